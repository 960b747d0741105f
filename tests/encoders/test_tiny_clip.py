"""tiny_clip: a real small CLIP trained on synthetic coloured-shape frames, saved and loaded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from decovln.core.encoders import retrieval, train_contrastive
from decovln.core.interfaces import ENCODERS

COLOURS = {"red": (220, 30, 30), "green": (30, 200, 40), "blue": (30, 40, 220), "yellow": (230, 220, 30)}
PLACES = {"left": slice(0, 8), "right": slice(8, 16)}


def shape_frames(n: int, seed: int) -> tuple[np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 40, size=(n, 16, 16, 3)).astype(np.uint8)
    captions = []
    for i in range(n):
        colour, place = rng.choice(list(COLOURS)), rng.choice(list(PLACES))
        images[i, 4:12, PLACES[place]] = COLOURS[colour]
        captions.append(f"{colour} block on the {place}")
    return images, captions


def small_encoder(**pretrain):
    return ENCODERS.build({
        "name": "tiny_clip", "image_size": 16, "patch_size": 4, "hidden_size": 32, "num_layers": 1,
        "num_heads": 2, "embed_dim": 32, "vocab_size": 300, "seed": 0,
        "pretrain": {"epochs": 20, "batch_size": 32, "lr": 3e-3, **pretrain},
    })


@pytest.fixture(scope="module")
def trained():
    torch.set_num_threads(1)
    images, captions = shape_frames(256, 0)
    encoder = small_encoder()
    encoder.prepare(captions + ["walk past the red sofa and stop at the door"])
    losses = train_contrastive(encoder, images, captions, seed=0)
    return encoder, losses


def test_training_lowers_loss_and_beats_chance(trained) -> None:
    encoder, losses = trained
    assert losses[-1] < 0.6 * losses[0]
    images, captions = shape_frames(96, 1)
    scores = retrieval(encoder, images, captions)
    assert scores["queries"] == 8
    assert scores["R@1"] >= 0.75 > 3 * scores["chance R@1"]


def test_outputs_are_unit_norm_and_resized(trained) -> None:
    encoder, _ = trained
    images = np.random.default_rng(0).integers(0, 255, size=(3, 40, 40, 3), dtype=np.uint8)  # resized to 16
    img = encoder.encode_images(images)
    txt = encoder.encode_texts(["red block on the left", "an instruction longer than anything seen " * 10])
    assert img.shape == (3, encoder.dim) and txt.shape == (2, encoder.dim)
    assert torch.allclose(img.norm(dim=1), torch.ones(3), atol=1e-5)
    assert torch.allclose(txt.norm(dim=1), torch.ones(2), atol=1e-5)


def test_save_load_roundtrip(trained, tmp_path) -> None:
    encoder, _ = trained
    encoder.save(tmp_path)
    assert (tmp_path / "model" / "model.safetensors").is_file()
    again = small_encoder()
    again.load(tmp_path)
    images, captions = shape_frames(4, 2)
    assert torch.allclose(again.encode_images(images), encoder.encode_images(images), atol=1e-6)
    assert torch.allclose(again.encode_texts(captions), encoder.encode_texts(captions), atol=1e-6)


def test_errors_name_the_problem() -> None:
    with pytest.raises(RuntimeError, match="load_encoder"):
        small_encoder().encode_texts(["x"])
    with pytest.raises(ValueError, match="pretrain option"):
        small_encoder(epoch=3)
    with pytest.raises(ValueError, match="multiple of patch_size"):
        ENCODERS.build({"name": "tiny_clip", "image_size": 30, "patch_size": 8})
    encoder, _ = small_encoder(), None
    encoder.prepare(["a b c"])
    with pytest.raises(ValueError, match=r"uint8 \[N, H, W, 3\]"):
        encoder.encode_images(np.zeros((2, 16, 16), np.float32))

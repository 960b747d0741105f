"""tiny_clip: a real small CLIP trained on synthetic coloured-shape frames (with and without depth),
saved and loaded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from decovln.core.depth import cell_log_depth
from decovln.core.interfaces import ENCODERS
from decovln.pipeline.training.encoder import depth_probe, retrieval, train_encoder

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


def shape_depth(images: np.ndarray) -> np.ndarray:
    """Metres ``[N, H, W, 1]``: the block 1 m away, before a floor from 2 m (bottom row) to 6 m (top)."""
    rows = images.shape[1]
    floor = np.broadcast_to(6.0 - 4.0 * np.arange(rows)[:, None] / (rows - 1), images.shape[1:3])
    return np.where(images.max(axis=-1) > 100, 1.0, floor)[..., None].astype(np.float32)


def small_encoder(depth_weight: float = 0.0, depth_cells: int = 2, **pretrain):
    return ENCODERS.build({
        "name": "tiny_clip", "image_size": 16, "patch_size": 4, "hidden_size": 32, "num_layers": 1,
        "num_heads": 2, "embed_dim": 32, "vocab_size": 300, "seed": 0,
        "depth_weight": depth_weight, "depth_cells": depth_cells,
        "pretrain": {"epochs": 20, "batch_size": 32, "lr": 3e-3, **pretrain},
    })


@pytest.fixture(scope="module")
def trained():
    torch.set_num_threads(1)
    images, captions = shape_frames(256, 0)
    encoder = small_encoder()
    encoder.prepare(captions + ["walk past the red sofa and stop at the door"])
    losses = train_encoder(encoder, images, captions, seed=0)
    return encoder, losses


@pytest.fixture(scope="module")
def depth_trained():
    torch.set_num_threads(1)
    images, captions = shape_frames(256, 0)
    encoder = small_encoder(depth_weight=1.0)
    encoder.prepare(captions)
    untrained = predict_error(encoder, shape_frames(64, 1)[0])
    losses = train_encoder(encoder, images, captions, seed=0, depth=shape_depth(images))
    return encoder, losses, untrained


def predict_error(encoder, images: np.ndarray) -> float:
    """Mean absolute error (m) of the depth head on the 8x8 cells of ``images``."""
    truth = torch.expm1(cell_log_depth(shape_depth(images), 4, 2))
    truth = truth.reshape(-1, 4, 4, 2, 2).permute(0, 1, 3, 2, 4).reshape(-1, 8, 8)
    return float((encoder.predict_depth(images) - truth).abs().mean())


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


def test_cell_log_depth_is_patch_major() -> None:
    depth = np.arange(16, dtype=np.float32).reshape(1, 4, 4, 1)
    cells = torch.expm1(cell_log_depth(depth, grid=2, cells=2))
    assert torch.allclose(cells[0, 1], torch.tensor([2.0, 3.0, 6.0, 7.0]))  # top-right patch, row-major cells
    assert torch.allclose(cells[0, 2], torch.tensor([8.0, 9.0, 12.0, 13.0]))
    means = torch.expm1(cell_log_depth(depth, grid=2, cells=1))  # area average over each 2x2 patch
    assert torch.allclose(means[0, :, 0], torch.tensor([2.5, 4.5, 10.5, 12.5]))


def test_depth_head_learns_depth(depth_trained) -> None:
    encoder, losses, untrained = depth_trained
    assert losses[-1] < 0.6 * losses[0]
    images, _ = shape_frames(64, 1)
    trained = predict_error(encoder, images)
    assert trained < 0.3 * untrained and trained < 0.3
    assert encoder.patch_features(images).shape == (64, 16, 32)


def test_depth_training_puts_depth_in_the_patch_tokens(depth_trained, trained) -> None:
    train, _ = shape_frames(128, 2)
    val, _ = shape_frames(64, 3)
    probe = depth_probe(depth_trained[0], train, shape_depth(train), val, shape_depth(val), cells=2)
    contrastive_only = depth_probe(trained[0], train, shape_depth(train), val, shape_depth(val), cells=2)
    assert probe["cells"] == 64 and probe["frames"] == 64
    assert probe["constant MAE"] == pytest.approx(contrastive_only["constant MAE"])
    assert probe["MAE"] < 0.3 * probe["constant MAE"] and probe["MAE"] < 0.5 * contrastive_only["MAE"]


def test_depth_head_save_load_roundtrip(depth_trained, tmp_path) -> None:
    encoder, _, _ = depth_trained
    encoder.save(tmp_path)
    assert (tmp_path / "depth_head.safetensors").is_file()
    again = small_encoder(depth_weight=1.0)
    again.load(tmp_path)
    images, _ = shape_frames(4, 4)
    assert torch.allclose(again.predict_depth(images), encoder.predict_depth(images), atol=1e-6)
    assert again.vision_checkpoint() == str(tmp_path / "model")


def test_missing_depth_head_is_named(trained, tmp_path) -> None:
    encoder, _ = trained
    encoder.save(tmp_path)
    assert not (tmp_path / "depth_head.safetensors").exists()
    with pytest.raises(FileNotFoundError, match=f"{tmp_path}.*depth_head"):
        small_encoder(depth_weight=1.0).load(tmp_path)
    with pytest.raises(RuntimeError, match="depth_weight"):
        encoder.predict_depth(shape_frames(1, 0)[0])


@pytest.mark.parametrize("options,name", [({"depth_weight": -1.0}, "depth_weight"),
                                          ({"depth_cells": 0}, "depth_cells"),
                                          ({"depth_cells": 3}, "depth_cells")])
def test_bad_depth_options_are_named(options, name) -> None:
    with pytest.raises(ValueError, match=name):
        small_encoder(**options)


def test_encode_frames_gives_embedding_and_depth_estimate_in_one_pass(depth_trained, trained) -> None:
    encoder = depth_trained[0]
    images, _ = shape_frames(6, 5)
    embedding, estimate = encoder.encode_frames(images)
    assert torch.allclose(embedding, encoder.encode_images(images), atol=1e-5)
    assert torch.allclose(estimate, encoder.predict_depth(images), atol=1e-5)
    embedding, estimate = trained[0].encode_frames(images)
    assert estimate is None and torch.allclose(embedding, trained[0].encode_images(images), atol=1e-6)

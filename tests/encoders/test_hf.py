"""hf: tiny CLIP and SigLIP models of the real classes, saved to disk and loaded by path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from decovln.core.interfaces import ENCODERS
from decovln.core.tokenizers import train_tokenizer

TOWER = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2)


def save_tiny(kind: str, directory) -> None:
    from transformers import CLIPConfig, CLIPImageProcessor, CLIPModel, SiglipConfig, SiglipImageProcessor, SiglipModel

    tok = train_tokenizer(["a red chair in the kitchen", "walk to the blue sofa"], vocab_size=300)
    torch.manual_seed(0)
    text = dict(vocab_size=len(tok), max_position_embeddings=32, pad_token_id=tok.pad_token_id,
                bos_token_id=tok.bos_token_id, eos_token_id=tok.eos_token_id, **TOWER)
    vision = dict(image_size=32, patch_size=8, **TOWER)
    if kind == "clip":
        model = CLIPModel(CLIPConfig(text_config=text, vision_config=vision, projection_dim=24))
        processor = CLIPImageProcessor(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32})
    else:
        model = SiglipModel(SiglipConfig(text_config=text, vision_config=vision))
        processor = SiglipImageProcessor(size={"height": 32, "width": 32})
    model.save_pretrained(directory)
    processor.save_pretrained(directory)
    tok.save_pretrained(directory)


@pytest.mark.parametrize("kind,dim", [("clip", 24), ("siglip", 32)])
def test_loads_a_saved_checkpoint_by_path(kind: str, dim: int, tmp_path) -> None:
    save_tiny(kind, tmp_path)
    encoder = ENCODERS.build({"name": "hf", "model": str(tmp_path), "max_text_length": 32})
    images = np.random.default_rng(0).integers(0, 255, size=(3, 48, 64, 3), dtype=np.uint8)
    img = encoder.encode_images(images)
    txt = encoder.encode_texts(["a red chair", "walk to the blue sofa and stop"])
    assert encoder.dim == dim and img.shape == (3, dim) and txt.shape == (2, dim)
    assert torch.allclose(img.norm(dim=1), torch.ones(3), atol=1e-5)
    assert torch.allclose(txt.norm(dim=1), torch.ones(2), atol=1e-5)
    assert not torch.allclose(img[0], img[1])


def test_missing_model_is_named(tmp_path) -> None:
    with pytest.raises(ValueError, match="model="):
        ENCODERS.build({"name": "hf", "model": str(tmp_path / "nowhere")})

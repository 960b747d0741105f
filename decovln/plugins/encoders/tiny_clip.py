"""``tiny_clip``: a small transformers ``CLIPModel`` and a BPE tokenizer, both trained here.

Built from a small config (default: 64 px images, 8 px patches, width 128, 3 layers per tower);
``prepare`` trains the tokenizer on the caption corpus and initialises the weights from ``seed``;
``task=pretrain_encoder`` trains it contrastively (see ``decovln.core.encoders``). Saved with
``save_pretrained`` (safetensors).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from decovln.core.interfaces import ENCODERS, TrainableEncoder
from decovln.core.text import train_tokenizer

PRETRAIN_DEFAULTS: dict[str, Any] = {
    "frames_per_scene": 100,
    "val_frames_per_scene": 40,
    "min_object_fraction": 0.01,
    "max_objects": 3,
    "epochs": 10,
    "batch_size": 128,
    "lr": 1.0e-3,
    "weight_decay": 0.05,
    "num_threads": 2,
}


@ENCODERS.register("tiny_clip")
class TinyClipEncoder(TrainableEncoder):
    """Small CLIP trained here; ``dim`` = ``embed_dim``; images are resized to ``image_size``."""

    def __init__(
        self,
        image_size: int = 64,
        patch_size: int = 8,
        hidden_size: int = 128,
        num_layers: int = 3,
        num_heads: int = 4,
        embed_dim: int = 128,
        vocab_size: int = 1000,
        max_text_length: int = 48,
        seed: int = 0,
        batch_size: int = 256,
        device: str = "cpu",
        pretrain: dict[str, Any] | None = None,
    ) -> None:
        if image_size % patch_size:
            raise ValueError(f"encoder 'tiny_clip': image_size {image_size} must be a multiple of patch_size {patch_size}")
        if hidden_size % num_heads:
            raise ValueError(f"encoder 'tiny_clip': hidden_size {hidden_size} must be a multiple of num_heads {num_heads}")
        unknown = sorted(set(pretrain or {}) - set(PRETRAIN_DEFAULTS))
        if unknown:
            raise ValueError(
                f"encoder 'tiny_clip': unknown pretrain option(s) {', '.join(unknown)}; "
                f"valid: {', '.join(PRETRAIN_DEFAULTS)}"
            )
        self.pretrain_options = {**PRETRAIN_DEFAULTS, **(pretrain or {})}
        self.image_size, self.patch_size = image_size, patch_size
        self.hidden_size, self.num_layers, self.num_heads = hidden_size, num_layers, num_heads
        self.dim, self.vocab_size, self.max_text_length = embed_dim, vocab_size, max_text_length
        self.seed, self.batch_size, self.device = seed, batch_size, torch.device(device)
        self.model = None
        self.tokenizer = None
        self._saved: Path | None = None

    # ------------------------------------------------------------------ building, saving
    def _config(self):
        from transformers import CLIPConfig

        tok = self.tokenizer
        tower = dict(hidden_size=self.hidden_size, intermediate_size=4 * self.hidden_size,
                     num_hidden_layers=self.num_layers, num_attention_heads=self.num_heads)
        return CLIPConfig(
            text_config=dict(vocab_size=len(tok), max_position_embeddings=self.max_text_length,
                             pad_token_id=tok.pad_token_id, bos_token_id=tok.bos_token_id,
                             eos_token_id=tok.eos_token_id, **tower),
            vision_config=dict(image_size=self.image_size, patch_size=self.patch_size, num_channels=3, **tower),
            projection_dim=self.dim,
        )

    def prepare(self, texts: Sequence[str]) -> None:
        from transformers import CLIPModel

        self.tokenizer = train_tokenizer(texts, vocab_size=self.vocab_size, lowercase=True)
        if self.tokenizer.eos_token_id == 2:  # CLIP treats eos id 2 as the legacy argmax pooling
            raise RuntimeError("tokenizer EOS id must not be 2 for CLIP pooling")
        torch.manual_seed(self.seed)
        self.model = CLIPModel(self._config()).to(self.device).eval()

    def module(self) -> torch.nn.Module:
        return self._ready()

    def save(self, directory: str | os.PathLike) -> None:
        self._ready().save_pretrained(Path(directory) / "model", safe_serialization=True)
        self.tokenizer.save_pretrained(Path(directory) / "tokenizer")

    def load(self, directory: str | os.PathLike) -> None:
        from transformers import CLIPModel, PreTrainedTokenizerFast

        directory = Path(directory)
        self.tokenizer = PreTrainedTokenizerFast.from_pretrained(directory / "tokenizer")
        self.model = CLIPModel.from_pretrained(directory / "model").to(self.device).eval()
        if self.model.config.vision_config.image_size != self.image_size or self.model.config.projection_dim != self.dim:
            raise ValueError(f"{directory}: saved tiny_clip does not match this config (image_size, embed_dim)")
        self._saved = directory / "model"

    def vision_checkpoint(self) -> str | None:
        """The saved ``CLIPModel`` folder (after ``load``): its vision tower can seed a policy's."""
        return None if self._saved is None else str(self._saved)

    def _ready(self):
        if self.model is None:
            raise RuntimeError(
                "encoder 'tiny_clip' has no weights yet: get it with decovln.core.encoders.load_encoder(cfg), "
                "which trains it (task=pretrain_encoder) or loads it from the artifact cache"
            )
        return self.model

    # ------------------------------------------------------------------ features
    def _pixels(self, images: np.ndarray) -> torch.Tensor:
        images = np.asarray(images)
        if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
            raise ValueError(f"encode_images expects uint8 [N, H, W, 3], got {images.dtype} {list(images.shape)}")
        x = torch.from_numpy(images).to(self.device).permute(0, 3, 1, 2).float() / 255.0
        if x.shape[-2:] != (self.image_size, self.image_size):
            x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", antialias=True, align_corners=False)
        return (x - 0.5) / 0.5

    def _tokens(self, texts: Sequence[str]) -> dict[str, torch.Tensor]:
        tok = self.tokenizer
        body = self.max_text_length - 2
        rows = [[tok.bos_token_id, *tok.encode(t, add_special_tokens=False)[:body], tok.eos_token_id] for t in texts]
        width = max(len(r) for r in rows)
        ids = torch.full((len(rows), width), tok.pad_token_id, dtype=torch.long)
        mask = torch.zeros((len(rows), width), dtype=torch.long)
        for i, r in enumerate(rows):
            ids[i, : len(r)] = torch.tensor(r)
            mask[i, : len(r)] = 1
        return {"input_ids": ids.to(self.device), "attention_mask": mask.to(self.device)}

    def _image_features(self, pixels: torch.Tensor) -> torch.Tensor:
        return F.normalize(self._ready().get_image_features(pixel_values=pixels).pooler_output, dim=-1)

    def _text_features(self, texts: Sequence[str]) -> torch.Tensor:
        return F.normalize(self._ready().get_text_features(**self._tokens(texts)).pooler_output, dim=-1)

    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        model = self._ready()
        model.eval()
        with torch.inference_mode():
            out = [self._image_features(self._pixels(images[i : i + self.batch_size]))
                   for i in range(0, len(images), self.batch_size)]
        return torch.cat(out).float().cpu() if out else torch.empty(0, self.dim)

    def encode_texts(self, texts: Sequence[str]) -> torch.Tensor:
        model = self._ready()
        model.eval()
        texts = list(texts)
        with torch.inference_mode():
            out = [self._text_features(texts[i : i + self.batch_size]) for i in range(0, len(texts), self.batch_size)]
        return torch.cat(out).float().cpu() if out else torch.empty(0, self.dim)

    def contrastive_loss(self, images: np.ndarray, texts: Sequence[str]) -> torch.Tensor:
        """Symmetric InfoNCE where every pair with the same caption counts as a positive."""
        img = self._image_features(self._pixels(images))
        txt = self._text_features(texts)
        logits = self._ready().logit_scale.exp().clamp(max=100.0) * txt @ img.T
        codes = {t: i for i, t in enumerate(dict.fromkeys(texts))}
        ids = torch.tensor([codes[t] for t in texts], device=logits.device)
        same = (ids[:, None] == ids[None, :]).float()
        target = same / same.sum(dim=1, keepdim=True)
        return 0.5 * (torch.sum(-target * F.log_softmax(logits, dim=1), dim=1).mean()
                      + torch.sum(-target * F.log_softmax(logits.T, dim=1), dim=1).mean())

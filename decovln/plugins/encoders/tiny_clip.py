"""``tiny_clip``: a small transformers ``CLIPModel`` and a BPE tokenizer, both trained here.

Built from a small config (default: 64 px images, 8 px patches, width 128, 3 layers per tower);
``prepare`` trains the tokenizer on the caption corpus and initialises the weights from ``seed``;
``task=pretrain_encoder`` trains it contrastively (see ``decovln.pipeline.graph.encoder``) and, with
``depth_weight > 0``, with dense depth supervision: a linear head on the vision tower's last-layer
patch tokens predicts log1p of the mean depth of ``depth_cells x depth_cells`` cells of every patch,
so the tokens a policy's vision tower starts from carry geometry. Saved with ``save_pretrained``
(safetensors) into ``model/`` (a plain ``CLIPModel``), ``tokenizer/`` and ``depth_head.safetensors``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from decovln.core.depth import cell_log_depth
from decovln.core.interfaces import ENCODERS, TrainableEncoder
from decovln.core.tokenizers import train_tokenizer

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
DEPTH_HEAD = "depth_head.safetensors"


@ENCODERS.register("tiny_clip")
class TinyClipEncoder(TrainableEncoder):
    """Small CLIP trained here; ``dim`` = ``embed_dim``; images are resized to ``image_size``.

    ``depth_weight``: weight of the L1 depth loss on log1p metres (0: contrastive only, no head);
    ``depth_cells``: depth cells per patch side (must divide ``patch_size``).
    """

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
        depth_weight: float = 0.0,
        depth_cells: int = 2,
        pretrain: dict[str, Any] | None = None,
    ) -> None:
        if image_size % patch_size:
            raise ValueError(f"encoder 'tiny_clip': image_size {image_size} must be a multiple of patch_size {patch_size}")
        if not depth_weight >= 0:
            raise ValueError(f"encoder 'tiny_clip': depth_weight must be >= 0, got {depth_weight}")
        if depth_cells < 1 or patch_size % depth_cells:
            raise ValueError(
                f"encoder 'tiny_clip': depth_cells must be >= 1 and divide patch_size {patch_size}, got {depth_cells}"
            )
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
        self.grid = image_size // patch_size
        self.depth_weight, self.depth_cells = float(depth_weight), depth_cells
        self.model = None
        self.depth_head: torch.nn.Linear | None = None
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
        self.depth_head = self._new_depth_head()

    def _new_depth_head(self) -> torch.nn.Linear | None:
        """``Linear(hidden_size, depth_cells**2)`` when ``depth_weight > 0`` (from the seeded global RNG)."""
        if self.depth_weight == 0:
            return None
        return torch.nn.Linear(self.hidden_size, self.depth_cells**2).to(self.device)

    def module(self) -> torch.nn.Module:
        model = self._ready()
        if self.depth_head is None:
            return model
        return torch.nn.ModuleDict({"clip": model, "depth_head": self.depth_head})

    def save(self, directory: str | os.PathLike) -> None:
        from safetensors.torch import save_file

        self._ready().save_pretrained(Path(directory) / "model", safe_serialization=True)
        self.tokenizer.save_pretrained(Path(directory) / "tokenizer")
        if self.depth_head is not None:
            weights = {k: v.detach().cpu() for k, v in self.depth_head.state_dict().items()}
            save_file(weights, Path(directory) / DEPTH_HEAD)

    def load(self, directory: str | os.PathLike) -> None:
        from safetensors.torch import load_file
        from transformers import CLIPModel, PreTrainedTokenizerFast

        directory = Path(directory)
        self.tokenizer = PreTrainedTokenizerFast.from_pretrained(directory / "tokenizer")
        self.model = CLIPModel.from_pretrained(directory / "model").to(self.device).eval()
        if self.model.config.vision_config.image_size != self.image_size or self.model.config.projection_dim != self.dim:
            raise ValueError(f"{directory}: saved tiny_clip does not match this config (image_size, embed_dim)")
        self.depth_head = self._new_depth_head()
        if self.depth_head is not None:
            if not (directory / DEPTH_HEAD).is_file():
                raise FileNotFoundError(
                    f"{directory}: no {DEPTH_HEAD} for tiny_clip with depth_weight {self.depth_weight} "
                    "(saved by an encoder trained without depth)"
                )
            self.depth_head.load_state_dict(load_file(directory / DEPTH_HEAD))
        self._saved = directory / "model"

    def vision_checkpoint(self) -> str | None:
        """The saved ``CLIPModel`` folder (after ``load``): its vision tower can seed a policy's."""
        return None if self._saved is None else str(self._saved)

    def _ready(self):
        if self.model is None:
            raise RuntimeError(
                "encoder 'tiny_clip' has no weights yet: get it with decovln.pipeline.graph.encoder.load_encoder(cfg), "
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

    def _patch_tokens(self, pixels: torch.Tensor) -> torch.Tensor:
        return self._ready().vision_model(pixel_values=pixels).last_hidden_state[:, 1:]

    def _text_features(self, texts: Sequence[str]) -> torch.Tensor:
        return F.normalize(self._ready().get_text_features(**self._tokens(texts)).pooler_output, dim=-1)

    def _over_images(self, images: np.ndarray, features: Callable[[torch.Tensor], torch.Tensor],
                     empty: tuple[int, ...]) -> torch.Tensor:
        """``features(pixels)`` over batches of ``images`` in inference mode, concatenated on the CPU."""
        model = self._ready()
        if model.training:  # (eval() walks every module: 5 % of a demo collection when called per batch)
            model.eval()
        with torch.inference_mode():
            out = [features(self._pixels(images[i : i + self.batch_size]))
                   for i in range(0, len(images), self.batch_size)]
        return torch.cat(out).float().cpu() if out else torch.empty(0, *empty)

    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        return self._over_images(images, self._image_features, (self.dim,))

    def patch_features(self, images: np.ndarray) -> torch.Tensor:
        """Last-layer patch tokens ``[N, grid*grid, hidden_size]`` (CLS dropped, row-major patch grid):
        what a policy's vision tower started from this encoder reads."""
        return self._over_images(images, self._patch_tokens, (self.grid**2, self.hidden_size))

    def _metres(self, patches: torch.Tensor) -> torch.Tensor:
        """The depth head over patch tokens -> metres ``[N, grid*depth_cells, grid*depth_cells]``."""
        g, c = self.grid, self.depth_cells
        return torch.expm1(self.depth_head(patches)).reshape(-1, g, g, c, c).permute(0, 1, 3, 2, 4).reshape(-1, g * c, g * c)

    def predict_depth(self, images: np.ndarray) -> torch.Tensor:
        """The depth head's estimate, metres ``[N, grid*depth_cells, grid*depth_cells]`` (mean per cell)."""
        if self.depth_head is None:
            raise RuntimeError("encoder 'tiny_clip' has no depth head: set depth_weight > 0 and pretrain it")
        side = self.grid * self.depth_cells
        return self._over_images(images, lambda px: self._metres(self._patch_tokens(px)), (side, side))

    def _frame_features(self, pixels: torch.Tensor) -> torch.Tensor:
        """One pass of the tower: the unit-norm embedding and the flattened depth estimate, side by side."""
        vision = self._ready().get_image_features(pixel_values=pixels)
        depth = self._metres(vision.last_hidden_state[:, 1:])
        return torch.cat([F.normalize(vision.pooler_output, dim=-1), depth.flatten(1)], dim=1)

    def encode_frames(self, images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The embedding and, with a depth head, its depth estimate (``predict_depth``) in one pass."""
        if self.depth_head is None:
            return self.encode_images(images), None
        side = self.grid * self.depth_cells
        both = self._over_images(images, self._frame_features, (self.dim + side * side,))
        return both[:, : self.dim], both[:, self.dim:].reshape(-1, side, side)

    def encode_texts(self, texts: Sequence[str]) -> torch.Tensor:
        model = self._ready()
        if model.training:
            model.eval()
        texts = list(texts)
        with torch.inference_mode():
            out = [self._text_features(texts[i : i + self.batch_size]) for i in range(0, len(texts), self.batch_size)]
        return torch.cat(out).float().cpu() if out else torch.empty(0, self.dim)

    def pretrain_loss(self, images: np.ndarray, texts: Sequence[str],
                      depth: np.ndarray | None = None) -> torch.Tensor:
        """Symmetric InfoNCE where every pair with the same caption counts as a positive, plus
        ``depth_weight`` x L1 between the depth head and log1p cell depth when ``depth`` is given."""
        model = self._ready()
        vision = model.get_image_features(pixel_values=self._pixels(images))
        img = F.normalize(vision.pooler_output, dim=-1)
        txt = self._text_features(texts)
        logits = model.logit_scale.exp().clamp(max=100.0) * txt @ img.T
        codes = {t: i for i, t in enumerate(dict.fromkeys(texts))}
        ids = torch.tensor([codes[t] for t in texts], device=logits.device)
        same = (ids[:, None] == ids[None, :]).float()
        target = same / same.sum(dim=1, keepdim=True)
        loss = 0.5 * (torch.sum(-target * F.log_softmax(logits, dim=1), dim=1).mean()
                      + torch.sum(-target * F.log_softmax(logits.T, dim=1), dim=1).mean())
        if depth is None or self.depth_head is None:
            return loss
        predicted = self.depth_head(vision.last_hidden_state[:, 1:])
        truth = cell_log_depth(depth, self.grid, self.depth_cells).to(predicted.device)
        return loss + self.depth_weight * F.l1_loss(predicted, truth)

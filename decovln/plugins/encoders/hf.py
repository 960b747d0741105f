"""``hf``: any hub CLIP / SigLIP checkpoint (by name or local path) as an encoder.

Loads ``AutoModel`` with its ``AutoImageProcessor`` and ``AutoTokenizer`` and uses the model's
``get_image_features`` / ``get_text_features``; outputs are L2-normalised.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from decovln.core.interfaces import ENCODERS, Encoder


def _features(output) -> torch.Tensor:
    """transformers 5 returns a model output whose ``pooler_output`` is the projected feature."""
    return output if isinstance(output, torch.Tensor) else output.pooler_output


@ENCODERS.register("hf")
class HFEncoder(Encoder):
    """A pretrained dual encoder; ``model`` is a hub id or a directory saved with ``save_pretrained``."""

    def __init__(self, model: str, device: str = "cpu", batch_size: int = 64, max_text_length: int = 64) -> None:
        from transformers import AutoImageProcessor, AutoModel, AutoTokenizer

        try:
            self.model = AutoModel.from_pretrained(model).to(device).eval()
            self.processor = AutoImageProcessor.from_pretrained(model)
            self.tokenizer = AutoTokenizer.from_pretrained(model)
        except (OSError, ValueError) as exc:
            raise ValueError(f"encoder 'hf': cannot load model={model!r} (a hub id or a local directory): {exc}") from exc
        if not (hasattr(self.model, "get_image_features") and hasattr(self.model, "get_text_features")):
            raise ValueError(f"encoder 'hf': {model!r} is a {type(self.model).__name__}, not a CLIP/SigLIP dual encoder")
        self.device, self.batch_size, self.max_text_length = torch.device(device), batch_size, max_text_length
        self.checkpoint = model
        self.dim = int(self.model.config.projection_dim if hasattr(self.model.config, "projection_dim")
                       else self.model.config.text_config.hidden_size)
        # SigLIP text towers are trained on max-length padding; CLIP pools at the EOS token
        self.padding = "max_length" if "siglip" in type(self.model).__name__.lower() else True

    def vision_checkpoint(self) -> str | None:
        return self.checkpoint

    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        images = np.asarray(images)
        if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
            raise ValueError(f"encode_images expects uint8 [N, H, W, 3], got {images.dtype} {list(images.shape)}")
        out = []
        with torch.inference_mode():
            for i in range(0, len(images), self.batch_size):
                pixels = self.processor(images=list(images[i : i + self.batch_size]), return_tensors="pt")["pixel_values"]
                out.append(F.normalize(_features(self.model.get_image_features(pixel_values=pixels.to(self.device))), dim=-1))
        return torch.cat(out).float().cpu() if out else torch.empty(0, self.dim)

    def encode_texts(self, texts: Sequence[str]) -> torch.Tensor:
        texts = list(texts)
        out = []
        with torch.inference_mode():
            for i in range(0, len(texts), self.batch_size):
                tokens = self.tokenizer(texts[i : i + self.batch_size], padding=self.padding, truncation=True,
                                        max_length=self.max_text_length, return_tensors="pt")
                tokens = {k: v.to(self.device) for k, v in tokens.items() if k in ("input_ids", "attention_mask")}
                out.append(F.normalize(_features(self.model.get_text_features(**tokens)), dim=-1))
        return torch.cat(out).float().cpu() if out else torch.empty(0, self.dim)

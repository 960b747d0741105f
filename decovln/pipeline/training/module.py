"""``PolicyModule``: Lightning training of any ``TrainablePolicy`` (AdamW, warmup + cosine), on one
process or data-parallel (``decovln.pipeline.training.strategy``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import lightning as L
import torch

from decovln.core.interfaces import TrainablePolicy
from decovln.pipeline.training.strategy import shard


@dataclass(frozen=True)
class OptimConfig:
    """AdamW with separate peak learning rates (paper: 2e-5 LM + projector, 5e-6 vision tower).

    ``freeze_vision``: the vision tower gets no gradients and no optimizer group.
    """

    lr_lm: float = 1e-3
    lr_vision: float = 2.5e-4
    freeze_vision: bool = False
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_ratio: float = 0.05
    min_lr_ratio: float = 0.1

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | None) -> "OptimConfig":
        options = dict(options or {})
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ValueError(f"optim: unknown option(s) {', '.join(unknown)}; valid: {', '.join(valid)}")
        if "betas" in options:
            options["betas"] = tuple(options["betas"])
        return cls(**options)


def warmup_cosine(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Learning-rate multiplier: linear warmup to 1, then cosine down to ``min_ratio``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


class PolicyModule(L.LightningModule):
    """Trains ``policy.model`` on ``policy.loss_terms``.

    Across the N processes of a data-parallel fit each loss term's numerator is divided by its
    denominator summed over the ranks (times N, as DDP and FSDP average gradients), so that N ranks
    with a share of a batch each take the step one process takes on the whole batch. A training
    batch comes as ``(batch, loss scale)``: scale 0 marks a rank's stand-in for an empty share
    (``decovln.pipeline.training.data``). ``sharded``: FSDP2 over the policy's ``shard_units()`` in
    ``configure_model``, with this module as the root unit; ``checkpointing``: the policy recomputes
    its layers' activations in the backward pass.
    """

    def __init__(self, policy: TrainablePolicy, optim: OptimConfig, sharded: bool = False,
                 checkpointing: bool = False, precision: str = "32-true") -> None:
        super().__init__()
        self.policy, self.optim = policy, optim
        self.model = policy.model
        self.sharded, self.checkpointing, self.precision = sharded, checkpointing, precision

    def configure_model(self) -> None:
        if self.checkpointing:
            self.policy.checkpoint_activations(True)
        if self.sharded:
            shard(self, self.policy.shard_units(), self.device_mesh["data_parallel"], self.precision)

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        return self.policy.loss_terms(batch)

    def on_fit_start(self) -> None:
        self.model.train()  # the policy keeps its model in eval mode for acting

    def _global_loss(self, terms: list[tuple[torch.Tensor, torch.Tensor]], scale: torch.Tensor) -> torch.Tensor:
        numerators = torch.stack([n for n, _ in terms]) * scale
        denominators = torch.stack([d.detach().to(numerators.dtype) for _, d in terms]) * scale
        world = self.trainer.world_size
        if world > 1:
            denominators = self.trainer.strategy.reduce(denominators.clone(), reduce_op="sum")
        return (numerators * world / denominators.clamp(min=1e-12)).sum()

    def _log(self, stage: str, batch: dict[str, torch.Tensor], loss: torch.Tensor, accuracy: torch.Tensor) -> None:
        size = int(batch["batch_size"]) if "batch_size" in batch else len(batch["input_ids"]) if "input_ids" in batch else None
        self.log(f"{stage}/loss", loss, prog_bar=True, batch_size=size, sync_dist=stage == "val")
        self.log(f"{stage}/chunk_accuracy", accuracy, prog_bar=True, batch_size=size, sync_dist=stage == "val")

    def training_step(self, batch: tuple[dict[str, torch.Tensor], torch.Tensor], batch_idx: int) -> torch.Tensor:
        batch, scale = batch
        terms, accuracy = self(batch)
        self._log("train", batch, sum(n.detach() / d.detach().clamp(min=1e-12) for n, d in terms), accuracy)
        return self._global_loss(terms, scale)

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        terms, accuracy = self(batch)
        self._log("val", batch, sum(n / d.clamp(min=1e-12) for n, d in terms), accuracy)

    def configure_optimizers(self) -> dict[str, Any]:
        o = self.optim
        groups = self.policy.parameter_groups(o.lr_lm, None if o.freeze_vision else o.lr_vision)
        optimizer = torch.optim.AdamW(groups, weight_decay=o.weight_decay, betas=o.betas)
        total = max(1, int(self.trainer.estimated_stepping_batches))
        warmup = max(1, int(o.warmup_ratio * total))
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda step: warmup_cosine(step, total, warmup, o.min_lr_ratio)
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

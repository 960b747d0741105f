"""The memory plan of a fit, from the config alone: before any download, before any GPU.

The policy builds its model on the meta device from its config node (``TrainablePolicy.model_shape``:
shapes, no weights) and describes it as a ``ModelShape``. The plan then gives, per GPU, what the fit
holds under the configured strategy, precision, process count and micro-batch:

* weights: the master copy, ``m`` bytes a parameter (4 under a ``*-mixed`` precision, which trains
  float32 weights; else the policy's ``dtype``); under FSDP ``1/N`` of it, plus the gathered 16-bit
  copies of the root unit (kept from forward to backward) and of two layer units (the one computing
  and the one prefetched);
* gradients: ``m`` bytes a trainable parameter (FSDP: ``1/N``, plus the root's and one unit's
  unsharded 16-bit gradients before they are reduced);
* AdamW state: two moments, ``2m`` bytes a trainable parameter (FSDP: ``1/N``);
* activations of one micro-batch (an estimate): per sample, each layer stack keeps ``stored``
  values a token per layer for the backward pass, in the compute type (2 bytes under ``*-mixed``);
  with activation checkpointing only each layer's input (``hidden`` values a token) and one layer's
  recomputed values at a time; plus the float32 logits of the labelled positions and their gradient.

Not counted: the CUDA context, communication buffers (DDP's gradient buckets add ``m`` bytes a
trainable parameter), allocator fragmentation; ``plan.reserve_gb`` stands for them. ``task=plan``
prints the plan of DDP and of FSDP side by side; a training task on GPUs whose configured plan
exceeds ``plan.gpu_memory_gb`` stops at start-up with that table's numbers (``check_plan``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omegaconf import DictConfig

from decovln.core.interfaces import POLICIES
from decovln.core.model_shape import ModelShape
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.training.strategy import SHARDED, data_parallel_size, is_mixed, trainer_options

GB = 1e9
STRATEGIES = ("ddp", SHARDED)
HALF_PRECISIONS = ("bf16-true", "16-true")  # Lightning casts the model: 16-bit weights, no master copy


@dataclass(frozen=True)
class MemoryPlan:
    """Per-GPU bytes of one configuration of a fit."""

    strategy: str
    processes: int
    micro_batch: int
    checkpointing: bool
    weights: float
    gradients: float
    optimizer: float
    activations: float
    budget: float | None  # bytes usable per GPU (null plan.gpu_memory_gb: none stated)

    @property
    def total(self) -> float:
        return self.weights + self.gradients + self.optimizer + self.activations

    @property
    def fits(self) -> bool:
        return self.budget is None or self.total <= self.budget


def activation_bytes(shape: ModelShape, checkpointing: bool, compute_bytes: int, freeze_vision: bool) -> float:
    """One training sample's activations: see the module docstring."""
    out = 2 * 4 * shape.logits
    for s in shape.stacks:
        if s.vision and freeze_vision:
            continue
        kept = s.layers * s.hidden + s.stored if checkpointing else s.layers * s.stored
        out += s.tokens * kept * compute_bytes
    return float(out)


def memory_plan(shape: ModelShape, strategy: str, processes: int, precision: str, micro_batch: int,
                checkpointing: bool, freeze_vision: bool, budget: float | None) -> MemoryPlan:
    """The per-GPU memory of ``shape`` trained with ``strategy`` (``ddp``: a whole replica per
    process; ``fsdp``: sharded over ``processes``) at ``precision``."""
    half = precision in HALF_PRECISIONS
    master = 4 if is_mixed({"precision": precision}) else 2 if half else shape.weight_bytes
    compute = 2 if half or is_mixed({"precision": precision}) else master
    trainable = shape.total - (shape.vision if freeze_vision else shape.frozen)
    if strategy == SHARDED:
        weights = shape.total * master / processes + (shape.root + 2 * shape.largest_unit) * compute
        gradients = trainable * master / processes + (shape.root + shape.largest_unit) * compute
        optimizer = trainable * 2 * master / processes
    else:
        weights, gradients, optimizer = shape.total * master, trainable * master, trainable * 2 * master
    activations = micro_batch * activation_bytes(shape, checkpointing, compute, freeze_vision)
    return MemoryPlan(strategy, processes, micro_batch, checkpointing, float(weights), float(gradients),
                      float(optimizer), activations, budget)


def configured_plans(cfg: DictConfig) -> tuple[ModelShape, dict[str, MemoryPlan], str] | None:
    """The policy's shape, its plan under DDP and under FSDP with the configured process count,
    precision, micro-batch and checkpointing, and the configured strategy's name; ``None`` for a
    policy without a ``model_shape``."""
    trainer = trainer_options(cfg.trainer)
    shape = POLICIES.get(cfg.policy.name).model_shape(resolved_dict(cfg.policy), int(cfg.memory.get("k", 0)),
                                                      int(cfg.plan.episode_steps))
    if shape is None:
        return None
    processes = data_parallel_size(trainer)
    if processes < 1:
        raise ValueError(f"trainer.devices={trainer.get('devices')!r} counts the GPUs of this machine, which has none: "
                         "give the GPUs per node the plan is for, e.g. trainer.devices=8")
    micro = int(cfg.sft.sequence_batch_size if shape.packed else cfg.sft.data.batch_size)
    gpu = cfg.plan.gpu_memory_gb
    budget = None if gpu is None else (float(gpu) - float(cfg.plan.reserve_gb)) * GB
    options = dict(processes=processes, precision=str(trainer.get("precision", "32-true")), micro_batch=micro,
                   checkpointing=bool(trainer.get("activation_checkpointing", False)),
                   freeze_vision=bool(cfg.sft.optim.freeze_vision), budget=budget)
    plans = {s: memory_plan(shape, s, **options) for s in STRATEGIES}
    if not options["checkpointing"]:  # what FSDP with activation checkpointing (trainer=fsdp's default) would take
        plans[f"{SHARDED} + activation checkpointing"] = memory_plan(shape, SHARDED, **{**options, "checkpointing": True})
    configured = SHARDED if trainer.get("strategy") == SHARDED else "ddp"
    return shape, plans, configured


def plan_rows(plans: dict[str, MemoryPlan], configured: str) -> list[list[Any]]:
    rows = []
    for name, p in plans.items():
        fits = "-" if p.budget is None else "yes" if p.fits else "NO"
        rows.append([name + (" (configured)" if name == configured else ""), p.processes, p.micro_batch,
                     f"{p.weights / GB:.1f}", f"{p.gradients / GB:.1f}", f"{p.optimizer / GB:.1f}",
                     f"{p.activations / GB:.1f}", f"{p.total / GB:.1f}", fits])
    return rows


PLAN_COLUMNS = ["strategy", "GPUs", "micro-batch", "weights GB", "gradients GB", "AdamW GB", "activations GB",
                "total GB / GPU", "fits"]


def check_plan(cfg: DictConfig) -> None:
    """Stop a GPU training task whose configured plan exceeds ``plan.gpu_memory_gb`` (before any
    download), naming what would fit."""
    planned = configured_plans(cfg)
    if planned is None:
        return
    shape, plans, configured = planned
    plan = plans[configured]
    if plan.fits:
        return
    budget = f"{cfg.plan.gpu_memory_gb:g} GB less plan.reserve_gb={cfg.plan.reserve_gb:g}"
    fitting = [name for name, p in plans.items() if p.fits]
    advice = (f"trainer=fsdp fits ({', '.join(fitting)}: {plans[fitting[0]].total / GB:.1f} GB)" if fitting and configured != SHARDED
              else "more GPUs (trainer.devices, trainer.num_nodes), a smaller micro-batch with "
                   "trainer.accumulate_grad_batches, or trainer.activation_checkpointing=true")
    raise ValueError(
        f"trainer: policy {cfg.policy.name!r} has {shape.total / 1e9:.2f} B parameters; trained with strategy "
        f"{configured} on {plan.processes} GPU(s) it needs {plan.total / GB:.1f} GB per GPU (weights {plan.weights / GB:.1f}, "
        f"gradients {plan.gradients / GB:.1f}, AdamW {plan.optimizer / GB:.1f}, activations {plan.activations / GB:.1f}) "
        f"and plan.gpu_memory_gb gives {budget}; {advice}; python -m decovln task=plan prints the plan")

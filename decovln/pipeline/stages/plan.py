"""``task=plan``: the memory plan of training the configured policy, from the config alone (no
weights, no download; ``decovln.pipeline.training.plan``): parameters per module, the tokens of one
training sample, and per GPU the weights, gradients, AdamW state and activations under DDP and
under FSDP with the configured GPUs, precision and micro-batch."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.core.progress import print_table
from decovln.pipeline.tasks import TASKS, RunContext
from decovln.pipeline.training.plan import GB, PLAN_COLUMNS, configured_plans, plan_rows
from decovln.pipeline.training.strategy import trainer_options


@TASKS.register("plan")
def plan(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    planned = configured_plans(cfg)
    if planned is None:
        raise ValueError(f"task=plan: policy {cfg.policy.name!r} gives no model shape to plan (the vlm policies do)")
    shape, plans, configured = planned
    rows = [[name, f"{count:,}"] for name, count in shape.parts.items()] + [["total", f"{shape.total:,}"]]
    print_table(f"policy {cfg.policy.name}: parameters (built on the meta device from its config)", ["module", "parameters"], rows)
    micro = plans[configured].micro_batch
    processes = plans[configured].processes
    accumulate = int(cfg.trainer.get("accumulate_grad_batches", 1) or 1)
    print(f"one training sample: {shape.sample_tokens:,} tokens, a {shape.sample}")
    print(f"global batch: {micro} per GPU x {processes} GPU(s) x {accumulate} accumulated = {micro * processes * accumulate}")
    gpu = cfg.plan.gpu_memory_gb
    budget = "no GPU memory stated" if gpu is None else f"{gpu:g} GB GPUs, {cfg.plan.reserve_gb:g} GB reserved"
    print_table(f"per-GPU memory, precision {trainer_options(cfg.trainer)['precision']} ({budget})", PLAN_COLUMNS, plan_rows(plans, configured))
    return {"parameters": shape.total, "parts": dict(shape.parts), "sample_tokens": shape.sample_tokens,
            "configured": configured,
            "plans": {name: {"total_gb": p.total / GB, "weights_gb": p.weights / GB, "gradients_gb": p.gradients / GB,
                             "optimizer_gb": p.optimizer / GB, "activations_gb": p.activations / GB, "fits": p.fits}
                      for name, p in plans.items()}}

"""``task=sft``: train (or find cached) the SFT artifact (``decovln.pipeline.graph.sft``) and print the
input ablation of its held-out houses."""

from __future__ import annotations

import json
from typing import Any

from omegaconf import DictConfig

from decovln.core.entries import is_complete
from decovln.pipeline.graph import sft as sft_artifact
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("sft")
def sft(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    fresh = not is_complete(sft_artifact.path(cfg, ctx))
    path = sft_artifact.artifact(cfg, ctx)
    print(f"sft checkpoint: {path}")
    report = path / sft_artifact.ABLATION_FILE
    if not fresh and report.exists():  # a fresh run printed it when it trained
        sft_artifact.report_ablation(json.loads(report.read_text()), ctx)
    return {"path": str(path)}


sft.trains_policy = True  # trains the policy when its artifact is missing: the memory plan is checked first

"""``task=ecf``: corrective fine-tuning of the SFT checkpoint (correction data + replay + VL QA).

``correction=trust_region`` (paper Algorithm 1) or ``correction=dagger`` picks how the data are
collected; ``correction=none`` has no ECF (the SFT checkpoint is the result). Artifacts and the
round structure: ``decovln.pipeline.graph.ecf``. Prints and logs the statistics of every collection round.
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.pipeline.graph import ecf as ecf_artifacts
from decovln.pipeline.graph import sft
from decovln.pipeline.graph.correction import print_stats
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("ecf")
def ecf(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    if cfg.correction.name == "none":
        path = sft.artifact(cfg, ctx)
        print(f"correction=none: no corrective fine-tuning; the policy is the SFT checkpoint {path}")
        return {"path": str(path), "rounds": []}
    reports = ecf_artifacts.round_reports(cfg, ctx)
    for r in reports:
        print_stats(f"{cfg.correction.name} round {r['stats']['round']}: correction data", r["stats"])
    path = ecf_artifacts.artifact(cfg, ctx)
    print(f"ecf checkpoint: {path}")
    return {"path": str(path), "rounds": reports}


ecf.trains_policy = True  # trains the policy when its artifact is missing: the memory plan is checked first

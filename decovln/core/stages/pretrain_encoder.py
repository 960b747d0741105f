"""``task=pretrain_encoder``: train the configured trainable encoder (tiny_clip); report retrieval and
the depth probe."""

from __future__ import annotations

import json
from typing import Any

from omegaconf import DictConfig

from decovln.core.artifacts import artifact_lock, atomic_write_json, is_complete
from decovln.core.encoders import (
    encoder_artifact,
    pretrain_encoder as run_pretraining,
    print_depth_probe,
    print_retrieval,
)
from decovln.core.interfaces import ENCODERS, TrainableEncoder
from decovln.core.progress import console
from decovln.core.tasks import TASKS, RunContext


@TASKS.register("pretrain_encoder")
def pretrain_encoder(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    """Trains once per config hash (``<cache>/encoder/<hash>``); a cached encoder is only re-reported."""
    if not isinstance(ENCODERS.build(cfg.encoder), TrainableEncoder):
        raise ValueError(f"task=pretrain_encoder: encoder={cfg.encoder.name} is not trained here (try encoder=tiny_clip)")
    path = encoder_artifact(cfg, ctx.cache_dir)
    if is_complete(path) and not cfg.task.force:
        console.print(f"encoder artifact exists: {path} (task.force=true retrains)")
        report = json.loads((path / "report.json").read_text())
    else:
        with artifact_lock(path):
            report = run_pretraining(cfg, path, ctx.logger)
    print_retrieval(report)
    print_depth_probe(report)
    trained = report["trained"]
    ctx.logger.log_metrics({f"encoder/val_unseen/{k}": v for k, v in trained.items()})
    if "depth_probe" in report:
        probe = report["depth_probe"]["trained"]
        ctx.logger.log_metrics({f"encoder/val_unseen/depth_probe/{k}": v for k, v in probe.items()})
    ctx.logger.log_table("encoder_retrieval", ["encoder", "R@1", "R@5", "chance R@1", "chance R@5"],
                         [[name, report[name]["R@1"], report[name]["R@5"], report[name]["chance R@1"],
                           report[name]["chance R@5"]] for name in ("untrained", "trained")])
    atomic_write_json(ctx.run_dir / "encoder_report.json", {"artifact": str(path), **report})
    return report

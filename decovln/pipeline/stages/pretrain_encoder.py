"""``task=pretrain_encoder``: train the configured trainable encoder (tiny_clip); report retrieval and
the depth probe."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.core.atomic import atomic_write_json
from decovln.core.interfaces import ENCODERS, TrainableEncoder
from decovln.core.progress import print_table
from decovln.pipeline.graph import encoder
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("pretrain_encoder")
def pretrain_encoder(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    """Trains once per config hash (``<cache>/encoder/<hash>``); a cached encoder is only re-reported."""
    if not isinstance(ENCODERS.build(cfg.encoder), TrainableEncoder):
        raise ValueError(f"task=pretrain_encoder: encoder={cfg.encoder.name} is not trained here (try encoder=tiny_clip)")
    path = encoder.encoder_artifact(cfg, ctx.cache_dir)
    report = encoder.report(cfg, ctx, force=bool(cfg.task.force))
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


def print_retrieval(report: dict[str, Any]) -> None:
    rows = [[name, report[name]["R@1"], report[name]["R@5"], report[name]["chance R@1"], report[name]["chance R@5"]]
            for name in ("untrained", "trained")]
    print_table(f"text→frame retrieval, val_unseen ({int(report['trained']['queries'])} captions, "
                f"{int(report['trained']['frames'])} frames)", ["encoder", "R@1", "R@5", "chance R@1", "chance R@5"], rows)


def print_depth_probe(report: dict[str, Any]) -> None:
    """The depth probe of a pretraining report, if it has one (encoders with ``patch_features``)."""
    if "depth_probe" not in report:
        return
    probe = report["depth_probe"]
    trained = probe["trained"]
    rows = [["constant (train mean per cell)", trained["constant MAE"]],
            ["untrained patch tokens", probe["untrained"]["MAE"]], ["trained patch tokens", trained["MAE"]]]
    print_table(f"depth probe, val_unseen ({int(trained['frames'])} frames, {int(trained['cells'])} cells each): "
                "mean absolute error", ["read-out", "MAE (m)"], rows)

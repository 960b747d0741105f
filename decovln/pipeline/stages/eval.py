"""``task=eval``: evaluate the configured policy and memory (``decovln.pipeline.graph.eval``), print
the metrics table (mean and 95 % bootstrap CI) and log it; the job leaves its records in its run
directory (``decovln.pipeline.jobs``) for the table of its sweep."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.core.progress import print_table
from decovln.pipeline.graph.eval import ENDINGS, evaluate
from decovln.pipeline.jobs import write_job
from decovln.pipeline.tasks import TASKS, RunContext

TABLE_KEYS = ("ne", "os", "sr", "spl", "ndtw", "sdtw")


def metrics_rows(summary: dict[str, dict[str, float]]) -> list[tuple[str, str]]:
    return [(k, f"{summary[k]['mean']:.3f} [{summary[k]['ci_low']:.3f}, {summary[k]['ci_high']:.3f}]") for k in TABLE_KEYS]


def report(cfg: DictConfig, ctx: RunContext, summary: dict[str, Any], label: str | None = None) -> None:
    """Print and log a finished evaluation's summary."""
    title = f"{label or cfg.policy.name} on {cfg.eval.split} ({len(summary['records'])} episodes, 95 % bootstrap CI)"
    if cfg.eval.get("ablate") is not None:
        title += f", {cfg.eval.ablate} ablated"
    print_table(title, ["metric", "mean [95 % CI]"], metrics_rows(summary)
                + [(f"ended by {e}", f"{summary[f'ended_by_{e}']['mean']:.1%}") for e in ENDINGS])
    ctx.logger.log_metrics({f"eval/{cfg.eval.split}/{k}": v["mean"] for k, v in summary.items() if isinstance(v, dict)})


@TASKS.register("eval")
def eval_stage(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    summary = evaluate(cfg, ctx)
    if "records" in summary:  # every shard is in: the job's results (decovln.pipeline.jobs)
        report(cfg, ctx, summary)
        write_job(ctx.run_dir, cfg, [(None, summary["records"], summary["folder"])], ctx.started)
    return summary


eval_stage.trains_policy = True  # trains the policy when its artifact is missing: the memory plan is checked first

"""``task=pipeline`` (the default): generate → pretrain encoder → collect → SFT → eval, then a table.

Each row of ``task.rows`` is a label and a list of overrides (``policy=vlm``, ``memory=uniform``)
composed on top of the job's own overrides; every row is evaluated on ``eval.split`` and the
results table (mean and 95 % bootstrap CI per metric) is printed and written as Markdown and CSV.
With ``task.baseline`` (a row label), every row also gets its SR and SPL difference from that row,
paired by episode, with a bootstrap CI. ``task=table`` is the same task without the main job's
rows, for experiments that list their own. Cached stages are skipped, so a second run only prints
the table again. The job leaves every row's records in its run directory (``decovln.pipeline.jobs``)
for the table of its sweep.
"""

from __future__ import annotations

import csv
import io
import time
from typing import Any

from hydra import compose
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from decovln.core.atomic import atomic_write_text
from decovln.core.metrics import paired_difference
from decovln.core.progress import print_table
from decovln.core.registry import RegistryError
from decovln.pipeline.checks import check_config
from decovln.pipeline.graph import demos, encoder, episodes, sft
from decovln.pipeline.graph.eval import evaluate
from decovln.pipeline.jobs import write_job
from decovln.pipeline.stages.eval import report
from decovln.pipeline.tasks import TASKS, RunContext

COLUMNS = ("ne", "os", "sr", "spl", "ndtw")


def compose_variant(cfg: DictConfig, overrides: list[str]) -> DictConfig:
    """The job's config with ``overrides`` applied after the job's own command-line overrides."""
    if not GlobalHydra.instance().is_initialized():
        raise RuntimeError("task=pipeline composes its rows with Hydra: run it as `python -m decovln task=pipeline`")
    job_overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    groups = {o.split("=", 1)[0] for o in overrides}
    kept = [o for o in job_overrides if o.split("=", 1)[0] not in groups]
    return compose(config_name="config", overrides=[*kept, *overrides])


def cell(summary: dict[str, Any], key: str) -> str:
    scale = 1 if key == "ne" else 100
    s = summary[key]
    return f"{s['mean'] * scale:.1f} [{s['ci_low'] * scale:.1f}, {s['ci_high'] * scale:.1f}]"


PAIRED = ("sr", "spl")


def row_cells(summary: dict[str, Any], baseline: dict[str, Any] | None = None) -> list[str]:
    """The metric cells of one row, the share of episodes the policy ended by STOP, and with a
    ``baseline`` summary the paired differences from it."""
    cells = [*[cell(summary, k) for k in COLUMNS], f"{100 * summary['ended_by_stop']['mean']:.0f}"]
    if baseline is not None:
        for key in PAIRED:
            if summary is baseline:
                cells.append("—")
                continue
            d = paired_difference(baseline["records"], summary["records"], key, seed=0)
            cells.append(f"{100 * d['mean']:+.1f} [{100 * d['ci_low']:+.1f}, {100 * d['ci_high']:+.1f}]")
    return cells


def header(baseline: str | None) -> list[str]:
    paired = [f"Δ{k.upper()} vs {baseline}" for k in PAIRED] if baseline is not None else []
    return ["method", *[k.upper() for k in COLUMNS], "ended by STOP", *paired]


def table_rows(rows: list[tuple[str, dict[str, Any]]], baseline: str | None) -> list[list[str]]:
    if baseline is not None and baseline not in dict(rows):
        raise ValueError(f"task.baseline={baseline!r} is not a row; valid: {', '.join(label for label, _ in rows)}")
    reference = dict(rows)[baseline] if baseline is not None else None
    return [[label, *row_cells(s, reference)] for label, s in rows]


def table_text(rows: list[tuple[str, dict[str, Any]]], markdown: bool, baseline: str | None = None) -> str:
    head = header(baseline)
    body = table_rows(rows, baseline)
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines) + "\n"
    out = io.StringIO()
    csv.writer(out).writerows([head, *body])
    return out.getvalue()


@TASKS.register("pipeline")
def pipeline(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    start = time.perf_counter()
    if not cfg.task.rows:
        raise ValueError("task.rows is empty: list the rows to evaluate as `label: [overrides]` "
                         "(e.g. conf/experiment/compare_dagger.yaml), or run task=pipeline for the main job's rows")
    variants = {label: compose_variant(cfg, list(overrides)) for label, overrides in cfg.task.rows.items()}
    for label, row_cfg in variants.items():
        try:
            check_config(row_cfg)
        except (RegistryError, ValueError) as exc:
            raise ValueError(f"task.rows[{label!r}]: {exc}") from None
    for split in ("train", "val_seen", cfg.eval.split):
        episodes.for_split(cfg, ctx, split)
    encoder.artifact(cfg, ctx)
    if any(sft.is_trainable(row_cfg) for row_cfg in variants.values()):
        demos.artifact(cfg, ctx)
    results: list[tuple[str, dict[str, Any]]] = []
    for label, row_cfg in variants.items():
        if sft.is_trainable(row_cfg):
            sft.artifact(row_cfg, ctx)
        summary = evaluate(row_cfg, ctx, label=label)
        if "records" not in summary:  # a shard of a row whose merge another process makes
            continue
        report(row_cfg, ctx, summary, label)
        results.append((label, summary))
    if len(results) < len(variants):
        print(f"task={cfg.task.name}: this process evaluated its shards; the table is made where they merge")
        return {"rows": {}}
    minutes = (time.perf_counter() - start) / 60
    baseline = cfg.task.get("baseline")
    title = f"{cfg.eval.split}: NE (m), OS/SR/SPL/nDTW (%), mean [95 % bootstrap CI] — {minutes:.1f} min"
    print_table(title, header(baseline), table_rows(results, baseline))
    atomic_write_text(ctx.run_dir / "results.md", f"# {title}\n\n" + table_text(results, True, baseline))
    atomic_write_text(ctx.run_dir / "results.csv", table_text(results, False, baseline))
    write_job(ctx.run_dir, cfg, [(label, s["records"], s["folder"]) for label, s in results], ctx.started)
    ctx.logger.log_table("results", ["method", *COLUMNS], [[label, *[s[k]["mean"] for k in COLUMNS]] for label, s in results])
    print(f"results table: {ctx.run_dir / 'results.md'}")
    rows = {label: {k: v for k, v in s.items() if k not in ("records", "folder")} for label, s in results}
    return {"rows": rows, "minutes": minutes}


pipeline.trains_policy = True  # trains the policy when its artifact is missing: the memory plan is checked first

"""The table of a sweep directory, end to end: read the sweep, compute the table, write
``results.md`` / ``results.csv`` / ``results.png`` into the sweep directory (atomically), print it,
and log it as one summary run of the experiment's group (``logger``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from decovln.core.atomic import atomic_write_text
from decovln.pipeline.loggers import LOGGERS
from decovln.pipeline.report.figure import draw_figure
from decovln.pipeline.report.render import (
    CSV_COLUMNS,
    VERDICT_HEADER,
    csv_rows,
    csv_text,
    describe_missing,
    markdown,
    print_report,
    verdict_rows,
)
from decovln.pipeline.report.sweep import open_sweep
from decovln.pipeline.report.table import Table, build_table

RESULTS_MD, RESULTS_CSV, RESULTS_PNG = "results.md", "results.csv", "results.png"


class IncompleteSweep(ValueError):
    """Jobs of the declared grid are missing; the files hold the partial table, marked as such."""


@dataclass
class Report:
    table: Table
    files: list[Path]


def summary_logger_options(options: dict[str, Any], experiment: str) -> dict[str, Any]:
    """The run logger's options for the summary run: in the experiment's group, as a report."""
    names = {
        "group": experiment,
        "job_type": "report",
        "run_name": f"{experiment} (table)",
        "experiment": experiment,
        "version": "report",
    }
    return {**options, **{k: v for k, v in names.items() if k in options}}


def log_summary(report: Report, options: dict[str, Any]) -> None:
    """One run holding the table (``results``), the claims and the figure, then finished."""
    table = report.table
    sweep = table.sweep
    logger = LOGGERS.build(summary_logger_options(options, sweep.experiment))
    try:
        logger.log_table("results", CSV_COLUMNS, csv_rows(table))
        if table.verdicts:
            logger.log_table("claims", VERDICT_HEADER, verdict_rows(table))
        for section in table.sections:
            logger.log_metrics(
                {
                    f"{section.name}/{label}/{metric}": c.mean
                    for label, row in section.rows.items()
                    for metric, c in row.cells.items()
                    if c is not None
                }
            )
        for path in report.files:
            if path.suffix == ".png":
                logger.log_image("figure", path)
        logger.log_metrics(
            {
                "jobs/declared": len(sweep.grid),
                "jobs/finished": len(sweep.jobs),
                "jobs/missing": len(sweep.missing),
            }
        )
    finally:
        logger.finish()


def make_report(
    sweep_dir: str | Path, logger_options: dict[str, Any] | None = None, strict: bool = True
) -> Report:
    """Tabulate ``sweep_dir``. With jobs missing, the files and the print say which and the table is
    marked partial; ``strict`` then raises ``IncompleteSweep`` after writing them."""
    sweep = open_sweep(sweep_dir)
    table = build_table(sweep)
    files = [sweep.folder / RESULTS_MD, sweep.folder / RESULTS_CSV]
    atomic_write_text(files[0], markdown(table))
    atomic_write_text(files[1], csv_text(table))
    png = draw_figure(table, sweep.folder / RESULTS_PNG)
    if png is not None:
        files.append(png)
    print_report(table)
    print(f"sweep table: {files[0]}" + (f" (figure {png})" if png is not None else ""))
    report = Report(table, files)
    if logger_options is not None:
        log_summary(report, logger_options)
    if strict and sweep.missing:
        raise IncompleteSweep(
            f"sweep={sweep.folder}: {len(sweep.missing)} of {len(sweep.grid)} jobs are missing "
            f"({describe_missing(sweep.missing, sweep.swept)}); {files[0]} holds the partial table "
            "and the command for each missing job"
        )
    return report

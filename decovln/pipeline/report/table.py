"""The numbers of a sweep's table: one cell per section, row and metric over the seeds, the paired
difference of every row from the baseline row, the paper's values and a verdict per claim.

* A cell is the mean over seeds of each seed's mean over episodes, ± the half-width of the 95 %
  Student-t interval over those per-seed means (``metrics.mean_ci_over_seeds``).
* A difference pairs the two rows by episode id within each seed (a repeat: a world, or a world
  and a training seed) and is the mean over seeds of each seed's mean difference, with the 95 %
  Student-t interval over those per-seed differences (``evidence.compare``): it covers what a repeat
  draws anew (worlds, their houses, training), not only the episodes. One seed gives the interval
  over its episodes only, and no verdict.
* A claim "A better than B on M" *holds* when that interval excludes zero in the better direction
  (lower NE, memory and selection time; higher everything else), is *reversed* when it excludes zero
  the other way, and is *not separable at this scale* otherwise; beside it the minimal detectable
  effect at the seeds run, the seeds the paper's difference would need, and the probability of
  improvement (``decovln.core.evidence``).
* A job on a development world (``decovln.core.protocol``) is marked: a choice may have looked at it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from decovln.core import evidence
from decovln.core.metrics import mean_ci_over_seeds
from decovln.pipeline.report.spec import ClaimConfig, ReportConfig, check_spec, metric_info
from decovln.pipeline.report.sweep import GridPoint, Sweep, parse_override

HOLDS, NOT_SEPARABLE, REVERSED, NOT_RUN = "holds", "not separable at this scale", "reversed", "not run"
ONE_SEED = "one seed: no verdict (its interval covers episodes only)"
LENGTH_KEY = "reference_length"  # per-episode reference path length (m), the x of SR-against-length bins


@dataclass
class Cell:
    mean: float
    half: float
    seeds: int


Diff = evidence.Difference  # in shown units (``Difference.scaled``)


@dataclass
class Row:
    label: str
    seeds: dict[Any, list[dict[str, Any]]] = field(default_factory=dict)  # seed -> per-episode records
    cells: dict[str, Cell | None] = field(default_factory=dict)  # None: not recorded in these records
    diffs: dict[str, Diff | None] = field(default_factory=dict)  # against the baseline row


@dataclass
class Section:
    name: str
    rows: dict[str, Row] = field(default_factory=dict)


@dataclass
class Verdict:
    claim: ClaimConfig
    section: str
    ours: Diff | None
    paper: float | None  # the paper's difference, where it gives both values
    verdict: str
    improvement: float | None = None  # P(the claim's row beats the other in a seed), rliable's
    seeds_for_paper: int | None = None  # the seeds at which the paper's difference is found with 80 % power


@dataclass
class Table:
    sweep: Sweep
    sections: list[Section]
    verdicts: list[Verdict]

    @property
    def spec(self) -> ReportConfig:
        return self.sweep.spec

    def paper(self, section: str, row: str, metric: str) -> float | None:
        return self.spec.paper.get(section, {}).get(row, {}).get(metric)


def axis_label(key: str, value: Any, labels: dict[str, str]) -> str:
    """A swept value's row label: ``report.labels["key=value"]`` (values compared parsed), else
    ``key=value``."""
    for text, label in labels.items():
        if parse_override(text) == (key, value):
            return label
    return f"{key}={value}"


def row_label(
    job_label: str | None, point: GridPoint, axis: Sequence[str], labels: dict[str, str], default: str
) -> str:
    """The table row of a job's row at a grid point: its ``task.rows`` label and its swept values."""
    coords = point.coords
    parts = ([job_label] if job_label is not None else []) + [
        axis_label(k, coords[k], labels) for k in axis if k in coords
    ]
    return " · ".join(parts) or default


def declared_rows(sweep: Sweep, job_labels: Sequence[str | None], grid: Sequence[GridPoint]) -> list[str]:
    """Every row ``grid`` makes, in order, given the row labels each job evaluates."""
    rows: list[str] = []
    for point in grid:
        for label in job_labels:
            name = row_label(label, point, sweep.axis, sweep.spec.labels, sweep.experiment)
            if name not in rows:
                rows.append(name)
    return rows


def declared_sections(sweep: Sweep, grid: Sequence[GridPoint]) -> list[str]:
    return list(dict.fromkeys(sweep.section(p) for p in grid))


def check_declared(sweep: Sweep, job_labels: Sequence[str | None], where: str | None = None) -> None:
    """The report block against the rows and sections of the experiment's own sweep (command line
    aside, so a sweep the command line narrows still checks the whole experiment file)."""
    grid = sweep.own_grid or sweep.grid
    check_spec(
        sweep.spec,
        declared_rows(sweep, job_labels, grid),
        declared_sections(sweep, grid),
        where or f"{sweep.folder} (report:)",
    )


def job_labels(sweep: Sweep) -> list[str | None]:
    """The row labels the finished jobs evaluated (a job of ``task.rows`` evaluates all of them)."""
    labels: list[str | None] = []
    for job in sweep.jobs.values():
        for row in job.result.rows:
            if row.label not in labels:
                labels.append(row.label)
    return labels


def gather(sweep: Sweep) -> list[Section]:
    """The records of every finished job, by section, row and seed, in the grid's order."""
    sections: dict[str, Section] = {}
    for point in sweep.grid:
        job = sweep.jobs.get(point)
        if job is None:
            continue
        section = sections.setdefault(sweep.section(point), Section(sweep.section(point)))
        for job_row in job.result.rows:
            label = row_label(job_row.label, point, sweep.axis, sweep.spec.labels, sweep.experiment)
            row = section.rows.setdefault(label, Row(label))
            seed = job.result.repeat
            if seed in row.seeds:
                raise ValueError(
                    f"{job.folder}: row {label!r} of section {section.name!r} has seed {seed} twice; "
                    f"the grid's swept keys {sweep.swept} do not tell its jobs apart (report.sections="
                    f"{sweep.spec.sections})"
                )
            row.seeds[seed] = job_row.records
    return list(sections.values())


def cell(row: Row, metric: str) -> Cell | None:
    """Mean ± CI over seeds of ``metric`` in shown units; ``None`` when a record lacks it."""
    scale = metric_info(metric, "report").scale
    per_seed = []
    for records in row.seeds.values():
        if not records or any(metric not in r for r in records):
            return None
        per_seed.append(scale * float(np.mean([float(r[metric]) for r in records])))
    mean, half = mean_ci_over_seeds(per_seed)
    return Cell(mean, half, len(per_seed))


def difference(row: Row, base: Row, metric: str) -> Diff | None:
    """``row − base`` on ``metric`` paired by episode and seed, in shown units; ``None`` when they
    share no seed or a record lacks the metric."""
    seeds = [s for s in base.seeds if s in row.seeds]
    if not seeds or any(metric not in r for s in seeds for r in [*row.seeds[s], *base.seeds[s]]):
        return None
    d = evidence.compare({s: base.seeds[s] for s in seeds}, {s: row.seeds[s] for s in seeds}, metric)
    return d.scaled(metric_info(metric, "report").scale)


def verdict(diff: Diff | None, lower_is_better: bool) -> str:
    if diff is None:
        return NOT_RUN
    if not diff.over_repeats:
        return ONE_SEED
    better, worse = (diff.high < 0, diff.low > 0) if lower_is_better else (diff.low > 0, diff.high < 0)
    return HOLDS if better else REVERSED if worse else NOT_SEPARABLE


def claim_verdict(claim: ClaimConfig, section: str, ours: Diff | None, paper: float | None) -> Verdict:
    """The verdict of ``claim`` in ``section`` from our difference (its row − the other), with the
    probability of improvement and the seeds the paper's difference would need."""
    lower = metric_info(claim.metric, "claim").lower_is_better
    if ours is None:
        return Verdict(claim, section, None, paper, NOT_RUN)
    sign = -1.0 if lower else 1.0
    improvement = evidence.probability_of_improvement([sign * d for d in ours.per_repeat], [0.0] * ours.repeats)
    needed = evidence.repeats_needed(paper, ours.sd) if paper is not None and ours.sd is not None else None
    return Verdict(claim, section, ours, paper, verdict(ours, lower), improvement, needed)


class NothingToReport(ValueError):
    """The sweep directory holds no finished job."""


def build_table(sweep: Sweep) -> Table:
    """Cells, differences and verdicts of every finished job of ``sweep``; the report block is checked
    against the rows and sections the grid declares first."""
    if not sweep.jobs:
        raise NothingToReport(
            f"sweep={sweep.folder}: no finished job (a job folder with job.json) in it; "
            f"{len(sweep.grid)} declared, {sum(len(v) for v in sweep.unfinished.values())} unfinished"
        )
    spec = sweep.spec
    check_declared(sweep, job_labels(sweep))
    sections = gather(sweep)
    for section in sections:
        base = section.rows.get(spec.baseline) if spec.baseline is not None else None
        if spec.baseline is not None and base is None:
            sweep.notes.append(
                f"{section.name}: the baseline row {spec.baseline!r} has no finished job; no differences"
            )
        for row in section.rows.values():
            row.cells = {m: cell(row, m) for m in dict.fromkeys([*spec.metrics, *spec.paired])}
            if base is not None and row is not base:
                row.diffs = {m: difference(row, base, m) for m in spec.paired}
    verdicts = []
    by_name = {s.name: s for s in sections}
    for claim in spec.claims:
        for name in claim.sections or [s.name for s in sections]:
            section = by_name.get(name, Section(name))
            better, worse = section.rows.get(claim.row), section.rows.get(claim.than)
            ours = (
                difference(better, worse, claim.metric) if better is not None and worse is not None else None
            )
            values = spec.paper.get(name, {})
            a, b = values.get(claim.row, {}).get(claim.metric), values.get(claim.than, {}).get(claim.metric)
            verdicts.append(claim_verdict(claim, name, ours, a - b if a is not None and b is not None else None))
    return Table(sweep, sections, verdicts)


# --------------------------------------------------------------------------- SR against path length
@dataclass
class Bins:
    edges: list[float]
    cells: dict[str, list[Cell | None]]  # row -> one cell per bin (None: no episode of a seed in it)


def length_bins(section: Section, metric: str, count: int) -> Bins:
    """``metric`` of every row in ``count`` equal-count bins of the episodes' reference path length
    (the last bin includes its upper edge); a bin's cell is over the seeds with episodes in it."""
    lengths = [
        float(r[LENGTH_KEY])
        for row in section.rows.values()
        for rs in row.seeds.values()
        for r in rs
        if LENGTH_KEY in r
    ]
    if not lengths:
        raise ValueError(
            f"section {section.name!r}: the records carry no {LENGTH_KEY!r}; evaluate again to record it"
        )
    edges = np.unique(np.quantile(lengths, np.linspace(0, 1, count + 1)))
    if len(edges) < 2:
        edges = np.array([edges[0], edges[0]])
    scale = metric_info(metric, "report").scale
    cells: dict[str, list[Cell | None]] = {}
    for label, row in section.rows.items():
        per_bin: list[list[float]] = [[] for _ in range(len(edges) - 1)]  # the per-seed means in each bin
        for records in row.seeds.values():
            inside = [r for r in records if LENGTH_KEY in r]
            index = np.clip(
                np.searchsorted(edges, [float(r[LENGTH_KEY]) for r in inside], side="right") - 1,
                0,
                len(edges) - 2,
            )
            for b in range(len(edges) - 1):
                values = [float(r[metric]) for r, i in zip(inside, index) if i == b]
                if values:
                    per_bin[b].append(scale * float(np.mean(values)))
        cells[label] = [Cell(*mean_ci_over_seeds(v), len(v)) if v else None for v in per_bin]
    return Bins(edges.tolist(), cells)

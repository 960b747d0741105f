"""What an experiment declares for its table (the ``report:`` block of ``conf/experiment/<name>.yaml``).

The structured schema types every key, so a mistyped one fails at composition; ``check_spec`` checks
what the types cannot: that the baseline, the claims, the paper's values and the figure name rows
and sections that the sweep makes, and that every metric is one the table knows.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Dict, List, Optional

from omegaconf import MISSING


@dataclass
class ClaimConfig:
    claim: str = MISSING  # as the paper states it, e.g. "AMR > uniform on SR"
    row: str = MISSING  # the row the paper says is better ...
    than: str = MISSING  # ... than this row
    metric: str = "sr"  # better = higher, or lower for NE, memory and selection time
    sections: Optional[List[str]] = None  # the sections the claim is made for (null: every section)


@dataclass
class PanelConfig:
    title: str = MISSING
    xlabel: str = ""
    # row label -> x value: one line per section ...
    x: Optional[Dict[str, float]] = None
    # ... or a number of equal-count bins of the episodes' reference path length: one line per row
    bins: Optional[int] = None


@dataclass
class FigureConfig:
    metric: str = "sr"
    reference: Optional[str] = None  # a row drawn as a dashed horizontal line in every x panel
    panels: List[PanelConfig] = field(default_factory=list)


@dataclass
class ReportConfig:
    # the row every row is paired with (by episode and seed)
    baseline: Optional[str] = None
    # keys whose values split the table into sections (one table per dataset)
    sections: List[str] = field(default_factory=lambda: ["dataset"])
    metrics: List[str] = field(default_factory=lambda: ["ne", "os", "sr", "spl", "ndtw", "sdtw"])
    # the metrics of the paired-difference columns
    paired: List[str] = field(default_factory=lambda: ["sr", "spl"])
    # "key=value" of a swept row axis -> its row label
    labels: Dict[str, str] = field(default_factory=dict)
    # where the paper's values come from (its table's label)
    paper_source: Optional[str] = None
    # section -> row -> metric -> the paper's value, as printed (%, m)
    paper: Dict[str, Dict[str, Dict[str, float]]] = field(default_factory=dict)
    claims: List[ClaimConfig] = field(default_factory=list)
    figure: Optional[FigureConfig] = None


@dataclass(frozen=True)
class MetricInfo:
    title: str
    scale: float = 100.0  # stored value -> shown value (rates in %)
    digits: int = 1
    lower_is_better: bool = False


METRICS: dict[str, MetricInfo] = {
    "ne": MetricInfo("NE (m)", 1.0, 2, True),
    "os": MetricInfo("OS"),
    "sr": MetricInfo("SR"),
    "spl": MetricInfo("SPL"),
    "ndtw": MetricInfo("nDTW"),
    "sdtw": MetricInfo("SDTW"),
    "path_length": MetricInfo("path length (m)", 1.0, 2),
    "steps": MetricInfo("steps", 1.0, 1),
    "memory_bytes": MetricInfo("memory (KiB)", 1.0 / 1024, 0, True),
    "select_ms": MetricInfo("selection (ms/decision)", 1.0, 3, True),
}


class SpecError(ValueError):
    """A ``report:`` block that names a row, section or metric the sweep does not have."""


def metric_info(name: str, where: str) -> MetricInfo:
    if name not in METRICS:
        raise SpecError(f"{where}: metric {name!r} is not one of {', '.join(METRICS)}")
    return METRICS[name]


def check_spec(spec: ReportConfig, rows: Iterable[str], sections: Iterable[str], where: str) -> None:
    """Raise ``SpecError`` naming the first field of ``spec`` (in ``where``) that refers to a row,
    section or metric that the sweep does not make."""
    rows, sections = list(rows), list(sections)

    def row(label: str, field_name: str) -> None:
        if label not in rows:
            raise SpecError(
                f"{where}: {field_name}={label!r} is not a row of the table; rows: {', '.join(rows)}"
            )

    def section(name: str, field_name: str) -> None:
        if name not in sections:
            valid = ", ".join(sections)
            raise SpecError(
                f"{where}: {field_name}={name!r} is not a section of the table; sections: {valid}"
            )

    for name in [*spec.metrics, *spec.paired]:
        metric_info(name, f"{where}: report.metrics / report.paired")
    if spec.baseline is not None:
        row(spec.baseline, "report.baseline")
    for name, by_row in spec.paper.items():
        section(name, "report.paper")
        for label, values in by_row.items():
            row(label, f"report.paper.{name}")
            for metric in values:
                metric_info(metric, f"{where}: report.paper.{name}.{label}")
    for i, claim in enumerate(spec.claims):
        row(claim.row, f"report.claims[{i}].row")
        row(claim.than, f"report.claims[{i}].than")
        metric_info(claim.metric, f"{where}: report.claims[{i}].metric")
        for name in claim.sections or ():
            section(name, f"report.claims[{i}].sections")
    if spec.figure is not None:
        metric_info(spec.figure.metric, f"{where}: report.figure.metric")
        if spec.figure.reference is not None:
            row(spec.figure.reference, "report.figure.reference")
        for i, panel in enumerate(spec.figure.panels):
            if (panel.x is None) == (panel.bins is None):
                raise SpecError(
                    f"{where}: report.figure.panels[{i}] ({panel.title!r}) needs exactly one of x "
                    "(row label -> x value) and bins (a number of path-length bins)"
                )
            for label in panel.x or {}:
                row(label, f"report.figure.panels[{i}].x")
            if panel.bins is not None and panel.bins < 1:
                raise SpecError(
                    f"{where}: report.figure.panels[{i}].bins={panel.bins}: expected a number >= 1"
                )

"""The PNG of a figure-style experiment (``report.figure``): one panel per ``report.figure.panels``
entry, error bars the cells' 95 % CI over seeds.

* an ``x`` panel draws the rows it names against their x value, one line per section, and the
  ``reference`` row as a dashed horizontal line (``ablation_k``, ``ablation_memory_weights``);
* a ``bins`` panel draws every row against equal-count bins of the episodes' reference path length,
  one panel per section (``long_horizon``).
"""

from __future__ import annotations

import io
from pathlib import Path

from decovln.core.atomic import atomic_write_bytes
from decovln.pipeline.report.spec import PanelConfig, metric_info
from decovln.pipeline.report.table import Section, Table, length_bins


def _errorbar(ax, points: list, **style) -> None:
    """``(x, cell)`` points as means with their CI half-widths."""
    ax.errorbar([x for x, _ in points], [c.mean for _, c in points], yerr=[c.half for _, c in points],
                marker="o", capsize=3, **style)


def _x_panel(ax, table: Table, panel: PanelConfig, metric: str, reference: str | None) -> None:
    for i, section in enumerate(table.sections):
        color = f"C{i}"
        points = [
            (x, section.rows[label].cells.get(metric))
            for label, x in panel.x.items()
            if label in section.rows
        ]
        points = [(x, c) for x, c in points if c is not None]
        if points:
            _errorbar(ax, sorted(points, key=lambda p: p[0]), color=color, label=section.name)
        ref = section.rows.get(reference) if reference is not None else None
        if ref is not None and ref.cells.get(metric) is not None:
            ax.axhline(
                ref.cells[metric].mean,
                color=color,
                linestyle="--",
                linewidth=1,
                label=f"{reference} ({section.name})",
            )


def _bins_panel(ax, section: Section, panel: PanelConfig, metric: str) -> None:
    bins = length_bins(section, metric, panel.bins)
    centres = [(a + b) / 2 for a, b in zip(bins.edges[:-1], bins.edges[1:])]
    for label, cells in bins.cells.items():
        _errorbar(ax, [(x, c) for x, c in zip(centres, cells) if c is not None], label=label)
    ax.set_xticks(centres, [f"{a:.0f}–{b:.0f}" for a, b in zip(bins.edges[:-1], bins.edges[1:])])


def draw_figure(table: Table, path: str | Path) -> Path | None:
    """Write the experiment's figure to ``path`` (atomically); ``None`` when it declares none."""
    figure = table.spec.figure
    if figure is None or not figure.panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layout = [(panel, None) for panel in figure.panels if panel.x is not None]
    layout += [
        (panel, section) for panel in figure.panels if panel.bins is not None for section in table.sections
    ]
    fig, axes = plt.subplots(1, len(layout), figsize=(5 * len(layout), 4), squeeze=False)
    title = metric_info(figure.metric, "report.figure.metric").title
    for ax, (panel, section) in zip(axes[0], layout):
        if section is None:
            _x_panel(ax, table, panel, figure.metric, figure.reference)
            ax.set_title(panel.title)
        else:
            _bins_panel(ax, section, panel, figure.metric)
            ax.set_title(f"{panel.title} ({section.name})")
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{table.sweep.experiment}: {title}, mean ± 95 % CI over seeds")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return Path(path)

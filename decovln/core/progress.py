"""Progress bars with rates and result tables (rich)."""

from __future__ import annotations

import sys

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

T = TypeVar("T")
console = Console(stderr=True)


class RateColumn(TextColumn):
    """Items per second of a task: rich's recent-window speed while it runs, the mean over the whole
    task once it has finished (a window that saw only a final burst of items would overstate it)."""

    def __init__(self, unit: str = "it") -> None:
        super().__init__("")
        self.unit = unit

    def render(self, task):  # type: ignore[override]
        if task.finished and task.elapsed:
            speed = task.completed / task.elapsed
        else:
            speed = task.speed
        return f"{speed:.1f} {self.unit}/s" if speed else f"? {self.unit}/s"


def make_progress(unit: str = "it") -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        RateColumn(unit),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def track(iterable: Iterable[T], description: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """Iterate with a progress bar that shows count, percentage, rate and ETA."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    with make_progress(unit) as progress:
        task = progress.add_task(description, total=total)
        for item in iterable:
            yield item
            progress.advance(task)


@contextmanager
def progress_bar(description: str, total: int, unit: str = "it") -> Iterator[Callable[[int], None]]:
    """A progress bar for work that reports completions itself: yields ``advance(n=1)``."""
    with make_progress(unit) as progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print a result table to the terminal."""
    table = Table(title=title, header_style="bold")
    numeric = [bool(rows) and all(isinstance(r[i], (int, float)) for r in rows) for i in range(len(columns))]
    for col, is_number in zip(columns, numeric):
        table.add_column(col, justify="right" if is_number else "left")
    for row in rows:
        table.add_row(*(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row))
    Console(width=None if sys.stdout.isatty() else 140).print(table)

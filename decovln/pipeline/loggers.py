"""Experiment loggers (``logger=wandb|csv|none``): one small interface for every stage.

A ``RunLogger`` logs scalars, tables and images, gives Lightning a matching logger for training,
and is finished at the end of every job, so a multirun makes one wandb run per job.
"""

from __future__ import annotations

import csv
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from decovln.core.registry import Registry


class RunLogger(ABC):
    @abstractmethod
    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None: ...

    def log_table(self, name: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        """Default: nothing beyond the files a stage writes itself."""

    def log_image(self, name: str, path: str | os.PathLike) -> None:
        """Default: nothing beyond the files a stage writes itself."""

    def lightning(self) -> Any:
        """A Lightning logger writing to the same place, or ``False`` for none."""
        return False

    def finish(self) -> None:
        """Close the run."""


LOGGERS: Registry[RunLogger] = Registry("logger", RunLogger)


@LOGGERS.register("none")
class NoLogger(RunLogger):
    def __init__(self, **_: Any) -> None:
        pass

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        pass


@LOGGERS.register("csv")
class CSVRunLogger(RunLogger):
    """Metrics to ``<save_dir>/<experiment>/<version>/metrics.csv``; tables as CSV beside it."""

    def __init__(self, save_dir: str, experiment: str, version: str | None = None) -> None:
        self.dir = Path(save_dir) / experiment / (version or "")
        self.dir.mkdir(parents=True, exist_ok=True)
        self._rows: list[dict[str, Any]] = []

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        self._rows.append({"step": step, **{k: float(v) for k, v in metrics.items()}})
        keys = sorted({k for row in self._rows for k in row}, key=lambda k: (k != "step", k))
        with open(self.dir / "metrics.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys)
            writer.writeheader()
            writer.writerows(self._rows)

    def log_table(self, name: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        with open(self.dir / f"{name}.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(columns)
            writer.writerows(rows)

    def lightning(self) -> Any:
        from lightning.pytorch.loggers import CSVLogger

        return CSVLogger(save_dir=str(self.dir), name="lightning")


@LOGGERS.register("wandb")
class WandbRunLogger(RunLogger):
    """A wandb run (offline by default); group = experiment name, job_type = task."""

    def __init__(
        self,
        project: str,
        save_dir: str,
        mode: str = "offline",
        group: str | None = None,
        job_type: str | None = None,
        run_name: str | None = None,
        tags: Sequence[str] = (),
        config: Mapping[str, Any] | None = None,
    ) -> None:
        import wandb

        if mode not in ("online", "offline", "disabled"):
            raise ValueError(f"logger.mode: {mode!r} is not one of online, offline, disabled")
        Path(save_dir).mkdir(parents=True, exist_ok=True)
        self._wandb = wandb
        self.run = wandb.init(
            project=project,
            dir=save_dir,
            mode=os.environ.get("WANDB_MODE", mode),
            group=group,
            job_type=job_type,
            name=run_name,
            tags=list(tags),
            config=dict(config or {}),
            reinit="finish_previous",
            settings=wandb.Settings(console="off", silent=True),
        )

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        self.run.log(dict(metrics), step=step)

    def log_table(self, name: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        self.run.log({name: self._wandb.Table(columns=list(columns), data=[list(r) for r in rows])})

    def log_image(self, name: str, path: str | os.PathLike) -> None:
        self.run.log({name: self._wandb.Image(str(path))})

    def lightning(self) -> Any:
        from lightning.pytorch.loggers import WandbLogger

        return WandbLogger(experiment=self.run)

    def finish(self) -> None:
        self.run.summary.update({"finished": True})
        self.run.finish()

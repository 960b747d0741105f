"""The Hydra callback that ends every multirun with the sweep's table (``hydra.callbacks`` in
``conf/config.yaml``): its report block is checked against the declared grid before any job runs,
and the table of the sweep directory is made when the last job has returned."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


def check_experiment(config: DictConfig) -> None:
    """Raise ``SpecError`` when the report block of ``config`` (a multirun's, with its ``hydra``
    node) names a row or section that the experiment's own sweep does not make."""
    from decovln.pipeline.report.sweep import declared_sweep
    from decovln.pipeline.report.table import check_declared

    where = f"experiment {config.experiment_name} (report:)"
    sweep = declared_sweep(
        config, list(config.hydra.overrides.task), Path(str(config.hydra.sweep.dir)), where
    )
    choices = OmegaConf.to_container(config.hydra.runtime.choices)
    sweep.defaults = {k: choices.get(k, OmegaConf.select(config, k)) for k in sweep.spec.sections}
    check_declared(sweep, list(config.task.get("rows") or {}) or [None], where)


class SweepReport(Callback):
    """Checks the experiment's report block when a multirun starts (a bad one stops it before any
    job runs) and makes the sweep's table when it ends."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        from decovln.pipeline.report.spec import SpecError

        try:
            check_experiment(config)
        except SpecError as exc:
            log.error("%s", exc)
            raise SystemExit(2) from None  # Hydra turns a callback's exceptions into warnings

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        from decovln.pipeline.config import resolved_dict
        from decovln.pipeline.report.make import make_report
        from decovln.pipeline.report.table import NothingToReport

        sweep_dir = str(config.hydra.sweep.dir)
        try:
            make_report(sweep_dir, resolved_dict(config.logger), strict=False)
        except NothingToReport as exc:
            log.info("no sweep table: %s", exc)
        except (OSError, ValueError) as exc:
            log.error(
                "no sweep table: %s (once fixed: python -m decovln task=report sweep=%s)", exc, sweep_dir
            )

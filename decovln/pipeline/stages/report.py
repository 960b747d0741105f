"""``task=report sweep=<dir>``: the table of a sweep directory, as the multirun's callback makes it
(``decovln.pipeline.report``), for a sweep whose jobs ran one by one, elsewhere, or were killed."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.pipeline.config import resolved_dict
from decovln.pipeline.report.make import make_report
from decovln.pipeline.tasks import TASKS, RunContext


@TASKS.register("report")
def report(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    if cfg.sweep is None:
        raise ValueError(
            "task=report needs sweep=<dir>: a directory a multirun wrote "
            "(runs/multirun/<experiment>/<date>/<time>), or one holding job folders"
        )
    made = make_report(cfg.sweep, resolved_dict(cfg.logger), strict=True)
    return {"files": [str(p) for p in made.files]}


report.own_logger = True  # its one run is the sweep's summary run, in the sweep's experiment group

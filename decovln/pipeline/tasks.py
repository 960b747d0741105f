"""Stages: ``task=<name>`` names a stage function registered in ``TASKS`` (run by ``decovln.run``).

A stage is ``fn(cfg, ctx) -> dict | None``; ``ctx`` gives it the run directory, the artifact cache
and the logger. Stages live in ``decovln/pipeline/stages/`` (deployment's, ``task=serve`` and
``task=robot``, in ``decovln/serve/stages.py``) and reach plugins only through registries.
A stage that makes its own runs (``task=report``: the summary run of a sweep's group) sets
``fn.own_logger = True`` and gets ``NoLogger``. A stage that may train the policy sets
``fn.trains_policy = True``: on GPUs its memory plan is checked at start-up (``decovln.run``). In a
multirun, each job's wandb run is named after its overrides (``hydra.job.override_dirname``) and
finished before the next job starts.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.registry import Registry
from decovln.pipeline.loggers import RunLogger


class StageFailed(RuntimeError):
    """A stage that could not finish for a reason outside its config (a policy server that went away):
    ``python -m decovln`` prints the message, which says what happened and what to do, without a
    traceback, and exits with ``exit_code``."""

    exit_code = 1


@dataclass
class RunContext:
    run_dir: Path
    cache_dir: Path
    logger: RunLogger
    started: float = field(default_factory=time.time)  # when the stage began (a job's wall time)


Stage = Callable[[DictConfig, RunContext], "dict[str, Any] | None"]
TASKS: Registry[Stage] = Registry("task")

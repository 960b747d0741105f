"""Running one stage: check the config, clean the cache, build the logger, dispatch ``task.name``.

The stages are the pipeline's (``decovln.pipeline.stages``) and deployment's (``decovln.serve.stages``:
``task=serve``, ``task=robot``); this module, above both, registers them, so that the pipeline never
imports ``decovln.serve``. In a multirun, each job's wandb run is named after its overrides (``hydra.job.override_dirname``)
and finished before the next job starts.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from decovln.core.distributed import rank
from decovln.pipeline.cache import clean_cache, reset_ledger
from decovln.pipeline.checks import check_config
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.loggers import LOGGERS, NoLogger, RunLogger
from decovln.pipeline.stages import import_stages
from decovln.pipeline.tasks import TASKS, RunContext


def register_stages() -> None:
    """Register every ``task=`` stage: the pipeline's and deployment's."""
    import_stages()
    import decovln.serve.stages  # noqa: F401  (registers task=serve and task=robot)


def build_logger(cfg: DictConfig) -> RunLogger:
    options = resolved_dict(cfg.logger)
    if options.get("name") == "wandb":
        options.setdefault("config", resolved_dict(cfg))
        multirun = HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
        if options.get("run_name") is None and multirun:
            options["run_name"] = HydraConfig.get().job.override_dirname or None
    return LOGGERS.build(options)


def run_task(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any] | None:
    """Check every option (``decovln.pipeline.checks``) and, for a stage that trains the policy on GPUs,
    its memory plan (``decovln.pipeline.training.plan``); remove temporary folders that killed runs left
    in the cache, start the job's cache ledger, build the logger, run the selected stage, and always
    finish the logger. In a data-parallel job the job's outputs are rank 0's: another rank logs
    nothing and writes its run-directory files into a scratch folder that is removed at its end."""
    register_stages()
    stage = TASKS.get(cfg.task.name)
    check_config(cfg)
    if getattr(stage, "trains_policy", False):
        from decovln.pipeline.training.plan import check_plan
        from decovln.pipeline.training.strategy import uses_gpus

        if uses_gpus(resolved_dict(cfg.trainer)):
            check_plan(cfg)
    if rank() != 0:
        with tempfile.TemporaryDirectory(prefix=f".decovln-rank{rank()}-") as scratch:
            return _run(stage, cfg, RunContext(Path(scratch), Path(cfg.paths.cache), NoLogger()))
    logger = NoLogger() if getattr(stage, "own_logger", False) else build_logger(cfg)
    return _run(stage, cfg, RunContext(Path(run_dir), Path(cfg.paths.cache), logger))


def _run(stage, cfg: DictConfig, ctx: RunContext) -> dict[str, Any] | None:
    clean_cache(cfg.paths.cache)
    reset_ledger()
    try:
        return stage(cfg, ctx)
    finally:
        ctx.logger.finish()

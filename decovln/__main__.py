"""``python -m decovln [task=<stage>] [group=option ...] [-m]``: the Hydra app."""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from decovln.core.registry import RegistryError
from decovln.pipeline.config import CONFIG_MODULE, register_configs, validate
from decovln.pipeline.tasks import StageFailed
from decovln.run import run_task

log = logging.getLogger("decovln")
INTERRUPTED = "interrupted: every finished artifact stays in {cache}; the same command resumes from them"

register_configs()


@hydra.main(version_base="1.3", config_path=f"pkg://{CONFIG_MODULE}", config_name="config")
def app(cfg: DictConfig) -> None:
    validate(cfg)
    try:
        run_task(cfg, HydraConfig.get().runtime.output_dir)
    except (RegistryError, ValueError) as exc:
        log.error("%s", exc)
        sys.exit(2)
    except StageFailed as exc:
        log.error("%s", exc)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        log.warning(INTERRUPTED.format(cache=cfg.paths.cache))
        sys.exit(130)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:  # a multirun's launcher, outside any one job
        print(INTERRUPTED.format(cache="the cache"), file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()

"""``python -m decovln [task=<stage>] [group=option ...] [-m]``: the Hydra app."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from decovln.core.config import register_configs, validate
from decovln.core.registry import RegistryError
from decovln.core.tasks import run_task

CONFIG_DIR = str(Path(__file__).resolve().parent.parent / "conf")
log = logging.getLogger("decovln")

register_configs()


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="config")
def app(cfg: DictConfig) -> None:
    validate(cfg)
    try:
        run_task(cfg, HydraConfig.get().runtime.output_dir)
    except (RegistryError, ValueError) as exc:
        log.error("%s", exc)
        sys.exit(2)


def main() -> None:
    from transformers.utils import logging as hf_logging

    hf_logging.disable_progress_bar()  # our own bars show progress; keep the terminal readable
    app()


if __name__ == "__main__":
    main()

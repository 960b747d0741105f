"""``python -m decovln [task=<stage>] [group=option ...] [-m]``: the Hydra app."""

from __future__ import annotations

import logging
import os
import sys

# Our own bars show progress; hub/transformers bars (also in spawned workers) would clutter them.
# Set before anything imports huggingface_hub, which reads it once.
os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from decovln.core.config import CONFIG_MODULE, register_configs, validate# noqa: E402
from decovln.core.registry import RegistryError  # noqa: E402
from decovln.core.run import run_task  # noqa: E402

log = logging.getLogger("decovln")

register_configs()


@hydra.main(version_base="1.3", config_path=f"pkg://{CONFIG_MODULE}", config_name="config")
def app(cfg: DictConfig) -> None:
    validate(cfg)
    try:
        run_task(cfg, HydraConfig.get().runtime.output_dir)
    except (RegistryError, ValueError) as exc:
        log.error("%s", exc)
        sys.exit(2)


def main() -> None:
    app()


if __name__ == "__main__":
    main()

"""Stage functions (``task=<name>``). Each module registers its stages in ``TASKS``."""

import importlib
import pkgutil


def import_stages() -> None:
    for module in pkgutil.iter_modules(__path__, prefix=f"{__name__}."):
        importlib.import_module(module.name)

"""Built-in plugins. Importing this package imports every plugin module, which registers it.

This package is the ``builtin`` entry point of the ``decovln.plugins`` group; third-party packages
add their own entry points the same way (see CONTRIBUTING.md).
"""

import importlib
import pkgutil


def _import_all() -> None:
    for module in pkgutil.walk_packages(__path__, prefix=f"{__name__}."):
        importlib.import_module(module.name)


_import_all()

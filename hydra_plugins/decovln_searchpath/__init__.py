"""Hydra search-path plugin: the ``conf/`` folder of every ``decovln.plugins`` entry point's package.

A third-party package ``acme_vln`` advertising ``acme = "acme_vln.plugins"`` ships
``acme_vln/conf/<group>/<name>.yaml`` as package data; its options are then selectable
(``memory=<name>``) without a ``hydra.searchpath`` flag. Built-in configs come first, so a
plugin package adds options but cannot shadow them.
"""

from __future__ import annotations

import importlib.util
from importlib.metadata import entry_points
from pathlib import Path

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

ENTRY_POINT_GROUP = "decovln.plugins"  # decovln.core.registry.ENTRY_POINT_GROUP (not imported: keeps Hydra start-up light)
BUILTIN_PACKAGE = "decovln"  # its conf/ is the primary config (pkg://decovln.conf)


def plugin_conf_dirs() -> list[Path]:
    """The ``conf/`` folders beside the top-level packages of the entry points, sorted, deduplicated;
    found without importing the packages."""
    dirs: set[Path] = set()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        package = ep.value.split(":", 1)[0].split(".", 1)[0].strip()
        if package == BUILTIN_PACKAGE:
            continue
        spec = importlib.util.find_spec(package)
        for location in (spec.submodule_search_locations or []) if spec is not None else []:
            conf = Path(location) / "conf"
            if conf.is_dir():
                dirs.add(conf.resolve())
    return sorted(dirs)


class DecoVLNPluginSearchPath(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        for conf in plugin_conf_dirs():
            search_path.append(provider="decovln-plugin", path=f"file://{conf}")

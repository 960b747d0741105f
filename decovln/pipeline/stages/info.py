"""``task=info``: print the composed config and every registered plugin per family."""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from decovln.core.interfaces import FAMILIES
from decovln.core.progress import print_table
from decovln.core.registry import load_plugins
from decovln.pipeline.loggers import LOGGERS
from decovln.pipeline.tasks import TASKS, RunContext


def registered_plugins() -> dict[str, list[str]]:
    return {**{f: r.names() for f, r in FAMILIES.items()}, "logger": LOGGERS.names(), "task": TASKS.names()}


@TASKS.register("info")
def info(cfg: DictConfig, ctx: RunContext) -> dict[str, list[str]]:
    load_plugins()
    print(OmegaConf.to_yaml(cfg, resolve=True))
    plugins = registered_plugins()
    selected = {f: cfg[f].name for f in plugins if f in cfg and "name" in cfg[f]}
    rows = [
        (family, ", ".join(f"[bold]{n}[/bold]" if n == selected.get(family) else n for n in names) or "-")
        for family, names in plugins.items()
    ]
    print_table("Registered plugins (selected in bold)", ["family", "plugins"], rows)
    return plugins

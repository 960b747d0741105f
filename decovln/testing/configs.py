"""Config contracts: a plugin yaml names a registered plugin, its keys are constructor arguments, and
the defaults it writes are the constructor's.

The defaults rule, for the plugin's own file ``conf/<group>/<name>.yaml`` (its stem is the
registered name): every key the file writes itself (its literal, before the sizes file of its
defaults list, ``/sizes/<plugin>@_here_: ${scale}``, is merged) must equal the constructor's default.
Interpolations (``${seed}``, ``${simulator.hfov}``) are resolved in the default composition
(``config.yaml``'s scale), the value a run without overrides gets. Not compared:

* keys only a sizes file sets: scale-dependent by design, no scale-free default;
* a constructor default of ``None``: a value the plugin derives (a class preset such as
  ``rxr_style``'s path lengths, a table such as tiny_clip's ``PRETRAIN_DEFAULTS``) or one core
  resolves before building (``vision_init: encoder``), which the yaml writes out;
* presets, files of a plugin under another stem (``policy/llava_video_7b.yaml`` of ``vlm``):
  their keys must be accepted, their values are the point of the file.

Constructor arguments the yaml leaves out keep the constructor's default and are not required
(core passes some at build time, e.g. ``corpus``).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_module
from omegaconf import DictConfig, ListConfig, OmegaConf

from decovln.core.interfaces import FAMILIES
from decovln.core.registry import Registry
from decovln.pipeline.config import CONFIG_MODULE, register_configs
from decovln.pipeline.graph.episodes import DATASET_CORE_KEYS

CORE_KEYS: dict[str, tuple[str, ...]] = {"dataset": DATASET_CORE_KEYS}
"""Keys of a group's node that core reads and the plugin never sees."""
NO_PLUGIN = {"correction": "none"}
"""Options that select no plugin (``correction=none``: no correction stage)."""


class ContractError(AssertionError):
    """A plugin or its yaml breaks a contract; the message names the file, key and plugin."""


def yaml_options(conf_dir: str | Path, group: str) -> list[str]:
    """The options (file stems) of ``<conf_dir>/<group>/*.yaml``."""
    return sorted(p.stem for p in (Path(conf_dir) / group).glob("*.yaml"))


def compose_plugin(group: str, option: str, scale: str | None = "smoke",
                   conf_dir: str | Path | None = None, overrides: Sequence[str] = ()) -> DictConfig:
    """The whole config composed with ``group=option`` (``scale=None``: config.yaml's scale);
    ``conf_dir``: an extra config folder (a plugin package's ``conf/`` not yet on the search path)."""
    register_configs()
    extra = [f"hydra.searchpath=[file://{Path(conf_dir).resolve()}]"] if conf_dir is not None else []
    scale_override = [f"scale={scale}"] if scale is not None else []
    with initialize_config_module(CONFIG_MODULE, version_base="1.3"):
        return compose(config_name="config",
                       overrides=[*extra, "logger=none", *scale_override, f"{group}={option}", *overrides])


def check_config(group: str, option: str, yaml_path: str | Path, conf_dir: str | Path | None = None) -> None:
    """Registered name, accepted keys and yaml defaults = constructor defaults (module docstring)."""
    registry = FAMILIES[group]
    where = f"{yaml_path}"
    literal = OmegaConf.load(yaml_path)
    name = literal.get("name")
    if name is None:
        raise ContractError(f"{where}: needs 'name:' naming a registered {group} plugin")
    if NO_PLUGIN.get(group) == name:
        return
    if name not in registry:
        raise ContractError(f"{where}: name {name!r} is not a registered {group} plugin; registered: "
                            f"{', '.join(registry.names())}")
    node = compose_plugin(group, option, scale=None, conf_dir=conf_dir)[group]
    params = _parameters(registry, name)
    keys = set(node) - {"name", *CORE_KEYS.get(group, ())}
    if params is not None:
        unknown = sorted(keys - set(params))
        if unknown:
            raise ContractError(f"{where}: key(s) {', '.join(unknown)} are not arguments of {group} {name!r}; "
                                f"its arguments: {', '.join(params)}")
    if params is None or Path(yaml_path).stem != name:
        return
    for key in sorted(set(literal) - {"name", "defaults", *CORE_KEYS.get(group, ())}):
        default = params.get(key, inspect.Parameter.empty)
        if default is inspect.Parameter.empty or default is None:
            continue
        value = node[key] if OmegaConf.is_interpolation(literal, key) else literal[key]
        value = OmegaConf.to_container(value, resolve=True) if isinstance(value, DictConfig | ListConfig) else value
        if not same_value(value, default):
            raise ContractError(f"{where}: {key}: {value!r} differs from the default of {group} {name!r}'s "
                                f"constructor, {default!r}; write the same default in both")


def _parameters(registry: Registry[Any], name: str) -> dict[str, Any] | None:
    """Keyword arguments → defaults (``inspect.Parameter.empty`` if none); ``None``: takes ``**kwargs``."""
    params = inspect.signature(registry.get(name)).parameters.values()
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return {p.name: p.default for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def same_value(a: Any, b: Any) -> bool:
    """Equal as config values: sequences element-wise (list = tuple), numbers numerically, bools strictly."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or a == b
    if isinstance(a, Sequence) and not isinstance(a, str) and isinstance(b, Sequence) and not isinstance(b, str):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(same_value(a[k], b[k]) for k in a)
    return a == b

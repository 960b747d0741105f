"""Plugin registries, habitat-lab style.

A plugin registers itself with a decorator::

    @MEMORY.register("amr")
    class AMRMemory(MemoryStrategy): ...

and is built from its config node (``{name: amr, k: 8, ...}``) with ``MEMORY.build(cfg)``.
Plugins are discovered through the ``decovln.plugins`` entry-point group: each entry point names a
module whose import registers plugins (the built-ins are the entry point ``builtin``). Core never
imports a plugin by name.
"""

from __future__ import annotations

import inspect
import logging
import types
import typing
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from omegaconf import DictConfig, OmegaConf

ENTRY_POINT_GROUP = "decovln.plugins"
T = TypeVar("T")
log = logging.getLogger(__name__)


class RegistryError(LookupError):
    """Unknown or duplicate plugin name, or a config node that does not fit the plugin."""


_plugins_loaded = False


def load_plugins() -> list[str]:
    """Import every module advertised in the ``decovln.plugins`` entry-point group (once)."""
    global _plugins_loaded
    loaded: list[str] = []
    if _plugins_loaded:
        return loaded
    _plugins_loaded = True
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: (e.name != "builtin", e.name)):
        try:
            target = ep.load()
        except Exception as exc:  # a broken third-party plugin must not take the framework down
            if ep.name == "builtin":
                raise
            log.warning("plugin entry point %r (%s) failed to load: %s", ep.name, ep.value, exc)
            continue
        if callable(target) and not inspect.ismodule(target) and not inspect.isclass(target):
            target()
        loaded.append(ep.name)
    return loaded


class Registry(Generic[T]):
    """Name → class (or factory) for one plugin family."""

    def __init__(self, family: str, base: type | None = None) -> None:
        self.family = family
        self.base = base
        self._entries: dict[str, Callable[..., T]] = {}

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        def decorator(obj: Callable[..., T]) -> Callable[..., T]:
            if name in self._entries and self._entries[name] is not obj:
                existing = self._entries[name]
                raise RegistryError(
                    f"{self.family} plugin {name!r} is already registered by "
                    f"{existing.__module__}.{getattr(existing, '__qualname__', existing)}"
                )
            if self.base is not None and inspect.isclass(obj) and not issubclass(obj, self.base):
                raise RegistryError(
                    f"{self.family} plugin {name!r} ({obj.__qualname__}) must subclass {self.base.__qualname__}"
                )
            self._entries[name] = obj
            return obj

        return decorator

    def names(self) -> list[str]:
        load_plugins()
        return sorted(self._entries)

    def __contains__(self, name: str) -> bool:
        return name in self.names()

    def get(self, name: str) -> Callable[..., T]:
        load_plugins()
        if name not in self._entries:
            raise RegistryError(
                f"unknown {self.family} {name!r}; registered {self.family} plugins: {', '.join(self.names()) or 'none'}"
            )
        return self._entries[name]

    def build(self, cfg: Mapping[str, Any] | DictConfig, **extra: Any) -> T:
        """Build the plugin named by ``cfg.name`` with the node's other keys as keyword arguments. A
        registered class with a ``variant_for(options)`` classmethod names the sibling class built for
        those options (the ``vlm``'s packed policy for ``packing: true``); options are checked against
        the registered class."""
        name, factory, options = self._resolve(cfg, extra)
        variant_for = getattr(factory, "variant_for", None)
        return (variant_for(options) if variant_for is not None else factory)(**options)

    def check(self, cfg: Mapping[str, Any] | DictConfig) -> None:
        """What ``build`` would refuse without building: the name, the option names, and values whose
        annotated type is a plain ``int`` / ``float`` / ``bool`` / ``str`` (or ``None`` where allowed)."""
        name, factory, options = self._resolve(cfg, {})
        _check_types(self.family, name, factory, options)

    def _resolve(self, cfg: Mapping[str, Any] | DictConfig, extra: dict[str, Any]) -> tuple[str, Callable[..., T], dict[str, Any]]:
        options = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
        if "name" not in options:
            raise RegistryError(f"{self.family} config needs a 'name'; registered: {', '.join(self.names())}")
        name = options.pop("name")
        factory = self.get(name)
        options.update(extra)
        _check_options(self.family, name, factory, options)
        return name, factory, options

    def __repr__(self) -> str:
        return f"Registry({self.family!r}, {sorted(self._entries)})"


def _check_options(family: str, name: str, factory: Callable[..., Any], options: dict[str, Any]) -> None:
    params = inspect.signature(factory).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    accepted = [p for p, v in params.items() if v.kind in (v.POSITIONAL_OR_KEYWORD, v.KEYWORD_ONLY)]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise RegistryError(
            f"{family} {name!r}: unknown option(s) {', '.join(unknown)}; valid options: {', '.join(accepted)}"
        )
    missing = [
        p for p, v in params.items()
        if v.default is inspect.Parameter.empty and p not in options
        and v.kind in (v.POSITIONAL_OR_KEYWORD, v.KEYWORD_ONLY)
    ]
    if missing:
        raise RegistryError(f"{family} {name!r}: missing required option(s) {', '.join(missing)}")


SIMPLE_TYPES = (bool, int, float, str)


def _simple_types(hint: Any) -> tuple[type, ...] | None:
    """The accepted types of an annotation made of ``int``/``float``/``bool``/``str``/``None`` only."""
    args = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    if not all(a in SIMPLE_TYPES or a is type(None) for a in args):
        return None
    return tuple(args)


def _accepts(value: Any, accepted: tuple[type, ...]) -> bool:
    if value is None or isinstance(value, bool):
        return type(value) in accepted
    if isinstance(value, int) and float in accepted:
        return True
    return any(isinstance(value, t) and t is not bool for t in accepted)


def _check_types(family: str, name: str, factory: Callable[..., Any], options: dict[str, Any]) -> None:
    try:
        hints = typing.get_type_hints(factory.__init__ if inspect.isclass(factory) else factory)
    except Exception:  # an annotation that does not resolve here: nothing to check against
        return
    for option, value in options.items():
        accepted = _simple_types(hints.get(option))
        if accepted is not None and not _accepts(value, accepted):
            valid = " or ".join("null" if t is type(None) else t.__name__ for t in accepted)
            raise RegistryError(f"{family} {name!r}: option {option}={value!r} must be {valid}")

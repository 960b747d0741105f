"""Handing freed heap memory back to the system when a session's episode ends.

A long-running server frees each episode's frames, memory state and policy caches, but glibc's
allocator keeps much of what was freed in its arenas, so the process's RSS creeps up session after
session although nothing is held (``benchmarks/soak_serve.py``). ``trim()`` asks glibc to return it
(``malloc_trim(0)``); on a C library without it, it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from collections.abc import Callable


def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    try:
        return getattr(ctypes.CDLL(name), "malloc_trim") if name else None
    except (OSError, AttributeError):  # not glibc (musl, macOS): nothing to trim
        return None


_TRIM = _malloc_trim()


def trim() -> None:
    """Return the freed heap memory the allocator holds to the system (glibc; else a no-op)."""
    if _TRIM is not None:
        _TRIM(0)

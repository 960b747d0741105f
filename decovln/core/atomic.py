"""Atomic writes: a file is written under a temporary name (``.<name>.tmp-<pid>@<host>-*``) and
renamed into place, so a reader sees it whole or not at all; its mode is what ``open`` gives."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
from pathlib import Path
from typing import Any

TMP_INFIX = ".tmp-"


def owner_tag() -> str:
    """``<pid>@<host>``: who writes a temporary name (hosts may share a cache folder)."""
    return f"{os.getpid()}@{socket.gethostname()}"


_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once, at import: os.umask can only be read by setting it
FILE_MODE = 0o666 & ~_UMASK
DIR_MODE = 0o777 & ~_UMASK
"""The modes of a file and a folder written here: what ``open`` and ``mkdir`` give (``mkstemp`` and
``mkdtemp`` make theirs private, 0600 and 0700: a shared cache or job.json unreadable by the group)."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_INFIX}{owner_tag()}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            os.fchmod(f.fileno(), FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=str))

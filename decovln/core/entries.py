"""Finished folders: a cache entry (``decovln.pipeline.cache``) or a packaged policy base
(``core.bases``) is named by the hash of its key (``config_hash``) and holds a completion marker
(``_complete.json``) with the key and each file's size and SHA-256. An entry whose files no longer
match (truncated, corrupted, deleted) is not complete: it is named in a warning. Digests are checked
once per process and entry.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

COMPLETE_MARKER = "_complete.json"
log = logging.getLogger(__name__)
_verified: set[tuple[str, int]] = set()  # (entry, marker mtime) whose files matched their digests


def _plain(obj: Any) -> Any:
    if isinstance(obj, (DictConfig, ListConfig)):
        return OmegaConf.to_container(obj, resolve=True)
    return obj


def config_hash(obj: Any, length: int = 12) -> str:
    """Stable hash of a (nested) config: key order does not matter."""
    text = json.dumps(_plain(obj), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def file_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def manifest(folder: Path) -> dict[str, list[Any]]:
    """``{relative path: [size, sha256]}`` of every file under ``folder`` (the marker aside)."""
    return {p.relative_to(folder).as_posix(): [p.stat().st_size, file_digest(p)]
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != COMPLETE_MARKER}


def mismatch(folder: Path, files: dict[str, list[Any]], digests: bool = True) -> str | None:
    """Why ``folder``'s files differ from ``files`` (a marker's manifest: sizes, and with ``digests``
    the SHA-256 too), or ``None``."""
    for name, (size, _) in files.items():
        path = folder / name
        if not path.is_file():
            return f"{path} is missing"
        if path.stat().st_size != size:
            return f"{path} has {path.stat().st_size} bytes, {size} when it was written"
    for name, (_, digest) in files.items() if digests else ():
        if file_digest(folder / name) != digest:
            return f"{folder / name} does not match its checksum"
    return None


def is_complete(path: str | os.PathLike) -> bool:
    """The entry was finished and its files are as written: sizes at every call, digests once per
    process (an entry without a manifest, from before checksums, counts as complete). A damaged one
    is named in a warning and counts as missing, so it is rebuilt."""
    marker = Path(path) / COMPLETE_MARKER
    if not marker.is_file():
        return False
    try:
        files = json.loads(marker.read_text()).get("files") or {}
    except (OSError, ValueError):
        log.warning("%s is not readable; the cache entry %s is rebuilt", marker, marker.parent)
        return False
    stamp = (str(marker.parent), marker.stat().st_mtime_ns)
    why = mismatch(marker.parent, files, digests=stamp not in _verified)
    if why is not None:
        log.warning("corrupt cache entry %s: %s; it is rebuilt", marker.parent, why)
        return False
    _verified.add(stamp)
    return True

"""The artifact cache and atomic writes.

A stage's output lives in ``<cache>/<stage>/<hash>``, where the hash covers exactly the config that
determines it. Directories are built under a temporary name (``.<hash>.tmp-<pid>@<host>-*``) and renamed
into place, so a killed stage leaves nothing that looks finished; the next run starts that stage
again, and removes the temporary folders of processes that no longer run (``clean_stale``).

The completion marker (``_complete.json``) holds the key and each file's size and SHA-256; an entry
whose files no longer match (truncated, corrupted, deleted) is not complete: it is named in a
warning and rebuilt. Digests are checked once per process and entry.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

COMPLETE_MARKER = "_complete.json"
TMP_INFIX = ".tmp-"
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


def artifact_path(cache_root: str | os.PathLike, stage: str, key: Any) -> Path:
    return Path(cache_root) / stage / config_hash(key)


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


class ArtifactError(ValueError):
    """A file of a cache entry (or a given checkpoint) cannot be read; the message names the file
    and what to do."""


def load_error(path: str | os.PathLike, exc: BaseException, remedy: str | None = None) -> ArtifactError:
    """An ``ArtifactError`` for ``path`` that failed to load with ``exc``."""
    remedy = remedy or f"delete the cache entry {Path(path).parent} to rebuild it"
    return ArtifactError(f"{path}: cannot be read ({type(exc).__name__}: {exc}); {remedy}")


def owner_tag() -> str:
    """``<pid>@<host>``: who writes a temporary name (hosts may share a cache folder)."""
    return f"{os.getpid()}@{socket.gethostname()}"


def _dead_owner(tmp: Path) -> bool:
    """A temporary name ``.<name>.tmp-<pid>@<host>-<suffix>`` of a process of this host that is gone."""
    pid, _, rest = tmp.name.rpartition(TMP_INFIX)[2].partition("@")
    host = rest.rsplit("-", 1)[0]
    return pid.isdigit() and host == socket.gethostname() and int(pid) != os.getpid() and not _alive(int(pid))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary files and folders in ``folder`` whose owning process (on this host) is gone."""
    folder = Path(folder)
    removed = []
    for tmp in folder.glob(f".*{TMP_INFIX}*") if folder.is_dir() else ():
        if not _dead_owner(tmp):
            continue
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        removed.append(tmp)
    return removed


def clean_cache(cache_root: str | os.PathLike) -> list[Path]:
    """``clean_stale`` over every stage folder of the cache (run once at start-up)."""
    root = Path(cache_root)
    stages = [p for p in root.iterdir() if p.is_dir()] if root.is_dir() else []
    return [p for stage in stages for p in clean_stale(stage)]


@contextlib.contextmanager
def building(path: str | os.PathLike, key: Any = None) -> Iterator[Path]:
    """Build a directory artifact atomically: write into the yielded temp dir; renamed on success.

    The key config and the files' sizes and digests are saved beside the data (``_complete.json``),
    so a cache entry explains itself and a damaged one is found.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(final.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}{TMP_INFIX}{owner_tag()}-", dir=final.parent))
    try:
        yield tmp
        marker = {"key": _plain(key), "files": manifest(tmp)}
        (tmp / COMPLETE_MARKER).write_text(json.dumps(marker, indent=2, default=str))
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_INFIX}{owner_tag()}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=str))

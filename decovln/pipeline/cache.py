"""The artifact cache: build each entry once, atomically, under a lock.

A stage's output lives in ``<cache>/<stage>/<hash>``, where the hash covers exactly the config that
determines it. Directories are built under a temporary name (``.<hash>.tmp-<pid>@<host>-*``) and renamed
into place, so a killed stage leaves nothing that looks finished; the next run starts that stage
again, and removes the temporary folders of processes that no longer run (``clean_stale``).

The completion marker (``_complete.json``, ``decovln.core.entries``) holds the key and each file's
size and SHA-256; an entry whose files no longer match is not complete: it is rebuilt. Single files
are written with ``decovln.core.atomic``.

Jobs that run side by side (``hydra/launcher=joblib``, SLURM jobs on one shared cache) build an
entry once: ``build_once`` holds a lock file ``.<hash>.lock`` beside the entry while it builds, and a
second job that needs the same entry waits for the lock, then loads what the first one built. The
holder refreshes the lock's time stamp every few seconds; a lock whose process is gone (same host)
or that was not refreshed for ``DECOVLN_LOCK_STALE_S`` seconds (default 300, any host) is stale and
taken over, with a warning naming it.

An entry built by ``build_once`` also records in its marker its ``build_s``: the seconds of the
whole ``build()``, less those of the entries built inside it. A process keeps a ledger of the
entries it built and of those it found complete (``ledger``; ``reset_ledger`` starts a job's), so a job can say which of its stages it ran
and which another job had built, and what those cost then.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from decovln.core.atomic import DIR_MODE, TMP_INFIX, atomic_write_json, owner_tag
from decovln.core.distributed import rank
from decovln.core.entries import COMPLETE_MARKER, _plain, config_hash, is_complete, manifest

LOCK_SUFFIX = ".lock"
STALE_ENV = "DECOVLN_LOCK_STALE_S"
DEFAULT_STALE_S = 300.0
log = logging.getLogger(__name__)
_built: dict[str, float] = {}  # entry id -> build_s, built by this process since reset_ledger
_reused: dict[str, float | None] = {}  # entry id -> its recorded build_s (None: not recorded), found complete
_nested: list[float] = []  # per open build, the seconds of the builds nested in it


def artifact_path(cache_root: str | os.PathLike, stage: str, key: Any) -> Path:
    return Path(cache_root) / stage / config_hash(key)


class ArtifactError(ValueError):
    """A file of a cache entry (or a given checkpoint) cannot be read; the message names the file
    and what to do."""


def load_error(path: str | os.PathLike, exc: BaseException, remedy: str | None = None) -> ArtifactError:
    """An ``ArtifactError`` for ``path`` that failed to load with ``exc``."""
    remedy = remedy or f"delete the cache entry {Path(path).parent} to rebuild it"
    return ArtifactError(f"{path}: cannot be read ({type(exc).__name__}: {exc}); {remedy}")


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
        tmp.chmod(DIR_MODE)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def timed_build() -> Iterator[list[float]]:
    """Time the build inside the block: when it ends without an error the yielded list holds its own
    seconds, less those of the builds nested in it, and its whole time counts as nested in the
    build around it (so the ledger's seconds add up without counting a build twice)."""
    start, depth = time.perf_counter(), len(_nested)
    _nested.append(0.0)
    own: list[float] = []
    try:
        yield own
        elapsed = time.perf_counter() - start
        own.append(round(elapsed - _nested[depth], 3))
        del _nested[depth:]
        if _nested:
            _nested[-1] += elapsed
    finally:
        del _nested[depth:]


def entry_id(path: str | os.PathLike) -> str:
    """A cache entry's name in the ledger and in ``job.json``: ``<stage>/<hash>``."""
    path = Path(path)
    return f"{path.parent.name}/{path.name}"


def reset_ledger() -> None:
    """Start a new ledger (a job's): no entry built or found complete yet."""
    _built.clear()
    _reused.clear()


def ledger() -> dict[str, dict[str, float | None]]:
    """``{"built": {entry: build_s}, "reused": {entry: build_s or None}}`` since ``reset_ledger``:
    the entries this process built, and those it found complete (with the build time their
    markers record; None for an entry written before markers kept it)."""
    return {"built": dict(_built), "reused": {k: v for k, v in _reused.items() if k not in _built}}


def note_built(entry: str, build_s: float) -> None:
    """Enter ``entry`` in the ledger as built here in ``build_s`` seconds (added to any earlier part)."""
    _built[entry] = round(_built.get(entry, 0.0) + build_s, 3)


def note_reused(entry: str, build_s: float | None) -> None:
    """Enter ``entry`` in the ledger as found complete, ``build_s`` the seconds its build took then."""
    if entry not in _built:
        _reused.setdefault(entry, build_s)


def _note_reused(path: Path) -> None:
    try:
        build_s = json.loads((path / COMPLETE_MARKER).read_text()).get("build_s")
    except (OSError, ValueError, AttributeError):
        build_s = None
    note_reused(entry_id(path), build_s)


# --------------------------------------------------------------------------- build locks
class LockError(RuntimeError):
    """A build lock cannot be taken (this process holds it already)."""


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file of the cache entry ``path``: ``.<name>.lock`` beside it."""
    final = Path(path)
    return final.parent / f".{final.name}{LOCK_SUFFIX}"


def stale_after() -> float:
    """Seconds without a refresh after which a lock counts as stale (``DECOVLN_LOCK_STALE_S``)."""
    text = os.environ.get(STALE_ENV, str(DEFAULT_STALE_S))
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{STALE_ENV}={text!r}: expected a number of seconds > 0") from None
    if not value > 0:
        raise ValueError(f"{STALE_ENV}={text!r}: expected a number of seconds > 0")
    return value


def _read_owner(lock: Path) -> tuple[str, float] | None:
    """``(owner tag, mtime)`` of a lock file, ``None`` when it is gone; an owner not yet written is ``""``."""
    try:
        mtime = lock.stat().st_mtime
        text = lock.read_text()
    except FileNotFoundError:
        return None
    try:
        owner = str(json.loads(text)["owner"]) if text else ""
    except (ValueError, KeyError, TypeError):
        owner = ""
    return owner, mtime


def _stale_reason(owner: str, mtime: float, timeout: float) -> str | None:
    """Why a lock of ``owner`` last refreshed at ``mtime`` is stale, or ``None`` while it is held."""
    pid, _, host = owner.partition("@")
    if host == socket.gethostname() and pid.isdigit() and not _alive(int(pid)):
        return f"its process {pid} on this host is gone"
    age = time.time() - mtime
    if age > timeout:
        return f"it was not refreshed for {age:.0f} s (> {STALE_ENV}={timeout:g})"
    return None


def _heartbeat(lock: Path, stop: threading.Event, every: float) -> None:
    while not stop.wait(every):
        with contextlib.suppress(FileNotFoundError):
            os.utime(lock)


def _take(lock: Path, me: str) -> bool:
    """Create ``lock`` for ``me``; ``False`` when it exists."""
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps({"owner": me, "started": time.time()}))
    return True


def _remove_if_stale(lock: Path, path: Path, me: str, timeout: float) -> bool:
    """Remove ``lock`` when it is stale (with a warning); ``True`` when it is gone now."""
    held = _read_owner(lock)
    if held is None:
        return True
    owner, mtime = held
    if owner == me:
        raise LockError(f"{lock}: this process ({me}) already holds the build lock of {path}")
    reason = _stale_reason(owner, mtime, timeout)
    if reason is None:
        return False
    if _read_owner(lock) == held:  # still the lock judged stale, not a fresh one
        log.warning("removing the stale build lock %s of %s: %s", lock, owner or "an unknown owner", reason)
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()
    return True


@contextlib.contextmanager
def artifact_lock(path: str | os.PathLike, poll: float = 0.5, every_rank: bool = False) -> Iterator[None]:
    """Hold the build lock of the cache entry ``path``; wait while another process holds it.

    Only rank 0 of a distributed job takes locks on the entries it builds for all ranks (the others
    join its training or wait for what it builds, so a rank that waited for its own rank 0's lock
    would never start); ``every_rank``: an entry that each rank builds for itself (its evaluation
    shard) is locked on every rank.
    """
    if rank() != 0 and not every_rank:
        yield
        return
    path, lock = Path(path), lock_path(path)
    lock.parent.mkdir(parents=True, exist_ok=True)
    me, timeout = owner_tag(), stale_after()
    waited_since: float | None = None
    while not _take(lock, me):
        if _remove_if_stale(lock, path, me, timeout):
            continue
        if waited_since is None:
            waited_since = time.monotonic()
            owner = (_read_owner(lock) or ("",))[0] or "another process"
            print(f"waiting for {path}: {owner} is building it (lock {lock}; taken over when its process is "
                  f"gone or after {timeout:g} s without a refresh)", flush=True)
        time.sleep(poll)
    if waited_since is not None:
        print(f"{path}: lock free after {time.monotonic() - waited_since:.0f} s of waiting", flush=True)
    stop = threading.Event()
    every = max(0.1, min(10.0, timeout / 5))
    beat = threading.Thread(target=_heartbeat, args=(lock, stop, every), daemon=True)
    beat.start()
    try:
        yield
    finally:
        stop.set()
        beat.join()
        if (_read_owner(lock) or ("",))[0] == me:
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()


def build_once(path: str | os.PathLike, build: Callable[[], object], collective: bool = False) -> Path:
    """The cache entry ``path``: returned when complete, else ``build()`` under its lock. A job that
    waited for another job's lock finds the entry complete and loads it instead of building it.

    In a data-parallel job rank 0 builds and writes the entry; another rank waits until rank 0 has
    completed it, and first runs ``build()`` too when the build is ``collective`` (a training that
    every rank joins; its ``build`` writes only on rank 0, ``decovln.core.distributed``).
    """
    path = Path(path)
    if is_complete(path):
        _note_reused(path)
        return path
    if rank() != 0:
        if collective:
            build()
        wait_for_other_rank(path, lambda: is_complete(path), "rank 0")
        return path
    with artifact_lock(path):
        if is_complete(path):
            _note_reused(path)
        else:
            with timed_build() as own:
                build()
            _record_build_s(path, own[0])
    return path


def wait_for_other_rank(path: Path, done: Callable[[], bool], who: str, poll: float = 0.5) -> None:
    """Block until ``done()``: another process of this job (``who``) builds ``path`` under its lock.
    Raises when that lock is stale (its process is gone, or it went unrefreshed), or when nobody took
    it for ``DECOVLN_LOCK_STALE_S`` seconds."""
    lock, timeout, since = lock_path(path), stale_after(), time.monotonic()
    told = False
    while not done():
        held = _read_owner(lock)
        if held is not None:
            since = time.monotonic()
            reason = _stale_reason(*held, timeout)
            if reason is not None:
                raise RuntimeError(f"rank {rank()}: waiting for {who} to build {path}, whose lock is stale ({reason}); "
                                   f"{who} stopped: see its log")
        elif time.monotonic() - since > timeout:
            raise RuntimeError(f"rank {rank()}: {who} did not start building {path} within {STALE_ENV}={timeout:g} s; "
                               f"{who} stopped or took another path: see its log")
        if not told:
            print(f"rank {rank()}: waiting for {who} to build {path}", flush=True)
            told = True
        time.sleep(poll)


def _record_build_s(path: Path, build_s: float) -> None:
    """Enter a finished ``build_once`` build in the ledger and in the marker its ``building`` wrote
    (the whole build: what ran before that block, such as an encoder's training, counts too)."""
    note_built(entry_id(path), build_s)
    marker = path / COMPLETE_MARKER
    if marker.is_file():  # (the marker is not in its own manifest)
        atomic_write_json(marker, {**json.loads(marker.read_text()), "build_s": build_s})

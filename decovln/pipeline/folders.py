"""Run folders that cannot be written, named before anything is written (a Hydra callback).

``python -m decovln`` writes the Hydra output folder (``hydra.run.dir``, or ``hydra.sweep.dir`` in a
multirun), the run folders under ``paths.runs`` and the artifact cache ``paths.cache``. Hydra makes
its output folder before the job starts, so ``RunFolders`` checks all three when a run (or
multirun) starts: a folder that cannot be written stops it with one message per folder, naming the
option, the path and what to do, and exit status 2, instead of a traceback from whichever write
came first.

A folder is checked by writing in it: a probe file is made and removed in the folder, or, when it
does not exist yet, in its nearest existing parent (where it would be made). This is what the run
will do, so it answers the same for every user and every cause (mode bits, a read-only mount, an
immutable folder, a path through a file), also for root, whom mode bits do not stop.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger(__name__)
PROBE_PREFIX = ".decovln-write-probe-"
NOT_A_FOLDER = "not a folder"


def unwritable(folder: str | os.PathLike) -> tuple[Path, str] | None:
    """Where and why nothing can be written in ``folder`` (or, not there yet, in its nearest existing
    parent); ``None`` when something can."""
    target = Path(folder).absolute()
    while not os.path.lexists(target) and target != target.parent:
        target = target.parent
    if not target.is_dir():
        return target, NOT_A_FOLDER
    try:
        fd, probe = tempfile.mkstemp(prefix=PROBE_PREFIX, dir=target)
    except OSError as exc:
        return target, exc.strerror or str(exc)
    os.close(fd)
    os.unlink(probe)
    return None


def run_folders(config: DictConfig, multirun: bool) -> dict[str, str]:
    """The folders a run writes, by the option that sets each: ``paths.runs``, ``paths.cache`` and
    Hydra's output folder."""
    output = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    return {"paths.runs": str(config.paths.runs), "paths.cache": str(config.paths.cache),
            output: str(config.hydra.sweep.dir if multirun else config.hydra.run.dir)}


def folder_problems(folders: dict[str, str]) -> list[str]:
    """One line per folder that cannot be written: where, why, the options whose folders are in it
    (the first is the one to change) and what to do."""
    failing: dict[tuple[Path, str], list[str]] = {}
    for option, folder in folders.items():
        problem = unwritable(folder)
        if problem is not None:
            failing.setdefault(problem, []).append(f"{option}={folder}")
    return [f"cannot write in {target} ({why}), where {', '.join(options)} would be written: "
            f"{'remove that file' if why == NOT_A_FOLDER else 'make it writable for this user'}, or set "
            f"{options[0].split('=')[0]} to a folder this user can write" for (target, why), options in failing.items()]


class RunFolders(Callback):
    """Stops a run or multirun whose folders cannot be written (exit status 2), before Hydra writes."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config, multirun=False)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config, multirun=True)

    @staticmethod
    def _check(config: DictConfig, multirun: bool) -> None:
        problems = folder_problems(run_folders(config, multirun))
        if problems:
            log.error("cannot start: %s", "\n".join(problems))
            raise SystemExit(2)  # Hydra turns a callback's exceptions into warnings

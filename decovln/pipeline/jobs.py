"""What a job leaves in its run directory for the table of its sweep (``decovln.pipeline.report``).

A job that evaluates writes the per-episode records of every row it evaluated under ``records/``
and, last, ``job.json`` (its completion marker: a job folder without it was killed or failed). The
run directory then carries everything the sweep's table needs, so a job run on another machine is
tabulated by copying its folder into the sweep directory.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from decovln.core.atomic import atomic_write_json, atomic_write_text
from decovln.core.metrics import read_metrics
from decovln.pipeline.cache import ledger
from decovln.pipeline.config import train_seed

JOB_FILE = "job.json"
RECORDS_DIR = "records"
JOB_FORMAT = 1


@dataclass
class JobRow:
    label: str | None  # the row of ``task.rows``; None for a job that evaluates one configuration
    records: list[dict[str, Any]]


@dataclass
class JobResult:
    folder: Path
    seed: int
    finished: float
    rows: list[JobRow]
    wall_s: float | None = None  # the job's wall time (None in a job.json written before it was kept)
    code: str | None = None  # the code_version() that ran it
    train_seed: int | None = None  # None: the seed (a job.json written before train_seed existed)
    machine: str | None = None  # machine_description() of where it ran (None: a job.json written before it was kept)
    cache: dict[str, dict[str, float | None]] | None = None  # artifacts.ledger() of the job (None: not kept then)

    @property
    def repeat(self) -> int | str:
        """Which repeat of its grid point the job is: ``repeat_id(seed, train_seed)``."""
        return repeat_id(self.seed, self.train_seed)


def repeat_id(seed: int, train_seed: int | None) -> int | str:
    """A repeat's name in a table: the world's ``seed``, or ``"seed/train_seed"`` when training drew
    from another seed than the world."""
    return seed if train_seed is None or int(train_seed) == int(seed) else f"{seed}/{train_seed}"


def code_version() -> str:
    """The git commit of the running code (``+dirty`` with uncommitted changes), else the package
    version: jobs of one table should come from the same code."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                                text=True, check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", str(here.parent)],
                               cwd=here, capture_output=True, text=True, check=True, timeout=10).stdout.strip()
        return commit + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        from decovln import __version__

        return f"decovln {__version__}"


def machine_description() -> str:
    """The CPU model, the kernels torch picked for it, the threads, the torch and transformers builds
    and the GPUs. The same code and seed are repeatable on one kind of machine and environment;
    another CPU's kernels or another library release may round SFT's sums otherwise, and closed-loop
    rows then move, so a job says where it ran."""
    import torch
    import transformers

    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    gpus = [torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count())] if torch.cuda.is_available() else []
    return (f"{cpu} ({torch.backends.cpu.get_cpu_capability()}, {torch.get_num_threads()} threads), torch {torch.__version__}, "
            f"transformers {transformers.__version__}, " + (", ".join(gpus) if gpus else "no GPU"))


def cache_name(cache: str | Path, cfg: DictConfig) -> str:
    """An evaluation's cache folder as ``job.json`` records it: relative to ``paths.cache`` when it
    lies inside it (``eval/<key>``), else as given; no machine's absolute path in a checked-in job."""
    root = OmegaConf.select(cfg, "paths.cache", default=None, throw_on_resolution_failure=False)
    if root is not None:
        relative = os.path.relpath(Path(cache).resolve(), Path(str(root)).resolve())
        if not relative.startswith(os.pardir):
            return Path(relative).as_posix()
    return str(cache)


def write_job(
    run_dir: str | Path, cfg: DictConfig, rows: Sequence[tuple[str | None, Sequence[dict[str, Any]], Path]],
    started: float | None = None,
) -> Path:
    """Write ``records/<i>.jsonl`` for each ``(label, records, eval cache folder)``, then ``job.json``
    (with the job's wall time when ``started``, a ``time.time()``, is given; the trainer's resolved
    ``precision``; the cache folder relative
    to ``paths.cache``; the cache entries the job built and those it found built, ``artifacts.ledger``)."""
    from decovln.pipeline.training.strategy import trainer_options

    run_dir = Path(run_dir)
    entries = []
    for i, (label, records, cache) in enumerate(rows):
        name = f"{RECORDS_DIR}/{i}.jsonl"
        atomic_write_text(run_dir / name, "".join(json.dumps(r, default=float) + "\n" for r in records))
        entries.append({"label": label, "records": name, "episodes": len(records), "eval_cache": cache_name(cache, cfg)})
    now = time.time()
    job = {
        "format": JOB_FORMAT,
        "experiment": cfg.experiment_name,
        "task": cfg.task.name,
        "seed": int(cfg.seed),
        "train_seed": train_seed(cfg),
        "dataset": cfg.dataset.name,
        "split": cfg.eval.split,
        "finished": now,
        "wall_s": None if started is None else now - started,
        "code": code_version(),
        "machine": machine_description(),
        "precision": trainer_options(cfg.trainer)["precision"] if "trainer" in cfg else None,
        "cache": ledger(),
        "rows": entries,
    }
    atomic_write_json(run_dir / JOB_FILE, job)
    return run_dir / JOB_FILE


def read_job(folder: str | Path) -> JobResult | None:
    """The results of the job in ``folder``; ``None`` when it has no ``job.json`` (not finished)."""
    folder = Path(folder)
    path = folder / JOB_FILE
    if not path.is_file():
        return None
    try:
        job = json.loads(path.read_text())
        rows = [JobRow(entry["label"], read_metrics(folder / entry["records"])) for entry in job["rows"]]
        wall = job.get("wall_s")
        train = job.get("train_seed")
        return JobResult(folder, int(job["seed"]), float(job["finished"]), rows,
                         None if wall is None else float(wall), job.get("code"), None if train is None else int(train),
                         job.get("machine"), job.get("cache"))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{path}: not a readable job record ({type(exc).__name__}: {exc}); "
            "run the job again to rewrite it"
        ) from None

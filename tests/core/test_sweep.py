"""A real sweep at smoke scale, as a user runs it: ``ablation_tau`` at tau = 3 m over two seeds
(``policy=random``, so no training: the table's statistics over several rows are tested on made-up
jobs in ``test_report.py``). Started with ``python -m decovln ... -m`` and killed (SIGKILL) after its
first job, then started again with the same command: it ends with one table of every job and
recomputes nothing the first run finished. A report over the sweep with one job removed names that
job; the job run elsewhere (``hydra/launcher=submitit_local``) and copied in completes it.

The second and third runs are the same Hydra app run in this process (``run_app``), which saves the
start-up of a fresh interpreter; the first must be a process of its own to be killed."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decovln.pipeline.report.make import IncompleteSweep, make_report

pytestmark = pytest.mark.slow  # builds a base / runs a sweep per module

GRID = ["correction.tau=3.0", "dataset=r2r_style", "seed=0,1"]
SMOKE = [
    "+experiment=ablation_tau",
    "policy=random",
    "scale=smoke",
    "logger=none",
    "eval.num_episodes=2",
    "eval.maps=0",
    "eval.num_workers=1",
    "dataset.num_episodes.train=2",
    "encoder.pretrain.epochs=1",
]


def arguments(runs: Path, sweep_dir: Path, grid=GRID, *extra: str) -> list[str]:
    return ["-m", *SMOKE, *grid, f"paths.runs={runs}", f"hydra.sweep.dir={sweep_dir}", *extra]


def run_app(args: list[str]) -> str:
    """``python -m decovln <args>`` in this process (Hydra's global state restored after); its stdout."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig

    from decovln.__main__ import app

    argv, out = sys.argv, io.StringIO()
    sys.argv = ["decovln", *args, "hydra/job_logging=none", "hydra/hydra_logging=none"]
    try:
        with contextlib.redirect_stdout(out):
            app()
    finally:
        sys.argv = argv
        GlobalHydra.instance().clear()
        HydraConfig.instance().cfg = None
    return out.getvalue()


def finished(cache: Path) -> dict[Path, int]:
    """The modification time of every file of a finished cache entry and of every finished eval shard."""
    files = [
        p for marker in cache.glob("*/*/_complete.json") for p in marker.parent.rglob("*") if p.is_file()
    ]
    files += list(cache.glob("eval/*/shard-*.jsonl"))
    return {p: p.stat().st_mtime_ns for p in files}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """``(runs dir, cache files after the killed run, stdout of the resumed run)``."""
    runs = tmp_path_factory.mktemp("sweep")
    env = {**os.environ, "WANDB_MODE": "disabled"}
    first = subprocess.Popen(
        [sys.executable, "-m", "decovln", *arguments(runs, runs / "sweep")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    deadline = time.monotonic() + 240
    while not list((runs / "sweep").glob("0_*/job.json")):
        assert first.poll() is None and time.monotonic() < deadline, "the first job did not finish"
        time.sleep(0.1)
    os.killpg(first.pid, signal.SIGKILL)  # mid-sweep, as a kill -9 or a lost node would
    first.wait()
    before = finished(runs / "cache")
    return runs, before, run_app(arguments(runs, runs / "sweep"))


def test_the_resumed_sweep_ends_with_one_table_of_every_job(sweep):
    runs, _, out = sweep
    text = (runs / "sweep" / "results.md").read_text()
    assert "jobs: 2 of 2 declared (swept: seed)" in text and "Incomplete" not in text
    assert "| tau = 3 m | 0, 1 |" in text  # the experiment's row label, though the command line fixed tau
    assert "| a too small region is too conservative: tau = 3 m > tau = 1 m on SR | r2r_style | — |" in text
    csv_lines = (runs / "sweep" / "results.csv").read_text().splitlines()
    assert csv_lines[0].startswith("section,row,metric") and len(csv_lines) == 1 + 6
    assert "ablation_tau — r2r_style" in out and "sweep table:" in out


def test_the_resumed_sweep_recomputes_nothing_the_killed_one_finished(sweep):
    runs, before, _ = sweep
    assert any(p.parent.parent.name == "eval" for p in before), "the first job's evaluation is in the cache"
    changed = [p for p, t in before.items() if not p.exists() or p.stat().st_mtime_ns != t]
    assert not changed, f"rebuilt: {changed[:3]}"
    assert len(list((runs / "cache" / "encoder").glob("*/_complete.json"))) == 2  # one per seed


def test_each_job_records_the_stages_it_built_and_those_it_read_from_the_cache(sweep):
    runs, _, _ = sweep
    ledgers = {p.name[-6:]: json.loads((p / "job.json").read_text())["cache"] for p in (runs / "sweep").glob("*seed=*")}
    again, fresh = ledgers["seed=0"], ledgers["seed=1"]  # seed 0 ran again on what the killed run had built
    # (its evaluation cached, it needs no encoder)
    assert again["built"] == {} and {e.split("/")[0] for e in again["reused"]} >= {"episodes", "eval"}
    assert all(s is not None and s > 0 for s in again["reused"].values()), again  # the build times recorded then
    assert any(e.startswith("eval/") for e in fresh["built"]) and not set(fresh["built"]) & set(again["reused"])


def test_a_report_names_a_missing_job_and_a_job_run_elsewhere_completes_it(sweep, tmp_path):
    runs, _, _ = sweep
    copy = tmp_path / "sweep"
    shutil.copytree(runs / "sweep", copy)
    (gone,) = [p for p in copy.iterdir() if p.name.endswith("seed=1")]
    shutil.rmtree(gone)
    with pytest.raises(IncompleteSweep, match=r"1 of 2 jobs are missing \(seed=1\)"):
        make_report(copy)
    text = (copy / "results.md").read_text()
    assert "**Incomplete: 1 of 2 jobs are missing; the table below is partial**" in text
    assert (
        "- seed=1: not run (no job folder); run it: `python -m decovln" in text
        and "| tau = 3 m | 0 |" in text
    )

    elsewhere = tmp_path / "elsewhere"
    run_app(arguments(runs, elsewhere, [*GRID[:2], "seed=1"], "hydra/launcher=submitit_local"))
    (job,) = [p for p in elsewhere.iterdir() if (p / "job.json").is_file()]
    shutil.copytree(job, copy / job.name)
    assert "Incomplete" not in make_report(copy).files[0].read_text()

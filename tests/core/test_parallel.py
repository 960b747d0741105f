"""Rollout workers: the pool outlives a call and each call's job is the one its workers run; a part
that fails to build raises its own error in the main process (no hang); Ctrl-C stops them with one
traceback, the parent's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decovln.core.rollout import rollout
from decovln.core.types import Episode, Goal, Instruction
from decovln.pipeline import parallel
from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.parallel import RolloutJob, run_rollouts
from decovln.pipeline.tasks import RunContext
from tests.conftest import compose_config


def test_a_second_call_reuses_the_workers_and_runs_its_own_job(tmp_path):
    cfg = compose_config(["scale=smoke", "logger=none", "memory=recent"], runs_dir=tmp_path)
    episodes = episodes_for(cfg, RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger()), "val_unseen")[:4]
    jobs = {stop: RolloutJob(rollout_parts, dict(simulator=resolved_dict(cfg.simulator), memory=resolved_dict(cfg.memory),
                                                 policy={"name": "forward", "stop_after": stop}, num_envs=1))
            for stop in (3, 9)}
    try:
        first = run_rollouts(jobs[3], episodes, num_workers=2, batch_episodes=1)
        pool = parallel._POOL
        pids = sorted(parallel.on_each_worker(os.getpid))
        assert parallel.on_each_worker(parallel.holds_parts) == [False, False]  # the call's parts dropped
        second = run_rollouts(jobs[9], episodes, num_workers=2, batch_episodes=1)
        assert parallel._POOL is pool and sorted(parallel.on_each_worker(os.getpid)) == pids  # the same processes
        assert len(set(pids)) == 2 and os.getpid() not in pids
    finally:
        parallel.shutdown()
    assert parallel._POOL is None
    for job, results in ((jobs[3], first), (jobs[9], second)):  # each call as its own job runs in-process
        parts = job.build()
        expected = rollout(parts.sims, episodes, parts.policy, parts.make_memory)
        assert [r.episode_id for r in results] == [e.episode_id for e in episodes]
        assert [r.metrics for r in results] == [r.metrics for r in expected]
    assert [r.metrics["steps"] for r in first] != [r.metrics["steps"] for r in second]


def broken_parts(**kwargs):
    raise ValueError("memory.k=0 must be >= 1")


def test_a_worker_that_cannot_build_its_parts_fails_the_run_with_its_message():
    episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction("go"))
                for i in range(4)]
    with pytest.raises(ValueError, match=r"memory.k=0 must be >= 1"):
        run_rollouts(RolloutJob(broken_parts, {}), episodes, num_workers=2, batch_episodes=1)
    with pytest.raises(ValueError, match=r"memory.k=0 must be >= 1"):
        run_rollouts(RolloutJob(broken_parts, {}), episodes, num_workers=1)


# A run started in the background by a non-interactive shell (nohup, `&`, a queue script) inherits
# SIGINT ignored, and Python then installs no KeyboardInterrupt handler: put it back first, as a
# terminal's foreground job has it, or the test would see a run that Ctrl-C cannot reach.
INTERRUPTED_RUN = """
import signal
signal.signal(signal.SIGINT, signal.default_int_handler)
from decovln.pipeline.parallel import RolloutJob, run_rollouts
from decovln.core.types import Episode, Goal, Instruction
import test_parallel

episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction("go"))
            for i in range(4)]
run_rollouts(RolloutJob(test_parallel.slow_parts, {}), episodes, num_workers=2, batch_episodes=1)
"""


def slow_parts(**kwargs):
    print("worker building", flush=True)
    time.sleep(60)


@pytest.mark.slow
def test_ctrl_c_stops_the_workers_with_one_traceback_and_no_leaks(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.Popen([sys.executable, "-c", INTERRUPTED_RUN], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env, start_new_session=True)
    for _ in range(2):  # both workers are inside their task
        assert run.stdout.readline().strip() == "worker building"
    os.killpg(run.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    _, err = run.communicate(timeout=180)  # spawned workers exit slowly on a loaded machine (60 s timed out beside a training job)
    assert run.returncode != 0
    assert err.count("KeyboardInterrupt") == 1 and err.rstrip().endswith("KeyboardInterrupt"), err  # the parent's only
    assert "SpawnPoolWorker" not in err and "leaked" not in err, err

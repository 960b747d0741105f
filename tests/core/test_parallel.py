"""Rollout workers: a part that fails to build raises its own error in the main process (no hang);
Ctrl-C stops them with one traceback, the parent's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from decovln.core.parallel import RolloutJob, run_rollouts
from decovln.core.types import Episode, Goal, Instruction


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
from decovln.core.parallel import RolloutJob, run_rollouts
from decovln.core.types import Episode, Goal, Instruction
import test_parallel

episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction("go"))
            for i in range(4)]
run_rollouts(RolloutJob(test_parallel.slow_parts, {}), episodes, num_workers=2, batch_episodes=1)
"""


def slow_parts(**kwargs):
    print("worker building", flush=True)
    time.sleep(60)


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

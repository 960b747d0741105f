"""The streaming robot end to end on loopback: the houses simulator in continuous time against the
policy server, the watchdog, and a server killed mid-episode and restarted."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

from decovln.core.loggers import NoLogger
from decovln.core.stages.robot import robot_stage
from decovln.core.tasks import RunContext
from decovln.plugins.simulators.houses.env import HousesEnv
from decovln.serve.client import LinkOptions
from decovln.serve.robot import RobotOptions, run_robot
from decovln.serve.server import ServerOptions, ServerThread
from tests.conftest import REPO
from tests.serve.conftest import METADATA, forward_engine

FAST = ["robot.time_scale=8", "serve.encode_frames=false", "memory=recent"]


def test_expert_robot_streams_to_an_inprocess_server_and_succeeds(make_cfg, tmp_path):
    cfg = make_cfg("task=robot", "policy=expert", *FAST)
    ctx = RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger())
    (result,) = robot_stage(cfg, ctx)["results"]
    assert result.stopped and result.metrics["sr"] == 1.0 and result.metrics["spl"] > 0.5
    assert len(result.decisions) > 5 and result.frames_sent > len(result.decisions)
    assert result.watchdog_stops == 0 and result.reconnects == 0 and 0 <= result.waiting_ratio < 1
    assert len(result.trajectory) > 10 * len(result.decisions)  # continuous: many positions per decision
    assert (ctx.run_dir / "robot.jsonl").is_file() and list((ctx.run_dir / "episodes").glob("*.png"))


def _robot(url: str, options: RobotOptions, **kwargs):
    sim = HousesEnv(resolution=32, num_train_scenes=1, num_val_unseen_scenes=0)
    sim.reset(options={"scene_id": "train_000"})
    episode = sim.episode
    try:
        return asyncio.run(run_robot(sim, [episode], LinkOptions(url, backoff_max_s=0.5), options, **kwargs))[0]
    finally:
        sim.close()


def test_watchdog_stops_the_base_when_chunks_come_late():
    options = RobotOptions(time_scale=2, max_time_s=12, watchdog_s=0.3, camera_hz=5)
    with ServerThread(forward_engine(), ServerOptions(port=0), METADATA) as server:
        result = _robot(server.url, options, delay_s=0.5)  # one-way: a chunk comes >= 2 s (simulated) after asking
    assert result.watchdog_stops >= 1 and result.waiting_ratio > 0.3 and len(result.decisions) >= 2
    still = np.linalg.norm(np.diff(result.trajectory, axis=0), axis=1) < 1e-9
    moved = int(np.argmax(~still))  # the first motion; after it, the base stood still again for a while
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still[moved:].astype(int), [0]]))))[::2]
    assert runs.max() * (1 / options.control_hz) >= 0.5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_robot_recovers_from_a_server_killed_mid_episode(tmp_path):
    port = _free_port()
    command = [sys.executable, "-m", "decovln", "task=serve", "policy=forward", "memory=recent", "scale=smoke",
               "logger=none", "serve.encode_frames=false", f"serve.port={port}", f"paths.runs={tmp_path}"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "WANDB_MODE": "disabled"}
    server = subprocess.Popen(command, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1)
                break
            except OSError:
                assert server.poll() is None, server.stderr.read().decode()[-2000:]
                assert time.monotonic() < deadline, "task=serve did not come up"
                time.sleep(0.2)
        results = []
        robot = threading.Thread(target=lambda: results.append(
            _robot(f"ws://127.0.0.1:{port}", RobotOptions(time_scale=2, max_time_s=12, watchdog_s=0.5))))
        robot.start()
        time.sleep(2.0)
        server.send_signal(signal.SIGKILL)  # mid-episode, without a goodbye
        server.wait(timeout=10)
        time.sleep(0.5)
        with ServerThread(forward_engine(), ServerOptions(port=port), METADATA) as restarted:
            robot.join(timeout=60)
            opened = restarted.call(lambda: restarted.server.sessions)
    finally:
        if server.poll() is None:
            server.kill()
    (result,) = results
    assert result.reconnects >= 1 and result.new_sessions >= 1  # the restarted server knew nothing: a new session
    assert result.watchdog_stops >= 1  # the base was braked while the server was gone
    assert len(result.decisions) >= 3 and opened == {}  # chunks after the restart, and the robot said bye

"""The streaming robot end to end on loopback: the houses simulator in continuous time against the
policy server, the watchdog, a server terminated mid-episode and restarted in time, one that does not
come back (the robot exits naming it), and a full server that turns the robot away until a session
frees."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from decovln.core import geometry
from decovln.core.types import Episode, Goal, Instruction
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.plugins.simulators.houses.env import HousesEnv
from decovln.serve.client import LinkOptions
from decovln.serve.robot import RobotEpisode, RobotOptions, run_robot
from decovln.serve.server import ServerOptions, ServerThread
from decovln.serve.stages import robot_stage
from tests.conftest import REPO
from tests.serve.conftest import METADATA, forward_engine, open_session, receive, send

TIME_SCALE = 8
# a chunk may take up to a wall second (a loaded CI machine) before the watchdog brakes: in simulated seconds
FAST = [f"robot.time_scale={TIME_SCALE}", f"robot.watchdog_s={TIME_SCALE * 1.0}", "serve.encode_frames=false",
        "memory=recent"]


def _assert_continuous(result: RobotEpisode, options: RobotOptions) -> None:
    """One position per control tick, none farther from the last than the base moves in a tick."""
    assert len(result.trajectory) == round(result.duration_s * options.control_hz) + 1
    steps = np.linalg.norm(np.diff(result.trajectory, axis=0), axis=1)
    assert steps.max() <= options.controller.max_linear / options.control_hz + 1e-9


def test_expert_robot_streams_to_an_inprocess_server_and_succeeds(make_cfg, tmp_path, smoke_cache):
    cfg = make_cfg("task=robot", "policy=expert", *FAST, f"paths.cache={smoke_cache}")  # val_unseen episode 0
    ctx = RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger())
    (result,) = robot_stage(cfg, ctx)["results"]
    assert result.stopped and result.metrics["sr"] == 1.0 and result.metrics["spl"] > 0.5, result
    assert result.served_by == "expert + recent"  # the server's welcome, not the robot's own config
    assert result.outcome == "stop" and 0 <= result.frames_dropped < result.frames_taken
    assert len(result.decisions) > 5 and result.frames_sent > len(result.decisions)
    assert result.watchdog_stops == 0 and result.reconnects == 0 and 0 <= result.waiting_ratio < 1
    # the base stands still until the first chunk: that wait is part of the waiting, the rest came later
    assert 0 < result.first_chunk_s <= result.waiting_s + 1e-9 and result.waiting_after_first_s >= -1e-9
    _assert_continuous(result, RobotOptions.from_config(cfg.robot))
    assert (ctx.run_dir / "robot.jsonl").is_file() and list((ctx.run_dir / "episodes").glob("*.png"))


def _open_episode(sim: HousesEnv) -> Episode:
    """A fixed episode of the loaded scene: the start is its most open point (farthest from any obstacle),
    facing +x, so the ``forward`` policy drives a full chunk before it meets anything."""
    grid = sim.grid
    clearance = ndimage.distance_transform_edt(grid.navigable)
    start = grid.point(*np.unravel_index(int(np.argmax(clearance)), clearance.shape))
    goal = grid.snap(start + np.array([2.0, 0.0]))
    return Episode("open_start", 0, sim.scene_ids("train")[0], geometry.xy_to_position(start),
                   geometry.heading_to_quaternion(0.0), [Goal(geometry.xy_to_position(goal), sim.success_distance)],
                   [geometry.xy_to_position(start), geometry.xy_to_position(goal)], Instruction("walk forward"))


def _robot(url: str, options: RobotOptions, sim: HousesEnv | None = None, reconnect_timeout_s: float = 30.0,
           **kwargs) -> RobotEpisode:
    sim = sim or HousesEnv(resolution=32, num_train_scenes=1, num_val_unseen_scenes=0)
    try:
        sim.load_scene(sim.scene_ids("train")[0])
        episode = _open_episode(sim)
        link = LinkOptions(url, backoff_max_s=0.5, reconnect_timeout_s=reconnect_timeout_s)
        return asyncio.run(run_robot(sim, [episode], link, options, **kwargs))[0]
    finally:
        sim.close()


def test_watchdog_stops_the_base_when_chunks_come_late():
    delay_s = 0.25  # one-way, wall seconds
    # max_time_s is only a safety net: the episode ends with the server's STOP after 40 frames (8 simulated s)
    options = RobotOptions(time_scale=4, max_time_s=120, watchdog_s=0.3, camera_hz=5)
    late = 2 * delay_s * options.time_scale  # simulated seconds from asking to the chunk, at the least
    with ServerThread(forward_engine(stop_after=40), ServerOptions(port=0), METADATA) as server:
        result = _robot(server.url, options, delay_s=delay_s)
    assert result.stopped and len(result.decisions) >= 3, result  # moves, late chunks, then STOP
    assert result.watchdog_stops >= 1 and result.waiting_s >= late and result.waiting_ratio > 0.3, result
    assert result.waiting_after_first_s >= late - options.watchdog_s, result  # the late chunks after the first one
    _assert_continuous(result, options)
    still = np.linalg.norm(np.diff(result.trajectory, axis=0), axis=1) < 1e-9
    moved = int(np.argmax(~still))  # the first motion; after it, the base stood still again for a while
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still[moved:].astype(int), [0]]))))[::2]
    # braked watchdog_s after asking, at rest after braking from full speed, until the chunk came (half: margin)
    brake_s = options.controller.max_linear / options.controller.max_linear_accel
    assert runs.max() / options.control_hz >= 0.5 * (late - options.watchdog_s - brake_s)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Watched(HousesEnv):
    """Sets ``moved`` once the base is 20 cm from its start (its first chunk is being executed)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.moved = threading.Event()

    def move_continuous(self, *args, **kwargs):
        out = super().move_continuous(*args, **kwargs)
        if not self.moved.is_set() and np.linalg.norm(self.trajectory[-1] - self.trajectory[0]) >= 0.2:
            self.moved.set()
        return out


SUBPROCESS_ENV = {**os.environ, "PYTHONPATH": str(REPO), "WANDB_MODE": "disabled"}


@contextlib.contextmanager
def _serve(tmp_path: Path, port: int) -> Iterator[tuple[subprocess.Popen, Path]]:
    """``task=serve`` (the ``forward`` policy: it never stops) in a subprocess, once ``/health`` answers."""
    command = [sys.executable, "-m", "decovln", "task=serve", "policy=forward", "memory=recent", "scale=smoke",
               "logger=none", "serve.encode_frames=false", f"serve.port={port}", f"paths.runs={tmp_path / 'serve'}"]
    log = tmp_path / "serve.log"
    with log.open("wb") as sink:  # a file, not a pipe that nobody reads (a full pipe would block the server)
        server = subprocess.Popen(command, cwd=tmp_path, env=SUBPROCESS_ENV, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1)
                break
            except OSError:
                assert server.poll() is None, log.read_text(errors="replace")[-2000:]
                assert time.monotonic() < deadline, "task=serve did not come up"
                time.sleep(0.2)
        yield server, log
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(timeout=10)


def _health(port: int) -> dict:
    return json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=5).read())


@pytest.mark.slow
def test_robot_recovers_from_a_server_terminated_mid_episode_and_restarted(tmp_path, caplog):
    port = _free_port()
    url = f"ws://127.0.0.1:{port}"
    caplog.set_level(logging.INFO, logger="decovln.serve.client")
    with _serve(tmp_path, port) as (server, log):
        results = []
        sim = _Watched(resolution=32, num_train_scenes=1, num_val_unseen_scenes=0)
        # max_time_s is only a safety net: the restarted server answers STOP after 20 frames (2 simulated s)
        options = RobotOptions(time_scale=2, max_time_s=60, watchdog_s=0.5)
        robot = threading.Thread(target=lambda: results.append(_robot(url, options, sim)))
        robot.start()
        assert sim.moved.wait(timeout=60), "the robot never moved"
        server.send_signal(signal.SIGTERM)  # mid-chunk (1 m forward)
        assert server.wait(timeout=10) == 0 and "SIGTERM: closing 1 sessions" in log.read_text()
        time.sleep(1.0)  # gone for a while: the robot tries and fails to reconnect
        with ServerThread(forward_engine(stop_after=20), ServerOptions(port=port), METADATA) as restarted:
            robot.join(timeout=60)
            opened = restarted.call(lambda: restarted.server.sessions)
    (result,) = results
    assert result.reconnects >= 1 and result.new_sessions >= 1  # the restarted server knew nothing: a new session
    assert result.watchdog_stops >= 1  # the base was braked while the server was gone
    assert result.stopped and result.outcome == "stop" and len(result.decisions) >= 3 and opened == {}
    assert result.frames_dropped >= 1 and result.frames_dropped < result.frames_taken  # those taken while it was gone
    said = caplog.text  # the loss when it happened, each failed attempt with its count, and the reconnection
    assert f"lost the server {url}: the server closed the connection (1001" in said
    assert f"attempt 1 to reach the server {url} failed" in said
    assert f"reconnected to the server {url} after" in said and "a new session" in said


@pytest.mark.slow
def test_a_robot_whose_server_is_terminated_and_not_restarted_exits_naming_it(tmp_path, smoke_cache):
    port, timeout_s = _free_port(), 3.0
    url = f"ws://127.0.0.1:{port}"
    command = [sys.executable, "-m", "decovln", "task=robot", f"robot.server={url}", "scale=smoke", "logger=none",
               f"robot.reconnect_timeout_s={timeout_s}", "robot.time_scale=2", f"paths.runs={tmp_path / 'robot'}",
               f"paths.cache={smoke_cache}"]
    out = tmp_path / "robot.log"
    with _serve(tmp_path, port) as (server, _), out.open("wb") as sink:
        robot = subprocess.Popen(command, cwd=tmp_path, env=SUBPROCESS_ENV, stdout=sink, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 60
            while _health(port)["sessions"] == 0:  # streaming its episode (the forward policy never stops)
                assert robot.poll() is None and time.monotonic() < deadline, out.read_text(errors="replace")
                time.sleep(0.2)
            time.sleep(0.5)
            server.send_signal(signal.SIGTERM)
            rc = robot.wait(timeout=timeout_s + 5)  # the time bound of issue 62: reconnect_timeout_s + 5 s
        finally:
            if robot.poll() is None:
                robot.kill()
    said = out.read_text(errors="replace")
    assert rc == 3 and "Traceback" not in said, said
    assert f"lost the server {url}" in said and "attempt 2 to reach the server" in said
    assert f"lost the policy server {url}: it did not come back within robot.reconnect_timeout_s=3 s" in said
    assert "LOST ITS SERVER (not scored)" in said
    (record,) = [json.loads(line) for line in next((tmp_path / "robot").rglob("robot.jsonl")).read_text().splitlines()]
    assert record["outcome"] == "server_lost" and record["frames_dropped"] <= record["frames_taken"]


def test_a_robot_turned_away_by_a_full_server_retries_until_a_session_frees(caplog):
    with ServerThread(forward_engine(stop_after=10), ServerOptions(port=0, max_sessions=1), METADATA) as server:
        url = server.url
        holder, _ = open_session(url)  # the only session
        results = []
        robot = threading.Thread(target=lambda: results.append(_robot(url, RobotOptions(time_scale=4))))
        robot.start()
        deadline = time.monotonic() + 30
        while caplog.text.count("too_many_sessions") < 2:  # turned away, and again
            assert time.monotonic() < deadline and robot.is_alive(), caplog.text
            time.sleep(0.05)
        send(holder, {"type": "bye"})
        assert receive(holder)["type"] == "bye_ok"
        robot.join(timeout=60)
    (result,) = results
    assert result.outcome == "stop" and result.stopped and result.new_sessions == 0, result
    assert f"attempt 2 to reach the server {url} failed: refused for now: too_many_sessions" in caplog.text
    assert f"reached the server {url} after" in caplog.text


def test_streaming_asks_a_round_trip_before_the_chunk_ends():
    """Two-action chunks (1 s at full speed) and a round trip of 0.4 simulated seconds: asking when a
    fifth of the chunk is left (``request_at``) stalls at every chunk; with ``request_lead`` the robot
    asks while more is left than 1.5 round trips take, and does not stall."""
    waited = {}
    for lead in (0.0, 1.5):
        options = RobotOptions(time_scale=2, max_time_s=60, camera_hz=5, request_at=0.2, request_lead=lead, watchdog_s=4.0)
        with ServerThread(forward_engine(stop_after=15, chunk_size=2), ServerOptions(port=0), METADATA) as server:
            result = _robot(server.url, options, delay_s=0.1)
        assert result.stopped and len(result.decisions) >= 3, result
        waited[lead] = result.waiting_after_first_s
    assert waited[0.0] >= 0.1 and waited[1.5] < 0.5 * waited[0.0], waited


def test_a_blocked_base_asks_for_a_new_chunk_before_it_gives_up_on_the_old_one():
    """Driving forward into a wall: without ``request_lead`` the robot waits out ``stall_s`` with no
    progress before it counts the chunk done and asks; with it, it asks once it has come no closer
    for the lead's round trips, and the new chunk (a turn: the frame said it collided) replaces the
    blocked one before ``stall_s`` runs out."""
    stalls = {}
    for lead in (0.0, 1.5):
        options = RobotOptions(time_scale=4, max_time_s=60, camera_hz=5, request_lead=lead, watchdog_s=8.0)
        with ServerThread(forward_engine(stop_after=60), ServerOptions(port=0), METADATA) as server:
            result = _robot(server.url, options, delay_s=0.02)
        assert result.stopped, result
        stalls[lead] = result.stalls
    assert stalls[0.0] >= 1 and stalls[1.5] < stalls[0.0], stalls

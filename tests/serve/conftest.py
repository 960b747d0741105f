"""A policy server on loopback with real parts and no trained artifacts: the ``forward`` policy and
``recent`` memory (no encoder), plus raw protocol helpers."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from websockets.sync.client import ClientConnection, connect

from decovln.core.interfaces import EXPERTS, POLICIES, SIMULATORS, Simulator
from decovln.pipeline.builders import memory_factory
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.episodes import for_split
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.serve import protocol
from decovln.serve.engine import PolicyEngine
from decovln.serve.server import ServerOptions, ServerThread
from tests.conftest import compose_config

CAMERA = protocol.Camera(32, 32, 90.0)
METADATA = {"policy": "forward", "memory": "recent", "forward_step": 0.25, "turn_angle": 15.0}


def forward_engine(memory: dict[str, Any] | None = None, make_simulator: Callable[[], Simulator] | None = None,
                   **policy: Any) -> PolicyEngine:
    """The ``forward`` policy (``policy`` options, e.g. ``stop_after``) with ``memory`` (``recent``, k=8);
    ``make_simulator``: the simulator that checks streamed episodes."""
    make_memory = memory_factory(memory or {"name": "recent", "k": 8})
    return PolicyEngine(POLICIES.build({"name": "forward", **policy}), make_memory, make_simulator=make_simulator)


def expert_engine(cfg) -> PolicyEngine:
    """The ``expert`` reference policy (it stops at the goal, so SR means something) with ``recent``
    memory, and the simulator that gives it each streamed episode's scene."""
    sim_cfg = {**resolved_dict(cfg.simulator), "render_observations": False}
    return PolicyEngine(POLICIES.build({"name": "expert"}), memory_factory({"name": "recent", "k": 8}),
                        expert=EXPERTS.build(resolved_dict(cfg.expert)), make_simulator=lambda: SIMULATORS.build(sim_cfg))


@pytest.fixture(scope="session")
def smoke_cache(tmp_path_factory) -> Path:
    """A cache holding the smoke dataset's episodes, built once for every test that drives robots on
    them (``paths.cache=<it>``)."""
    runs = tmp_path_factory.mktemp("smoke_runs")
    cfg = compose_config(["scale=smoke", "logger=none"], runs_dir=runs)
    for_split(cfg, RunContext(runs / "run", Path(cfg.paths.cache), NoLogger()), "val_unseen")
    return Path(cfg.paths.cache)


@contextlib.contextmanager
def running_server(engine: PolicyEngine | None = None, **options: Any) -> Iterator[ServerThread]:
    with ServerThread(engine or forward_engine(), ServerOptions(**{"port": 0, **options}), METADATA) as server:
        yield server


@pytest.fixture
def make_server():
    with contextlib.ExitStack() as stack:
        yield lambda engine=None, **options: stack.enter_context(running_server(engine, **options))


def send(ws: ClientConnection, message: dict[str, Any]) -> None:
    ws.send(protocol.pack(message))


def receive(ws: ClientConnection) -> dict[str, Any]:
    return protocol.unpack(ws.recv(timeout=10), 1 << 24)


def open_session(url: str, token: str | None = None, **hello: Any) -> tuple[ClientConnection, dict[str, Any]]:
    ws = connect(url, proxy=None, compression=None, legacy=True)
    send(ws, {**protocol.hello("walk to the kitchen", CAMERA, token=token), **hello})
    return ws, receive(ws)


def frame(seq: int, image_format: str = "jpeg", size: int = 32) -> dict[str, Any]:
    rgb = np.random.default_rng(seq).integers(0, 256, (size, size, 3), dtype=np.uint8)
    return protocol.frame(seq, 0.1 * seq, protocol.encode_image(rgb, image_format), (0.0, 0.0, 0.0))


def act(ws: ClientConnection, req: int) -> dict[str, Any]:
    send(ws, {"type": "act", "req": req})
    return receive(ws)

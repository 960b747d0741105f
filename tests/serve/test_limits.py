"""Issue 31 over real websockets on loopback: bytes per session and per server, frames stored at no
more than ``serve.max_image_pixels``, abandoned sessions and silent connections that cannot lock
robots out, and streamed input checked as the dataset checks episode files."""

from __future__ import annotations

import io
import json
import socket
import time
import urllib.request
from collections.abc import Callable
from dataclasses import replace
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest
from PIL import Image
from websockets.sync.client import ClientConnection, connect

from decovln.core.episode_io import validate_split
from decovln.core.geometry import xy_to_position
from decovln.core.interfaces import SIMULATORS
from decovln.core.types import Episode, EpisodeError
from decovln.pipeline.builders import memory_factory
from decovln.plugins.policies.vlm import PackedVLMPolicy
from decovln.serve import protocol
from decovln.serve.engine import PolicyEngine
from decovln.serve.server import TRANSPORT_SLACK, ServerOptions
from tests.policies.policy_helpers import TINY
from tests.serve.conftest import CAMERA, act, forward_engine, frame, open_session, receive, send

UNIFORM = {"name": "uniform", "k": 8}  # the loop keeps every frame of the episode: bytes grow with frames
PIXELS = CAMERA.width * CAMERA.height  # the session budgets below hold 8 and 12 frames of the test camera
FRAME_BYTES = 3 * PIXELS
HOUSES = {"name": "houses", "seed": 0, "num_train_scenes": 3, "num_val_unseen_scenes": 2, "resolution": 16,
          "render_observations": False}


def until_chunk(ws: ClientConnection) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The next chunk and the errors that came before it."""
    errors = []
    while (reply := receive(ws))["type"] != "chunk":
        errors.append(reply)
    return reply, errors


def stream(ws: ClientConnection, seqs: range, req: int) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    for seq in seqs:
        send(ws, frame(seq, "raw"))
    send(ws, {"type": "act", "req": req})
    return until_chunk(ws)


def wait_for(condition: Callable[[], bool], seconds: float = 10.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "the server did not get there in time"
        time.sleep(0.02)


def detached(server) -> int:
    return server.call(lambda: sum(s.connection is None for s in server.server.sessions.values()))


def test_fit_size_keeps_the_aspect_within_the_pixel_budget():
    assert protocol.fit_size(32, 32, 2048) == (32, 32)
    assert protocol.fit_size(4096, 4096, 65536) == (256, 256)
    w, h = protocol.fit_size(640, 480, 65536)
    assert w * h <= 65536 and abs(w / h - 4 / 3) < 0.01 and w * h > 0.98 * 65536
    assert protocol.fit_size(4096, 1, 100) == (100, 1)


def test_a_big_jpeg_is_decoded_at_the_fitted_size_and_checked_against_the_camera_first():
    rgb = np.random.default_rng(0).integers(0, 256, (768, 1024, 3), dtype=np.uint8)
    image = protocol.encode_image(rgb, "jpeg")
    assert protocol.decode_image(image, size=(1024, 768), fit=(100, 75)).shape == (75, 100, 3)
    with pytest.raises(protocol.ProtocolError, match="is 1024x768 px, the hello declared camera 64x64") as error:
        protocol.decode_image(image, size=(64, 64), fit=(64, 64))
    assert error.value.code == "bad_frame"
    png = io.BytesIO()
    Image.fromarray(rgb).save(png, format="PNG")
    with pytest.raises(protocol.ProtocolError, match="is a PNG image"):
        protocol.decode_image({"format": "jpeg", "data": png.getvalue()})


@pytest.mark.parametrize(("options", "names"), [
    ({"max_image_pixels": 0}, "serve.max_image_pixels=0 must be >= 1"),
    ({"max_image_pixels": 4097 * 4096}, "serve.max_image_pixels=16781312 must be in 1..16777216"),
    ({"max_session_bytes": 1000}, "serve.max_session_bytes=1000 must hold the 4 recent frames"),
    ({"max_bytes": 1 << 20}, "serve.max_bytes=1048576 must be >= serve.max_session_bytes"),
    ({"max_pending": 0}, "serve.max_pending=0 must be >= 1"),
    ({"max_pending": 4, "max_pending_per_address": 5}, "serve.max_pending_per_address=5 must be <= serve.max_pending=4"),
    ({"hello_timeout_s": 0}, "serve.hello_timeout_s=0 must be > 0"),
])
def test_bad_limits_are_named(options, names):
    with pytest.raises(ValueError, match=names):
        ServerOptions(**options)


def test_the_transports_buffers_are_bounded_by_connections_queue_and_message_size():
    options = ServerOptions(max_pending=3, max_pending_per_address=3, max_sessions=2, transport_queue=3,
                            max_message_bytes=1000)
    assert options.max_connections == 5 and options.transport_bytes == 5 * 3 * TRANSPORT_SLACK * 1000
    assert replace(options, transport_queue=6).transport_bytes == 2 * options.transport_bytes


def test_frames_of_a_camera_over_max_image_pixels_are_stored_downscaled(make_server):
    server = make_server(max_image_pixels=16 * 16)
    ws, welcome = open_session(server.url)  # a 32 x 32 camera
    assert welcome["frame_size"] == [16, 16] and welcome["limits"]["max_image_pixels"] == 256
    send(ws, frame(0, "jpeg"))
    send(ws, frame(1, "raw"))
    assert act(ws, 1)["frames_observed"] == 2
    history = server.call(lambda: next(iter(server.server.sessions.values())).state.history)
    assert [r.rgb.shape for r in history.recent()] == [(16, 16, 3), (16, 16, 3)]
    send(ws, frame(2, "jpeg", size=64))
    error = receive(ws)
    assert error["code"] == "bad_frame" and error["seq"] == 2 and "declared camera 32x32" in error["message"]


def test_a_session_holds_no_more_bytes_than_its_budget_and_reset_frees_them(make_server):
    budget = 8 * FRAME_BYTES
    server = make_server(forward_engine(UNIFORM), max_image_pixels=PIXELS, max_session_bytes=budget,
                         max_bytes=budget)
    ws, _ = open_session(server.url)
    chunk, errors = stream(ws, range(8), req=1)
    assert not errors and chunk["frames_observed"] == 8 and server.call(server.server.held_bytes) == budget
    for seq in range(8, 12):  # the loop holds every frame: the session is full
        send(ws, frame(seq, "raw"))
    errors = [receive(ws) for _ in range(4)]
    assert [e["seq"] for e in errors] == [8, 9, 10, 11] and all(e["code"] == "over_budget" for e in errors)
    assert f"serve.max_session_bytes={budget}" in errors[0]["message"] and "send reset" in errors[0]["message"]
    assert not errors[0]["fatal"] and server.call(server.server.held_bytes) == budget
    refused = act(ws, 2)  # a chunk now would come from frame 7 while the robot sees frame 11
    assert refused["code"] == "over_budget" and refused["req"] == 2 and "frame 11, the newest" in refused["message"]
    send(ws, {"type": "reset"})
    assert receive(ws)["type"] == "reset_ok"
    chunk, errors = stream(ws, range(12, 16), req=3)
    assert not errors and chunk["frame_seq"] == 15 and server.call(server.server.held_bytes) == 4 * FRAME_BYTES


def test_a_sessions_bytes_count_the_policys_caches_for_its_episode(make_server):
    policy = PackedVLMPolicy(corpus=["walk to the kitchen"], history=8, vocabulary="symbols", **TINY)
    server = make_server(PolicyEngine(policy, memory_factory({"name": "recent", "k": 8})), max_image_pixels=PIXELS)
    ws, _ = open_session(server.url)
    chunk, errors = stream(ws, range(6), req=1)
    assert not errors and chunk["frames_observed"] == 6
    session = server.call(lambda: next(iter(server.server.sessions.values())))
    cached = server.call(lambda: policy.episode_nbytes(session.state.episode.episode_id))
    frames = server.call(lambda: session.state.history.nbytes + session.state.memory.nbytes)
    assert cached > 0 and server.call(server.server.held_bytes) == frames + cached  # the stream's keys and values
    send(ws, {"type": "reset"})
    assert receive(ws)["type"] == "reset_ok"
    assert server.call(lambda: policy.episode_nbytes(session.state.episode.episode_id)) == 0


@pytest.mark.parametrize("prepare", [True, False])
def test_frames_between_acts_are_encoded_before_the_act_when_serve_prepare(make_server, prepare):
    policy = PackedVLMPolicy(corpus=["walk to the kitchen"], history=8, vocabulary="symbols", **TINY)
    server = make_server(PolicyEngine(policy, memory_factory({"name": "recent", "k": 8})), max_image_pixels=PIXELS,
                         prepare=prepare)
    ws, _ = open_session(server.url)
    for seq in range(3):
        send(ws, frame(seq, "raw"))
    session = server.call(lambda: next(iter(server.server.sessions.values())))
    stored = lambda: server.call(lambda: policy.streams.streams.get(session.state.episode.episode_id))  # noqa: E731
    wait_for(lambda: server.call(lambda: session.observed) == 3)
    if prepare:  # the frames' keys, before any act
        wait_for(lambda: stored() is not None and stored().frames() == {0, 1, 2})
    else:
        assert stored() is None
    chunk, errors = stream(ws, range(3, 4), req=1)
    assert not errors and chunk["frames_observed"] == 4 and len(chunk["actions"]) == 4


def test_detached_sessions_give_their_bytes_to_live_robots_and_hear_session_expired(make_server):
    server = make_server(forward_engine(UNIFORM), max_image_pixels=PIXELS, max_session_bytes=8 * FRAME_BYTES,
                         max_bytes=12 * FRAME_BYTES)
    first, welcome = open_session(server.url)
    assert stream(first, range(8), req=1)[0]["frames_observed"] == 8
    first.close()  # dropped without bye: kept for a resume
    wait_for(lambda: detached(server) == 1)
    second, _ = open_session(server.url)
    chunk, errors = stream(second, range(8), req=1)
    assert not errors and chunk["frames_observed"] == 8  # the detached session made room
    _, expired = open_session(server.url, resume=welcome["session"])
    assert expired["code"] == "session_expired" and not expired["fatal"]
    assert "a live robot needed its bytes (serve.max_bytes" in expired["message"]

    third, _ = open_session(server.url)  # two live robots: the third gets what is left of the server's bytes
    chunk, errors = stream(third, range(4), req=1)
    assert not errors and chunk["frames_observed"] == 4
    for seq in range(4, 6):
        send(third, frame(seq, "raw"))
    errors = [receive(third) for _ in range(2)]
    assert [e["seq"] for e in errors] == [4, 5]
    assert all(e["code"] == "over_budget" and "serve.max_bytes=36864" in e["message"] for e in errors)
    assert server.call(server.server.held_bytes) == 12 * FRAME_BYTES
    assert act(third, 2)["code"] == "over_budget"  # its newest frame was refused: no chunk from older ones
    assert act(second, 2)["type"] == "chunk"  # the live sessions go on


def test_four_abandoned_sessions_do_not_lock_out_a_fifth_robot(make_server):
    server = make_server(max_sessions=4)  # idle_timeout_s: 60 s, far beyond this test
    abandoned = []
    for seq in range(4):
        ws, welcome = open_session(server.url)
        send(ws, frame(seq))
        assert act(ws, seq)["type"] == "chunk"
        ws.close()  # no bye
        abandoned.append(welcome["session"])
        wait_for(lambda: detached(server) == seq + 1)
    fifth, welcome = open_session(server.url)
    assert welcome["type"] == "welcome"
    send(fifth, frame(0))
    assert act(fifth, 1)["type"] == "chunk"
    _, expired = open_session(server.url, resume=abandoned[0])  # the longest-detached gave way
    assert expired["code"] == "session_expired" and "serve.max_sessions=4" in expired["message"]
    _, resumed = open_session(server.url, resume=abandoned[1])
    assert resumed["type"] == "welcome" and resumed["resumed"] and resumed["frames_received"] == 1
    assert server.call(lambda: len(server.server.sessions)) == 4


def test_a_hello_whose_robot_left_before_the_welcome_gives_way_to_the_next_robot(make_server):
    server = make_server(max_sessions=1)
    gone = connect(server.url, proxy=None, compression=None, legacy=True)
    send(gone, protocol.hello("walk to the kitchen", CAMERA))
    gone.close()  # before the welcome arrives: the session is open but has no robot
    wait_for(lambda: server.call(lambda: (len(server.server.sessions), len(server.server._connections))) == (1, 0))
    assert detached(server) == 1
    _, welcome = open_session(server.url)  # the slot is free for a live robot at once
    assert welcome["type"] == "welcome"


def connect_from(url: str, host: str) -> ClientConnection:
    """A websocket connection whose source address is ``host`` (any 127.x.y.z reaches a loopback server)."""
    sock = socket.create_connection(urlsplit(url).netloc.split(":"), source_address=(host, 0))
    return connect(url, sock=sock, proxy=None, compression=None, legacy=True)


def test_hello_less_connections_wait_in_a_pool_of_their_own_and_give_way_to_newcomers(make_server):
    server = make_server(max_sessions=2, max_pending=3, max_pending_per_address=2, hello_timeout_s=1.0)
    first, second = (connect_from(server.url, "127.0.0.2") for _ in range(2))
    other = connect_from(server.url, "127.0.0.3")
    wait_for(lambda: server.call(lambda: len(server.server._pending)) == 3)
    third = connect_from(server.url, "127.0.0.2")  # over its address's share: its own longest-waiting goes
    error = receive(first)
    assert error["code"] == "too_many_connections" and error["fatal"] and error["retry_after_s"] > 0
    assert "serve.max_pending_per_address=2" in error["message"] and "from 127.0.0.2" in error["message"]
    # the pool is full (second, other, third): a newcomer from a third address pushes out the longest-waiting
    # connection of the address holding most of the pool, not the one from 127.0.0.3
    robot = connect_from(server.url, "127.0.0.4")
    assert receive(second)["code"] == "too_many_connections"
    send(robot, protocol.hello("walk to the kitchen", CAMERA))
    assert receive(robot)["type"] == "welcome"  # and it left the pool: its session is not a pending connection
    for ws in (other, third):  # those that never said hello are closed at their deadline
        error = receive(ws)
        assert error["code"] == "hello_timeout" and error["fatal"] and "hello_timeout_s=1 s" in error["message"]
    send(robot, frame(0))
    assert act(robot, 1)["type"] == "chunk"  # the robot that said hello is past its own deadline, and served
    health = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{server.server.port}/health", timeout=5).read())
    assert health["pending"] == 0 and health["counts"]["pending_evicted"] == 2
    assert health["counts"]["hello_timeouts"] == 2 and health["limits"]["max_connections"] == 5


def test_non_finite_odometry_and_times_are_refused_by_name_and_the_session_goes_on(make_server):
    server = make_server()
    ws, _ = open_session(server.url)
    nan, inf = float("nan"), float("inf")
    for seq, change in enumerate([{"odometry": [nan, 0.0, 0.0]}, {"odometry": [0.0, inf, 0.0]}, {"t": -inf}]):
        send(ws, {**frame(seq), **change})
        error = receive(ws)
        assert error["code"] == "malformed" and error["seq"] == seq and not error["fatal"]
        assert f"field '{next(iter(change))}' must be" in error["message"] and "finite" in error["message"]
    send(ws, frame(3))
    chunk = act(ws, 1)
    assert chunk["type"] == "chunk" and chunk["frames_observed"] == 1 and chunk["frame_seq"] == 3


@pytest.fixture(scope="module")
def episodes() -> tuple[dict[str, Any], dict[str, Any], str]:
    """A valid VLN-CE record on the smoke houses, the same with its goal 1e9 m away, and what the
    dataset says about the far one (its message without the file and split around it)."""
    sim = SIMULATORS.build(HOUSES)
    rng = np.random.default_rng(0)
    scene = sim.scene_ids("val_unseen")[0]
    sim.load_scene(scene)
    while True:
        start, goal = sim.sample_navigable_point(rng), sim.sample_navigable_point(rng)
        if np.isfinite(sim.geodesic_distance(start, goal)):
            break
    valid = {"episode_id": "robot-7", "scene_id": scene, "start_position": xy_to_position(start),
             "start_rotation": [0, 0, 0, 1], "goals": [{"position": xy_to_position(goal), "radius": 3.0}],
             "instruction": {"instruction_text": "walk to the goal"}}
    far = {**valid, "goals": [{"position": [1e9, 0.0, 1e9], "radius": 3.0}]}
    with pytest.raises(EpisodeError) as error:
        validate_split(sim, "val_unseen", [Episode.from_dict(far)], "episodes.json.gz")
    sim.close()
    said = str(error.value).removeprefix("episodes.json.gz: split val_unseen: ").split(" (dataset.invalid")[0]
    assert "lies outside scene" in said
    return valid, far, said


def test_a_streamed_episode_gets_the_datasets_checks_and_words(make_server, episodes):
    valid, far, said = episodes
    server = make_server(forward_engine(make_simulator=lambda: SIMULATORS.build(HOUSES)))
    ws, error = open_session(server.url, episode=far)
    assert error["code"] == "malformed" and not error["fatal"] and error["message"] == f"hello.episode: {said}"
    send(ws, {**protocol.hello("walk to the goal", CAMERA, episode=valid)})
    assert receive(ws)["type"] == "welcome"
    send(ws, {"type": "reset", "episode": far})
    error = receive(ws)
    assert error["code"] == "malformed" and error["message"] == f"reset.episode: {said}"
    send(ws, frame(0))
    assert act(ws, 1)["type"] == "chunk"  # the session kept its episode and goes on

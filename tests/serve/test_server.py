"""The policy server on loopback: sessions, chunks, errors that name the problem, bounded state."""

from __future__ import annotations

import gc
import json
import time
import urllib.request
import weakref
from collections import deque

import msgpack
import pytest

from decovln.serve import protocol
from decovln.serve.engine import StreamedFrame
from decovln.serve.server import ServerOptions, Session
from tests.serve.conftest import act, frame, open_session, receive, send


def test_session_streams_frames_and_answers_with_a_chunk_and_its_pose(make_server):
    server = make_server()
    ws, welcome = open_session(server.url)
    assert welcome["type"] == "welcome" and not welcome["resumed"]
    assert welcome["policy"] == "forward" and welcome["chunk_size"] == 4 and welcome["actions"][0] == "STOP"
    for seq in range(6):
        send(ws, frame(seq, "jpeg" if seq % 2 else "raw"))
    chunk = act(ws, 1)
    assert chunk["type"] == "chunk" and chunk["req"] == 1
    assert chunk["actions"] == [1, 1, 1, 1] and chunk["pose"] == pytest.approx([1.0, 0.0, 0.0])
    assert chunk["frame_seq"] == 5 and chunk["frames_observed"] == 6 and chunk["frames_dropped"] == 0
    assert set(chunk["timings"]) >= {"queue_s", "encode_s", "select_s", "generate_s", "server_s"}
    state = server.call(lambda: next(iter(server.server.sessions.values())).state)
    assert len(state.history) == 6 and state.decisions == 1  # the core's episode state, observed frame by frame
    health = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{server.server.port}/health", timeout=5).read())
    assert health["status"] == "ok" and health["sessions"] == 1
    send(ws, {"type": "bye"})
    assert receive(ws)["type"] == "bye_ok"
    assert server.call(lambda: len(server.server.sessions)) == 0


def test_errors_name_the_problem_and_other_sessions_keep_working(make_server):
    server = make_server(max_sessions=2, max_message_bytes=20_000)
    good, _ = open_session(server.url)
    send(good, frame(0))

    bad, _ = open_session(server.url)
    bad.send(b"\xc1 not msgpack")
    assert receive(bad)["code"] == "malformed"
    send(bad, {"type": "warp"})
    error = receive(bad)
    assert error["code"] == "malformed" and "'warp'" in error["message"] and "hello" in error["message"]
    send(bad, {"type": "frame", "seq": 3, "t": 0.0, "image": {"format": "raw", "dtype": "uint8", "shape": [32, 32, 3],
                                                            "data": b"x" * 10}})
    error = receive(bad)
    assert error["code"] == "malformed" and error["seq"] == 3 and "image.data" in error["message"]
    send(bad, frame(4, "raw", size=64))  # 12 kB raw, within the size limit but not the declared camera
    error = receive(bad)
    assert error["code"] == "bad_frame" and "32x32" in error["message"]
    send(bad, frame(5, "raw", size=100))  # 30 kB
    error = receive(bad)
    assert error["code"] == "too_large" and "serve.max_message_bytes=20000" in error["message"]
    assert act(bad, 7)["code"] == "not_ready"  # no frame observed yet
    bad.send(msgpack.packb({"type": "act", "req": 8, "x": msgpack.ExtType(1, b"pickle")}))
    assert receive(bad)["code"] == "malformed"  # extension types (and so any pickled object) are refused

    third, refused = open_session(server.url)
    assert refused["code"] == "too_many_sessions" and "serve.max_sessions=2" in refused["message"] and refused["fatal"]
    _, version = open_session(server.url, v=99)
    assert version["code"] == "bad_version" and "v=1" in version["message"]
    _, unknown = open_session(server.url, resume="feedface")
    assert unknown["code"] == "unknown_session"

    assert act(good, 1)["type"] == "chunk"  # unaffected by all of the above


def test_token_is_required_off_loopback_and_checked(make_server):
    with pytest.raises(ValueError, match="serve.token"):
        ServerOptions(host="0.0.0.0")
    server = make_server(token="s3cret")
    _, refused = open_session(server.url, token="guess")
    assert refused["code"] == "bad_token" and "serve.token" in refused["message"]
    ws, welcome = open_session(server.url, token="s3cret")
    assert welcome["type"] == "welcome"
    send(ws, frame(0))
    assert act(ws, 1)["type"] == "chunk"


def test_resume_keeps_the_session_and_idle_sessions_are_freed(make_server):
    idle_timeout_s = 1.0  # the reconnect below must come within it (a loaded CI machine: keep it well above ms)
    server = make_server(idle_timeout_s=idle_timeout_s)
    ws, welcome = open_session(server.url)
    send(ws, frame(0))
    assert act(ws, 1)["type"] == "chunk"
    ws.close()
    again, resumed = open_session(server.url, resume=welcome["session"])
    assert resumed["resumed"] and resumed["session"] == welcome["session"] and resumed["frames_received"] == 1
    session = server.call(lambda: server.server.sessions[welcome["session"]])
    memory, state = weakref.ref(session.state.memory), session.state
    del session
    deadline = time.monotonic() + 10 * idle_timeout_s
    while server.call(lambda: len(server.server.sessions)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert server.call(lambda: len(server.server.sessions)) == 0
    assert receive(again)["code"] == "idle_timeout"
    assert len(state.history) == 1 and state.history.retained == 0 and state.memory is None  # frames released
    gc.collect()
    assert memory() is None  # nothing holds the idle session's memory any more


def test_frame_queue_is_bounded_and_counts_drops():
    session = Session("s", state=None, camera=protocol.Camera(8, 8, 90.0), queue=deque(maxlen=3), connection=None,
                      last_seen=0.0, frame_size=(8, 8))
    for seq in range(10):
        session.push(StreamedFrame(seq, 0.0, None, None, False))
        assert len(session.queue) <= 3
    assert [f.seq for f in session.queue] == [7, 8, 9] and session.dropped == 7 and session.received == 10

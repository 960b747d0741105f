"""The policy server: websockets + msgpack, one session per connected robot.

A session holds that robot's episode state (memory strategy, frame history, cached frame tokens in
the policy) through ``PolicyEngine``. Frames go into a bounded per-session queue (the oldest is
dropped and counted when the server falls behind) and are observed as they arrive, and between acts
the policy encodes them (``serve.prepare``); an ``act`` is answered after the frames received before
it are observed. All model work runs on one compute
thread, so sessions share the policy in arrival order while the event loop keeps every connection
served. ``GET /health`` on the same port answers in plain HTTP.

Bounded everything: message size (an oversize message gets a ``too_large`` error, far larger ones
are cut by the transport), connections that have not said ``hello`` (a pool apart from the sessions',
``admission.PendingPool``, each with a short deadline for its hello), sessions, the frame queue, the transport's receive queue, and bytes: frames are stored at no more than
``max_image_pixels`` (larger cameras are downscaled as they are decoded), and what a session holds
(its queued frames, the loop's frames, the memory strategy's state and the policy's caches for the
episode) stays within
``max_session_bytes``, all sessions together within ``max_bytes``. A session silent for
``idle_timeout_s`` is closed and its memory freed. A robot whose connection drops keeps its session
until then and resumes it with ``hello(resume=<session>)``; a detached session gives way, oldest
first, when a live robot needs its slot or its bytes (its robot is told ``session_expired``).
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import secrets
import threading
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields
from http import HTTPStatus
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.interfaces import RECENT_FRAMES
from decovln.core.rollout import SlotState
from decovln.core.types import Episode, EpisodeError
from decovln.serve import heap, protocol
from decovln.serve.admission import PendingPool
from decovln.serve.engine import PolicyEngine, StreamedFrame
from decovln.serve.protocol import Camera, ProtocolError

log = logging.getLogger(__name__)
TRANSPORT_SLACK = 4  # the transport refuses messages over this many times max_message_bytes outright
LIMITS = ("max_message_bytes", "max_queue_frames", "idle_timeout_s", "max_sessions", "max_image_pixels",
          "max_session_bytes", "max_bytes", "max_connections", "max_pending", "max_pending_per_address",
          "hello_timeout_s")  # announced in welcome
RETRY_AFTER_S = {"too_many_connections": 0.5, "too_many_sessions": 1.0, "hello_timeout": 0.5}  # temporary refusals
EXPIRED_IDS = 1024  # ids of evicted sessions remembered, so that their robots hear session_expired


@dataclass(frozen=True)
class ServerOptions:
    """The ``serve`` config group (see ``conf/serve/default.yaml``)."""

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    max_sessions: int = 4
    max_queue_frames: int = 64
    max_message_bytes: int = 2 * 1024 * 1024
    idle_timeout_s: float = 60.0
    transport_queue: int = 16
    max_image_pixels: int = 256 * 256
    max_session_bytes: int = 256 * 1024 * 1024
    max_bytes: int = 512 * 1024 * 1024
    max_pending: int = 32
    max_pending_per_address: int = 16
    hello_timeout_s: float = 2.0
    prepare: bool = True

    def __post_init__(self) -> None:
        for name in ("max_sessions", "max_queue_frames", "max_message_bytes", "transport_queue", "max_image_pixels",
                     "max_session_bytes", "max_bytes", "max_pending", "max_pending_per_address"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"serve.{name}={getattr(self, name)} must be >= 1")
        for name in ("idle_timeout_s", "hello_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"serve.{name}={getattr(self, name)} must be > 0")
        side, pixels = protocol.MAX_IMAGE_SIDE, self.max_image_pixels
        if pixels > side ** 2:
            raise ValueError(f"serve.max_image_pixels={pixels} must be in 1..{side ** 2} (cameras are at most "
                             f"{side} px a side)")
        least = (RECENT_FRAMES + 1) * 3 * pixels
        if self.max_session_bytes < least:
            raise ValueError(f"serve.max_session_bytes={self.max_session_bytes} must hold the {RECENT_FRAMES} "
                             f"recent frames and one arriving, {least} bytes at serve.max_image_pixels={pixels}: "
                             "raise it or lower serve.max_image_pixels")
        if self.max_bytes < self.max_session_bytes:
            raise ValueError(f"serve.max_bytes={self.max_bytes} must be >= serve.max_session_bytes="
                             f"{self.max_session_bytes} (the budget of all sessions together)")
        if self.max_pending_per_address > self.max_pending:
            raise ValueError(f"serve.max_pending_per_address={self.max_pending_per_address} must be <= "
                             f"serve.max_pending={self.max_pending} (one address's share of the pool)")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"serve.port={self.port} must be in 0..65535 (0: any free port)")
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"serve.host={self.host} is not a loopback address: set serve.token (or the "
                             "DECOVLN_SERVE_TOKEN environment variable) so that only robots holding it connect")

    @property
    def max_connections(self) -> int:
        """The most connections at once: one per session, and the pool of those not in a session yet."""
        return self.max_sessions + self.max_pending

    @property
    def transport_bytes(self) -> int:
        """The most the websocket transport buffers before the server reads it, outside ``max_bytes``:
        ``transport_queue`` messages of up to ``TRANSPORT_SLACK × max_message_bytes`` per connection."""
        return self.max_connections * self.transport_queue * TRANSPORT_SLACK * self.max_message_bytes

    @classmethod
    def from_config(cls, node: Mapping[str, Any], **overrides: Any) -> "ServerOptions":
        """The server's options out of the ``serve`` node (which also holds what the stage reads)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in {**dict(node), **overrides}.items() if k in names})


def remote_host(connection: ServerConnection) -> str:
    """The peer's address (its host, without the port): what the pending pool caps per address."""
    address = connection.remote_address
    return str(address[0]) if address else "?"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class PendingAct:
    req: int
    arrived: float  # time.perf_counter()


@dataclass
class Session:
    id: str
    state: SlotState
    camera: Camera
    queue: deque[StreamedFrame]
    connection: ServerConnection | None
    last_seen: float
    frame_size: tuple[int, int]  # (width, height) its frames are stored at (the camera, downscaled to max_image_pixels)
    act: PendingAct | None = None
    received: int = 0
    dropped: int = 0
    observed: int = 0
    queued_bytes: int = 0
    working_bytes: int = 0  # frames taken off the queue, being observed on the compute thread
    held_bytes: int = 0  # the episode state's, as of the last step (``settle``)
    refused: int | None = None  # seq of the newest frame, refused over budget (None: the newest was admitted)
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    worker: asyncio.Task | None = None

    @property
    def nbytes(self) -> int:
        """What the session holds: queued frames, frames being observed, the frames the loop keeps,
        the memory strategy's state and the policy's caches for the episode."""
        return self.queued_bytes + self.working_bytes + self.held_bytes

    def settle(self, held_bytes: int) -> None:
        """(event loop, no step of this session running) Count what the episode state holds now
        (``PolicyEngine.held_bytes``): the frames being observed are in it, or dropped."""
        self.held_bytes = held_bytes
        self.working_bytes = 0

    def push(self, frame: StreamedFrame) -> None:
        """Queue a frame; a full queue drops (and counts) its oldest."""
        if len(self.queue) == self.queue.maxlen:
            self.drop_oldest()
        self.queue.append(frame)
        self.queued_bytes += frame_bytes(frame)
        self.received += 1
        self.wake.set()

    def drop_oldest(self) -> bool:
        """Drop (and count) the oldest queued frame; ``False`` when the queue is empty."""
        if not self.queue:
            return False
        self.queued_bytes -= frame_bytes(self.queue.popleft())
        self.dropped += 1
        return True

    def take(self) -> list[StreamedFrame]:
        """Every queued frame, oldest first; the queue is left empty."""
        frames = list(self.queue)
        self.queue.clear()
        self.queued_bytes = 0
        return frames


def frame_bytes(frame: StreamedFrame) -> int:
    return 0 if frame.rgb is None else int(frame.rgb.nbytes)


class PolicyServer:
    def __init__(self, engine: PolicyEngine, options: ServerOptions, metadata: Mapping[str, Any]) -> None:
        self.engine, self.options = engine, options
        self.metadata = {**metadata, "protocol": protocol.PROTOCOL_VERSION, "chunk_size": CHUNK_SIZE,
                         "actions": [a.name for a in sorted(Action)],
                         "limits": {name: getattr(options, name) for name in LIMITS}}
        self.sessions: dict[str, Session] = {}
        self._connections: set[ServerConnection] = set()
        self._pending = PendingPool(options.max_pending, options.max_pending_per_address)
        self.counts: Counter[str] = Counter()  # what happened since start (in /health)
        self._closing: set[asyncio.Task] = set()  # connections pushed out of the pending pool, being closed
        self._expired: OrderedDict[str, str] = OrderedDict()  # evicted session id -> why (bounded)
        self._opening = asyncio.Lock()  # one new session at a time: capacity is checked, then taken
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="decovln-policy")
        self._server: Server | None = None
        self._reaper: asyncio.Task | None = None

    # ------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        self._server = await serve(
            self._handle, self.options.host, self.options.port, process_request=self._health,
            max_size=TRANSPORT_SLACK * self.options.max_message_bytes, max_queue=self.options.transport_queue,
            compression=None, ping_interval=5.0, ping_timeout=10.0, open_timeout=self.options.hello_timeout_s,
            close_timeout=self.options.hello_timeout_s,
            logger=protocol.TRANSPORT_LOG,
        )
        self._reaper = asyncio.create_task(self._reap())

    @property
    def port(self) -> int:
        assert self._server is not None, "start() the server first"
        return int(next(iter(self._server.sockets)).getsockname()[1])

    @property
    def url(self) -> str:
        return f"ws://{self.options.host}:{self.port}"

    async def serve_forever(self) -> None:
        await self.start()
        try:
            await self._server.serve_forever()
        finally:
            await self.stop()

    async def stop(self) -> None:
        """Stop listening, close every connection (1001, going away: robots know at once), then every session."""
        if self._reaper is not None:
            self._reaper.cancel()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        for task in list(self._closing):
            task.cancel()
        for session in list(self.sessions.values()):
            await self._close_session(session, None)
        self._pool.shutdown(wait=True)
        self.engine.shutdown()

    def _health(self, connection: ServerConnection, request: Request) -> Response | None:
        if request.path.split("?")[0] != "/health":
            return None
        body = {"status": "ok", "sessions": len(self.sessions), "connections": len(self._connections),
                "pending": len(self._pending), "bytes": self.held_bytes(),
                "frames_dropped": self.counts["frames_dropped"] + sum(s.dropped for s in self.sessions.values()),
                "counts": dict(self.counts), **self.metadata}
        return connection.respond(HTTPStatus.OK, json.dumps(body) + "\n")

    # ------------------------------------------------------------------ connections
    async def _handle(self, connection: ServerConnection) -> None:
        refused = self._enter(connection)
        if refused is not None:
            await self._refuse(connection, refused)
            return
        session: Session | None = None
        hello_by = time.monotonic() + self.options.hello_timeout_s
        try:
            while True:
                try:
                    data = await self._receive(connection, None if session is not None else hello_by)
                    message = protocol.unpack(data, self.options.max_message_bytes)
                    kind = message["type"]
                    if kind == "hello":
                        self._pending.greeting(connection, True)
                        try:
                            session = await self._hello(message, connection, session)
                        finally:
                            self._pending.greeting(connection, False)
                        self._pending.leave(connection)
                        continue
                    if session is None or session.id not in self.sessions:
                        raise ProtocolError("no_session", f"'{kind}' before 'hello' (or after the session closed): "
                                                          "send hello first")
                    session.last_seen = time.monotonic()
                    if kind == "frame":
                        await self._admit(session, self._frame(session, message))
                    elif kind == "act":
                        self._act(session, message)
                    elif kind == "reset":
                        await self._reset(session, message)
                    elif kind == "bye":
                        await self._close_session(session, None)
                        self.counts["sessions_bye"] += 1
                        await connection.send(protocol.pack({"type": "bye_ok"}))
                        await connection.close()
                        return
                    else:
                        raise ProtocolError("malformed", f"unknown message type {kind!r}; valid: "
                                                         f"{', '.join(protocol.ROBOT_TYPES)}")
                except ProtocolError as error:
                    if error.fatal:  # its place in the pool is free at once, not after the closing handshake
                        self._pending.leave(connection)
                    await connection.send(protocol.pack(error.reply()))
                    if error.fatal:
                        await connection.close(1008, error.code)
                        return
        except ConnectionClosed:
            pass
        finally:
            self._connections.discard(connection)
            self._pending.leave(connection)
            for held in self.sessions.values():  # also one opened by a hello whose welcome never got out
                if held.connection is connection:
                    held.connection = None  # kept for a resume until idle_timeout_s

    def _enter(self, connection: ServerConnection) -> ProtocolError | None:
        """Take a new connection into the pending pool, pushing out the longest-waiting hello-less
        connection of its address (or of the address holding most of the pool) when it is full; the
        error to refuse it with only when every one it could replace is saying hello."""
        address = remote_host(connection)
        admitted, victim = self._pending.admit(connection, address)
        if victim is not None:
            self.counts["pending_evicted"] += 1
            task = asyncio.create_task(self._refuse(victim, self._crowded(
                remote_host(victim), "was closed to make room for a newer connection")))
            self._closing.add(task)
            task.add_done_callback(self._closing.discard)
        if not admitted:
            self.counts["refused"] += 1
            return self._crowded(address, "is refused: every one is saying hello")
        self._connections.add(connection)
        return None

    def _crowded(self, address: str, what: str) -> ProtocolError:
        mine, pool = self._pending.from_address(address), len(self._pending)
        return ProtocolError(
            "too_many_connections", f"{pool} connections are waiting to say hello, {mine} of them from {address} "
                                    f"(serve.max_pending={self.options.max_pending}, serve.max_pending_per_address="
                                    f"{self.options.max_pending_per_address}); this one {what}: send hello as soon "
                                    "as the connection opens, and try again", fatal=True,
            retry_after_s=RETRY_AFTER_S["too_many_connections"])

    async def _receive(self, connection: ServerConnection, hello_by: float | None) -> bytes | str:
        """The next message; before a session is open, only until ``hello_by`` (``hello_timeout``)."""
        if hello_by is None:
            return await connection.recv()
        try:
            return await asyncio.wait_for(connection.recv(), max(0.0, hello_by - time.monotonic()))
        except asyncio.TimeoutError:
            self.counts["hello_timeouts"] += 1
            raise ProtocolError("hello_timeout", f"no session opened within serve.hello_timeout_s="
                                                 f"{self.options.hello_timeout_s:g} s of connecting: send hello "
                                                 "first", fatal=True, retry_after_s=RETRY_AFTER_S["hello_timeout"]) from None

    async def _refuse(self, connection: ServerConnection, error: ProtocolError) -> None:
        try:
            await connection.send(protocol.pack(error.reply()))
            await connection.close(1008, error.code)
        except ConnectionClosed:
            pass

    async def _hello(self, message: dict[str, Any], connection: ServerConnection, current: Session | None) -> Session:
        version = message.get("v")
        if version != protocol.PROTOCOL_VERSION:
            raise ProtocolError("bad_version", f"protocol version {version!r}; this server speaks "
                                               f"v={protocol.PROTOCOL_VERSION}", fatal=True)
        if self.options.token is not None:
            token = message.get("token")
            if not isinstance(token, str) or not hmac.compare_digest(token.encode(), self.options.token.encode()):
                raise ProtocolError("bad_token", "hello.token does not match the server's token (serve.token)",
                                    fatal=True)
        if current is not None and current.id in self.sessions:
            raise ProtocolError("session_open", f"session {current.id} is already open on this connection; "
                                                "send reset (new episode) or bye")
        resume = protocol.field(message, "resume", str, required=False)
        if resume is not None:
            return await self._resume(resume, connection)
        instruction = protocol.field(message, "instruction", str)
        camera = Camera.parse(message.get("camera"))
        episode = protocol.field(message, "episode", dict, required=False)
        if episode is None and self.engine.needs_episode:
            raise ProtocolError("needs_episode", f"policy {self.metadata.get('policy')!r} is a reference policy that "
                                                 "reads the scene: send the VLN-CE episode in hello.episode", fatal=True)
        session_id = secrets.token_hex(8)
        async with self._opening:
            episode_node = await self._episode(session_id, instruction, episode, "hello.episode")
            await self._make_room()
            state = await self._compute(self.engine.open, episode_node)
            frame_size = protocol.fit_size(camera.width, camera.height, self.options.max_image_pixels)
            session = Session(session_id, state, camera, deque(maxlen=self.options.max_queue_frames), connection,
                              time.monotonic(), frame_size)
            session.settle(await self._compute(self.engine.held_bytes, state))
            session.worker = asyncio.create_task(self._work(session))
            self.sessions[session_id] = session
            self.counts["sessions_opened"] += 1
        await connection.send(protocol.pack(self._welcome(session, resumed=False)))
        return session

    async def _resume(self, session_id: str, connection: ServerConnection) -> Session:
        session = self.sessions.get(session_id)
        if session is None and session_id in self._expired:
            why = self._expired[session_id]
            raise ProtocolError("session_expired", f"session {session_id!r} was closed {why}; send hello without "
                                                   "resume to open a new one")
        if session is None:
            raise ProtocolError("unknown_session", f"session {session_id!r} is unknown (expired after "
                                                   f"{self.options.idle_timeout_s:g} s idle, or the server "
                                                   "restarted); send hello without resume")
        if session.connection is not None and session.connection is not connection:
            await session.connection.close(1000, "resumed elsewhere")
        session.connection, session.last_seen = connection, time.monotonic()
        self.counts["sessions_resumed"] += 1
        await connection.send(protocol.pack(self._welcome(session, resumed=True)))
        return session

    def _welcome(self, session: Session, resumed: bool) -> dict[str, Any]:
        return {"type": "welcome", "session": session.id, "resumed": resumed, "frames_received": session.received,
                "frame_size": list(session.frame_size), **self.metadata}

    async def _episode(self, session_id: str, instruction: str, episode: dict[str, Any] | None,
                       source: str) -> Episode:
        """The session's episode, a streamed one checked as the dataset checks episode files."""
        try:
            return await self._compute(self.engine.episode, session_id, instruction, episode, source)
        except EpisodeError as exc:
            raise ProtocolError("malformed", str(exc)) from None
        except Exception as exc:  # the scene could not be loaded to check it: this hello's error, not the server's
            log.exception("%s of session %s: the check failed", source, session_id)
            raise ProtocolError("internal", f"{source}: checking it failed: {type(exc).__name__}: {exc}") from None

    # ------------------------------------------------------------------ capacity and budgets
    def _detached(self, besides: Session | None = None) -> list[Session]:
        """Sessions without a connection (kept for a resume), longest silent first."""
        return sorted((s for s in self.sessions.values() if s.connection is None and s is not besides),
                      key=lambda s: s.last_seen)

    async def _evict(self, session: Session, why: str) -> None:
        log.info("session %s evicted: %s", session.id, why)
        self.counts["sessions_evicted"] += 1
        self._expired[session.id] = why
        while len(self._expired) > EXPIRED_IDS:
            self._expired.popitem(last=False)
        await self._close_session(session, None)

    async def _make_room(self) -> None:
        """A free session slot: the longest-detached sessions give theirs up, else ``too_many_sessions``."""
        while len(self.sessions) >= self.options.max_sessions:
            detached = self._detached()
            if not detached:
                raise ProtocolError("too_many_sessions", f"the server holds {len(self.sessions)} sessions, all "
                                                         f"connected; serve.max_sessions={self.options.max_sessions}; "
                                                         "one frees when its robot leaves: try again",
                                    fatal=True, retry_after_s=RETRY_AFTER_S["too_many_sessions"])
            await self._evict(detached[0], "while detached (no connection): a new robot needed its slot "
                                           f"(serve.max_sessions={self.options.max_sessions})")

    async def _admit(self, session: Session, frame: StreamedFrame) -> None:
        """Queue ``frame`` within the byte budgets: the session's own oldest queued frames are dropped
        (counted) and detached sessions evicted (longest silent first) to make room; what still does not
        fit is refused with ``over_budget``, naming the budget, and the session goes on; until a frame
        is admitted again (or a reset), its acts are refused too."""
        try:
            await self._make_room_for(session, frame)
        except ProtocolError:
            session.refused = frame.seq
            raise
        session.refused = None
        session.push(frame)

    async def _make_room_for(self, session: Session, frame: StreamedFrame) -> None:
        size, ref = frame_bytes(frame), {"seq": frame.seq}
        budget = self.options.max_session_bytes
        while session.nbytes + size > budget and session.drop_oldest():
            pass
        if session.nbytes + size > budget:
            raise ProtocolError("over_budget", f"frame {frame.seq}: session {session.id} holds {session.nbytes} "
                                               f"bytes of frames, memory and policy caches; with this frame's {size} it would "
                                               f"exceed serve.max_session_bytes={budget}: send reset to start a new "
                                               "episode (it frees them), or a smaller camera in hello", ref=ref)
        while self.held_bytes() + size > self.options.max_bytes:
            detached = self._detached(besides=session)
            if detached:
                await self._evict(detached[0], "while detached (no connection): a live robot needed its bytes "
                                               f"(serve.max_bytes={self.options.max_bytes})")
            elif not session.drop_oldest():
                raise ProtocolError("over_budget", f"frame {frame.seq}: the server holds {self.held_bytes()} bytes "
                                                   f"of frames, memory and policy caches over {len(self.sessions)} sessions; with "
                                                   f"this frame's {size} it would exceed serve.max_bytes="
                                                   f"{self.options.max_bytes}: send reset to start a new episode (it "
                                                   "frees this session's), or try again later", ref=ref)

    def held_bytes(self) -> int:
        """Bytes of every session together (``Session.nbytes``)."""
        return sum(s.nbytes for s in self.sessions.values())

    def _frame(self, session: Session, message: dict[str, Any]) -> StreamedFrame:
        seq = protocol.field(message, "seq", int)
        camera = session.camera
        try:
            t = protocol.finite_number(message, "t")
            rgb = protocol.decode_image(message.get("image"), size=(camera.width, camera.height),
                                        fit=session.frame_size)
            odometry = protocol.parse_odometry(message)
            collided = bool(protocol.field(message, "collided", bool, required=False, default=False))
        except ProtocolError as error:
            raise ProtocolError(error.code, f"frame {seq}: {error}", ref={"seq": seq}) from None
        return StreamedFrame(seq, t, rgb, odometry, collided)

    def _act(self, session: Session, message: dict[str, Any]) -> None:
        req = protocol.field(message, "req", int)
        if session.act is not None:
            raise ProtocolError("act_pending", f"act {req}: act {session.act.req} is still being answered; "
                                               "one act at a time per session", ref={"req": req})
        if session.refused is not None:  # a chunk now would come from frames older than what the robot sees
            raise ProtocolError("over_budget", f"act {req}: frame {session.refused}, the newest, was refused over "
                                               "the byte budget; send reset to start a new episode (it frees the "
                                               "session's frames), then act", ref={"req": req})
        session.act = PendingAct(req, time.perf_counter())
        session.wake.set()

    async def _reset(self, session: Session, message: dict[str, Any]) -> None:
        instruction = protocol.field(message, "instruction", str, required=False,
                                     default=session.state.episode.instruction.instruction_text)
        episode = protocol.field(message, "episode", dict, required=False)
        episode_node = await self._episode(session.id, instruction, episode, "reset.episode")
        session.take()
        session.refused = None
        await self._compute(self._end_episode, session.state)
        state = await self._compute(self.engine.open, episode_node)
        if session.id not in self.sessions:  # closed while it reset (the server stopping, the idle reaper)
            await self._compute(self._end_episode, state)
            return
        session.state = state
        session.settle(await self._compute(self.engine.held_bytes, state))
        if session.connection is not None:
            await session.connection.send(protocol.pack({"type": "reset_ok", "session": session.id}))

    # ------------------------------------------------------------------ compute
    async def _compute(self, fn, *args):
        return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)

    def _end_episode(self, state: SlotState) -> None:
        """(compute thread) Free what an episode held, and hand the freed heap back to the system."""
        self.engine.close(state)
        heap.trim()

    async def _work(self, session: Session) -> None:
        """Observe the session's frames as they arrive; answer its act once the frames before it are in."""
        while True:
            await session.wake.wait()
            session.wake.clear()
            while session.queue or session.act is not None:
                frames = session.take()
                session.working_bytes = sum(frame_bytes(f) for f in frames)
                act, session.act = session.act, None
                try:
                    reply = await self._compute(self._step, session, frames, act)
                except LookupError as exc:
                    reply = ProtocolError("not_ready", str(exc), ref={"req": act.req} if act else {}).reply()
                except Exception as exc:  # the policy or memory failed: this session's error, not the server's
                    log.exception("session %s: compute failed", session.id)
                    ref = {"req": act.req} if act else {"seq": frames[-1].seq if frames else -1}
                    reply = ProtocolError("internal", f"{type(exc).__name__}: {exc}", ref=ref).reply()
                finally:
                    session.settle(await self._compute(self.engine.held_bytes, session.state))
                if reply is not None:
                    await self._send(session, reply)

    def _step(self, session: Session, frames: list[StreamedFrame], act: PendingAct | None) -> dict[str, Any] | None:
        """(compute thread) Observe ``frames``; then answer ``act``, with the time each part took."""
        start = time.perf_counter()
        self.engine.observe(session.state, frames)
        session.observed += len(frames)
        if act is None:
            if self.options.prepare:
                self.engine.prepare(session.state)
            return None
        encoded = time.perf_counter()
        decision = self.engine.decide(session.state)
        chunk = decision.chunk
        timings = {"queue_s": start - act.arrived, "encode_s": encoded - start, **decision.timings}
        timings["server_s"] = time.perf_counter() - act.arrived
        return {"type": "chunk", "req": act.req, "actions": [int(a) for a in chunk.actions],
                "names": [a.name for a in chunk.actions], "pose": list(chunk.to_pose()), "malformed": chunk.malformed,
                "frame_seq": decision.frame_seq, "timings": timings, "frames_received": session.received,
                "frames_observed": session.observed, "frames_dropped": session.dropped}

    async def _send(self, session: Session, message: dict[str, Any]) -> None:
        connection = session.connection
        if connection is None:
            return  # detached: the robot asks again after it resumes
        try:
            await connection.send(protocol.pack(message))
        except ConnectionClosed:
            pass

    # ------------------------------------------------------------------ session ends
    async def _close_session(self, session: Session, reason: ProtocolError | None) -> None:
        if self.sessions.pop(session.id, None) is None:
            return
        if session.worker is not None:
            session.worker.cancel()
        self.counts["frames_dropped"] += session.dropped
        session.take()
        await self._compute(self._end_episode, session.state)
        connection, session.connection = session.connection, None
        if reason is not None and connection is not None:
            try:
                await connection.send(protocol.pack(reason.reply()))
                await connection.close(1000, reason.code)
            except ConnectionClosed:
                pass

    async def _reap(self) -> None:
        """Close sessions silent for ``idle_timeout_s`` (their memory is freed)."""
        period = min(1.0, self.options.idle_timeout_s / 4)
        while True:
            await asyncio.sleep(period)
            now = time.monotonic()
            for session in [s for s in self.sessions.values() if now - s.last_seen > self.options.idle_timeout_s]:
                log.info("session %s idle for %.0f s: closed", session.id, now - session.last_seen)
                self.counts["sessions_idle_closed"] += 1
                await self._close_session(session, ProtocolError(
                    "idle_timeout", f"session {session.id} was idle over serve.idle_timeout_s="
                                    f"{self.options.idle_timeout_s:g} s and is closed", fatal=True))


class ServerThread:
    """A ``PolicyServer`` on its own event loop in a background thread (in-process demos, tests,
    benchmarks). ``with ServerThread(...) as server: server.url``."""

    def __init__(self, engine: PolicyEngine, options: ServerOptions, metadata: Mapping[str, Any]) -> None:
        self.server = PolicyServer(engine, options, metadata)
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="decovln-serve", daemon=True)

    def __enter__(self) -> "ServerThread":
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self.server.start(), self._loop).result(timeout=30)
        return self

    @property
    def url(self) -> str:
        return self.server.url

    def call(self, fn, *args):
        """Run ``fn(*args)`` on the server's loop (to read sessions safely)."""
        async def run():
            return fn(*args)
        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(timeout=30)

    def __exit__(self, *exc: object) -> None:
        asyncio.run_coroutine_threadsafe(self.server.stop(), self._loop).result(timeout=30)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()

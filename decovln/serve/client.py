"""The robot's connection to the policy server, built to outlive the server.

``Link`` never blocks its caller (the robot's control loop): ``send_frame`` and ``request`` only
queue (frames in a bounded outbox that drops its oldest frame), ``poll`` returns what arrived. A
background task connects, says hello and keeps sending. A fresh link does not wait for the
server's ``welcome`` before it sends: the frames and the ``act`` the robot queues while it opens go
out right behind ``hello`` (the server reads a connection's messages in order), so the first chunk
comes one round trip after the connection opens, not two. When the server goes away the link reconnects
with exponential back-off (with jitter), resumes its session, or opens a new one when the server
lost it (restarted, or the session expired), and tells the robot through ``poll`` so it can ask
again. Refusals the server marks temporary (``retry_after_s``: a crowded server,
``too_many_connections``, ``too_many_sessions``) are retried the same way. The loss, every failed
attempt (with its count) and the reconnection are logged as they happen. A link alone (never
connected, or lost) for ``reconnect_timeout_s`` gives up: ``poll`` raises ``ServerLost`` naming the
server. Errors during the handshake that retrying cannot fix (bad token, version mismatch) end the
link: ``poll`` raises ``LinkError`` with the server's message.
"""

from __future__ import annotations

import asyncio
import logging
import random
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from decovln.pipeline.tasks import StageFailed
from decovln.serve import protocol

log = logging.getLogger(__name__)
RETRYABLE_HANDSHAKE = ("unknown_session", "session_expired", "idle_timeout")


class LinkError(ValueError):
    """The server refused this robot for a reason reconnecting cannot fix (a token, a version:
    configuration to correct)."""


class ServerLost(StageFailed):
    """No server answered for ``reconnect_timeout_s`` (never reached, or lost and not back)."""

    exit_code = 3


class _Refused(Exception):
    """A refusal the server marks temporary (``retry_after_s``): try again after the back-off."""

    def __init__(self, reply: dict[str, Any]) -> None:
        super().__init__(f"{reply.get('code')}: {reply.get('message')}")
        self.retry_after_s = float(reply["retry_after_s"])


@dataclass(frozen=True)
class LinkOptions:
    url: str
    token: str | None = None
    max_outbox_frames: int = 8
    backoff_initial_s: float = 0.2
    backoff_max_s: float = 3.0
    open_timeout_s: float = 5.0
    max_message_bytes: int = 8 * 1024 * 1024
    reconnect_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if not self.url.startswith(("ws://", "wss://")):
            raise ValueError(f"robot.server={self.url!r}: expected ws://HOST:PORT (or wss://), or 'inprocess'")
        if self.max_outbox_frames < 1:
            raise ValueError(f"robot.max_outbox_frames={self.max_outbox_frames} must be >= 1")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError(f"robot.backoff_initial_s={self.backoff_initial_s} and backoff_max_s="
                             f"{self.backoff_max_s}: need 0 < initial <= max")
        if not self.reconnect_timeout_s > 0:
            raise ValueError(f"robot.reconnect_timeout_s={self.reconnect_timeout_s} must be > 0")


@dataclass
class Event:
    """What ``poll`` reports: ``chunk`` (a server reply, with ``rtt_s`` measured here), ``error`` (a
    non-fatal server error), ``lost`` (the connection dropped; an unanswered act is gone) or
    ``connected`` (``resumed``: the session survived; else the server starts the memory afresh)."""

    kind: str
    message: dict[str, Any] = field(default_factory=dict)
    rtt_s: float = 0.0


class Link:
    def __init__(self, options: LinkOptions, hello: dict[str, Any]) -> None:
        self.options, self._hello = options, hello
        self.session: str | None = None
        self.connected = False
        self.opening = True  # a fresh link: queues frames and acts until its first welcome (or failure)
        self.welcome: dict[str, Any] = {}
        self.connects = self.resumes = self.new_sessions = 0
        self.frames_sent = self.frame_bytes = self.frames_dropped = self.frames_offline = 0
        self._outbox: deque[tuple[int | None, bytes]] = deque()  # (an act's req, or None for a frame; message)
        self._queued_frames = 0
        self._wake = asyncio.Event()
        self._events: list[Event] = []
        self._requested: dict[int, float] = {}
        self._failure: LinkError | ServerLost | None = None
        self._alone_since: float | None = None  # (loop time) since when no server has served the link
        self.attempts = 0  # failed attempts to reach the server since then
        self.problem = "not connected yet"  # the last thing that went wrong
        self._connection: ClientConnection | None = None
        self._task: asyncio.Task | None = None
        self._closing = False

    # ------------------------------------------------------------------ robot side (never blocks)
    def start(self) -> None:
        self._alone_since = asyncio.get_running_loop().time()
        self._task = asyncio.create_task(self._run())

    @property
    def welcome_wait_s(self) -> float:
        """How long an open connection waits for its welcome: a crowded server that still answers its
        pings is slow, not gone (giving up sooner would leave it a session with no robot)."""
        return max(self.options.open_timeout_s, self.options.reconnect_timeout_s)

    def alone_s(self) -> float:
        """Seconds since a server last served the link (since it started, if none has): 0 while connected."""
        if self.connected or self._alone_since is None:
            return 0.0
        return asyncio.get_running_loop().time() - self._alone_since

    @property
    def accepting(self) -> bool:
        """Whether ``send_frame`` and ``request`` queue: connected, or opening the first session."""
        return self.connected or (self.opening and self._failure is None)

    def send_frame(self, message: dict[str, Any]) -> None:
        if not self.accepting:
            self.frames_offline += 1
            return
        if self._queued_frames >= self.options.max_outbox_frames:
            oldest = next(i for i, (req, _) in enumerate(self._outbox) if req is None)
            del self._outbox[oldest]
            self._queued_frames -= 1
            self.frames_dropped += 1
        self._outbox.append((None, protocol.pack(message)))
        self._queued_frames += 1
        self._wake.set()

    def request(self, req: int) -> bool:
        """Queue an ``act``; ``False`` while disconnected (ask again after ``connected``)."""
        if not self.accepting:
            return False
        self._outbox.append((int(req), protocol.pack({"type": "act", "req": int(req)})))
        self._wake.set()
        return True

    def poll(self) -> list[Event]:
        """What arrived since the last poll; raises ``LinkError`` (refused for good) or ``ServerLost``
        (alone for ``reconnect_timeout_s``)."""
        if self._failure is None and self.alone_s() > self.options.reconnect_timeout_s:
            self._fail(ServerLost(self._lost_message()))
        if self._failure is not None:
            raise self._failure
        events, self._events = self._events, []
        return events

    async def close(self) -> None:
        """Say bye (frees the server's session at once) and stop."""
        self._closing = True
        if self._connection is not None and self.connected:
            try:
                await asyncio.wait_for(self._connection.send(protocol.pack({"type": "bye"})), 1.0)
            except (ConnectionClosed, asyncio.TimeoutError, OSError):
                pass
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, LinkError):
                pass
        if self._connection is not None:
            await self._connection.close()

    # ------------------------------------------------------------------ background
    async def _run(self) -> None:
        delay = self.options.backoff_initial_s
        while not self._closing and self._failure is None:
            try:
                connection = await connect(self.options.url, proxy=None, compression=None,
                                           open_timeout=self.options.open_timeout_s,
                                           max_size=self.options.max_message_bytes, ping_interval=5.0,
                                           ping_timeout=10.0, logger=protocol.TRANSPORT_LOG)
            except InvalidURI as exc:
                self._fail(LinkError(f"robot.server={self.options.url!r}: {exc}"))
                return
            except (OSError, InvalidHandshake, asyncio.TimeoutError) as exc:
                await self._retry(describe(exc), delay)
                delay = min(2 * delay, self.options.backoff_max_s)
                continue
            self._connection = connection
            served, problem, hint = False, "", 0.0
            try:
                await self._handshake(connection)
                served, delay = True, self.options.backoff_initial_s
                await self._serve(connection)
            except ConnectionClosed:
                problem = closed(connection)
            except asyncio.TimeoutError:
                problem = f"no welcome within {self.welcome_wait_s:g} s of hello"
            except _Refused as exc:
                problem, hint = f"refused for now: {exc}", exc.retry_after_s
            except (LinkError, protocol.ProtocolError) as exc:
                self._fail(exc if isinstance(exc, LinkError) else LinkError(f"server sent a bad message: {exc}"))
                await connection.close()
                return
            finally:
                if self.connected or self._requested:  # (an act pipelined behind hello is lost too)
                    self.connected = False
                    self._drop_pending()
                    self._events.append(Event("lost"))
            if served:
                self._alone_since, self.attempts = asyncio.get_running_loop().time(), 0
                self.problem = problem = problem or closed(connection)
                log.warning("lost the server %s: %s; reconnecting (robot.reconnect_timeout_s=%g)", self.options.url,
                            problem, self.options.reconnect_timeout_s)
                await asyncio.sleep(delay * random.uniform(0.8, 1.2))
            else:
                wait = min(max(delay, hint), self.options.backoff_max_s)
                await self._retry(problem, wait)
                delay = min(2 * delay, self.options.backoff_max_s)

    async def _retry(self, problem: str, delay: float) -> None:
        """Count and log a failed attempt, then wait ``delay`` (with jitter) before the next."""
        self.attempts += 1
        self.problem = problem
        wait = delay * random.uniform(0.8, 1.2)
        log.warning("attempt %d to reach the server %s failed: %s; next in %.1f s (alone %.1f s of "
                    "robot.reconnect_timeout_s=%g)", self.attempts, self.options.url, problem, wait, self.alone_s(),
                    self.options.reconnect_timeout_s)
        await asyncio.sleep(wait)

    def _lost_message(self) -> str:
        if self.connects == 0:
            return (f"no policy server answered at {self.options.url} within robot.reconnect_timeout_s="
                    f"{self.options.reconnect_timeout_s:g} s ({self.attempts} attempts; the last: {self.problem}): "
                    "start task=serve there, or point robot.server at a running one")
        return (f"lost the policy server {self.options.url}: it did not come back within robot.reconnect_timeout_s="
                f"{self.options.reconnect_timeout_s:g} s ({self.attempts} attempts; the last: {self.problem}); the "
                "base is stopped. Restart task=serve there and run the robot again")

    async def _handshake(self, connection: ClientConnection) -> None:
        for resume in ([self.session, None] if self.session else [None]):
            hello = {**self._hello, "resume": resume, "token": self.options.token}
            await connection.send(protocol.pack(hello))
            if self.opening:  # pipelined behind hello: what the robot queued while the link opened
                await self._flush(connection)
            data = await asyncio.wait_for(connection.recv(), self.welcome_wait_s)
            reply = protocol.unpack(data, self.options.max_message_bytes)
            if reply["type"] == "welcome":
                self._welcomed(reply)
                return
            if reply["type"] == "error" and reply.get("code") in RETRYABLE_HANDSHAKE and resume is not None:
                continue  # the server lost the session: open a new one on this connection
            if reply["type"] == "error" and isinstance(reply.get("retry_after_s"), (int, float)):
                raise _Refused(reply)
            raise LinkError(f"server {self.options.url} refused the robot: {reply.get('code')}: {reply.get('message')}")
        raise LinkError(f"server {self.options.url}: no welcome after hello")

    def _welcomed(self, reply: dict[str, Any]) -> None:
        resumed = bool(reply.get("resumed"))
        if self.attempts or self.connects:
            log.warning("%s the server %s after %.1f s and %d failed attempts: %s", "reached" if not self.connects
                        else "reconnected to", self.options.url, self.alone_s(), self.attempts,
                        "the session resumed" if resumed else "a new session (the server had lost the old one: "
                        "its memory of the episode starts afresh)" if self.connects else "a new session")
        self.session, self.welcome, self.connected, self.opening = reply["session"], reply, True, False
        self.connects += 1
        self.resumes += int(resumed)
        self.new_sessions += int(not resumed)
        self.attempts = 0
        self._events.append(Event("connected", reply))

    async def _serve(self, connection: ClientConnection) -> None:
        """Send and receive on ``connection`` until either side ends; the other is cancelled then, so no
        loop of a dead connection is left to take (and lose) messages queued for the next one."""
        tasks = [asyncio.create_task(loop(connection)) for loop in (self._send_loop, self._receive_loop)]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                task.result()  # the error that ended it, if any
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _send_loop(self, connection: ClientConnection) -> None:
        while True:
            await self._flush(connection)
            self._wake.clear()
            await self._wake.wait()

    async def _flush(self, connection: ClientConnection) -> None:
        """Send everything queued, in order."""
        while self._outbox:
            req, data = self._outbox.popleft()
            if req is None:
                self._queued_frames -= 1
            else:  # an act's round trip counts from here (not from the wait for a connection)
                self._requested[req] = time.perf_counter()
            await connection.send(data)
            if req is None:
                self.frames_sent += 1
                self.frame_bytes += len(data)

    async def _receive_loop(self, connection: ClientConnection) -> None:
        async for data in connection:
            message = protocol.unpack(data, self.options.max_message_bytes)
            if message["type"] == "chunk":
                sent = self._requested.pop(int(message["req"]), None)
                rtt = time.perf_counter() - sent if sent is not None else 0.0
                self._events.append(Event("chunk", message, rtt))
            elif message["type"] == "error":
                self._requested.pop(message.get("req", -1), None)
                self._events.append(Event("error", message))

    def _fail(self, error: LinkError | ServerLost) -> None:
        self._failure, self.opening = error, False
        self._drop_pending()

    def _drop_pending(self) -> None:
        """Forget what was queued or asked (the frames count as dropped)."""
        self.frames_dropped += self._queued_frames
        self._outbox.clear()
        self._queued_frames = 0
        self._requested.clear()


def describe(exc: BaseException) -> str:
    """A failed connection attempt as one line: the exception's type and message."""
    if isinstance(exc, asyncio.TimeoutError):
        return "no answer (timed out)"
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def closed(connection: ClientConnection) -> str:
    """How a connection closed, as a line: the close code and reason, or that it dropped without one."""
    frame = connection.protocol.close_rcvd
    if frame is None:
        return "the connection dropped without a close frame"
    return f"the server closed the connection ({frame.code}{' ' + frame.reason if frame.reason else ''})"

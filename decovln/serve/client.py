"""The robot's connection to the policy server, built to outlive the server.

``Link`` never blocks its caller (the robot's control loop): ``send_frame`` and ``request`` only
queue (frames in a bounded outbox that drops its oldest frame), ``poll`` returns what arrived. A
background task connects, says hello and keeps sending. A fresh link does not wait for the
server's ``welcome`` before it sends: the frames and the ``act`` the robot queues while it opens go
out right behind ``hello`` (the server reads a connection's messages in order), so the first chunk
comes one round trip after the connection opens, not two. When the server goes away the link reconnects
with exponential back-off (with jitter), resumes its session, or opens a new one when the server
lost it (restarted, or the session expired), and tells the robot through ``poll`` so it can ask
again. Errors during the handshake that retrying cannot fix (bad token, version mismatch, server
full) end the link: ``poll`` raises ``LinkError`` with the server's message.
"""

from __future__ import annotations

import asyncio
import random
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from decovln.serve import protocol

RETRYABLE_HANDSHAKE = ("unknown_session", "session_expired", "idle_timeout")


class LinkError(ValueError):
    """The server refused this robot for a reason reconnecting cannot fix (a token, a version, a
    full server: configuration to correct)."""


@dataclass(frozen=True)
class LinkOptions:
    url: str
    token: str | None = None
    max_outbox_frames: int = 8
    backoff_initial_s: float = 0.2
    backoff_max_s: float = 3.0
    open_timeout_s: float = 5.0
    max_message_bytes: int = 8 * 1024 * 1024

    def __post_init__(self) -> None:
        if not self.url.startswith(("ws://", "wss://")):
            raise ValueError(f"robot.server={self.url!r}: expected ws://HOST:PORT (or wss://), or 'inprocess'")
        if self.max_outbox_frames < 1:
            raise ValueError(f"robot.max_outbox_frames={self.max_outbox_frames} must be >= 1")
        if not 0 < self.backoff_initial_s <= self.backoff_max_s:
            raise ValueError(f"robot.backoff_initial_s={self.backoff_initial_s} and backoff_max_s="
                             f"{self.backoff_max_s}: need 0 < initial <= max")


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
        self._failure: LinkError | None = None
        self._connection: ClientConnection | None = None
        self._task: asyncio.Task | None = None
        self._closing = False

    # ------------------------------------------------------------------ robot side (never blocks)
    def start(self) -> None:
        self._task = asyncio.create_task(self._run())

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
        while not self._closing:
            try:
                connection = await connect(self.options.url, proxy=None, compression=None,
                                           open_timeout=self.options.open_timeout_s,
                                           max_size=self.options.max_message_bytes, ping_interval=5.0,
                                           ping_timeout=10.0, logger=protocol.TRANSPORT_LOG)
            except InvalidURI as exc:
                self._fail(LinkError(f"robot.server={self.options.url!r}: {exc}"))
                return
            except (OSError, InvalidHandshake, asyncio.TimeoutError):
                await asyncio.sleep(delay * random.uniform(0.8, 1.2))
                delay = min(2 * delay, self.options.backoff_max_s)
                continue
            self._connection = connection
            try:
                await self._handshake(connection)
                delay = self.options.backoff_initial_s
                await self._serve(connection)
            except (ConnectionClosed, asyncio.TimeoutError):
                pass
            except (LinkError, protocol.ProtocolError) as exc:
                self._fail(exc if isinstance(exc, LinkError) else LinkError(f"server sent a bad message: {exc}"))
                await connection.close()
                return
            finally:
                if self.connected or self._requested:  # (an act pipelined behind hello is lost too)
                    self.connected = False
                    self._drop_pending()
                    self._events.append(Event("lost"))
            await asyncio.sleep(delay * random.uniform(0.8, 1.2))

    async def _handshake(self, connection: ClientConnection) -> None:
        for resume in ([self.session, None] if self.session else [None]):
            hello = {**self._hello, "resume": resume, "token": self.options.token}
            await connection.send(protocol.pack(hello))
            if self.opening:  # pipelined behind hello: what the robot queued while the link opened
                await self._flush(connection)
            data = await asyncio.wait_for(connection.recv(), self.options.open_timeout_s)
            reply = protocol.unpack(data, self.options.max_message_bytes)
            if reply["type"] == "welcome":
                self.session, self.welcome, self.connected, self.opening = reply["session"], reply, True, False
                self.connects += 1
                self.resumes += int(bool(reply.get("resumed")))
                self.new_sessions += int(not reply.get("resumed"))
                self._events.append(Event("connected", reply))
                return
            if reply["type"] == "error" and reply.get("code") in RETRYABLE_HANDSHAKE and resume is not None:
                continue  # the server lost the session: open a new one on this connection
            raise LinkError(f"server {self.options.url} refused the robot: {reply.get('code')}: {reply.get('message')}")
        raise LinkError(f"server {self.options.url}: no welcome after hello")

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

    def _fail(self, error: LinkError) -> None:
        self._failure, self.opening = error, False
        self._drop_pending()

    def _drop_pending(self) -> None:
        self._outbox.clear()
        self._queued_frames = 0
        self._requested.clear()

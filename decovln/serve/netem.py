"""A loopback TCP relay that adds one-way network delay and jitter, for measurements.

``DelayProxy(host, port, delay_s, jitter_s)`` listens on a free loopback port and forwards every
connection to ``host:port``; each chunk of bytes is released ``delay_s`` ± ``jitter_s`` (uniform)
after it arrived, in each direction, never before the chunk ahead of it (TCP keeps order).
"""

from __future__ import annotations

import asyncio
import random
from collections import deque


class DelayProxy:
    def __init__(self, host: str, port: int, delay_s: float, jitter_s: float = 0.0, seed: int = 0) -> None:
        if delay_s < 0 or jitter_s < 0:
            raise ValueError(f"robot.delay_ms and robot.jitter_ms must be >= 0, got {delay_s * 1e3}, {jitter_s * 1e3}")
        self.host, self.port, self.delay_s, self.jitter_s = host, int(port), float(delay_s), float(jitter_s)
        self._rng = random.Random(seed)
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task] = set()

    async def start(self) -> int:
        """Start listening; returns the proxy's port."""
        self._server = await asyncio.start_server(self._connect, "127.0.0.1", 0)
        return int(self._server.sockets[0].getsockname()[1])

    async def stop(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()

    async def _connect(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(self.host, self.port)
        except OSError:
            writer.close()
            return
        for source, sink in ((reader, up_writer), (up_reader, writer)):
            task = asyncio.create_task(self._pipe(source, sink))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        loop = asyncio.get_running_loop()
        pending: deque[tuple[float, bytes]] = deque()
        arrived = asyncio.Event()
        last = 0.0

        async def release() -> None:
            while True:
                while not pending:
                    arrived.clear()
                    await arrived.wait()
                due, data = pending.popleft()
                if data == b"":
                    writer.close()
                    return
                await asyncio.sleep(max(0.0, due - loop.time()))
                writer.write(data)
                await writer.drain()

        sender = asyncio.create_task(release())
        try:
            while True:
                try:
                    data = await reader.read(65536)
                except ConnectionError:
                    data = b""
                jitter = self._rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s else 0.0
                last = max(last, loop.time() + max(0.0, self.delay_s + jitter))
                pending.append((last, data))
                arrived.set()
                if not data:
                    break
            await sender
        except ConnectionError:
            pass
        finally:
            sender.cancel()
            writer.close()

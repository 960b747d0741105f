"""A hostile client for measurements and tests: connections that never say ``hello``.

``Flood(url, connections=16)`` keeps that many websocket connections open to a policy server,
none of which ever sends a message; each one the server closes (``hello_timeout``, or pushed out of
the pending pool for a newcomer: ``too_many_connections``) is opened again at once. It runs on its
own event loop in a background thread (``with Flood(url): ...``) and counts what it did.

    python -m decovln.serve.flood ws://127.0.0.1:8765 [--connections 16] [--seconds 60]
"""

from __future__ import annotations

import argparse
import asyncio
import threading
import time
from collections import Counter
from concurrent.futures import Future

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake

from decovln.serve import protocol


class Flood:
    def __init__(self, url: str, connections: int = 16) -> None:
        if connections < 1:
            raise ValueError(f"connections={connections} must be >= 1")
        self.url, self.connections = url, connections
        self.counts: Counter[str] = Counter()  # opened, failed (no websocket), and the server's error codes
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="decovln-flood", daemon=True)
        self._stopping = asyncio.Event()
        self._running: Future | None = None

    def __enter__(self) -> "Flood":
        self._thread.start()
        self._running = asyncio.run_coroutine_threadsafe(self._run(), self._loop)
        return self

    def __exit__(self, *exc: object) -> None:
        self._loop.call_soon_threadsafe(self._stopping.set)
        self._running.result(timeout=30)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()

    async def _run(self) -> None:
        tasks = [asyncio.create_task(self._hold()) for _ in range(self.connections)]
        await self._stopping.wait()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    async def _hold(self) -> None:
        """One connection slot: open, stay silent until the server closes it, open again."""
        while True:
            try:
                async with connect(self.url, proxy=None, compression=None, open_timeout=10,
                                   logger=protocol.TRANSPORT_LOG) as ws:
                    self.counts["opened"] += 1
                    try:
                        reply = protocol.unpack(await ws.recv(), 1 << 20)
                        self.counts[str(reply.get("code", reply.get("type")))] += 1
                        await ws.wait_closed()
                    except ConnectionClosed:
                        self.counts["closed"] += 1
            except (OSError, InvalidHandshake, asyncio.TimeoutError, ConnectionClosed):
                self.counts["failed"] += 1
                await asyncio.sleep(0.05)  # no server (yet): do not spin


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("url", help="ws://HOST:PORT of a task=serve")
    parser.add_argument("--connections", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()
    with Flood(args.url, args.connections) as flood:
        time.sleep(args.seconds)
    print(", ".join(f"{name} {n}" for name, n in sorted(flood.counts.items())), flush=True)


if __name__ == "__main__":
    main()

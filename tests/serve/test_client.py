"""The robot's ``Link`` against raw websocket servers: what a fresh link sends before ``welcome``."""

from __future__ import annotations

import asyncio

from websockets.asyncio.server import ServerConnection, serve

from decovln.serve import protocol
from decovln.serve.client import Event, Link, LinkOptions
from tests.serve.conftest import CAMERA, frame


async def _next(ws: ServerConnection) -> dict:
    return protocol.unpack(await asyncio.wait_for(ws.recv(), 5.0), 1 << 24)


def _chunk(req: int) -> dict:
    return {"type": "chunk", "req": req, "actions": [1, 1, 1, 1], "frame_seq": 0, "timings": {"server_s": 0.0}}


async def _until(link: Link, kind: str, timeout_s: float = 10.0) -> Event:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while loop.time() < end:
        for event in link.poll():
            if event.kind == kind:
                return event
        await asyncio.sleep(0.01)
    raise AssertionError(f"no {kind!r} event within {timeout_s} s")


async def _link_against(handler, requests: int = 1) -> tuple[Link, list[Event]]:
    async with serve(handler, "127.0.0.1", 0, compression=None) as server:
        port = server.sockets[0].getsockname()[1]
        link = Link(LinkOptions(f"ws://127.0.0.1:{port}", backoff_initial_s=0.05), protocol.hello("go", CAMERA))
        link.start()
        assert link.accepting and not link.connected  # a fresh link queues before it has a session
        link.send_frame(frame(0))
        assert link.request(1)
        try:
            events = [await _until(link, "chunk" if requests == 1 else "lost")]
            if requests > 1:
                assert link.accepting and not link.connected  # still opening its first session: ask again
                assert link.request(2)
                events.append(await _until(link, "chunk"))
            return link, events
        finally:
            await link.close()


def test_a_fresh_link_sends_its_first_frame_and_act_behind_hello():
    """This server says welcome only once it has read the frame and the act: a link that waited for
    welcome before sending them would never get its chunk."""
    seen = []

    async def handler(ws: ServerConnection) -> None:
        seen.extend([(await _next(ws))["type"] for _ in range(3)])
        await ws.send(protocol.pack({"type": "welcome", "session": "0" * 16, "resumed": False}))
        await ws.send(protocol.pack(_chunk(1)))
        await ws.wait_closed()

    link, (chunk,) = asyncio.run(_link_against(handler))
    assert seen == ["hello", "frame", "act"]
    assert chunk.message["req"] == 1 and link.connects == 1 and link.frames_sent == 1 and link.frames_offline == 0


def test_an_act_pipelined_behind_hello_is_lost_with_its_connection():
    """The first connection closes after reading hello, frame and act, before any welcome: the act is
    reported lost (the robot asks again), and the second connection answers the new one."""
    connections = []

    async def handler(ws: ServerConnection) -> None:
        connections.append([(await _next(ws))["type"] for _ in range(2 if connections else 3)])
        if len(connections) == 1:
            await ws.close()
            return
        await ws.send(protocol.pack({"type": "welcome", "session": "0" * 16, "resumed": False}))
        await ws.send(protocol.pack(_chunk(2)))
        await ws.wait_closed()

    link, (_, chunk) = asyncio.run(_link_against(handler, requests=2))
    assert connections == [["hello", "frame", "act"], ["hello", "act"]]
    assert chunk.message["req"] == 2 and link.connects == 1

"""``task=serve``: the policy server for robots (``decovln.serve``; options: the ``serve`` group).

``python -m decovln task=serve policy=vlm memory=amr`` serves the configured policy and memory on
``ws://serve.host:serve.port`` (``GET /health`` on the same port) until interrupted (Ctrl-C) or
terminated (SIGTERM): then every session is closed and every robot told the server is going away
(websocket close 1001), so that robots know at once.
"""

from __future__ import annotations

import asyncio
import signal

from omegaconf import DictConfig

from decovln.core.tasks import TASKS, RunContext
from decovln.serve.assemble import build_engine
from decovln.serve.server import TRANSPORT_SLACK, PolicyServer, ServerOptions


@TASKS.register("serve")
def serve_stage(cfg: DictConfig, ctx: RunContext) -> None:
    options = ServerOptions.from_config(cfg.serve)
    engine, metadata = build_engine(cfg, ctx)
    server = PolicyServer(engine, options, metadata)

    async def run() -> None:
        await server.start()
        print(f"serving policy={metadata['policy']} memory={metadata['memory']} on {server.url} "
              f"(health: http://{options.host}:{server.port}/health); Ctrl-C stops", flush=True)
        print(f"memory: sessions within serve.max_bytes={options.max_bytes / 2**20:.0f} MiB; the transport buffers "
              f"at most {options.transport_bytes / 2**20:.0f} MiB more ((serve.max_sessions + serve.max_pending) x "
              f"serve.transport_queue x {TRANSPORT_SLACK} x serve.max_message_bytes)", flush=True)
        terminated = asyncio.Event()
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, terminated.set)
        try:
            await terminated.wait()
            print(f"SIGTERM: closing {len(server.sessions)} sessions; their robots are told the server is going "
                  "away", flush=True)
        finally:
            await server.stop()

    try:
        asyncio.run(run())
    except KeyboardInterrupt:
        print("server stopped")

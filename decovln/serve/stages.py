"""The deployment's stages, ``task=serve`` and ``task=robot``, registered in ``TASKS`` like the
pipeline's (``decovln.pipeline.stages``; ``decovln.run`` imports both).

``task=serve``: the policy server for robots (``decovln.serve``; options: the ``serve`` group).

``python -m decovln task=serve policy=vlm memory=amr`` serves the configured policy and memory on
``ws://serve.host:serve.port`` (``GET /health`` on the same port) until interrupted (Ctrl-C) or
terminated (SIGTERM): then every session is closed and every robot told the server is going away
(websocket close 1001), so that robots know at once.

``task=robot``: the houses simulator as a robot streaming to a policy server (options: ``robot``).

``robot.server=ws://HOST:PORT`` drives episodes of ``robot.split`` against a running ``task=serve``;
``robot.server=inprocess`` starts the configured policy server in this process first (a one-command
demo). Writes per-episode JSONL and a top-down map with the continuous trajectory of every episode
under ``<run dir>/episodes/``, and prints the waiting ratio, latency split and SR / SPL. A server
that stays away for ``robot.reconnect_timeout_s`` ends the run after the episode it left: that
episode is recorded as ``server_lost`` (not scored), the table printed, and the stage raises
``ServerLost`` (exit status 3, the message naming the server).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.geometry import position_to_xy
from decovln.core.interfaces import SIMULATORS, Simulator
from decovln.core.metrics import MetricsWriter
from decovln.core.progress import print_table
from decovln.core.types import Episode
from decovln.pipeline.graph.episodes import for_split
from decovln.pipeline.tasks import TASKS, RunContext
from decovln.pipeline.visualize import plot_topdown
from decovln.serve.assemble import build_engine
from decovln.serve.client import LinkOptions, ServerLost
from decovln.serve.report import LATENCY_COLUMNS, SUMMARY_COLUMNS, latency_row, summary_row
from decovln.serve.robot import RobotEpisode, RobotOptions, run_robot
from decovln.serve.server import TRANSPORT_SLACK, PolicyServer, ServerOptions, ServerThread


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


@TASKS.register("robot")
def robot_stage(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    opts = cfg.robot
    episodes = for_split(cfg, ctx, opts.split)
    first, count = int(opts.episode_index), int(opts.num_episodes)
    if not 0 <= first < len(episodes) or count < 1:
        raise ValueError(f"robot.episode_index={first}, robot.num_episodes={count}: split {opts.split} has "
                         f"{len(episodes)} episodes")
    episodes = episodes[first: first + count]
    instruction = None
    if opts.instruction_wav is not None:
        from decovln.serve.voice import transcribe

        instruction = transcribe(opts.instruction_wav)
        print(f"instruction heard in {opts.instruction_wav}: {instruction!r}")
    options = RobotOptions.from_config(opts)
    sim = SIMULATORS.build(cfg.simulator)
    out = ctx.run_dir / "episodes"
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack, MetricsWriter(ctx.run_dir / "robot.jsonl") as writer:
        url = str(opts.server)
        if url == "inprocess":
            engine, metadata = build_engine(cfg, ctx)
            url = stack.enter_context(ServerThread(engine, ServerOptions.from_config(cfg.serve, port=0), metadata)).url
        link = LinkOptions(url, token=opts.token, max_outbox_frames=int(opts.max_outbox_frames),
                           backoff_initial_s=float(opts.backoff_initial_s), backoff_max_s=float(opts.backoff_max_s),
                           reconnect_timeout_s=float(opts.reconnect_timeout_s))

        def done(result: RobotEpisode) -> None:
            writer.write(result.episode_id, result.record())
            _map(sim, result, next(e for e in episodes if e.episode_id == result.episode_id), out)
            ended = (f"LOST ITS SERVER (not scored): {result.lost}" if result.server_lost else
                     f"SR={result.metrics['sr']:.0f} NE={result.metrics['ne']:.2f} m"
                     f"{', time limit' if result.outcome == 'time_limit' else ''}")
            print(f"episode {result.episode_id}: {ended}, waiting {result.waiting_ratio:.1%}, "
                  f"{len(result.decisions)} decisions, frames dropped {result.frames_dropped} of {result.frames_taken}"
                  f"{f', {result.reconnects} reconnects' if result.reconnects else ''}", flush=True)

        results = asyncio.run(run_robot(
            sim, episodes, link, options, delay_s=float(opts.delay_ms) / 1e3, jitter_s=float(opts.jitter_ms) / 1e3,
            hfov=float(cfg.simulator.hfov), forward_step=sim.forward_step,
            turn_angle=sim.turn_angle, instruction=instruction, on_result=done))
    sim.close()
    served = next((r.served_by for r in results if r.served_by), "a server that never welcomed the robot")
    label = f"{served}, {options.execution}, request_at={options.request_at}"
    print_table(f"robot: {label}, {len(results)} episodes of {opts.split}", SUMMARY_COLUMNS, [summary_row(results)])
    print_table("decision latency (ms)", LATENCY_COLUMNS, [["p50 / p95", *latency_row(results)]])
    print(f"maps and robot.jsonl in {ctx.run_dir}")
    scored = [r for r in results if not r.server_lost]
    if scored:
        ctx.logger.log_metrics({"robot/waiting_ratio": float(np.mean([r.waiting_ratio for r in scored])),
                                "robot/sr": float(np.mean([r.metrics["sr"] for r in scored])),
                                "robot/spl": float(np.mean([r.metrics["spl"] for r in scored]))})
    if results[-1].server_lost:
        raise ServerLost(f"{results[-1].lost} ({len(results) - 1} of {len(episodes)} episodes ran to their end)")
    return {"results": results}


def _map(sim: Simulator, result: RobotEpisode, episode: Episode, out: Path) -> None:
    semantics = sim.load_scene(episode.scene_id)
    reference = np.array([position_to_xy(p) for p in episode.reference_path])
    path = out / f"{result.episode_id.replace('/', '_')}.png"
    plot_topdown(semantics, path, reference_path=reference, trajectory=result.trajectory,
                 occupancy=sim.navigation_map(),
                 title=f"{result.episode_id}  SR={result.metrics['sr']:.0f} NE={result.metrics['ne']:.2f} m  "
                       f"waiting {result.waiting_ratio:.0%}")

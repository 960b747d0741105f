"""Deployment on loopback: decoupled streaming against stop-and-go, under injected network delay.

    python benchmarks/bench_serve.py [--seconds 15] [--episodes 4] [--delays 0,50,200] [--jitter 0.2]
                                     [--vlm policy.packing=false] [--no-expert] [--request-lead 1.5]

Two tables, every row on the same episodes (smoke-scale houses, 64 px frames):

1. The small ``vlm`` policy (``conf/sizes/vlm/small.yaml``) with AMR memory over the small
   ``tiny_clip`` encoder, both freshly initialised (no trained artifact is needed: the cost of a
   decision does not depend on the weights), in real time for ``--seconds`` simulated seconds per row:
   waiting ratio (share of time the base stands still waiting for a chunk), decision latency p50 / p95
   split into network (round trip minus server time), queueing, encoding (frames still to observe),
   memory selection and generation, bytes per frame and dropped frames. Stop-and-go (``request_at=0``:
   ask at rest, wait, execute) and decoupled streaming (``request_at=0.5``) at each one-way delay
   (``--delays`` ms, uniform jitter of ``--jitter`` times the delay) of a loopback proxy, each with
   the server encoding frames between acts (``serve.prepare``, the default) and without.
2. The ``expert`` policy (it stops, so SR / SPL mean something) at ``--time-scale`` simulated seconds
   per wall second: the core's discrete loop (teleporting steps) against the robot executing each
   chunk action by action and as one pose, stop-and-go and streaming.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from decovln.core.interfaces import ENCODERS, EXPERTS, POLICIES, SIMULATORS
from decovln.core.progress import print_table
from decovln.core.rollout import rollout
from decovln.pipeline.builders import memory_factory
from decovln.pipeline.config import register_configs, resolved_dict
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.serve.client import LinkOptions
from decovln.serve.engine import PolicyEngine
from decovln.serve.report import LATENCY_COLUMNS, SUMMARY_COLUMNS, latency_row, summary_row
from decovln.serve.robot import RobotOptions, run_robot
from decovln.serve.server import ServerOptions, ServerThread

REPO = Path(__file__).resolve().parent.parent
RUNS = REPO / "runs" / "bench_serve"
MODES = {"stop-and-go": 0.0, "streaming": 0.5}


def compose_config(overrides: list[str]):
    register_configs()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=[f"paths.runs={RUNS}", *overrides])


def robot_rows(sim, episodes, engine, metadata, options_for, delays_ms, jitter) -> tuple[list, list]:
    """Per delay and mode, the server with ``serve.prepare`` (frames encoded between acts) and without."""
    summary, latency = [], []
    for delay in delays_ms:
        for mode, request_at in MODES.items():
            for prepare in (True, False):
                with ServerThread(engine, ServerOptions(port=0, prepare=prepare), metadata) as server:
                    start = time.perf_counter()
                    results = asyncio.run(run_robot(sim, episodes, LinkOptions(server.url), options_for(request_at),
                                                    delay_s=delay / 1e3, jitter_s=jitter * delay / 1e3))
                label = f"{mode}, {delay:g} ms{'' if prepare else ', serve.prepare=false'}"
                summary.append([label, *summary_row(results)])
                latency.append([label, *latency_row(results)])
                print(f"  {label}: {time.perf_counter() - start:.0f} s wall", flush=True)
    return summary, latency


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=15.0, help="simulated seconds per vlm row (real time)")
    parser.add_argument("--episodes", type=int, default=4, help="expert episodes (table 2)")
    parser.add_argument("--delays", default="0,50,200", help="one-way delays in ms")
    parser.add_argument("--jitter", type=float, default=0.2, help="uniform jitter as a share of the delay")
    parser.add_argument("--time-scale", type=float, default=8.0, help="simulated s per wall s in table 2")
    parser.add_argument("--vlm", nargs="*", default=[], help="overrides of the small vlm, e.g. policy.packing=false")
    parser.add_argument("--no-expert", action="store_true", help="table 1 only")
    parser.add_argument("--request-lead", type=float, default=RobotOptions.request_lead,
                        help="streaming asks no later than this many round trips before a chunk's end (0: request_at alone)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    delays = [float(d) for d in args.delays.split(",")]
    cfg = compose_config(["scale=smoke", "logger=none", "simulator.resolution=64"])
    small = compose_config(["scale=small", "policy=vlm", "policy.device=cpu", "policy.vision_init=null", *args.vlm])
    ctx = RunContext(RUNS / "run", Path(cfg.paths.cache), NoLogger())
    episodes = episodes_for(cfg, ctx, "val_unseen")
    sim = SIMULATORS.build(cfg.simulator)
    forward_step, turn_angle = float(cfg.simulator.forward_step), float(cfg.simulator.turn_angle)
    corpus = [e.instruction.instruction_text for e in episodes_for(cfg, ctx, "train")]

    encoder = ENCODERS.build(small.encoder)
    encoder.prepare(corpus)
    vlm = POLICIES.build(small.policy, corpus=corpus)
    engine = PolicyEngine(vlm, memory_factory(resolved_dict(cfg.memory)), encoder)
    meta = {"policy": f"vlm (small, untrained{', packed' if small.policy.get('packing') else ''})", "memory": cfg.memory.name}
    print(f"table 1: vlm small + {cfg.memory.name}, {args.seconds:g} s per row, real time", flush=True)
    summary, latency = robot_rows(sim, episodes[:1], engine, meta,
                                  lambda r: RobotOptions(request_at=r, request_lead=args.request_lead, max_time_s=args.seconds), delays, args.jitter)
    print_table(f"vlm (small) + {cfg.memory.name}: waiting and traffic, episode {episodes[0].episode_id}, "
                f"{args.seconds:g} s each, real time", ["mode, one-way delay", *SUMMARY_COLUMNS], summary)
    print_table("vlm (small): decision latency p50 / p95 (ms)", ["mode, one-way delay", *LATENCY_COLUMNS[1:]], latency)
    if args.no_expert:
        sim.close()
        return

    chosen = episodes[: args.episodes]
    expert_cfg = resolved_dict(cfg.expert)
    make_memory = memory_factory({"name": "recent", "k": 8})
    print(f"table 2: expert, {len(chosen)} episodes, time scale {args.time_scale:g}", flush=True)
    discrete = rollout([sim], chosen, POLICIES.build({"name": "expert"}), make_memory, expert=EXPERTS.build(expert_cfg))
    rows = [["core discrete loop (teleporting steps)", f"{np.mean([r.metrics['sr'] for r in discrete]):.2f}",
             f"{np.mean([r.metrics['spl'] for r in discrete]):.2f}", f"{np.mean([r.metrics['ne'] for r in discrete]):.2f}",
             "-", "-", str(sum(r.decisions for r in discrete))]]
    for execution in ("actions", "pose"):
        for mode, request_at in MODES.items():
            engine = PolicyEngine(POLICIES.build({"name": "expert"}), make_memory, expert=EXPERTS.build(expert_cfg),
                                  make_simulator=lambda: SIMULATORS.build({**resolved_dict(cfg.simulator),
                                                                           "render_observations": False}))
            options = RobotOptions(request_at=request_at, request_lead=args.request_lead, execution=execution,
                                   time_scale=args.time_scale)
            with ServerThread(engine, ServerOptions(port=0), {"policy": "expert", "memory": "recent"}) as server:
                results = asyncio.run(run_robot(sim, chosen, LinkOptions(server.url), options,
                                                forward_step=forward_step, turn_angle=turn_angle))
            cell = dict(zip(SUMMARY_COLUMNS, summary_row(results)))
            rows.append([f"robot, {execution}, {mode}", cell["SR"], cell["SPL"],
                         f"{np.mean([r.metrics['ne'] for r in results]):.2f}",
                         *(cell[c] for c in ("waiting ratio", "episode s (sim / wall)", "decisions"))])
            print(f"  {rows[-1][0]}: done", flush=True)
    print_table(f"expert on {len(chosen)} val_unseen episodes (robot at {args.time_scale:g}x real time)",
                ["loop", "SR", "SPL", "NE m", "waiting ratio", "episode s (sim / wall)", "decisions"], rows)
    sim.close()


if __name__ == "__main__":
    main()

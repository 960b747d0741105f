"""Four robots against one server, alone and beside a hostile client holding 16 connections that never
say hello, reopened as soon as the server closes them (issue 62): every robot gets its session within
``SESSION_WAIT_S``, no session is dropped, and each episode ends as it does without the flood. The
short variant of ``benchmarks/soak_serve.py`` (ten minutes, with per-minute figures): the smoke
``val_unseen`` episodes cut to their first 2 m with a goal radius of 1 m (so a robot must drive at
least 1 m and stop near the goal to succeed), at 8x real time."""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import replace
from pathlib import Path

from decovln.core.interfaces import SIMULATORS
from decovln.core.types import Episode, Goal
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph.episodes import for_split
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.serve.client import LinkOptions
from decovln.serve.flood import Flood
from decovln.serve.robot import RobotEpisode, RobotOptions, drive
from decovln.serve.server import ServerOptions, ServerThread
from tests.serve.conftest import METADATA, expert_engine
from tests.serve.test_limits import wait_for

ROBOTS = 4
FLOOD = 16
TIME_SCALE = 8  # simulated seconds per wall second: 10 frames per simulated second, 80 per wall second
CUT = 8  # the expert's first 8 steps of 25 cm
GOAL_RADIUS_M = 1.0
SESSION_WAIT_S = 15.0  # wall seconds from a robot's start to its first chunk, at the most (a time bound, not a speed)


def _cut(episode: Episode) -> Episode:
    """The episode up to the expert's ``CUT``-th step, whose position becomes the goal (radius ``GOAL_RADIUS_M``)."""
    dense = episode.info["gt_locations"][:CUT + 1]
    return replace(episode, goals=[Goal(dense[-1], GOAL_RADIUS_M)], reference_path=dense[::CUT // 2],
                   info={**episode.info, "gt_locations": dense})


def _fleet(cfg, url: str, episodes) -> list[RobotEpisode]:
    """One robot per episode, all at once, each on its own simulator."""
    sims = [SIMULATORS.build(resolved_dict(cfg.simulator)) for _ in episodes]
    options = RobotOptions(time_scale=TIME_SCALE, watchdog_s=TIME_SCALE * 1.0)
    step, turn = float(cfg.simulator.forward_step), float(cfg.simulator.turn_angle)

    async def run() -> list[RobotEpisode]:
        return list(await asyncio.gather(*(drive(sim, episode, LinkOptions(url), options, forward_step=step,
                                                 turn_angle=turn) for sim, episode in zip(sims, episodes))))

    try:
        return asyncio.run(run())
    finally:
        for sim in sims:
            sim.close()


def test_four_robots_beside_a_flood_of_hello_less_connections_finish_as_without_it(make_cfg, smoke_cache):
    cfg = make_cfg(f"paths.cache={smoke_cache}")
    ctx = RunContext(Path(cfg.paths.runs) / "run", smoke_cache, NoLogger())
    episodes = [_cut(e) for e in for_split(cfg, ctx, "val_unseen")[:ROBOTS]]
    ended = {}
    for flooded in (False, True):
        with ServerThread(expert_engine(cfg), ServerOptions(port=0), METADATA) as server, \
                contextlib.ExitStack() as stack:
            flood = stack.enter_context(Flood(server.url, FLOOD)) if flooded else None
            if flood is not None:  # the flood holds its connections before the robots come
                wait_for(lambda: server.call(lambda: len(server.server._pending)) == FLOOD)
            results = _fleet(cfg, server.url, episodes)
            # a robot returns once its bye is sent; the server may count it a moment later
            wait_for(lambda: server.call(lambda: server.server.counts["sessions_bye"]) >= ROBOTS)
            counts = server.call(lambda: dict(server.server.counts))
        for result in results:
            assert result.outcome == "stop" and result.reconnects == 0 and result.new_sessions == 0, result
            assert result.decisions[0]["at"] - result.started_at <= SESSION_WAIT_S, result
        assert counts["sessions_opened"] == counts["sessions_bye"] == ROBOTS  # none evicted, none closed idle
        if flood is not None:  # it flooded all along: robots pushed its connections out, and it reopened them
            assert counts["pending_evicted"] >= 1 and flood.counts["opened"] > FLOOD, (counts, flood.counts)
        ended[flooded] = [(r.episode_id, r.metrics["sr"]) for r in results]
    assert ended[True] == ended[False] and all(sr == 1.0 for _, sr in ended[False]), ended

"""Houses env throughput: RGB-D steps/s in one process and in two (AsyncVectorEnv), field builds.

    python benchmarks/bench_env.py [--resolution 64] [--steps 3000]

Actions are random MOVE_FORWARD / TURN_LEFT / TURN_RIGHT (no STOP, so episodes run to max_steps
and autoreset, a new random episode with its goal field, is included). Goals: >= 1000 steps/s in
one process and about x1.9 with two worker processes.
"""

from __future__ import annotations

import argparse
import functools
import time

import gymnasium as gym
import numpy as np

from decovln.core.progress import print_table
from decovln.plugins.simulators.houses.env import HousesEnv


def single(factory, steps: int) -> float:
    env = factory()
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(1, 4, size=steps)
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t)
    env.close()
    return rate


def vectorised(factory, steps: int, workers: int) -> float:
    vec = gym.vector.AsyncVectorEnv([factory] * workers)
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    batches = steps // workers
    actions = rng.integers(1, 4, size=(batches, workers))
    t = time.perf_counter()
    for a in actions:
        vec.step(a)
    rate = batches * workers / (time.perf_counter() - t)
    vec.close()
    return rate


def render_and_fields(factory, frames: int) -> tuple[float, float, int, float]:
    env = factory()
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    poses = [(env.sample_navigable_point(rng), float(rng.uniform(-np.pi, np.pi))) for _ in range(frames)]
    t = time.perf_counter()
    for p, h in poses:
        env.renderer.render(p, h)
    render_ms = (time.perf_counter() - t) / frames * 1e3
    grid = env.grid
    goals = [env.sample_navigable_point(rng) + 1e-3 * k for k in range(20)]
    t = time.perf_counter()
    for g in goals:
        grid.goal_field(g)
    field_ms = (time.perf_counter() - t) / len(goals) * 1e3
    t = time.perf_counter()
    for _ in range(2000):
        env.geodesic_distance(poses[0][0], goals[0])
    lookup_us = (time.perf_counter() - t) / 2000 * 1e6
    cells = grid.shape[0] * grid.shape[1]
    env.close()
    return render_ms, field_ms, cells, lookup_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    factory = functools.partial(HousesEnv, resolution=args.resolution, num_train_scenes=4, num_val_unseen_scenes=0)
    one = single(factory, args.steps)
    two = vectorised(factory, args.steps, 2)
    render_ms, field_ms, cells, lookup_us = render_and_fields(factory, 500)
    print_table(
        f"houses env, RGB-D {args.resolution}x{args.resolution}",
        ["measure", "value", "goal"],
        [
            ["steps/s, 1 process", round(one, 1), ">= 1000"],
            ["steps/s, 2 processes (AsyncVectorEnv)", round(two, 1), ""],
            ["speed-up 2 vs 1", round(two / one, 2), "~1.9"],
            ["render ms / frame", round(render_ms, 3), "~1"],
            [f"geodesic field build ms ({cells} cells)", round(field_ms, 2), ""],
            ["geodesic lookup us", round(lookup_us, 2), ""],
        ],
    )


if __name__ == "__main__":
    main()

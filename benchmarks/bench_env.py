"""Houses env throughput, the current renderer beside a previous one, in one run.

    python benchmarks/bench_env.py [--resolution 64] [--steps 3000] [--previous 1a6e919] [--repeats 3]

For each renderer (this checkout's, and ``render.py`` as it was at git revision ``--previous``,
loaded from ``git show``; the column is left out where git or the revision is missing):

- steps/s in one process: random MOVE_FORWARD / TURN_LEFT / TURN_RIGHT (no STOP, so episodes run to
  ``max_steps`` and the reset of a new random episode with its goal field is included);
- steps/s summed over two independent processes, the way ``run_rollouts`` workers collect demos and
  evaluate (each takes whole episodes), and through ``gymnasium``'s ``AsyncVectorEnv`` with two
  workers, which steps both in lockstep;
- ms per rendered frame at random poses (RGB-D, no segmentation) and with segmentation;
- and once, since no renderer takes part: a goal field's build time and a geodesic lookup's.

Every figure is the median of ``--repeats`` runs, the renderers interleaved. Goals (issue #15):
>= 1000 steps/s in one process, about x1.9 with two processes.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import multiprocessing as mp
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from decovln.core.progress import print_table
from decovln.plugins.simulators.houses.env import HousesEnv

RENDER_PY = "decovln/plugins/simulators/houses/render.py"
ROOT = Path(__file__).resolve().parents[1]


def previous_renderer(rev: str, folder: Path) -> Path | None:
    """``render.py`` at ``rev`` written into ``folder``; None (with a note) if git cannot give it."""
    try:
        text = subprocess.run(["git", "show", f"{rev}:{RENDER_PY}"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError) as err:
        print(f"previous renderer: git show {rev}:{RENDER_PY} failed ({err}); its column is left out")
        return None
    path = folder / f"render_{rev}.py"
    path.write_text(text)
    return path


def make_env(resolution: int, renderer_file: str | None = None) -> HousesEnv:
    """A four-house env; with ``renderer_file``, its ``HouseRenderer`` replaces the current one."""
    env = HousesEnv(resolution=resolution, num_train_scenes=4, num_val_unseen_scenes=0)
    if renderer_file:
        spec = importlib.util.spec_from_file_location(Path(renderer_file).stem, renderer_file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        current = env.renderer
        env.renderer = module.HouseRenderer(resolution, np.degrees(2 * current.half_fov), current.camera_height,
                                            max_depth=current.far, near=current.near)
        current.close()
    return env


def steps_per_second(factory, steps: int) -> float:
    env = factory()
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(1, 4, size=steps)
    t = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(int(a))
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t)
    env.close()
    return rate


def _worker(factory, steps: int, start, queue) -> None:
    start.wait()
    queue.put(steps_per_second(factory, steps))


def two_processes(factory, steps: int) -> float:
    """Summed rate of two spawned processes stepping their own env at the same time."""
    ctx = mp.get_context("spawn")
    start, queue = ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(factory, steps, start, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    start.set()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def lockstep(factory, steps: int) -> float:
    vec = gym.vector.AsyncVectorEnv([factory] * 2, shared_memory=True)
    vec.reset(seed=0)
    actions = np.random.default_rng(0).integers(1, 4, size=(steps // 2, 2))
    t = time.perf_counter()
    for a in actions:
        vec.step(a)
    rate = actions.size / (time.perf_counter() - t)
    vec.close()
    return rate


def frame_ms(factory, frames: int, segmentation: bool) -> float:
    env = factory()
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    poses = [(env.sample_navigable_point(rng), float(rng.uniform(-np.pi, np.pi))) for _ in range(frames)]
    t = time.perf_counter()
    for p, h in poses:
        env.renderer.render(p, h, segmentation=segmentation)
    ms = (time.perf_counter() - t) / frames * 1e3
    env.close()
    return ms


def geodesic_costs(resolution: int) -> tuple[float, float, int]:
    """``(ms per goal-field build, us per geodesic lookup, grid cells)`` in the first house."""
    env = make_env(resolution)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    grid, start = env.grid, env.sample_navigable_point(rng)
    goals = [env.sample_navigable_point(rng) + 1e-3 * k for k in range(20)]
    t = time.perf_counter()
    for g in goals:
        grid.goal_field(g)
    field_ms = (time.perf_counter() - t) / len(goals) * 1e3
    t = time.perf_counter()
    for _ in range(2000):
        env.geodesic_distance(start, goals[0])
    lookup_us = (time.perf_counter() - t) / 2000 * 1e6
    cells = grid.shape[0] * grid.shape[1]
    env.close()
    return field_ms, lookup_us, cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--previous", default="1a6e919", help="git revision of the previous renderer")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        renderers = {"current": None}
        old = previous_renderer(args.previous, Path(tmp))
        if old is not None:
            renderers = {f"previous ({args.previous})": str(old), **renderers}
        measures = {
            "steps/s, 1 process": lambda f: steps_per_second(f, args.steps),
            "steps/s, 2 processes (episode workers)": lambda f: two_processes(f, args.steps),
            "steps/s, 2 in lockstep (AsyncVectorEnv)": lambda f: lockstep(f, args.steps),
            "render ms / frame, RGB-D": lambda f: frame_ms(f, 500, False),
            "render ms / frame, RGB-D + segmentation": lambda f: frame_ms(f, 500, True),
        }
        runs: dict[tuple[str, str], list[float]] = {}
        for _ in range(args.repeats):
            for measure, fn in measures.items():
                for name, path in renderers.items():
                    factory = functools.partial(make_env, args.resolution, path)
                    runs.setdefault((measure, name), []).append(fn(factory))
    value = {k: float(np.median(v)) for k, v in runs.items()}
    names = list(renderers)
    rows = [[m, *(round(value[(m, n)], 2) for n in names)] for m in measures]
    for label, measure in (("speed-up, 2 episode workers", "steps/s, 2 processes (episode workers)"),
                           ("speed-up, 2 in lockstep", "steps/s, 2 in lockstep (AsyncVectorEnv)")):
        rows.append([label, *(round(value[(measure, n)] / value[("steps/s, 1 process", n)], 2) for n in names)])
    if len(names) == 2:
        rows.append(["steps/s, 1 process: current / previous", "",
                     round(value[("steps/s, 1 process", names[1])] / value[("steps/s, 1 process", names[0])], 2)])
    print_table(f"houses env, {args.resolution}x{args.resolution}, median of {args.repeats} "
                f"({sys.platform}, goals: >= 1000 steps/s, x1.9 with 2 processes)", ["measure", *names], rows)
    field_ms, lookup_us, cells = geodesic_costs(args.resolution)
    print_table("geodesic queries (no rendering)", ["measure", "value"],
                [[f"goal field build ms ({cells} cells)", round(field_ms, 2)], ["geodesic lookup us", round(lookup_us, 2)]])


if __name__ == "__main__":
    main()

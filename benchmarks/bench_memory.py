"""Memory strategies: per-decision cost and bytes held against the episode length, and training's replay.

A decision = the 4 ``observe`` calls of one action chunk + one ``select``. Frames carry random
unit-norm embeddings (``--dim``) and random depth maps (``--res``), as the loop would pass them.
Prints one table per measure plus the goal ratios (amr_streaming vs voxel; amr_streaming 400 vs 50),
then the replay of one episode with a selection at every step (how the stream-packed SFT reads a
demo): observe-and-select frame by frame beside the strategy's own ``replay``, side by side.
``--store`` replays a recorded demo store (e.g. a main job's ``<cache>/demos/<hash>``) both ways
at every expert step, as the packed SFT does (a random instruction embedding), and counts the
selections that differ (the strategy's ``replay`` must return exactly the frame-by-frame ones).

    python benchmarks/bench_memory.py [--lengths 50 100 200 400 1000] [--repeats 30] [--store DIR]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable

import numpy as np
import torch

from decovln.core.interfaces import MEMORY, MemoryStrategy
from decovln.core.progress import print_table, track
from decovln.core.types import FrameRecord, MemorySelection

STRATEGIES = ["uniform", "recent", "voxel", "amr", "amr_streaming"]
CHUNK = 4


def frames(n: int, dim: int, res: int, seed: int = 0) -> list[FrameRecord]:
    rng = np.random.default_rng(seed)
    emb = rng.normal(size=(n, dim)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    depth = rng.uniform(0.3, 8.0, size=(n, res, res, 1)).astype(np.float32)
    rgb = np.zeros((res, res, 3), np.uint8)
    xy = np.cumsum(rng.normal(scale=0.2, size=(n, 2)), axis=0)
    return [FrameRecord(t, rgb, depth[t], (float(xy[t, 0]), float(xy[t, 1]), 0.1 * t), emb[t]) for t in range(n)]


def measure(name: str, stream: list[FrameRecord], instruction: torch.Tensor, repeats: int) -> dict[str, float]:
    memory = MEMORY.build({"name": name})
    memory.reset(instruction)
    observe_times = []
    for record in stream:
        start = time.perf_counter()
        memory.observe(record)
        observe_times.append(time.perf_counter() - start)
    select_times = []
    for _ in range(repeats):
        start = time.perf_counter()
        memory.select()
        select_times.append(time.perf_counter() - start)
    observe = float(np.median(observe_times[-min(len(observe_times), 50):]))
    select = float(np.median(select_times))
    return {"observe_us": 1e6 * observe, "select_us": 1e6 * select, "decision_us": 1e6 * (select + CHUNK * observe),
            "bytes": float(memory.nbytes)}


def timed_replay(name: str, instruction: torch.Tensor, frames: list[FrameRecord], steps: Iterable[int],
                 own: bool) -> tuple[dict[int, MemorySelection], float]:
    """A fresh strategy's selections at ``steps`` and the seconds they took: its own ``replay``
    (``own``) or the interface's frame-by-frame one."""
    memory = MEMORY.build({"name": name})
    memory.reset(instruction)
    start = time.perf_counter()
    out = memory.replay(frames, steps) if own else MemoryStrategy.replay(memory, frames, steps)
    return out, time.perf_counter() - start


def replay_ms(name: str, stream: list[FrameRecord], instruction: torch.Tensor, own: bool, repeats: int = 3) -> float:
    """Milliseconds (best of ``repeats``) to replay ``stream`` with a selection after every frame."""
    return 1e3 * min(timed_replay(name, instruction, stream, range(len(stream)), own)[1] for _ in range(repeats))


def replay_store(root: str, name: str) -> None:
    """Replay every episode of the demo store at ``root`` both ways; print the times and differences."""
    from decovln.pipeline.graph.demos import EpisodeStore, expert_steps

    store = EpisodeStore(root)
    seconds, steps_total, differ = {False: 0.0, True: 0.0}, 0, 0  # own replay?
    for e in track(range(len(store)), f"replay {name}", unit="episode"):
        episode = store.load(e)
        steps = expert_steps(episode, 1, CHUNK)
        if not steps:
            continue
        frames = [episode.frame(t) for t in range(max(steps) + 1)]
        instruction = torch.nn.functional.normalize(torch.randn(frames[0].embedding.shape[0]), dim=0)
        got = {}
        for own in seconds:
            got[own], took = timed_replay(name, instruction, frames, steps, own)
            seconds[own] += took
        steps_total += len(steps)
        differ += sum(got[True][t].indices != got[False][t].indices for t in steps)
    print_table(f"{name}: replay of {len(store)} recorded episodes, a selection at every expert step",
                ["selections", "frame by frame, s", "replay, s", "ratio", "selections that differ"],
                [[f"{steps_total:,}", f"{seconds[False]:.1f}", f"{seconds[True]:.1f}",
                  f"{seconds[False] / max(seconds[True], 1e-9):.1f}x", str(differ)]])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[50, 100, 200, 400, 1000])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--dim", type=int, default=128)
    parser.add_argument("--res", type=int, default=64)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--store", help="a recorded demo store to replay both ways (see above)")
    parser.add_argument("--store-memory", default="amr", help="the strategy --store replays with")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.store:
        replay_store(args.store, args.store_memory)
        return
    instruction = torch.nn.functional.normalize(torch.randn(args.dim), dim=0)
    stream = frames(max(args.lengths), args.dim, args.res)
    results = {(name, n): measure(name, stream[:n], instruction, args.repeats) for name in STRATEGIES for n in args.lengths}
    header = ["strategy", *[f"{n} frames" for n in args.lengths]]
    for key, title in [("decision_us", "per decision (4 observe + select), µs"), ("select_us", "select, µs"),
                       ("observe_us", "observe, µs per frame"), ("bytes", "bytes held")]:
        fmt = (lambda v: f"{int(v):,}") if key == "bytes" else (lambda v: f"{v:.1f}")
        print_table(title, header, [[name, *[fmt(results[name, n][key]) for n in args.lengths]] for name in STRATEGIES])
    ratio_rows = []
    for n in args.lengths:
        v, s = results["voxel", n]["decision_us"], results["amr_streaming", n]["decision_us"]
        ratio_rows.append([f"{n} frames", f"{v / s:.1f}x"])
    print_table("voxel / amr_streaming per decision (goal >= 10x)", ["length", "ratio"], ratio_rows)
    rows = []
    for name in STRATEGIES:
        cells = []
        for n in args.lengths:
            step, own = replay_ms(name, stream[:n], instruction, False), replay_ms(name, stream[:n], instruction, True)
            cells.append(f"{step:.1f} / {own:.1f} ({step / own:.1f}x)")
        rows.append([name, *cells])
    print_table("replay, a selection at every step: frame by frame / the strategy's replay, ms", header, rows)
    if 50 in args.lengths and 400 in args.lengths:
        flat = results["amr_streaming", 400]["decision_us"] / results["amr_streaming", 50]["decision_us"]
        print_table("amr_streaming flatness (goal <= 1.2x)", ["measure", "400 / 50 frames"], [["per decision", f"{flat:.2f}x"]])


if __name__ == "__main__":
    main()

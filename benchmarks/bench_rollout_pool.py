"""What a rollout phase pays to start its workers: a fresh pool per phase beside one reused pool.

A job runs many rollout phases (each evaluation, the weight selection's two, every correction
round), each a ``run_rollouts`` call. Before the pool outlived a call, each phase spawned its
workers, which imported torch, transformers and decovln again. This runs ``--phases`` calls of
``--episodes`` short episodes each (``policy=forward``, smoke scale, two workers), once with
``parallel.shutdown()`` before every call (a fresh pool per phase, as before) and once with the pool
kept, the two modes interleaved over ``--repeats``; it prints the median seconds of the first phase
and of the later ones, and the start cost a kept pool saves per phase.

    python benchmarks/bench_rollout_pool.py [--phases 5] [--episodes 8] [--repeats 3] [--runs /tmp/bench-pool]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from decovln.core.progress import print_table
from decovln.pipeline import parallel
from decovln.pipeline.config import register_configs
from decovln.pipeline.graph.episodes import for_split as episodes_for
from decovln.pipeline.graph.eval import rollout_job as evaluation_job
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
MODES = ("fresh pool per phase", "one pool, reused")


def phase_times(job, episodes, phases: int, reuse: bool) -> list[float]:
    """Seconds of each of ``phases`` rollout calls; without ``reuse`` each call starts a new pool."""
    parallel.shutdown()
    times = []
    for _ in range(phases):
        if not reuse:
            parallel.shutdown()
        start = time.perf_counter()
        parallel.run_rollouts(job, episodes, num_workers=2, batch_episodes=1)
        times.append(time.perf_counter() - start)
    parallel.shutdown()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--runs", default="/tmp/bench-pool")
    args = parser.parse_args()

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            f"paths.runs={args.runs}", "scale=smoke", "logger=none", "policy=forward", "memory=recent"])
    ctx = RunContext(Path(args.runs) / "run", Path(cfg.paths.cache), NoLogger())
    episodes = episodes_for(cfg, ctx, "val_unseen")[:args.episodes]
    job = evaluation_job(cfg, ctx, step_limit=40)

    runs: dict[str, list[list[float]]] = {mode: [] for mode in MODES}
    for _ in range(args.repeats):
        for mode in MODES:
            runs[mode].append(phase_times(job, episodes, args.phases, reuse=mode == MODES[1]))
    first = {mode: statistics.median(t[0] for t in runs[mode]) for mode in MODES}
    later = {mode: statistics.median(x for t in runs[mode] for x in t[1:]) for mode in MODES}
    rows = [[mode, f"{first[mode]:.2f}", f"{later[mode]:.2f}", f"{sum(first[mode] if i == 0 else later[mode] for i in range(args.phases)):.1f}"]
            for mode in MODES]
    print_table(f"{args.phases} phases of {len(episodes)} episodes, 2 workers, median of {args.repeats} repeats (s)",
                ["mode", "first phase", "each later phase", f"{args.phases} phases"], rows)
    print(f"a kept pool saves {later[MODES[0]] - later[MODES[1]]:.2f} s per phase after the first "
          f"(later phases x{later[MODES[0]] / later[MODES[1]]:.2f} faster)")


if __name__ == "__main__":
    main()

"""Peak memory of the one loop against the episode length: bounded strategies stay flat.

One forward-walking agent (``policy=forward``, one env) runs a single episode of N steps with a
memory strategy; each (strategy, N, mode) runs in a fresh process, which reports its peak RSS, the
RSS growth during the rollout and the frames the loop held at the end. ``mode`` ``all`` keeps every
frame of the episode (``rollout(keep_all_frames=True)``, the loop before issue 14 item 4) beside
``bounded`` (only the recent window and the strategy's ``live_frames``).

    python benchmarks/bench_loop_memory.py [--steps 500 2000 5000] [--memory amr_streaming recent] \
        [--resolution 64] [--runs /tmp/bench-loop-memory]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path

from decovln.core.progress import print_table

MODES = ("all", "bounded")
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


def config(runs: str, resolution: int, memory: str = "amr_streaming", steps: int = 500):
    from hydra import compose, initialize_config_dir

    from decovln.pipeline.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=[
            f"paths.runs={runs}", "scale=smoke", "logger=none", "policy=forward", f"memory={memory}",
            f"simulator.resolution={resolution}", f"simulator.max_steps={steps + 1}"])


def prepare(runs: str, resolution: int) -> None:
    """Generate the episodes and pretrain the encoder once, outside the measured processes."""
    from decovln.pipeline.graph.encoder import loader as encoder_loader
    from decovln.pipeline.graph.episodes import for_split as episodes_for
    from decovln.pipeline.loggers import NoLogger
    from decovln.pipeline.tasks import RunContext

    cfg = config(runs, resolution)
    ctx = RunContext(Path(runs) / "run", Path(cfg.paths.cache), NoLogger())
    episodes_for(cfg, ctx, "val_unseen")
    encoder_loader(cfg, ctx)


def measure(runs: str, resolution: int, memory: str, steps: int, mode: str) -> dict[str, float]:
    """One rollout of ``steps`` steps in this process (call in a fresh one)."""
    import torch

    from decovln.core.rollout import RolloutHook, rollout
    from decovln.pipeline.graph.episodes import for_split as episodes_for
    from decovln.pipeline.graph.eval import rollout_job as evaluation_job
    from decovln.pipeline.loggers import NoLogger
    from decovln.pipeline.tasks import RunContext

    class LastHeld(RolloutHook):
        held = 0

        def on_decision(self, slot, state, sim) -> bool:
            self.held = state.history.retained
            return True

    torch.set_num_threads(1)
    cfg = config(runs, resolution, memory, steps)
    ctx = RunContext(Path(runs) / "run", Path(cfg.paths.cache), NoLogger())
    episode = episodes_for(cfg, ctx, "val_unseen")[0]
    parts = evaluation_job(cfg, ctx, step_limit=steps).build()
    parts.policy.blind = False  # a walker that sees: the loop renders, encodes and remembers as for the vlm
    hook = LastHeld()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    [result] = rollout(parts.sims, [episode], parts.policy, parts.make_memory, parts.encoder, hooks=[hook],
                       step_limit=steps, keep_all_frames=mode == "all")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"steps": len(result.actions), "peak_mb": peak, "growth_mb": peak - before, "held": hook.held}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[500, 2000, 5000])
    parser.add_argument("--memory", nargs="+", default=["amr_streaming", "recent"])
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--runs", default="/tmp/bench-loop-memory")
    parser.add_argument("--child", nargs=3, metavar=("MEMORY", "STEPS", "MODE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        memory, steps, mode = args.child
        print(json.dumps(measure(args.runs, args.resolution, memory, int(steps), mode)))
        return
    prepare(args.runs, args.resolution)
    rows = []
    for memory in args.memory:
        for steps in args.steps:
            cells = [memory, str(steps)]
            for mode in MODES:
                out = subprocess.run([sys.executable, __file__, "--runs", args.runs, "--resolution", str(args.resolution),
                                      "--child", memory, str(steps), mode], check=True, capture_output=True, text=True)
                m = json.loads(out.stdout.strip().splitlines()[-1])
                cells += [f"{m['peak_mb']:.0f}", f"{m['growth_mb']:+.0f}", str(m["held"])]
            rows.append(cells)
    head = ["memory", "steps", *[f"{mode}: {c}" for mode in MODES for c in ("peak RSS MB", "growth MB", "frames held")]]
    print_table(f"loop memory, one episode, {args.resolution}x{args.resolution} RGB-D, forward policy", head, rows)


if __name__ == "__main__":
    main()

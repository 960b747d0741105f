"""Where another episode's instruction costs the ``vlm`` its held-out chunk accuracy.

    python -m decovln.tools.swap_gap --runs runs [OVERRIDE ...]       # e.g. seed=1; the row: policy=vlm memory=amr

Reads the world's ``vlm + AMR`` SFT (its kept weights; the cache entry must be complete) and the
held-out houses its input ablation scored (the same sequences, ``input_ablation.json``), then scores
every supervised decision with the episode's own instruction and with another episode's, as
``instructions swapped`` does. Per kind of decision (the first of an episode; later ones whose
expert chunk is all forward, holds a turn, or ends with STOP) it prints the share of decisions,
chunk accuracy own / swapped, the gap, the share of the whole gap it makes, and how much more likely
the expert's answer is with its own instruction (mean log-likelihood difference, nats). The "all"
row pools the decisions; ``input_ablation.json`` weights each batch of 32 episodes by its episodes,
so its figures, printed beside, can differ a little.

``--checkpoint DIR`` scores those weights instead (a packaged base, an exported policy) on the same
held-out houses; the world's demos must be cached, its SFT need not be::

    python -m decovln.tools.swap_gap --runs runs --checkpoint decovln/bases/vlm_small_weighted_10 seed=1
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from decovln.core.actions import Action
from decovln.core.input_edits import swap_sample_instructions
from decovln.core.protocol import FORCE_FLAG, check_tuning_world, seed_of
from decovln.core.types import Decision, EpisodeSequence
from decovln.pipeline.builders import build_policy
from decovln.pipeline.config import compose_config, register_configs
from decovln.pipeline.graph import demos, sft
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.report.render import markdown_table
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.training.held_out_ablation import spread_samples
from decovln.plugins.policies.vlm import VLMPolicy

KINDS: dict[str, Callable[[Decision], bool]] = {
    "first decision (t = 0)": lambda d: d.t == 0,
    "later, all forward": lambda d: d.t > 0 and Action.STOP not in d.target and all(a == Action.MOVE_FORWARD for a in d.target),
    "later, a turn": lambda d: d.t > 0 and Action.STOP not in d.target and any(a != Action.MOVE_FORWARD for a in d.target),
    "later, ends with STOP": lambda d: d.t > 0 and Action.STOP in d.target,
}


def score(policy: VLMPolicy, samples: Sequence[EpisodeSequence], batch: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Per decision of ``samples`` (in order): answer exact, and the expert answer's log-likelihood."""
    parts = [policy.decision_scores(samples[i: i + batch]) for i in range(0, len(samples), batch)]
    return np.concatenate([exact for exact, _ in parts]), np.concatenate([logp for _, logp in parts])


def gap_table(decisions: list[Decision], own: tuple[np.ndarray, np.ndarray],
              swapped: tuple[np.ndarray, np.ndarray]) -> list[list[str]]:
    """One row per kind of decision and one for all: share, accuracy own / swapped, gap (points),
    share of the whole gap, mean log-likelihood own − swapped."""
    total_gap = float(own[0].mean() - swapped[0].mean())
    rows = []
    for name, test in [*KINDS.items(), ("all", lambda d: True)]:
        m = np.array([test(d) for d in decisions])
        if not m.any():
            continue
        a, b = float(own[0][m].mean()), float(swapped[0][m].mean())
        part = (a - b) * m.mean() / total_gap if total_gap else float("nan")
        rows.append([name, f"{m.sum()} ({100 * m.mean():.1f} %)", f"{100 * a:.1f} / {100 * b:.1f}", f"{100 * (a - b):+.1f}",
                     f"{100 * part:.0f} %", f"{float((own[1][m] - swapped[1][m]).mean()):+.3f}"])
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", required=True, help="the world's runs folder (its cache/ holds the SFT)")
    parser.add_argument("--checkpoint", help="score these weights (a policy folder) instead of the SFT's kept ones")
    parser.add_argument("overrides", nargs="*", help="the world's and the row's overrides (seed=1 ...)")
    parser.add_argument(FORCE_FLAG, action="store_true", help="score a test world (seed >= 100) anyway")
    args = parser.parse_args()
    check_tuning_world(seed_of(args.overrides), "swap_gap", args.force_test_world)
    register_configs()
    cfg = compose_config(["policy=vlm", "memory=amr", *args.overrides, f"paths.runs={args.runs}", "logger=none"])
    if not cfg.policy.get("packing"):
        raise SystemExit("policy.packing=false: this probe scores stream-packed sequences; drop that override")
    ctx = RunContext(Path(args.runs) / "swap_gap", Path(cfg.paths.cache), NoLogger())
    if args.checkpoint:
        where, recorded = Path(args.checkpoint), ""
        if not where.is_dir():
            raise SystemExit(f"--checkpoint {where}: no such folder (a policy folder: decovln/bases/<name>, an exported SFT)")
    else:
        where = sft.path(cfg, ctx)
        if not (where / sft.ABLATION_FILE).is_file():
            raise SystemExit(f"{where}: no complete SFT with an input ablation; build it first (python -m decovln "
                             f"task=sft policy=vlm memory=amr paths.runs={args.runs} ...), with held-out houses "
                             "(sft.val_fraction > 0 and two houses or more), or score a policy folder with --checkpoint")
        ablation = json.loads((where / sft.ABLATION_FILE).read_text())
        recorded = " ({}: own {:.1f} %, swapped {:.1f} %)".format(
            sft.ABLATION_FILE, *(100 * ablation[v]["chunk_accuracy"] for v in ("as recorded", "instructions swapped")))
    policy = build_policy(cfg.policy, checkpoint=str(where))
    samples = sft.chunk_samples(cfg, ctx, demos.artifact(cfg, ctx), policy)
    _, val = sft.split_by_scene(samples, float(cfg.sft.val_fraction))
    held = spread_samples(val)
    decisions = [d for s in held for d in s.decisions]
    own, swapped = score(policy, held), score(policy, swap_sample_instructions(held))
    print(f"{where.name}: {len(held)} held-out episodes, {len(decisions)} decisions{recorded}")
    print(markdown_table(["decisions", "count (share)", "chunk accuracy own / swapped (%)", "gap (points)",
                          "share of the gap", "log-likelihood own − swapped (nats)"], gap_table(decisions, own, swapped)))


if __name__ == "__main__":
    main()

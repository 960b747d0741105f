"""Supervised decisions per second of the ``vlm``'s SFT: stream-packed against per-decision.

    python benchmarks/bench_sft.py [--scale small] [--episodes 48] [--steps 12] [--threads 2]

Both recipes train the same model sizes (``conf/sizes/vlm/<scale>.yaml``, a fresh tower of the
encoder's sizes: cached frame features, as ``freeze_vision``) on the same synthetic demos: episodes
of 40–110 steps, forward-heavy actions, uniform memory of 8 frames. Per-decision: one prompt per
chunk boundary (``sft.sample_stride=4``, today's samples), ``sft.data.batch_size`` a batch. Packed:
one sequence per episode with a decision at every step (``SequenceSamples``), ``sft.sequence_batch_size``
episodes a batch (2 at ``small``).
Each timed step is forward, backward and an AdamW update, after one warm-up step.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.config import register_configs
from decovln.core.interfaces import POLICIES, RECENT_FRAMES
from decovln.core.progress import print_table
from decovln.core.types import Decision, EpisodeSequence, TrainingSample

TEXT = "walk down the hall, turn left at the kitchen and stop next to the red table by the window"


def uniform_memory(t: int, k: int = 8) -> list[int]:
    """The uniform strategy's selection at ``t``: ``k`` frames spread over those before the recent window."""
    pool = t - RECENT_FRAMES + 1
    return sorted(set(np.linspace(0, pool - 1, k).round().astype(int).tolist())) if pool > 0 else []


def synthetic_demos(count: int, features_shape: tuple[int, ...], seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        steps = int(rng.integers(40, 111))
        actions = np.append(rng.choice([1, 2, 3], steps - 1, p=[0.7, 0.15, 0.15]), 0).astype(np.int64)
        out.append((actions, rng.standard_normal((steps + 1, *features_shape)).astype(np.float16)))
    return out


def chunk_samples(demos, stride: int) -> list[TrainingSample]:
    samples = []
    for e, (actions, feats) in enumerate(demos):
        for t in range(0, len(actions), stride):
            memory = uniform_memory(t)
            samples.append(TrainingSample(
                instruction=TEXT, memory_rgb=np.zeros((0, 1, 1, 3), np.uint8), recent_rgb=np.zeros((0, 1, 1, 3), np.uint8),
                target=[Action(int(a)) for a in actions[t: t + CHUNK_SIZE]], episode_id=f"e{e}", t=t,
                history=tuple(int(a) for a in actions[:t]), memory_features=feats[memory],
                recent_features=feats[max(0, t - RECENT_FRAMES + 1): t + 1],
            ))
    return samples


def sequences(demos) -> list[EpisodeSequence]:
    return [EpisodeSequence(
        instruction=TEXT, history=tuple(int(a) for a in actions[:-1]), features=feats[: len(actions)], episode_id=f"e{e}",
        decisions=[Decision(t, [Action(int(a)) for a in actions[t: t + CHUNK_SIZE]], uniform_memory(t)) for t in range(len(actions))],
    ) for e, (actions, feats) in enumerate(demos)]


def rate(policy, samples, batch_size: int, steps: int, decisions_of) -> tuple[float, float]:
    """``(supervised decisions per second, language-model tokens per decision)`` over ``steps`` updates."""
    policy.model.train()
    params = [p for g in policy.parameter_groups(1e-4, None) for p in g["params"]]
    optimizer = torch.optim.AdamW(params, lr=1e-4)
    batches = [samples[i: i + batch_size] for i in range(0, len(samples), batch_size)][: steps + 1]
    decisions = tokens = 0
    for i, chunk in enumerate(batches):
        batch = policy.collate(chunk)
        if i == 1:
            start = time.perf_counter()
        loss, _ = policy.loss(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if i >= 1:
            decisions += decisions_of(chunk)
            tokens += int(batch["packed_ids" if "packed_ids" in batch else "attention_mask"].numel())
    return decisions / (time.perf_counter() - start), tokens / decisions


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small", help="the policy sizes of conf/sizes/vlm/<scale>.yaml")
    parser.add_argument("--episodes", type=int, default=48)
    parser.add_argument("--steps", type=int, default=12, help="timed optimizer steps per recipe")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--packed-batch", type=int, help="episodes per packed batch (default: the scale's sft.sequence_batch_size)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    register_configs()
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parent.parent / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[f"scale={args.scale}", "policy=vlm", "policy.device=cpu",
                                           "policy.pretrained=null", "policy.vision_init=null", "policy.vision_hidden=128"])
    rows = []
    for packing in (False, True):
        policy = POLICIES.build(cfg.policy, corpus=[TEXT], packing=packing)
        shape = (policy.frame_tokens, policy.model.config.vision_config.hidden_size)
        demos = synthetic_demos(args.episodes, shape)
        if packing:
            batch = args.packed_batch or int(cfg.sft.sequence_batch_size)
            per_s, tokens = rate(policy, sequences(demos), batch, args.steps, lambda c: sum(len(s.decisions) for s in c))
        else:
            per_s, tokens = rate(policy, chunk_samples(demos, 4), int(cfg.sft.data.batch_size), args.steps, len)
        label = f"packed (every step), {batch} episodes a batch" if packing else f"per-decision (chunk boundaries), {cfg.sft.data.batch_size} a batch"
        rows.append([label, per_s, per_s * CHUNK_SIZE, tokens])
    for row in rows:
        row.append(row[1] / rows[0][1])
    print_table(f"vlm SFT throughput, scale={args.scale}, {args.threads} thread(s)",
                ["recipe", "decisions/s", "labelled actions/s", "LM tokens per decision", "x per-decision"], rows)


if __name__ == "__main__":
    main()

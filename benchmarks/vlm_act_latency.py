"""Latency of the ``vlm`` policy's ``act`` per decision: both action vocabularies of the
per-decision prompt and the stream-packed policy (``packing``), side by side.

    python benchmarks/vlm_act_latency.py [--scale small] [--batch 1] [--memory 8] [--decisions 100] [--threads 1]

Streams one synthetic episode per batch slot: each decision adds 4 new frames (and 4 executed
actions), so with the vision-token cache (packed: the stream's keys) only those are computed; memory
frames come from the history. Medians are given early in the episode (steps 12–60) and late (the
last 12 decisions, steps up to ``4 * decisions``): flat means the cost does not grow with the episode.
The rows "prepared" call ``policy.prepare`` on each frame as it arrives, untimed, as the server does
while the robot moves (``serve.prepare``): the act then computes only its answer; the last column is
what prepare took per frame.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from decovln.core.interfaces import POLICIES, PolicyContext
from decovln.core.progress import print_table
from decovln.core.types import AgentState, Episode, FrameRecord, Goal, Instruction
from decovln.pipeline.config import register_configs


def latency(policy, batch: int, memory_k: int, decisions: int, prepared: bool = False) -> tuple[np.ndarray, float]:
    """Milliseconds per ``act`` over a streamed synthetic episode per batch slot (steady state), and
    the median milliseconds of ``prepare`` per frame (0 unless ``prepared``)."""
    text = "walk down the hall, turn left at the kitchen and stop next to the red table"
    size = policy.image_size
    rng = np.random.default_rng(0)
    steps = 4 * decisions + 4
    history = [[FrameRecord(t, rng.integers(0, 256, (size, size, 3), dtype=np.uint8)) for t in range(steps)]
               for _ in range(batch)]
    episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction(text))
                for i in range(batch)]
    policy.reset(batch)
    times, prepare_times = [], []
    actions_all = tuple(int(a) for a in rng.integers(1, 4, steps))
    for d in range(decisions):
        now = 4 * d + 4
        memory = sorted(set(np.linspace(0, now - 5, memory_k).astype(int))) if now > 4 else []
        actions = actions_all[: now - 1]
        for t in range(now - 4, now) if prepared else ():
            so_far = [PolicyContext(ep, t, AgentState(np.zeros(2), 0.0), [], h[max(0, t - 3): t + 1], actions=actions_all[:t])
                      for ep, h in zip(episodes, history)]
            start = time.perf_counter()
            policy.prepare(so_far)
            prepare_times.append(time.perf_counter() - start)
        contexts = [PolicyContext(ep, now - 1, AgentState(np.zeros(2), 0.0), [h[i] for i in memory], h[now - 4:now],
                                  actions=actions) for ep, h in zip(episodes, history)]
        start = time.perf_counter()
        policy.act(contexts)
        times.append(time.perf_counter() - start)
    return np.array(times[2:]) * 1000, float(np.median(prepare_times) * 1000) if prepare_times else 0.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small", help="the policy sizes of conf/sizes/vlm/<scale>.yaml")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--memory", type=int, default=8)
    parser.add_argument("--decisions", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    register_configs()
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parent.parent / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=[f"scale={args.scale}", "policy=vlm", "policy.device=cpu"])
    corpus = ["walk down the hall, turn left at the kitchen and stop next to the red table"]
    rows = []
    variants = [(v, packing, prepared) for v in ("words", "symbols") for packing in (False, True)
                for prepared in (False, True) if v == "symbols" or not packing]
    if cfg.policy.get("pretrained"):  # a packaged base fixes the vocabulary
        variants = [v for v in variants if v[0] == cfg.policy.vocabulary]
    for vocabulary, packing, prepared in variants:
        policy = POLICIES.build(cfg.policy, corpus=corpus, vocabulary=vocabulary, packing=packing)
        ms, prepare_ms = latency(policy, args.batch, args.memory, args.decisions, prepared)
        early, late = ms[: min(13, len(ms))], ms[-12:]
        name = f"{vocabulary}{', packed' if packing else ''}{', prepared' if prepared else ''}"
        rows.append([name, float(np.median(ms)), float(np.percentile(ms, 90)), float(np.median(early)),
                     float(np.median(late)), float(np.median(ms) / args.batch), prepare_ms])
    for row in rows:
        row.append(row[1] / rows[0][1])
    print_table(f"vlm act latency, scale={args.scale}, batch {args.batch}, K={args.memory} + 4 recent, "
                f"{args.threads} thread(s), steps 9 to {4 * args.decisions}",
                ["policy", "ms/act (median)", "p90", "median, steps 12-60", f"median, last 12 decisions",
                 "ms/decision", "prepare ms/frame", f"x {rows[0][0]}"], rows)


if __name__ == "__main__":
    main()

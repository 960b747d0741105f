"""Latency of ``VLMPolicy.act`` per decision (default small config, 64 px, K memory + 4 recent).

    python benchmarks/vlm_act_latency.py [--batch 1] [--memory 8] [--decisions 20] [--threads 2]

Streams one synthetic episode per batch slot: each decision adds 4 new frames, so with the
vision-token cache only those are encoded; memory frames come from the history.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from decovln.core.interfaces import PolicyContext
from decovln.core.types import AgentState, Episode, FrameRecord, Goal, Instruction
from decovln.plugins.policies.vlm import VLMPolicy


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--memory", type=int, default=8)
    parser.add_argument("--decisions", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    text = "walk down the hall, turn left at the kitchen and stop next to the red table"
    policy = VLMPolicy(corpus=[text], device=args.device)
    rng = np.random.default_rng(0)
    steps = 4 * args.decisions + 4
    history = [[FrameRecord(t, rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)) for t in range(steps)]
               for _ in range(args.batch)]
    episodes = [Episode(f"e{i}", 0, "s", [0, 0, 0], [0, 0, 0, 1], [Goal([1, 0, 1])], [[0, 0, 0]], Instruction(text))
                for i in range(args.batch)]
    times = []
    for d in range(args.decisions):
        now = 4 * d + 4
        memory = sorted(set(np.linspace(0, now - 5, args.memory).astype(int))) if now > 4 else []
        contexts = [PolicyContext(ep, now - 1, AgentState(np.zeros(2), 0.0), [h[i] for i in memory], h[now - 4:now])
                    for ep, h in zip(episodes, history)]
        start = time.perf_counter()
        policy.act(contexts)
        times.append(time.perf_counter() - start)
    steady = np.array(times[2:]) * 1000
    print(f"batch {args.batch}, K={args.memory}, {policy.grid ** 2} tokens/frame, threads {args.threads}: "
          f"{np.median(steady):.1f} ms per act (median; p90 {np.percentile(steady, 90):.1f} ms), "
          f"{np.median(steady) / args.batch:.1f} ms per decision; frames encoded {policy.frames_encoded}")


if __name__ == "__main__":
    main()

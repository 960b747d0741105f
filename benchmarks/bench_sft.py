"""Supervised decisions per second of the ``vlm``'s SFT: stream-packed against per-decision, and
packed under ``trainer.precision=auto`` (bf16 autocast on a CPU with bf16 kernels; an option, not the
default: docs/benchmarks.md) against float32; and the same two precisions for ``seq2seq``'s SFT (whole episodes, 16 a batch).

    python benchmarks/bench_sft.py [--scale small] [--episodes 48] [--steps 12] [--threads 2]

Both recipes train the same model sizes (``conf/sizes/vlm/<scale>.yaml``, a fresh tower of the
encoder's sizes: cached frame features, as ``freeze_vision``) on the same synthetic demos: episodes
of 40–110 steps, forward-heavy actions, uniform memory of 8 frames. Per-decision: one prompt per
chunk boundary (``sft.sample_stride=4``, today's samples), ``sft.data.batch_size`` a batch. Packed:
one sequence per episode with a decision at every step (``SequenceSamples``), ``sft.sequence_batch_size``
episodes a batch (2 at ``small``). ``precision: auto`` runs the packed step under
``torch.autocast("cpu", torch.bfloat16)`` with float32 master weights, as Lightning's ``bf16-mixed``
does; on a CPU without bf16 kernels that row is left out. Each timed step is forward, backward and an
AdamW update, after one warm-up step.

``seq2seq`` trains on the same synthetic episodes as whole-episode samples (``EpisodeSamples``: a
target at every step, the encoder's embedding and a depth grid per frame), ``sft.data.batch_size``
episodes a batch, at the main job's sizes (``conf/policy/seq2seq.yaml``, ``frame_dim`` 128).

Beside the rates, in the same run: the machine's matmul peak (a 2048² matmul on the benchmark's
threads, fp32 and, where the CPU has it, bf16), each recipe's FLOPs per decision (torch's
``FlopCounterMode`` around one forward and backward), the GFLOP/s it achieves and its share of each
peak, and a profile of one step (torch.profiler) split into matmul, attention (SDPA and the packed
attention's gathers), elementwise and other tensor ops, the optimizer, collate, and the rest (Python
and dispatch: the step's wall time less every op's own time).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from decovln.core.actions import CHUNK_SIZE, Action
from decovln.core.interfaces import POLICIES, RECENT_FRAMES
from decovln.core.progress import print_table
from decovln.core.types import Decision, EpisodeSequence, TrainingSample
from decovln.pipeline.config import register_configs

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


MATMUL = ("aten::mm", "aten::addmm", "aten::bmm", "aten::matmul", "aten::linear", "aten::baddbmm", "aten::_mkldnn")
ATTENTION = ("scaled_dot_product", "aten::index_select", "aten::index_add", "aten::_softmax", "aten::_safe_softmax")
PHASES = ("collate", "forward and backward", "optimizer")


def matmul_peak(dtype: torch.dtype, n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of an ``n``² matmul in ``dtype`` (the best of ``repeats``, after a warm-up)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * n**3 / best / 1e9


def has_bf16() -> bool:
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def step_flops(policy, chunk) -> int:  # the same count under autocast: FlopCounterMode counts shapes
    """FLOPs of one forward and backward of ``chunk`` (torch's counter: matmuls and SDPA)."""
    from torch.utils.flop_counter import FlopCounterMode

    batch = policy.collate(chunk)
    with FlopCounterMode(display=False) as counter:
        loss, _ = policy.loss(batch)
        loss.backward()
    policy.model.zero_grad(set_to_none=True)
    return int(counter.get_total_flops())


def autocast(bf16: bool):
    """The SFT's compute context: Lightning's ``bf16-mixed`` on CPU, or plain float32."""
    return torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()


def step_profile(policy, chunk, optimizer, bf16: bool = False) -> dict[str, float]:
    """Seconds of one training step by kind: the ops' own CPU time grouped by name, the optimizer and
    collate phases, and the rest of the step's wall time (Python, dispatch, allocation)."""
    from torch.profiler import ProfilerActivity, profile, record_function

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        with record_function("collate"):
            batch = policy.collate(chunk)
        with record_function("forward and backward"):
            with autocast(bf16):
                loss, _ = policy.loss(batch)
            loss.backward()
        with record_function("optimizer"):
            optimizer.step()
            optimizer.zero_grad()
    phases = {e.key: e.cpu_time_total / 1e6 for e in prof.key_averages() if e.key in PHASES}
    shares = {"matmul": 0.0, "attention": 0.0, "elementwise and other ops": 0.0}
    for e in prof.events():  # ops of the forward and backward only (the optimizer's are its own row)
        if e.key in PHASES or not e.key.startswith("aten::") or _inside(e, ("optimizer", "collate")):
            continue
        kind = "matmul" if e.key.startswith(MATMUL) else "attention" if any(a in e.key for a in ATTENTION) else "elementwise and other ops"
        shares[kind] += e.self_cpu_time_total / 1e6
    shares["optimizer"] = phases.get("optimizer", 0.0)
    shares["collate"] = phases.get("collate", 0.0)
    total = sum(phases.values())
    shares["Python and dispatch"] = max(0.0, total - sum(shares.values()))
    return {k: v / total for k, v in shares.items()}


def _inside(event, names: tuple[str, ...]) -> bool:
    parent = event.cpu_parent
    while parent is not None:
        if parent.name in names:
            return True
        parent = parent.cpu_parent
    return False


def rate(policy, samples, batch_size: int, steps: int, decisions_of, bf16: bool = False) -> tuple[float, float]:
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
        with autocast(bf16):
            loss, _ = policy.loss(batch)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        if i >= 1:
            decisions += decisions_of(chunk)
            ids = next((batch[k] for k in ("packed_ids", "attention_mask") if k in batch), None)  # seq2seq: none
            tokens += 0 if ids is None else int(ids.numel())
    return decisions / (time.perf_counter() - start), tokens / decisions


def episode_samples(demos, frame_dim: int) -> list[TrainingSample]:
    """Whole-episode samples of ``seq2seq``: a target and a frame feature per step."""
    rng = np.random.default_rng(1)
    return [TrainingSample(
        instruction=TEXT, memory_rgb=np.zeros((0, 1, 1, 3), np.uint8), recent_rgb=np.zeros((0, 1, 1, 3), np.uint8),
        target=[Action(int(a)) for a in actions], episode_id=f"e{e}", history=tuple(int(a) for a in actions[:-1]),
        recent_features=rng.standard_normal((len(actions) + 1, frame_dim)).astype(np.float32),
    ) for e, (actions, _) in enumerate(demos)]


def seq2seq_rows(cfg, episodes: int, steps: int, peaks: dict[str, float]) -> list[list]:
    """``seq2seq``'s SFT at float32 and (where the CPU has it) bf16 autocast: decisions/s and ×."""
    rows = []
    for bf16 in (False, True)[: 1 + ("bf16" in peaks)]:
        policy = POLICIES.build(cfg.policy, corpus=[TEXT])
        dim = int(cfg.policy.frame_dim) + int(cfg.policy.depth_grid) ** 2
        samples = episode_samples(synthetic_demos(episodes, (1,)), dim)
        per_s, _ = rate(policy, samples, int(cfg.sft.data.batch_size), steps, lambda c: sum(len(s.target) for s in c), bf16)
        rows.append([f"seq2seq, {cfg.sft.data.batch_size} episodes a batch, " + ("bf16 autocast (precision: auto)" if bf16 else "float32"),
                     per_s])
    for row in rows:
        row.append(row[1] / rows[0][1])
    return rows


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
    peaks = {"fp32": matmul_peak(torch.float32)}
    if has_bf16():
        peaks["bf16"] = matmul_peak(torch.bfloat16)
    print("matmul peak (2048², {} threads): {}".format(
        args.threads, ", ".join(f"{k} {v:.0f} GFLOP/s" for k, v in peaks.items())))
    rows, profiles = [], {}
    recipes = [(False, False), (True, False)] + [(True, True)] * ("bf16" in peaks)
    for packing, bf16 in recipes:
        policy = POLICIES.build(cfg.policy, corpus=[TEXT], packing=packing)
        shape = (policy.frame_tokens, policy.model.config.vision_config.hidden_size)
        demos = synthetic_demos(args.episodes, shape)
        if packing:
            batch = args.packed_batch or int(cfg.sft.sequence_batch_size)
            samples, decisions_of = sequences(demos), (lambda c: sum(len(s.decisions) for s in c))
        else:
            batch, samples, decisions_of = int(cfg.sft.data.batch_size), chunk_samples(demos, 4), len
        per_s, tokens = rate(policy, samples, batch, args.steps, decisions_of, bf16)
        first = samples[:batch]
        flops = step_flops(policy, first) / decisions_of(first)
        optimizer = torch.optim.AdamW([p for g in policy.parameter_groups(1e-4, None) for p in g["params"]], lr=1e-4)
        label = f"packed (every step), {batch} episodes a batch" if packing else f"per-decision (chunk boundaries), {batch} a batch"
        label += ", bf16 autocast (precision: auto)" if bf16 else ", float32"
        profiles[label] = step_profile(policy, first, optimizer, bf16)
        achieved = per_s * flops / 1e9
        rows.append([label, per_s, per_s * CHUNK_SIZE, tokens, flops / 1e6, achieved,
                     *(f"{100 * achieved / peak:.0f} %" for peak in peaks.values())])
    for row in rows:
        row[4:4] = [row[1] / rows[0][1], row[1] / rows[1][1]]
    print_table(f"vlm SFT throughput, scale={args.scale}, {args.threads} thread(s)",
                ["recipe", "decisions/s", "labelled actions/s", "LM tokens per decision", "x per-decision", "x packed float32",
                 "MFLOP per decision", "GFLOP/s", *(f"share of {k} peak" for k in peaks)], rows)
    kinds = list(next(iter(profiles.values())))
    print_table("one training step, share of its time (torch.profiler)", ["recipe", *kinds],
                [[label, *(f"{100 * p[k]:.0f} %" for k in kinds)] for label, p in profiles.items()])
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parent.parent / "conf"), version_base="1.3"):
        s2s = compose("config", overrides=[f"scale={args.scale}", "policy=seq2seq", "policy.device=cpu"])
    print_table(f"seq2seq SFT throughput, scale={args.scale}, {args.threads} thread(s)",
                ["recipe", "decisions/s", "x float32"], seq2seq_rows(s2s, 3 * int(s2s.sft.data.batch_size), args.steps // 2, peaks))


if __name__ == "__main__":
    main()

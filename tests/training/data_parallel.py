"""Run fits and stages on two CPU processes over gloo, as a data-parallel job's ranks
(``torch.multiprocessing`` spawns them with the environment torchrun and SLURM give: the processes are
created outside Lightning, which then only joins them).

A job is ``("stage", name, overrides)``: ``run_task`` on the smoke-scale config with ``overrides``;
or ``("fit", name, options)``: ``fit_job`` on synthetic samples. Each rank writes
``<runs>/rank<r>.json`` (per job: its cache ledger and result, or the indices its fit read).
"""

from __future__ import annotations

import json
import os
import socket
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.multiprocessing as mp
from torch.utils.data import Dataset

from decovln.core.actions import CHUNK_SIZE, Action

WORLD = 2
FIT_TRAINER = dict(accelerator="cpu", max_epochs=1, enable_progress_bar=False,
                   enable_model_summary=False, log_every_n_steps=1, gradient_clip_val=1.0)
FIT_OPTIM = dict(lr_lm=1e-3, lr_vision=2.5e-4, warmup_ratio=0.0)


class Recorded(Dataset):
    """A list of samples that records which indices were read (a rank's share of the epoch)."""

    def __init__(self, samples: Sequence[Any]) -> None:
        self.samples, self.seen = list(samples), []

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> Any:
        self.seen.append(int(index))
        return self.samples[index]


def sequences(count: int, steps: int = 12, size: int = 32) -> list:
    """``count`` synthetic stream-packed episodes with different numbers of decisions (so that the
    ranks' shares hold different numbers of labelled tokens)."""
    from training_helpers import INSTRUCTIONS

    from decovln.core.types import Decision, EpisodeSequence

    out = []
    for i in range(count):
        rng = np.random.default_rng(i)
        actions = tuple(int(a) for a in rng.integers(1, 4, steps))
        padded = (*actions, 0, 0, 0, 0)
        times = sorted(rng.choice(np.arange(1, steps), size=1 + i % 3, replace=False).tolist())
        decisions = [Decision(t, [Action(a) for a in padded[t: t + CHUNK_SIZE]], [0] if t > 4 else []) for t in times]
        out.append(EpisodeSequence(INSTRUCTIONS[i % 4], actions, decisions,
                                   rgb=rng.integers(0, 256, (steps + 1, size, size, 3), dtype=np.uint8),
                                   episode_id=f"e{i}"))
    return out


def fit_samples(packing: bool, count: int) -> list:
    from training_helpers import make_samples

    return sequences(count) if packing else make_samples(count, memory=1)


def tiny_policy(packing: bool):
    from training_helpers import INSTRUCTIONS, TINY

    from decovln.core.interfaces import POLICIES

    return POLICIES.build({"name": "vlm", "corpus": INSTRUCTIONS, "packing": packing, "seed": 0, **TINY})


def fit_job(runs: Path, name: str, options: dict[str, Any], devices: int, batch_size: int) -> dict[str, Any]:
    """One epoch of ``fit`` on ``options["count"]`` synthetic samples (``packing``: stream-packed
    episodes) with ``options["strategy"]`` (and ``precision``, ``activation_checkpointing``) on
    ``devices`` processes, ``batch_size`` each; rank 0 saves the trained weights to
    ``<runs>/<name>-<devices>.pt`` and, with ``save``, the policy to ``<runs>/policy-<name>``. With
    ``resume``, a second fit of two epochs then continues from the first one's last checkpoint.
    Returns the indices this rank read, and how many the resumed fit read."""
    from decovln.core.distributed import rank
    from decovln.pipeline.training.fit import fit

    packing, count, strategy = bool(options["packing"]), int(options["count"]), str(options["strategy"])
    data = Recorded(fit_samples(packing, count))
    trainer = {**FIT_TRAINER, "devices": devices, "strategy": strategy if devices > 1 else "auto",
               "precision": options.get("precision", "32-true"),
               "activation_checkpointing": bool(options.get("activation_checkpointing", False))}
    run = dict(cfg_optim=FIT_OPTIM, cfg_data={"batch_size": batch_size, "augment": True, "seed": 3},
               ckpt_dir=runs / f"ckpt-{name}-{devices}",
               save_dir=runs / f"policy-{name}" if options.get("save") else None)
    policy = fit(tiny_policy(packing), data, None, trainer, **run)
    seen = list(data.seen)
    resumed = None
    if options.get("resume"):
        policy = fit(tiny_policy(packing), data, None, {**trainer, "max_epochs": 2}, resume=True, **run)
        resumed = len(data.seen) - len(seen)  # indices read by the resumed fit: its second epoch only
    if rank() == 0:
        weights = {k: v.detach().cpu().clone() for k, v in policy.model.state_dict().items()}
        torch.save(weights, runs / f"{name}-{devices}.pt")
    return {"seen": seen, "resumed_reads": resumed}


def rank_main(rank: int, port: int, runs: str, jobs: Sequence[tuple[str, str, Any]]) -> None:
    """Rank ``rank`` runs ``jobs`` in order (see the module docstring)."""
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(WORLD), RANK=str(rank),
                      LOCAL_RANK=str(rank), NODE_RANK="0")
    torch.set_num_threads(1)
    from decovln.pipeline.cache import ledger
    from decovln.run import run_task
    from tests.conftest import compose_config

    out: dict[str, object] = {}
    try:
        for kind, name, payload in jobs:
            if kind == "fit":
                out[name] = fit_job(Path(runs), name, payload, WORLD, int(payload["batch_size"]))
                continue
            cfg = compose_config(["scale=smoke", "logger=none", *payload], runs_dir=runs)
            result = run_task(cfg, Path(runs) / "jobs" / name)
            out[name] = {"ledger": ledger(), "result": json.loads(json.dumps(result, default=str))}
    except BaseException:
        out["error"] = traceback.format_exc()
        raise
    finally:
        Path(runs, f"rank{rank}.json").write_text(json.dumps(out, indent=1))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_ranks(runs: Path, jobs: Sequence[tuple[str, str, Any]]) -> list[dict]:
    """``jobs`` run by two ranks; each rank's ``{job: ...}``."""
    mp.start_processes(rank_main, args=(free_port(), str(runs), list(jobs)), nprocs=WORLD, start_method="spawn")
    return [json.loads(Path(runs, f"rank{r}.json").read_text()) for r in range(WORLD)]

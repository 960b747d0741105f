"""Closed-loop weight selection on the SFT's held-out houses (``sft.select_episodes``).

A fine-tuning that starts from pretrained weights (``policy.pretrained``) can end worse than it
started. With ``sft.select_episodes=N`` the SFT rolls out both, the starting weights and the
fine-tuned ones, through the one loop with its own memory strategy on up to ``N`` train-split
episodes of the houses it held out (all of them where those houses hold fewer; never
``eval.split``), and keeps the one with the higher success rate (a tie keeps the fine-tuned
weights). ``selection.json`` in the artifact says what each scored and which was kept.

A candidate's rollouts are a cache entry of their own (``selection-rollouts/``), keyed on the
digest of its weights' files and on what the rollouts read, so starting weights that another SFT
already rolled out on the same episodes (another ``train_seed``, a learning-bench variant) are read,
not rolled out again.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig
from torch.utils.data import Subset

from decovln.core.atomic import atomic_write_json
from decovln.core.entries import config_hash, manifest
from decovln.core.interfaces import POLICIES
from decovln.core.progress import print_table
from decovln.core.types import Episode
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph import encoder, episodes, rollouts
from decovln.pipeline.parallel import run_rollouts
from decovln.pipeline.tasks import RunContext

SELECTION_FILE = "selection.json"
SCORES_FILE = "scores.json"
CANDIDATES = ("starting weights", "fine-tuned")


def selection_episodes(cfg: DictConfig) -> int:
    """``sft.select_episodes`` (0: no selection), checked."""
    n = cfg.sft.get("select_episodes", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"sft.select_episodes={n!r}: must be a whole number >= 0 (0 keeps the fine-tuned weights)")
    return n


def selects(cfg: DictConfig) -> bool:
    """Whether the SFT of ``cfg`` chooses between its starting and fine-tuned weights: only a policy
    that starts from pretrained weights has starting weights worth keeping."""
    return selection_episodes(cfg) > 0 and cfg.policy.get("pretrained") is not None


def key(cfg: DictConfig) -> dict[str, Any]:
    """What the selection's rollouts read from ``eval`` (its step limit and chunk execution), for the
    SFT's cache key: weights kept under one step limit are not reused under another."""
    return {"step_limit_factor": cfg.eval.get("step_limit_factor"), **rollouts.key(cfg)}


def heldout_episodes(cfg: DictConfig, ctx: RunContext, samples: Any, val: Subset) -> list[Episode]:
    """The first ``sft.select_episodes`` train-split episodes whose demos ``val`` holds (its houses)."""
    ids = list(dict.fromkeys(samples.store.load(samples.index[i].episode).episode_id for i in val.indices))
    by_id = {e.episode_id: e for e in episodes.for_split(cfg, ctx, "train")}
    missing = [i for i in ids if i not in by_id]
    if missing:
        raise ValueError(f"sft.select_episodes: demos {missing[:3]} name episodes the train split does not hold "
                         "(demos of another world?); delete the demos' cache entry to collect them again")
    return [by_id[i] for i in ids[: selection_episodes(cfg)]]


def rollouts_key(cfg: DictConfig, weights: Path, episode_ids: list[str], step_limit: int | None) -> dict[str, Any]:
    """What a candidate's successes on the episodes ``episode_ids`` depend on: the digest of its weights' files; the
    policy's options but those of training alone (``seed`` draws the initialisation, which the weights
    hold, and a policy with weights to keep decides deterministically; its ``training_options`` act
    only in training); memory, simulator, expert and encoder; the episodes; the step limit and the
    chunk execution."""
    training_only = {"seed", *getattr(POLICIES.get(cfg.policy.name), "training_options", ())}
    policy = {k: v for k, v in resolved_dict(cfg.policy).items() if k not in training_only}
    return {"weights": config_hash(manifest(weights)), "policy": policy, "encoder": encoder.key(cfg),
            **rollouts.parts_key(cfg), "episode_ids": episode_ids, "step_limit": step_limit}


def success_rates(cfg: DictConfig, ctx: RunContext, weights: dict[str, Path], split: list[Episode]) -> dict[str, dict[str, Any]]:
    """Each candidate's per-episode successes and SR on ``split``, rolled out as the evaluation rolls
    its policy out (``cfg``'s memory, step limit and ``eval.action_steps``; no input ablated), or read
    from the cache when the same weights were rolled out on it before."""
    out: dict[str, dict[str, Any]] = {}
    limit = episodes.step_limit(cfg, split)
    for name, folder in weights.items():
        key = rollouts_key(cfg, folder, [e.episode_id for e in split], limit)
        path = artifact_path(ctx.cache_dir, "selection-rollouts", key)
        build_once(path, functools.partial(_roll_out, cfg, ctx, folder, name, split, limit, path, key))
        out[name] = json.loads((path / SCORES_FILE).read_text())
    return out


def _roll_out(cfg: DictConfig, ctx: RunContext, folder: Path, name: str, split: list[Episode], limit: int | None,
              path: Path, key: dict[str, Any]) -> None:
    with building(path, key) as tmp:
        job = rollouts.policy_job(cfg, ctx, folder, limit)
        results = run_rollouts(job, split, int(cfg.eval.num_workers), description=f"sft: select, {name}")
        successes = [float(r.metrics["sr"]) for r in results]
        atomic_write_json(tmp / SCORES_FILE, {"sr": sum(successes) / max(1, len(successes)), "successes": successes})


def choose(scores: dict[str, dict[str, Any]]) -> str:
    """The candidate with the higher SR; a tie keeps the fine-tuned weights."""
    start, tuned = (scores[c]["sr"] for c in CANDIDATES)
    return CANDIDATES[0] if start > tuned else CANDIDATES[1]


def record(folder: Path, scores: dict[str, dict[str, Any]], kept: str, split: list[Episode], ctx: RunContext) -> None:
    """Write ``selection.json`` into ``folder``, print the choice and log it."""
    atomic_write_json(folder / SELECTION_FILE, {
        "kept": kept, "episodes": [e.episode_id for e in split],
        "split": "train episodes of the SFT's held-out houses",
        "candidates": scores,
    })
    rows = [[name, len(split), 100 * s["sr"], "kept" if name == kept else ""] for name, s in scores.items()]
    print_table("sft: weights chosen on the held-out houses", ["weights", "episodes", "SR", ""], rows)
    ctx.logger.log_table("sft_selection", ["weights", "episodes", "sr", "kept"], rows)

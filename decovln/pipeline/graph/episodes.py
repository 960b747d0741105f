"""Episodes: the dataset's splits, each with the dense expert locations (``task=generate``).

The cache: ``<cache>/episodes/<hash of simulator + dataset (+ expert) config>/`` holds one file
pair per split (``decovln.core.episode_io``); the splits are the keys of ``dataset.num_episodes``.
``load_episodes`` returns a split, generating the whole cache first if it is missing; only the
episodes that can be scored are kept (``dataset.invalid``). Instruction tokens index a word
vocabulary built over all generated splits (``<pad>`` = 0, ``<unk>`` = 1, then the words in sorted
order), in R2R-CE's ``instruction_vocab`` layout.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.actions import Action
from decovln.core.episode_io import read_episodes, read_ground_truth, validate_split, write_split
from decovln.core.expert_policy import ExpertPolicy
from decovln.core.geometry import position_to_xy, xy_to_position
from decovln.core.interfaces import DATASETS, EXPERTS, SIMULATORS, EpisodeDataset, Expert, Simulator
from decovln.core.metrics import dedupe_locations, path_length
from decovln.core.progress import progress_bar
from decovln.core.tokenizers import PAD, UNK
from decovln.core.types import Episode
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.tasks import RunContext

STAGE = "episodes"
WORD_SPLIT = str.maketrans({c: " " for c in ",.;:!?\"()"})


# --------------------------------------------------------------------------- vocabulary
def words(text: str) -> list[str]:
    return text.lower().translate(WORD_SPLIT).split()


def build_vocab(texts: Iterable[str]) -> dict[str, Any]:
    """R2R-CE-style ``instruction_vocab`` over ``texts``: ``<pad>`` 0, ``<unk>`` 1, words sorted."""
    word_list = [PAD, UNK] + sorted({w for t in texts for w in words(t)})
    return {
        "word_list": word_list,
        "word2idx_dict": {w: i for i, w in enumerate(word_list)},
        "num_vocab": len(word_list),
        "PAD_INDEX": 0,
        "UNK_INDEX": 1,
    }


def tokenize_episodes(episodes: Iterable[Episode], vocab: dict[str, Any]) -> None:
    """Fill every episode's ``instruction_tokens`` from ``vocab`` (unknown words -> ``<unk>``)."""
    index = vocab["word2idx_dict"]
    unk = vocab["UNK_INDEX"]
    for ep in episodes:
        ep.instruction.instruction_tokens = [index.get(w, unk) for w in words(ep.instruction.instruction_text)]


# --------------------------------------------------------------------------- expert ground truth
def expert_ground_truth(
    simulator: Simulator, expert: Expert, episodes: Sequence[Episode], description: str = "expert ground truth"
) -> dict[str, dict[str, Any]]:
    """Roll the expert through each episode with the one loop (noise must be off); per episode its
    distinct locations (VLN-CE ``[x, y, z]``), actions and number of forward steps."""
    from decovln.core.rollout import rollout

    with progress_bar(description, len(episodes), "ep") as advance:
        results = rollout([simulator], episodes, ExpertPolicy(), None, expert=expert,
                          on_result=lambda _: advance())
    return ground_truth_of(results, episodes)


def parallel_ground_truth(cfg: DictConfig, episodes: Sequence[Episode], num_workers: int,
                          description: str = "expert ground truth") -> dict[str, dict[str, Any]]:
    """``expert_ground_truth`` of ``cfg``'s simulator and expert, over ``num_workers`` rollout
    processes (each its own simulator, noise off; the expert policy is blind, so nothing is
    rendered): the same result."""
    from decovln.pipeline.builders import rollout_parts
    from decovln.pipeline.parallel import RolloutJob, run_rollouts

    job = RolloutJob(rollout_parts, dict(simulator=resolved_dict(cfg.simulator), memory=None,
                                         policy={"name": "expert"}, expert=resolved_dict(cfg.expert),
                                         num_envs=1, step_noise=(0.0, 0.0)))
    return ground_truth_of(run_rollouts(job, episodes, num_workers, description=description), episodes)


def ground_truth_of(results: Sequence[Any], episodes: Sequence[Episode]) -> dict[str, dict[str, Any]]:
    """The expert's rollouts (``EpisodeResult``s) as ground truth: per episode its distinct
    locations (VLN-CE ``[x, y, z]``), actions and number of forward steps."""
    out: dict[str, dict[str, Any]] = {}
    by_id = {e.episode_id: e for e in episodes}
    for result in results:
        height = by_id[result.episode_id].start_position[1]
        locations = [xy_to_position(p, height) for p in dedupe_locations(result.trajectory)]
        actions = [int(a) for a in result.actions]
        out[result.episode_id] = {"locations": locations, "actions": actions,
                                  "forward_steps": actions.count(int(Action.MOVE_FORWARD))}
    return out


# --------------------------------------------------------------------------- the cache
def dataset_splits(cfg: DictConfig) -> list[str]:
    """The splits of the configured dataset: the keys of ``dataset.num_episodes``."""
    counts = cfg.dataset.get("num_episodes")
    if not counts:
        raise ValueError(
            f"dataset {cfg.dataset.name!r} needs 'num_episodes' mapping each split to a count, "
            "e.g. {train: 100, val_seen: 20, val_unseen: 20}"
        )
    return list(counts.keys())


def simulator_key(cfg: DictConfig) -> dict[str, Any]:
    """The simulator options that determine what it renders and where (its ``runtime_options`` aside)."""
    runtime = SIMULATORS.get(cfg.simulator.name).runtime_options
    return {k: v for k, v in resolved_dict(cfg.simulator).items() if k not in runtime}


def key(cfg: DictConfig, ground_truth: bool = True) -> dict[str, Any]:
    """What determines the episodes: the simulator (noise aside), the dataset, and the expert for gt."""
    out = {"simulator": simulator_key(cfg), "dataset": dataset_key(cfg)}
    if ground_truth:
        out["expert"] = resolved_dict(cfg.expert)
    return out


def episodes_dir(cfg: DictConfig, cache_dir: str | os.PathLike, ground_truth: bool = True) -> Path:
    return artifact_path(cache_dir, STAGE, key(cfg, ground_truth))


def build_simulator(cfg: DictConfig) -> Simulator:
    """The configured simulator with step noise off (episodes and gt are noise-free) and, where it
    can, without rendering observations (generation and ground truth need geometry only)."""
    node = resolved_dict(cfg.simulator)
    blind = {"render_observations": False} if "render_observations" in node else {}
    simulator = SIMULATORS.build(node, **blind)
    simulator.set_step_noise(0.0, 0.0)
    return simulator


def split_statistics(episodes: Sequence[Episode]) -> dict[str, float]:
    """Count, mean reference-path length (m), mean instruction length (words), distinct words."""
    lengths = [path_length(np.array([position_to_xy(p) for p in e.reference_path])) for e in episodes]
    n_words = [len(words(e.instruction.instruction_text)) for e in episodes]
    vocab = {w for e in episodes for w in words(e.instruction.instruction_text)}
    return {
        "episodes": float(len(episodes)),
        "path_length_m": float(np.mean(lengths)) if lengths else 0.0,
        "instruction_words": float(np.mean(n_words)) if n_words else 0.0,
        "vocab_size": float(len(vocab)),
    }


INVALID_CHOICES = ("error", "skip")
DATASET_CORE_KEYS = ("invalid",)  # options of the dataset node that the pipeline reads; the plugin never sees them


def dataset_options(cfg: DictConfig) -> dict[str, Any]:
    """The dataset node as its plugin is built from (the pipeline's own keys, ``DATASET_CORE_KEYS``, aside)."""
    return {k: v for k, v in resolved_dict(cfg.dataset).items() if k not in DATASET_CORE_KEYS}


def dataset_key(cfg: DictConfig) -> dict[str, Any]:
    """What of the dataset node determines the episodes: the plugin's options, and ``invalid`` when it
    is ``skip`` (with ``error`` the episodes are the same as without the option, so are the keys)."""
    key = dataset_options(cfg)
    if invalid_policy(cfg) != "error":
        key["invalid"] = invalid_policy(cfg)
    return key


def invalid_policy(cfg: DictConfig) -> str:
    """``dataset.invalid``: ``error`` (default) fails on the first invalid episode, ``skip`` drops it."""
    value = cfg.dataset.get("invalid", "error")
    if value not in INVALID_CHOICES:
        raise ValueError(f"dataset.invalid={value!r}: valid values are {', '.join(INVALID_CHOICES)}")
    return value


def generate_episode_cache(cfg: DictConfig, cache_dir: str | os.PathLike, ground_truth: bool = True) -> Path:
    """Generate every split of the configured dataset into the cache (skipped when complete)."""
    target = episodes_dir(cfg, cache_dir, ground_truth)
    return build_once(target, lambda: _generate(cfg, target, ground_truth))


def _generate(cfg: DictConfig, target: Path, ground_truth: bool) -> None:
    simulator = build_simulator(cfg)
    try:
        invalid = invalid_policy(cfg)
        dataset: EpisodeDataset = DATASETS.build(dataset_options(cfg))
        splits = {split: validate_split(simulator, split, dataset.episodes(split, simulator),
                                        dataset.source(split) or f"dataset {cfg.dataset.name}", invalid)
                  for split in dataset_splits(cfg)}
        vocab = build_vocab(e.instruction.instruction_text for eps in splits.values() for e in eps)
        expert = EXPERTS.build(cfg.expert) if ground_truth else None
        workers = int(cfg.collect.num_workers)  # the ground truth's rollouts run as the demos' do
        with building(target, key(cfg, ground_truth)) as tmp:
            for split, eps in splits.items():
                tokenize_episodes(eps, vocab)
                gt = None
                if expert is not None and workers > 1:
                    gt = parallel_ground_truth(cfg, eps, workers, f"expert ground truth {split}")
                elif expert is not None:
                    gt = expert_ground_truth(simulator, expert, eps, f"expert ground truth {split}")
                write_split(tmp, split, eps, vocab, gt)
    finally:
        simulator.close()


def load_episodes(cfg: DictConfig, split: str, cache_dir: str | os.PathLike, ground_truth: bool = True) -> list[Episode]:
    """The cached episodes of ``split`` (generating the cache first if it is missing)."""
    splits = dataset_splits(cfg)
    if split not in splits:
        raise ValueError(f"split {split!r} is not generated by dataset {cfg.dataset.name!r}; its splits: {', '.join(splits)}")
    return read_episodes(generate_episode_cache(cfg, cache_dir, ground_truth) / f"{split}.json.gz")


def load_ground_truth(cfg: DictConfig, split: str, cache_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """The expert's dense locations and actions per episode of ``split`` (generated if missing)."""
    load_episodes(cfg, split, cache_dir, ground_truth=True)
    return read_ground_truth(episodes_dir(cfg, cache_dir, True) / f"{split}_gt.json.gz")


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    return generate_episode_cache(cfg, ctx.cache_dir)


def for_split(cfg: DictConfig, ctx: RunContext, split: str) -> list[Episode]:
    """The cached episodes of a split, each with its dense expert locations in ``info["gt_locations"]``
    (the nDTW reference, as VLN-CE uses the ``_gt.json.gz`` locations)."""
    episodes = load_episodes(cfg, split, ctx.cache_dir)
    ground_truth = load_ground_truth(cfg, split, ctx.cache_dir)
    for e in episodes:
        if e.episode_id in ground_truth:
            e.info["gt_locations"] = ground_truth[e.episode_id]["locations"]
    return episodes


def step_limit(cfg: DictConfig, split: list[Episode]) -> int | None:
    """``eval.step_limit_factor`` times the longest expert trajectory of the split (its dense
    ``gt_locations``, one per step), so failing episodes end early; ``None``: the simulator's limit."""
    factor = cfg.eval.get("step_limit_factor")
    if factor is None:
        return None
    lengths = [len(e.info.get("gt_locations") or ()) for e in split]
    if not lengths or max(lengths) == 0:
        raise ValueError(f"eval.step_limit_factor={factor}: the split's episodes have no expert trajectories "
                         "(gt_locations); set eval.step_limit_factor=null")
    return int(math.ceil(float(factor) * max(lengths)))


def across_scenes(split: list[Episode], count: int) -> list[Episode]:
    """The first ``count`` episodes of ``split`` taken round robin over its scenes (each scene's
    episodes in split order), so that a subset covers every house instead of the first few."""
    if count < 0:
        raise ValueError(f"eval.num_episodes={count}: must be >= 0 (null: the whole split)")
    by_scene: dict[str, list[Episode]] = {}
    for e in split:
        by_scene.setdefault(e.scene_id, []).append(e)
    rounds = max((len(v) for v in by_scene.values()), default=0)
    order = [episodes[i] for i in range(rounds) for episodes in by_scene.values() if i < len(episodes)]
    return order[:count]

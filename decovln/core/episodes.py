"""VLN-CE episode files and the episode cache that later stages read.

Files, as R2R-CE / RxR-CE ship them:

* ``{split}.json.gz``: ``{"episodes": [...], "instruction_vocab": {...}}``; the reader ignores
  extra fields, defaults missing optional ones (``trajectory_id``, ``reference_path``, ``info``,
  ``instruction_tokens``) and names the file, episode and field of anything malformed.
* ``{split}_gt.json.gz``: ``{episode_id: {"locations": [[x, y, z], ...], "actions": [...],
  "forward_steps": n}}`` from rolling the expert with noise off; a location is recorded only when it
  changed (VLN-CE's nDTW rule), so ``locations`` is the nDTW reference.

Instruction tokens index a word vocabulary built over all generated splits (``<pad>`` = 0,
``<unk>`` = 1, then the words in sorted order), in R2R-CE's ``instruction_vocab`` layout.

The cache: ``<cache>/episodes/<hash of simulator + dataset (+ expert) config>/`` holds one file
pair per split; the splits are the keys of ``dataset.num_episodes``. ``load_episodes`` returns a
split, generating the whole cache first if it is missing.
"""

from __future__ import annotations

import gzip
import itertools
import json
import logging
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.actions import Action
from decovln.core.artifacts import artifact_path, atomic_write_bytes, build_once, building
from decovln.core.config import resolved_dict
from decovln.core.geometry import position_to_xy, xy_to_position
from decovln.core.expert_policy import ExpertPolicy
from decovln.core.interfaces import DATASETS, EXPERTS, SIMULATORS, EpisodeDataset, Expert, Simulator
from decovln.core.metrics import dedupe_locations, path_length
from decovln.core.progress import progress_bar
from decovln.core.tokenizers import PAD, UNK
from decovln.core.types import Episode, EpisodeError

STAGE = "episodes"
log = logging.getLogger(__name__)
WORD_SPLIT = str.maketrans({c: " " for c in ",.;:!?\"()"})


# --------------------------------------------------------------------------- files
def _read_json_gz(path: str | os.PathLike) -> Any:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise EpisodeError(f"{path}: episode file not found") from None
    except (OSError, EOFError) as exc:
        raise EpisodeError(f"{path}: not a readable gzip file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise EpisodeError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError as exc:
        raise EpisodeError(f"{path}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start} of the "
                           "unzipped file); VLN-CE episode files are UTF-8 JSON, re-encode it") from None


def _write_json_gz(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, gzip.compress(json.dumps(obj).encode("utf-8"), mtime=0))


def read_episodes(path: str | os.PathLike) -> list[Episode]:
    """Episodes of a VLN-CE ``{split}.json.gz`` (ours or the real R2R-CE / RxR-CE files)."""
    data = _read_json_gz(path)
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise EpisodeError(f"{path}: field 'episodes' must be a list of episode records")
    episodes = [Episode.from_dict(record, source=str(path)) for record in data["episodes"]]
    seen: set[str] = set()
    for ep in episodes:
        if ep.episode_id in seen:
            raise EpisodeError(f"{path}: episode {ep.episode_id}: field 'episode_id' is not unique")
        seen.add(ep.episode_id)
    return episodes


def read_ground_truth(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """``{episode_id: {"locations", "actions", "forward_steps"}}`` of a ``{split}_gt.json.gz``."""
    data = _read_json_gz(path)
    if not isinstance(data, dict):
        raise EpisodeError(f"{path}: must map episode ids to {{locations, actions}}")
    for eid, entry in data.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("locations"), list) or not entry["locations"]:
            raise EpisodeError(f"{path}: episode {eid}: field 'locations' must be a non-empty list of [x, y, z]")
    return data


def write_split(
    directory: str | os.PathLike,
    split: str,
    episodes: Sequence[Episode],
    vocab: dict[str, Any] | None = None,
    ground_truth: dict[str, dict[str, Any]] | None = None,
) -> None:
    """Write ``{split}.json.gz`` (and ``{split}_gt.json.gz`` when ``ground_truth`` is given)."""
    directory = Path(directory)
    ids = [e.episode_id for e in episodes]
    if len(set(ids)) != len(ids):
        duplicate = next(i for i in ids if ids.count(i) > 1)
        raise EpisodeError(f"split {split}: episode {duplicate}: field 'episode_id' is not unique")
    _write_json_gz(directory / f"{split}.json.gz", {"episodes": [e.to_dict() for e in episodes], "instruction_vocab": vocab or {}})
    if ground_truth is not None:
        _write_json_gz(directory / f"{split}_gt.json.gz", ground_truth)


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
    from decovln.core.builders import rollout_parts
    from decovln.core.parallel import RolloutJob, run_rollouts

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


def episodes_key(cfg: DictConfig, ground_truth: bool = True) -> dict[str, Any]:
    """What determines the episodes: the simulator (noise aside), the dataset, and the expert for gt."""
    key = {"simulator": simulator_key(cfg), "dataset": dataset_key(cfg)}
    if ground_truth:
        key["expert"] = resolved_dict(cfg.expert)
    return key


def episodes_dir(cfg: DictConfig, cache_dir: str | os.PathLike, ground_truth: bool = True) -> Path:
    return artifact_path(cache_dir, STAGE, episodes_key(cfg, ground_truth))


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
DATASET_CORE_KEYS = ("invalid",)  # options of the dataset node that core reads; the plugin never sees them


def dataset_options(cfg: DictConfig) -> dict[str, Any]:
    """The dataset node as its plugin is built from (core's own keys, ``DATASET_CORE_KEYS``, aside)."""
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


def _scene_problems(simulator: Simulator, scene_id: str, episodes: Sequence[Episode]) -> Iterator[tuple[Episode, str, str]]:
    """``(episode, field, why)`` for each episode of one scene that cannot be scored."""
    try:
        semantics = simulator.load_scene(scene_id)
    except (KeyError, ValueError) as exc:
        for e in episodes:
            yield e, "scene_id", f"{scene_id!r} is not a scene of the simulator ({exc})"
        return
    extent = simulator.navigation_map()  # once per scene: the map's bounds
    for e in episodes:
        start, goal = position_to_xy(e.start_position), position_to_xy(e.goal_position)
        if not e.instruction.instruction_text.strip():
            yield e, "instruction.instruction_text", "is empty"
        elif not simulator.is_navigable(start):
            yield e, "start_position", f"{list(e.start_position)} is not on the navigable area of {scene_id}"
        elif extent is not None and not _inside(extent[1], goal):
            x0, y0, x1, y1 = extent[1]
            yield e, "goals[0].position", (f"{list(e.goal_position)} lies outside scene {scene_id} "
                                           f"(x in [{x0:.1f}, {x1:.1f}], z in [{-y1:.1f}, {-y0:.1f}])")
        elif semantics.rooms and semantics.room_at(goal) is None:
            yield e, "goals[0].position", f"{list(e.goal_position)} lies in no room of scene {scene_id} (outside the house)"
        elif not np.isfinite(simulator.geodesic_distance(start, goal)):
            yield e, "goals[0].position", f"{list(e.goal_position)} cannot be reached from the start"


def check_episode(simulator: Simulator, episode: Episode, source: str) -> None:
    """The checks ``validate_split`` applies, on one episode (a robot's streamed ``hello.episode``):
    raises ``EpisodeError`` naming ``source``, the episode and the field, with the dataset's words."""
    for e, field, why in _scene_problems(simulator, episode.scene_id, [episode]):
        raise EpisodeError(f"{source}: {_problem(e, field, why)}")


def _problem(episode: Episode, field: str, why: str) -> str:
    return f"episode {episode.episode_id}: field '{field}' {why}"


def _inside(bounds: Sequence[float], xy: Sequence[float]) -> bool:
    x0, y0, x1, y1 = bounds
    return x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1


def validate_split(simulator: Simulator, split: str, episodes: Sequence[Episode], source: str,
                   invalid: str = "error") -> list[Episode]:
    """The episodes that can be scored. An invalid one (empty instruction, a start off the navigable
    area, a goal outside the scene's map, in no room of the house or unreachable from the start)
    raises ``EpisodeError`` naming the split, episode and field with ``invalid="error"``; with
    ``"skip"`` it is dropped and the count is warned about. An empty split always raises."""
    if not episodes:
        raise EpisodeError(f"{source}: split {split} has no episodes (check its count in dataset.num_episodes)")
    bad: dict[str, str] = {}
    by_scene = itertools.groupby(sorted(episodes, key=lambda e: e.scene_id), key=lambda e: e.scene_id)
    for scene_id, scene_episodes in by_scene:
        for e, field, why in _scene_problems(simulator, scene_id, list(scene_episodes)):
            problem = _problem(e, field, why)
            if invalid != "skip":
                raise EpisodeError(f"{source}: split {split}: {problem} "
                                   "(dataset.invalid=skip drops such episodes with a warning)")
            bad[e.episode_id] = problem
    if bad:
        log.warning("%s: split %s: skipped %d of %d invalid episodes (dataset.invalid=skip), first: %s",
                    source, split, len(bad), len(episodes), next(iter(bad.values())))
    kept = [e for e in episodes if e.episode_id not in bad]
    if not kept:
        raise EpisodeError(f"{source}: split {split}: every one of its {len(episodes)} episodes is invalid")
    return kept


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
        with building(target, episodes_key(cfg, ground_truth)) as tmp:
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

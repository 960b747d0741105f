"""Evaluations: rollouts of the configured policy and memory through the one loop, per-episode
records cached under ``<cache>/eval/<hash(key)>`` (``task=eval``).

``eval.num_episodes=n`` evaluates ``n`` episodes drawn across all the split's houses (round robin
over its scenes). Every record names its house (``scene_id``). ``eval.shard=i/n`` runs every n-th
episode (the ranks of a data-parallel job shard the episodes themselves, rank ``i`` of ``n``);
shards of one evaluation meet in one cache folder and are merged, checked against the exact episode
set, as soon as the last one finishes; a finished shard file that lost records (its last whole
line, or a line cut mid-way) is named and re-run for
the missing episodes first. A finished evaluation is not run again. Two jobs that need the same
evaluation run it once (a lock; the second waits, then reads it). Top-down maps and videos of the
first ``eval.maps`` episodes (of each shard) go into the run directory.
"""

from __future__ import annotations

import functools
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from decovln.core.atomic import atomic_write_json, atomic_write_text
from decovln.core.distributed import rank, world_size
from decovln.core.entries import config_hash
from decovln.core.geometry import position_to_xy
from decovln.core.input_edits import swap_instructions
from decovln.core.interfaces import SIMULATORS, SceneSemantics
from decovln.core.metrics import METRIC_KEYS, MetricsWriter, aggregate, read_metrics
from decovln.core.rollout import EpisodeResult
from decovln.core.types import Episode
from decovln.pipeline.cache import (
    artifact_lock,
    entry_id,
    note_built,
    note_reused,
    timed_build,
    wait_for_other_rank,
)
from decovln.pipeline.config import resolved_dict, seed_key
from decovln.pipeline.eval_ablation import check_ablation
from decovln.pipeline.graph import episodes, policy, rollouts
from decovln.pipeline.parallel import RolloutJob, run_rollouts
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.visualize import plot_topdown, save_video, topdown_video_frames, video_format

log = logging.getLogger(__name__)
ENDINGS = ("stop", "limit", "abort")  # how episodes end (EpisodeResult.ended_by)
RECORD_FORMAT = 2  # 2: records carry memory_bytes, select_ms and reference_length
SECONDS_SUFFIX = ".seconds"  # beside a shard: its rollout seconds when it was written


def parse_shard(text: str) -> tuple[int, int]:
    try:
        index, count = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ValueError(f"eval.shard={text!r}: expected 'i/n' with 0 <= i < n, e.g. 0/4") from None
    if not 0 <= index < count:
        raise ValueError(f"eval.shard={text!r}: expected 'i/n' with 0 <= i < n, e.g. 0/4")
    return index, count


def shard_of(cfg: DictConfig) -> tuple[int, int]:
    """``eval.shard``; in a data-parallel job of N processes, this process's rank of N."""
    index, count = parse_shard(cfg.eval.shard)
    processes = world_size()
    if processes == 1:
        return index, count
    if count != 1:
        raise ValueError(f"eval.shard={cfg.eval.shard}: this job's {processes} processes shard the episodes over their "
                         "ranks already; leave eval.shard=0/1")
    return rank(), processes


def merge_shards(folder: Path, count: int, expected_ids: list[str]) -> list[dict[str, Any]]:
    """Union of the shard files; raises unless it is exactly ``expected_ids`` without duplicates."""
    records: list[dict[str, Any]] = []
    for i in range(count):
        records.extend(read_metrics(folder / f"shard-{i}-of-{count}.jsonl"))
    ids = [r["episode_id"] for r in records]
    if len(ids) != len(set(ids)):
        raise ValueError(f"{folder}: shards overlap; duplicate episode ids {sorted({i for i in ids if ids.count(i) > 1})[:5]}")
    if set(ids) != set(expected_ids):
        missing, extra = set(expected_ids) - set(ids), set(ids) - set(expected_ids)
        raise ValueError(f"{folder}: merged shards miss {len(missing)} episodes {sorted(missing)[:5]} and add "
                         f"{len(extra)} {sorted(extra)[:5]} (records of another evaluation?); delete {folder} "
                         "to evaluate again")
    order = {e: i for i, e in enumerate(expected_ids)}
    return sorted(records, key=lambda r: order[r["episode_id"]])


def key(cfg: DictConfig, episode_ids: list[str], limit: int | None, ablate: str | None) -> dict[str, Any]:
    """Everything the numbers of an evaluation depend on, every node resolved (``${seed}`` enters
    as its value): the policy (its trained artifact's key), memory, simulator, expert, the episodes'
    own key (dataset and simulator that generated them), the split and its episode ids, the step
    limit, the ablation, the seeds, the format of the records and, when set, ``eval.action_steps``
    (absent at its default, so the keys of whole-chunk evaluations stay what they were)."""
    return {"policy": policy.key(cfg), **rollouts.parts_key(cfg), "split": cfg.eval.split, "episode_ids": episode_ids,
            "step_limit": limit, "ablate": ablate, **seed_key(cfg), "records": RECORD_FORMAT}


def evaluate(cfg: DictConfig, ctx: RunContext, label: str | None = None) -> dict[str, Any]:
    """The evaluation of the configured policy and memory on ``cfg.eval.split`` (run now when it is
    not cached): its summary, per-episode ``records`` and cache ``folder``; or, while other shards
    are missing, ``{"shard": path}``. In a data-parallel job every rank rolls out its shard and
    rank 0 waits for the others' and merges them (the other ranks return ``{"shard": path}``)."""
    index, count = shard_of(cfg)
    all_episodes = episodes.for_split(cfg, ctx, cfg.eval.split)
    if cfg.eval.num_episodes is not None:
        all_episodes = episodes.across_scenes(all_episodes, int(cfg.eval.num_episodes))
    ablate = check_ablation(cfg.eval.get("ablate"))
    if ablate == "instruction":
        all_episodes = swap_instructions(all_episodes)
    mine = all_episodes[index::count]
    limit = episodes.step_limit(cfg, all_episodes)
    eval_key = key(cfg, [e.episode_id for e in all_episodes], limit, ablate)
    folder = ctx.cache_dir / "eval" / config_hash(eval_key)
    shard_path = folder / f"shard-{index}-of-{count}.jsonl"
    partial = shard_path.with_suffix(".jsonl.partial")
    if not shard_path.exists():
        with artifact_lock(shard_path, every_rank=True):
            if not shard_path.exists():
                with timed_build() as own:  # its rollouts, less a policy trained for them on the way
                    _run_shard(cfg, ctx, mine, all_episodes, limit, partial, label)
                atomic_write_text(shard_path.with_name(shard_path.name + SECONDS_SUFFIX), f"{own[0]:.3f}\n")
                os.replace(partial, shard_path)
                note_built(entry_id(folder), own[0])
    note_reused(entry_id(folder), shard_seconds(shard_path))  # (not when this job built it)
    shards = [folder / f"shard-{i}-of-{count}.jsonl" for i in range(count)]
    if world_size() > 1 and rank() != 0:  # rank 0 merges the ranks' shards
        return {"shard": shard_path}
    if world_size() > 1:
        for i, shard in enumerate(shards):
            wait_for_other_rank(shard, shard.exists, f"rank {i}")
    elif not all(shard.exists() for shard in shards):
        print(f"shard {index}/{count} written to {shard_path}; the merge waits for the other shards")
        return {"shard": shard_path}
    for i in range(count):
        _complete_shard(cfg, ctx, folder / f"shard-{i}-of-{count}.jsonl", all_episodes[i::count], all_episodes,
                        limit, label)
    scenes = {e.episode_id: e.scene_id for e in all_episodes}
    records = [{**r, "scene_id": scenes[r["episode_id"]]} for r in merge_shards(folder, count, list(scenes))]
    summary = aggregate(records, METRIC_KEYS, seed=int(cfg.seed))
    summary["parse_failures"] = {"mean": sum(r["parse_failures"] for r in records) / max(1, sum(r["decisions"] for r in records))}
    for ending in ENDINGS:
        summary[f"ended_by_{ending}"] = {"mean": sum(r.get("ended_by") == ending for r in records) / max(1, len(records))}
    atomic_write_json(folder / "summary.json", summary)
    return {**summary, "records": records, "folder": folder}


def shard_seconds(shard: Path) -> float | None:
    """The seconds the rollouts of ``shard`` took when it was written (None: not recorded)."""
    try:
        return float(shard.with_name(shard.name + SECONDS_SUFFIX).read_text())
    except (OSError, ValueError):
        return None


def _run_shard(cfg: DictConfig, ctx: RunContext, mine: list[Episode], all_episodes: list[Episode],
               limit: int | None, partial: Path, label: str | None) -> None:
    """Roll out the shard's episodes not yet in ``partial`` (resumed), appending their records."""
    with MetricsWriter(partial) as writer:
        done = set(writer.ids)
        todo = [e for e in mine if e.episode_id not in done]
        if done:
            print(f"eval: resuming {partial}: {len(done)} of {len(mine)} episodes already recorded")
        job = rollout_job(cfg, ctx, keep_frames=int(cfg.eval.maps), step_limit=limit)
        results = run_rollouts(job, todo, int(cfg.eval.num_workers),
                               description=f"eval {label or ''}".strip(),
                               on_result=lambda r: writer.write(r.episode_id, r.record()))
    _pictures(cfg, ctx, results, all_episodes)


def _complete_shard(cfg: DictConfig, ctx: RunContext, path: Path, episodes: list[Episode],
                    all_episodes: list[Episode], limit: int | None, label: str | None) -> None:
    """Re-run the episodes of a finished shard that its file lacks (its last whole line lost, or a
    line cut mid-way), with a warning naming the file: it is resumed as the ``.partial`` it was."""
    partial = path.with_suffix(".jsonl.partial")
    with artifact_lock(path):
        if path.exists():  # (else a job re-running it was killed: its partial resumes)
            missing = _missing_records(path, episodes)
            if not missing:
                return
            log.warning("%s: the records of %d of its %d episodes are missing (%s); running them again", path,
                        len(missing), len(episodes), ", ".join(missing[:5]))
            os.replace(path, partial)
        _run_shard(cfg, ctx, episodes, all_episodes, limit, partial, label)
        os.replace(partial, path)


def _missing_records(path: Path, episodes: list[Episode]) -> list[str]:
    """The ids of ``episodes`` without a whole record in ``path`` (a last line cut short is none)."""
    recorded = {r["episode_id"] for r in read_metrics(path, whole_lines=True)}
    return [e.episode_id for e in episodes if e.episode_id not in recorded]


def rollout_job(cfg: DictConfig, ctx: RunContext, keep_frames: int = 0, step_limit: int | None = None) -> RolloutJob:
    """The evaluation's rollouts: the configured policy (its artifact built when missing), memory and
    ``eval.ablate``."""
    return rollouts.policy_job(cfg, ctx, policy.artifact(cfg, ctx), step_limit, keep_frames, cfg.eval.get("ablate"))


@functools.lru_cache(maxsize=4)
def _scene_simulator(sim_cfg: tuple) -> Any:
    return SIMULATORS.build(dict(sim_cfg))


def scene_semantics(cfg: DictConfig, scene_id: str) -> tuple[SceneSemantics, Any]:
    """Semantics (and the occupancy grid, when the simulator has one) of a scene, for pictures."""
    sim = _scene_simulator(tuple(sorted(resolved_dict(cfg.simulator).items())))
    semantics = sim.load_scene(scene_id)
    return semantics, sim.navigation_map()


def _pictures(cfg: DictConfig, ctx: RunContext, results: list[EpisodeResult], split: list[Episode]) -> None:
    """Top-down maps and videos of the episodes whose frames were kept."""
    kept = [r for r in results if r.frames is not None]
    if not kept:
        return
    by_id = {e.episode_id: e for e in split}
    out = ctx.run_dir / "episodes"
    out.mkdir(parents=True, exist_ok=True)
    for r in kept:
        episode = by_id[r.episode_id]
        semantics, occupancy = scene_semantics(cfg, episode.scene_id)
        name = r.episode_id.replace("/", "_")
        png = out / f"{name}.png"
        reference = np.array([position_to_xy(p) for p in episode.reference_path])
        plot_topdown(semantics, png, reference_path=reference, trajectory=r.trajectory,
                     occupancy=occupancy, title=f"{r.episode_id}  SR={r.metrics['sr']:.0f} NE={r.metrics['ne']:.2f} m")
        ctx.logger.log_image(f"map/{name}", png)
        video = video_format(cfg.eval.video)
        if video is not None:
            pictures = topdown_video_frames(semantics, r.frames, r.trajectory, reference, occupancy, title=r.episode_id)
            save_video(pictures, out / f"{name}.{video}")

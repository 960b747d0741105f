"""The stage graph and its artifacts: episodes → encoder → demos → sft → eval.

Each ``*_artifact`` function returns the cache folder of one stage, keyed by the hash of exactly
the config that determines it, and builds it first (atomically) when it is missing, so a τ sweep
trains SFT once and a killed stage starts over cleanly. Stages call these; nothing else decides
what is cached.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.artifacts import artifact_path, build_once, building
from decovln.core.bases import base_fingerprint
from decovln.core.components import rollout_parts
from decovln.core.config import plain
from decovln.core.demos import EpisodeWriter
from decovln.core.encoders import encoder_key, ensure_encoder, load_encoder_from
from decovln.core.episodes import episodes_key, load_episodes, load_ground_truth
from decovln.core.expert_policy import ExpertPolicy
from decovln.core.interfaces import POLICIES, SIMULATORS, SceneSemantics, TrainablePolicy
from decovln.core.parallel import RolloutJob, run_rollouts
from decovln.core.tasks import RunContext
from decovln.core.types import Episode


def episodes_for(cfg: DictConfig, ctx: RunContext, split: str) -> list[Episode]:
    """The cached episodes of a split, each with its dense expert locations in ``info["gt_locations"]``
    (the nDTW reference, as VLN-CE uses the ``_gt.json.gz`` locations)."""
    episodes = load_episodes(cfg, split, ctx.cache_dir)
    ground_truth = load_ground_truth(cfg, split, ctx.cache_dir)
    for e in episodes:
        if e.episode_id in ground_truth:
            e.info["gt_locations"] = ground_truth[e.episode_id]["locations"]
    return episodes


def encoder_loader(cfg: DictConfig, ctx: RunContext) -> functools.partial:
    """A picklable loader of the pretrained encoder (trained now if it is not cached)."""
    return functools.partial(load_encoder_from, str(ensure_encoder(cfg, ctx.cache_dir, ctx.logger)))


# --------------------------------------------------------------------------- demos
DEMOS_FORMAT = 2  # 2: demos also store the encoder's depth estimates


def demos_key(cfg: DictConfig) -> dict[str, Any]:
    return {
        "format": DEMOS_FORMAT,
        "episodes": episodes_key(cfg),
        "encoder": encoder_key(cfg),
        "expert": plain(cfg.expert),
        "collect": {k: v for k, v in plain(cfg.collect).items() if k not in ("num_workers", "num_envs")},
    }


def demos_artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    """Expert demonstrations on the train split, with stochastic steps (``task=collect``)."""
    path = artifact_path(ctx.cache_dir, "demos", demos_key(cfg))
    return build_once(path, lambda: _collect_demos(cfg, ctx, path))


def _collect_demos(cfg: DictConfig, ctx: RunContext, path: Path) -> None:
    episodes = episodes_for(cfg, ctx, cfg.collect.split)
    if cfg.collect.num_episodes is not None:
        episodes = episodes[: int(cfg.collect.num_episodes)]
    with building(path, demos_key(cfg)) as tmp:
        job = RolloutJob(
            rollout_parts,
            dict(
                simulator=plain(cfg.simulator),
                memory=plain(cfg.memory),
                policy=ExpertPolicy(float(cfg.collect.noise), int(cfg.collect.noise_length), int(cfg.seed)),
                expert=plain(cfg.expert),
                num_envs=int(cfg.collect.num_envs),
                encoder_loader=encoder_loader(cfg, ctx),
                hooks=[EpisodeWriter(tmp, only_successful=bool(cfg.collect.only_successful))],
                step_noise=(float(cfg.collect.forward_noise), float(cfg.collect.turn_noise)),
            ),
        )
        results = run_rollouts(job, episodes, int(cfg.collect.num_workers), description="collect demos")
        kept = sum(1 for p in tmp.iterdir() if (p / "meta.json").is_file())
        sr = sum(r.metrics["sr"] for r in results) / max(1, len(results))
        ctx.logger.log_metrics({"collect/episodes": len(results), "collect/kept": kept, "collect/expert_sr": sr})
        print(f"collected {len(results)} expert episodes (noisy steps), expert SR {sr:.1%}, kept {kept}")


# --------------------------------------------------------------------------- policies
def is_trainable(cfg: DictConfig) -> bool:
    return issubclass(POLICIES.get(cfg.policy.name), TrainablePolicy)


TRAINING_OPTIONS = ("max_epochs", "max_steps", "precision", "accumulate_grad_batches", "gradient_clip_val")


def sft_key(cfg: DictConfig) -> dict[str, Any]:
    """Demos, memory, policy, the SFT options, the trainer options that change the weights, seed; and
    the packaged base the policy starts from (``policy.pretrained=base:<name>``), by its own key."""
    trainer = {k: v for k, v in plain(cfg.trainer).items() if k in TRAINING_OPTIONS}
    sft = {k: v for k, v in plain(cfg.sft).items() if k != "resume"}
    key = {"demos": demos_key(cfg), "memory": plain(cfg.memory), "policy": plain(cfg.policy),
           "sft": sft, "trainer": trainer, "seed": int(cfg.seed)}
    base = base_fingerprint(cfg.policy.get("pretrained"))
    return key if base is None else {**key, "base": base}


def sft_path(cfg: DictConfig, ctx: RunContext) -> Path:
    """Where the SFT artifact of ``cfg`` lives (complete or not)."""
    return artifact_path(ctx.cache_dir, "sft", sft_key(cfg))


def sft_artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    from decovln.core.stages.sft import train_sft

    path = sft_path(cfg, ctx)
    return build_once(path, lambda: train_sft(cfg, ctx, path))


def policy_checkpoint(cfg: DictConfig, ctx: RunContext) -> str | None:
    """The folder the evaluated policy loads from: ``eval.checkpoint``, or the ECF artifact (with a
    ``correction``), or the SFT artifact."""
    if cfg.eval.checkpoint is not None:
        return str(cfg.eval.checkpoint)
    if not is_trainable(cfg):
        return None
    if cfg.correction.name != "none":
        from decovln.core.ecf import ecf_artifact

        return str(ecf_artifact(cfg, ctx))
    return str(sft_artifact(cfg, ctx))


def policy_key(cfg: DictConfig, ctx: RunContext) -> Any:
    if cfg.eval.checkpoint is not None:
        return {"checkpoint": str(Path(cfg.eval.checkpoint).resolve())}
    if not is_trainable(cfg):
        return plain(cfg.policy)
    if cfg.correction.name != "none":
        from decovln.core.ecf import ecf_key

        return ecf_key(cfg)
    return sft_key(cfg)


def evaluation_job(cfg: DictConfig, ctx: RunContext, keep_frames: int = 0, step_limit: int | None = None) -> RolloutJob:
    return RolloutJob(
        rollout_parts,
        dict(
            simulator=plain(cfg.simulator),
            memory=plain(cfg.memory),
            policy=plain(cfg.policy),
            expert=plain(cfg.expert),
            num_envs=int(cfg.eval.num_envs),
            checkpoint=policy_checkpoint(cfg, ctx),
            encoder_loader=encoder_loader(cfg, ctx),
            step_limit=step_limit,
            ablate=cfg.eval.get("ablate"),
        ),
        keep_frames=keep_frames,
    )


@functools.lru_cache(maxsize=4)
def _scene_simulator(sim_cfg: tuple) -> Any:
    return SIMULATORS.build(dict(sim_cfg))


def scene_semantics(cfg: DictConfig, scene_id: str) -> tuple[SceneSemantics, Any]:
    """Semantics (and the occupancy grid, when the simulator has one) of a scene, for pictures."""
    sim = _scene_simulator(tuple(sorted(plain(cfg.simulator).items())))
    semantics = sim.load_scene(scene_id)
    return semantics, sim.navigation_map()

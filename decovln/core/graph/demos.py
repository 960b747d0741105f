"""Expert demonstrations on the train split, with DART-style noisy steps (``task=collect``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.artifacts import artifact_path, build_once, building
from decovln.core.builders import rollout_parts
from decovln.core.config import resolved_dict
from decovln.core.demos import EpisodeWriter
from decovln.core.expert_policy import ExpertPolicy
from decovln.core.graph import encoder, episodes
from decovln.core.parallel import RolloutJob, run_rollouts
from decovln.core.tasks import RunContext

FORMAT = 2  # 2: demos also store the encoder's depth estimates


def key(cfg: DictConfig) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "episodes": episodes.key(cfg),
        "encoder": encoder.key(cfg),
        "expert": resolved_dict(cfg.expert),
        "collect": {k: v for k, v in resolved_dict(cfg.collect).items() if k not in ("num_workers", "num_envs")},
    }


def path(cfg: DictConfig, ctx: RunContext) -> Path:
    """Where the demos of ``cfg`` live (complete or not)."""
    return artifact_path(ctx.cache_dir, "demos", key(cfg))


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    target = path(cfg, ctx)
    return build_once(target, lambda: _collect(cfg, ctx, target))


def _collect(cfg: DictConfig, ctx: RunContext, target: Path) -> None:
    split = episodes.for_split(cfg, ctx, cfg.collect.split)
    if cfg.collect.num_episodes is not None:
        split = split[: int(cfg.collect.num_episodes)]
    with building(target, key(cfg)) as tmp:
        job = RolloutJob(
            rollout_parts,
            dict(
                simulator=resolved_dict(cfg.simulator),
                memory=resolved_dict(cfg.memory),
                policy=ExpertPolicy(float(cfg.collect.noise), int(cfg.collect.noise_length), int(cfg.seed)),
                expert=resolved_dict(cfg.expert),
                num_envs=int(cfg.collect.num_envs),
                encoder_loader=encoder.loader(cfg, ctx),
                hooks=[EpisodeWriter(tmp, only_successful=bool(cfg.collect.only_successful))],
                step_noise=(float(cfg.collect.forward_noise), float(cfg.collect.turn_noise)),
            ),
        )
        results = run_rollouts(job, split, int(cfg.collect.num_workers), description="collect demos")
        kept = sum(1 for p in tmp.iterdir() if (p / "meta.json").is_file())
        sr = sum(r.metrics["sr"] for r in results) / max(1, len(results))
        ctx.logger.log_metrics({"collect/episodes": len(results), "collect/kept": kept, "collect/expert_sr": sr})
        print(f"collected {len(results)} expert episodes (noisy steps), expert SR {sr:.1%}, kept {kept}")

"""The rollout job of a trained policy in closed loop: one builder for every stage that rolls one
out — the evaluation (``graph.eval``) and the SFT's weight selection (``graph.selection``) — so both
run the same loop with the same simulator, memory, expert, step limit and chunk execution."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from decovln.pipeline.builders import rollout_parts
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph import encoder, episodes
from decovln.pipeline.parallel import RolloutJob
from decovln.pipeline.tasks import RunContext


def action_steps(cfg: DictConfig) -> int | None:
    """``eval.action_steps``: the actions of each chunk executed before the policy decides again."""
    n = cfg.eval.get("action_steps")
    if n is None:
        return None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"eval.action_steps={n!r}: must be a whole number >= 1, or null to execute "
                         "every action of each chunk")
    return n


def key(cfg: DictConfig) -> dict[str, int]:
    """The rollout options for a cache key: ``action_steps`` only when set (keys as before it existed)."""
    steps = action_steps(cfg)
    return {} if steps is None else {"action_steps": steps}


def parts_key(cfg: DictConfig) -> dict:
    """What a rollout reads besides its policy, episode ids and step limit, for a cache key: memory,
    simulator, expert, the episodes' own key and the rollout options (``key``)."""
    return {"memory": resolved_dict(cfg.memory), "simulator": resolved_dict(cfg.simulator),
            "expert": resolved_dict(cfg.expert), "episodes": episodes.key(cfg), **key(cfg)}


def policy_job(cfg: DictConfig, ctx: RunContext, checkpoint: str | Path | None, step_limit: int | None,
               keep_frames: int = 0, ablate: str | None = None) -> RolloutJob:
    """Rollouts of ``cfg``'s policy with the weights in ``checkpoint`` (None: untrained or none)
    under ``cfg``'s memory, ``step_limit`` steps at most, ``ablate`` denying it one input."""
    return RolloutJob(
        rollout_parts,
        dict(
            simulator=resolved_dict(cfg.simulator),
            memory=resolved_dict(cfg.memory),
            policy=resolved_dict(cfg.policy),
            expert=resolved_dict(cfg.expert),
            num_envs=int(cfg.eval.num_envs),
            checkpoint=None if checkpoint is None else str(checkpoint),
            encoder_loader=encoder.loader(cfg, ctx),
            step_limit=step_limit,
            ablate=ablate,
            action_steps=action_steps(cfg),
        ),
        keep_frames=keep_frames,
    )

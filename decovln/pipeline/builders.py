"""Building the parts of a rollout from config nodes (through the registries only)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from decovln.core.interfaces import (
    EXPERTS,
    MEMORY,
    POLICIES,
    RECENT_FRAMES,
    SIMULATORS,
    MemoryStrategy,
    Policy,
    Simulator,
)
from decovln.core.rollout import RolloutHook
from decovln.pipeline.cache import load_error
from decovln.pipeline.eval_ablation import ablated_policy
from decovln.pipeline.parallel import RolloutParts


def build_simulators(sim_cfg: Mapping[str, Any], count: int,
                     step_noise: tuple[float, float] | None = None) -> list[Simulator]:
    """``count`` simulators; ``step_noise`` (forward m, turn deg) replaces the configured noise."""
    sims = [SIMULATORS.build(sim_cfg) for _ in range(count)]
    if step_noise is not None:
        for sim in sims:
            sim.set_step_noise(*step_noise)
    return sims


def memory_factory(memory_cfg: Mapping[str, Any]) -> Callable[[], MemoryStrategy]:
    """Builds the configured memory strategy once now (a bad option fails here, in the main
    process, as does a ``recent_window`` other than the loop's ``RECENT_FRAMES``), then per episode."""
    memory_cfg = dict(memory_cfg)
    memory = MEMORY.build(memory_cfg)
    if memory.recent_window != RECENT_FRAMES:
        raise ValueError(
            f"memory.recent_window={memory.recent_window}: the loop gives the policy the last {RECENT_FRAMES} frames "
            f"apart from the memory (decovln.core.interfaces.RECENT_FRAMES); set memory.recent_window={RECENT_FRAMES}"
        )
    return lambda: MEMORY.build(memory_cfg)


def build_policy(policy_cfg: Mapping[str, Any] | Policy, checkpoint: str | None = None) -> Any:
    """A policy from its config (or as given), or a trained one from ``checkpoint`` (its class's ``load``)."""
    if isinstance(policy_cfg, Policy):
        return policy_cfg
    if checkpoint is None:
        return POLICIES.build(policy_cfg)
    cls = POLICIES.get(policy_cfg["name"])
    try:
        return cls.load(checkpoint)
    except (OSError, RuntimeError, ValueError, KeyError) as exc:  # safetensors' errors are among these
        raise load_error(checkpoint, exc, f"it is not a {policy_cfg['name']} policy folder that save() wrote; "
                                          "delete that cache entry to retrain, or fix eval.checkpoint") from None


def rollout_parts(
    simulator: Mapping[str, Any],
    memory: Mapping[str, Any] | None,
    policy: Mapping[str, Any] | Policy,
    num_envs: int,
    expert: Mapping[str, Any] | None = None,
    checkpoint: str | None = None,
    encoder_loader: Callable[[], Any] | None = None,
    hooks: Sequence[RolloutHook] = (),
    step_noise: tuple[float, float] | None = None,
    per_step: bool = False,
    step_limit: int | None = None,
    ablate: str | None = None,
    action_steps: int | None = None,
) -> RolloutParts:
    """Everything one rollout worker needs (module-level, so a spawned worker can call it);
    ``memory``: its config node (``None``: no historical memory); ``policy``: its config node, or a
    policy instance (picklable); ``step_noise``: see ``build_simulators``;
    ``ablate``: the policy is denied one input (``decovln.pipeline.eval_ablation``); ``action_steps``:
    the actions of each chunk executed before the policy decides again (``None``: all)."""
    return RolloutParts(
        sims=build_simulators(simulator, num_envs, step_noise),
        policy=ablated_policy(build_policy(policy, checkpoint), ablate),
        make_memory=memory_factory(memory) if memory is not None else None,
        encoder=encoder_loader() if encoder_loader is not None else None,
        expert=EXPERTS.build(expert) if expert is not None else None,
        hooks=list(hooks),
        per_step=per_step,
        step_limit=step_limit,
        action_steps=action_steps,
    )

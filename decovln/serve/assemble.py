"""Building the server's engine from the composed config, the way evaluation builds its parts.

The policy is the configured one (a trainable policy loads ``serve.checkpoint``, else the
pipeline's cached SFT / ECF artifact, as ``task=eval`` does), the memory comes from the pipeline's
memory factory, frames are encoded by the pipeline's encoder, and a geometry-only simulator checks the
episodes robots stream (and gives a reference policy that needs the expert the episode's scene); it
keeps the scenes and geodesic fields of ``serve.max_sessions`` sessions at most (each checked
episode adds a field, which a long-running server would otherwise keep).
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from decovln.core.interfaces import EXPERTS, MEMORY, SIMULATORS
from decovln.pipeline.builders import build_policy, memory_factory
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.graph import encoder as encoder_artifact
from decovln.pipeline.graph import policy as policy_artifact
from decovln.pipeline.tasks import RunContext
from decovln.serve.engine import PolicyEngine


def build_engine(cfg: DictConfig, ctx: RunContext) -> tuple[PolicyEngine, dict[str, Any]]:
    """The engine and the metadata the server announces in its welcome and health replies."""
    memory_cfg = resolved_dict(cfg.memory)
    if MEMORY.get(memory_cfg["name"]).requires_depth:
        raise ValueError(f"memory={memory_cfg['name']} needs depth, and the robot streams RGB only; "
                         "choose an RGB memory (amr, amr_streaming, uniform, recent)")
    make_memory = memory_factory(memory_cfg)
    checkpoint = cfg.serve.checkpoint if cfg.serve.checkpoint is not None else policy_artifact.artifact(cfg, ctx)
    policy = build_policy(resolved_dict(cfg.policy), None if checkpoint is None else str(checkpoint))
    encoder = encoder_artifact.loader(cfg, ctx)() if cfg.serve.encode_frames else None
    expert = EXPERTS.build(resolved_dict(cfg.expert)) if policy.needs_expert else None
    node = resolved_dict(cfg.simulator)
    sessions = int(cfg.serve.max_sessions)  # the scenes and geodesic fields live sessions need, no more
    caches = {k: v for k, v in {"scene_cache_size": sessions, "field_cache_size": 2 * sessions}.items() if k in node}
    sim_cfg = {**node, "render_observations": False, **caches}
    make_simulator = lambda: SIMULATORS.build(sim_cfg)  # noqa: E731  (built when a robot streams an episode)
    engine = PolicyEngine(policy, make_memory, encoder, expert, make_simulator)
    metadata = {"policy": cfg.policy.name, "memory": memory_cfg["name"], "encoder": cfg.encoder.name if encoder else None,
                "forward_step": float(cfg.simulator.forward_step), "turn_angle": float(cfg.simulator.turn_angle)}
    return engine, metadata

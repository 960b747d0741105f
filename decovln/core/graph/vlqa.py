"""The visual-language QA set mixed into corrective fine-tuning: frames rendered from the scenes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from decovln.core.artifacts import artifact_path, build_once, building
from decovln.core.config import resolved_dict
from decovln.core.interfaces import SIMULATORS
from decovln.core.tasks import RunContext
from decovln.core.vlqa import write_qa_set


def key(cfg: DictConfig) -> dict[str, Any]:
    return {"simulator": resolved_dict(cfg.simulator), "frames_per_scene": int(cfg.ecf.vlqa_frames_per_scene), "seed": int(cfg.seed)}


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    path = artifact_path(ctx.cache_dir, "vlqa", key(cfg))

    def build() -> None:
        with building(path, key(cfg)) as tmp:
            count = write_qa_set(SIMULATORS.build(resolved_dict(cfg.simulator)), tmp, int(cfg.ecf.vlqa_frames_per_scene), int(cfg.seed))
            print(f"VL QA set: {count} questions")

    return build_once(path, build)

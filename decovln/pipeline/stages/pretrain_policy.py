"""``task=pretrain_policy``: build a packaged policy base (``policy.pretrained=base:<name>``).

The base is the SFT artifact of its recipe (``task.common`` then ``task.recipes.<task.base>``, or ``task.recipe``) — overrides composed over this run's scale, by
default a world the main job never sees (its own seed, so other houses and episodes), more houses
and more passes than the main job can afford — trained through the ``sft`` stage and cache (from
scratch, unless the recipe continues another base with ``policy.pretrained=base:<name>``), then
exported into ``decovln/bases/<task.base>`` (or ``task.output``) with its weights in float16, its
SFT key and checksums in the marker and ``base.json``: recipe, command, held-out scores.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from omegaconf.errors import InterpolationKeyError
from safetensors.torch import load_file, save_file

from decovln.core.bases import BASE_INFO, BASES_DIR
from decovln.core.distributed import rank
from decovln.core.entries import COMPLETE_MARKER
from decovln.core.progress import console
from decovln.pipeline.cache import building
from decovln.pipeline.config import compose_config
from decovln.pipeline.graph import sft
from decovln.pipeline.report.sweep import parse_override
from decovln.pipeline.tasks import TASKS, RunContext

WEIGHTS = "model.safetensors"


def recipe(cfg: DictConfig) -> list[str]:
    """``task.common`` then ``task.recipe`` (by default the entry of ``task.base`` in ``task.recipes``)."""
    try:
        return [str(o) for o in [*(cfg.task.get("common") or []), *cfg.task.recipe]]
    except InterpolationKeyError:
        valid = ", ".join(cfg.task.get("recipes") or {}) or "none"
        raise ValueError(f"task.base={cfg.task.base!r}: no recipe for it in conf/task/pretrain_policy.yaml's "
                         f"recipes (valid: {valid}); add one there, or give task.recipe='[...]'") from None


def recipe_config(cfg: DictConfig) -> DictConfig:
    """The config the base trains under: this run's scale and paths, then its recipe; from scratch
    (``policy.pretrained=null``) unless the recipe sets ``policy.pretrained`` (a base it continues)."""
    base = [f"scale={cfg.scale_name}", f"paths.runs={cfg.paths.runs}", f"paths.cache={cfg.paths.cache}",
            f"logger={cfg.logger.name}", "task=sft"]
    overrides = recipe(cfg)
    starts = [value for key, value in map(parse_override, overrides) if key == "policy.pretrained"]
    if f"base:{cfg.task.base}" in starts:
        raise ValueError(f"task.base={cfg.task.base!r}: its recipe sets policy.pretrained=base:{cfg.task.base}, "
                         "the base it would overwrite; continue another base, or drop the option to train from scratch")
    return compose_config([*base, *overrides, *([] if starts else ["policy.pretrained=null"])])


def export_base(artifact: Path, out: Path, key: dict[str, Any], info: dict[str, Any]) -> None:
    """Copy the SFT artifact to ``out`` atomically, float32 weights stored as float16 (loaded back
    in the policy's dtype), with ``base.json``; the marker keeps the SFT key."""
    with building(out, key) as tmp:
        for f in artifact.iterdir():
            if f.name == COMPLETE_MARKER:
                continue
            if f.name == WEIGHTS:
                weights = load_file(f)
                save_file({k: v.half() if v.dtype == torch.float32 else v for k, v in weights.items()},
                          tmp / WEIGHTS, metadata={"format": "pt"})
            else:
                shutil.copy2(f, tmp / f.name)
        (tmp / BASE_INFO).write_text(json.dumps(info, indent=2, default=str))


@TASKS.register("pretrain_policy")
def pretrain_policy(cfg: DictConfig, ctx: RunContext) -> dict[str, Any]:
    base_cfg = recipe_config(cfg)
    out = Path(cfg.task.output) if cfg.task.output else BASES_DIR / str(cfg.task.base)
    console.print(f"pretrain_policy: base {cfg.task.base!r} = policy {base_cfg.policy.name!r} trained with "
                  f"{' '.join(recipe(cfg))} (scale={cfg.scale_name})")
    started = time.time()
    artifact = sft.artifact(base_cfg, ctx)
    if rank() != 0:  # data-parallel: rank 0 exports the base
        return {"path": str(out), "sft_artifact": str(artifact)}
    ablation = artifact / sft.ABLATION_FILE
    held_out = json.loads(ablation.read_text()) if ablation.exists() else {}
    if held_out:
        sft.report_ablation(held_out, ctx)
    info = {
        "name": str(cfg.task.base), "policy": base_cfg.policy.name, "scale": cfg.scale_name,
        "recipe": recipe(cfg), "command": f"python -m decovln task=pretrain_policy task.base={cfg.task.base}",
        "built": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "build_seconds_this_run": round(time.time() - started, 1),
        "held_out_houses": held_out,
    }
    export_base(artifact, out, sft.key(base_cfg), info)
    size = sum(f.stat().st_size for f in out.iterdir()) / 2**20
    console.print(f"pretrain_policy: wrote {out} ({size:.1f} MiB); runs start from it with "
                  f"policy.pretrained=base:{cfg.task.base}")
    return {"path": str(out), "sft_artifact": str(artifact)}

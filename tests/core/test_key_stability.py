"""Cache keys stay where they were: every artifact key of every row of the smoke and small main jobs
(both datasets) equals the one recorded in ``key_hashes.json``. A refactoring that moves a key
would silently rebuild every cache and orphan the checked-in tables' caches; a change that means
to move keys (a new recipe) records them again, in the same commit:

    DECOVLN_RECORD_KEYS=1 python -m pytest -q tests/core/test_key_stability.py

A job with ``trainer.precision=auto`` would key on what it resolves to; the record is of the defaults
(``32-true``), and ``auto`` is taken as resolved on a CPU with bf16 kernels, so it holds on any machine.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from decovln.core.atomic import atomic_write_json
from decovln.core.entries import config_hash
from decovln.pipeline.graph import sft
from decovln.pipeline.training import strategy
from tests.conftest import CONF_DIR, compose_config
from tests.core.test_cache_keys import KEYS

RECORD = Path(__file__).with_name("key_hashes.json")
JOBS = {f"{scale} {dataset}": [f"scale={scale}", f"dataset={dataset}", "logger=none"]
        for scale in ("smoke", "small") for dataset in ("r2r_style", "rxr_style")}
ROWS: dict[str, list[str]] = yaml.safe_load((CONF_DIR / "task" / "pipeline.yaml").read_text())["rows"]
WORLD = ("episodes", "encoder", "demos", "eval")  # every row's; a trained row adds its SFT's and its selection's
CORRECTION = ("correction", "ecf", "vlqa")  # and a corrected row these


def row_keys(tmp_path: Path, job: list[str], row: list[str]) -> dict[str, str]:
    cfg = compose_config([*job, *row], runs_dir=tmp_path)
    names = [*WORLD, *(("sft", "selection-rollouts") if sft.is_trainable(cfg) else ()),
             *(CORRECTION if cfg.correction.name != "none" else ())]
    return {name: config_hash(KEYS[name](cfg, tmp_path)) for name in names}


def test_every_main_job_key_is_the_recorded_one(tmp_path, monkeypatch):
    monkeypatch.setattr(strategy, "cpu_has_bf16", lambda: True)
    keys = {f"{job} / {label}": row_keys(tmp_path, overrides, row)
            for job, overrides in JOBS.items() for label, row in ROWS.items()}
    if os.environ.get("DECOVLN_RECORD_KEYS"):
        atomic_write_json(RECORD, keys)
        pytest.skip(f"recorded {len(keys)} rows' keys in {RECORD}")
    recorded = json.loads(RECORD.read_text())
    moved = {f"{row}: {name}" for row, names in keys.items() for name, digest in names.items()
             if recorded.get(row, {}).get(name) != digest}
    assert set(keys) == set(recorded), "rows differ from the record: record the keys again (module docstring)"
    assert not moved, f"{len(moved)} keys moved: {sorted(moved)[:8]} (a recipe change records them again: module docstring)"

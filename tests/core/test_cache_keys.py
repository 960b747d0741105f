"""Cache keys: every option that changes an evaluation's numbers changes its key, resolved."""

from __future__ import annotations

from pathlib import Path

import pytest

from decovln.core.artifacts import config_hash
from decovln.core.loggers import NoLogger
from decovln.core.stages.eval import eval_key
from decovln.core.tasks import RunContext
from tests.conftest import compose_config

BASE = ["scale=smoke", "logger=none", "policy=forward", "memory=uniform"]


def key(tmp_path: Path, *overrides: str) -> str:
    cfg = compose_config([*BASE, *overrides], runs_dir=tmp_path)
    ctx = RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger())
    return config_hash(eval_key(cfg, ctx, ["ep0", "ep1"], 100, None))


@pytest.mark.parametrize("override", [
    "seed=1",                           # the seed (the simulator's and dataset's ${seed} too)
    "dataset.min_length=5.0",           # the episodes: dataset options
    "dataset=rxr_style",
    "simulator.forward_noise=0.1",      # simulator options
    "memory=amr",                       # memory options
    "memory.k=4",
    "policy.turn=right",                # policy options
    "expert.goal_radius=0.4",           # the expert (ground truth and reference rows)
])
def test_every_option_that_changes_the_numbers_changes_the_eval_key(tmp_path, override):
    assert key(tmp_path, override) != key(tmp_path)


def test_the_eval_key_holds_no_interpolation_text(tmp_path):
    cfg = compose_config(BASE, runs_dir=tmp_path)
    text = str(eval_key(cfg, RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger()), [], None, None))
    assert "${" not in text
    assert key(tmp_path, "eval.num_workers=1") == key(tmp_path)  # how it runs is not what it computes

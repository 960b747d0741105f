"""The main job end to end at smoke scale, in a subprocess as a user runs it; the second run is cached."""

import os
import subprocess
import sys

import pytest

STAGE_WORK = ("pretraining it", "collected", "sft:", "expert ground truth", "eval ")


def run_pipeline(runs) -> subprocess.CompletedProcess:
    args = ["task=pipeline", "scale=smoke", "logger=none", f"paths.runs={runs}", "eval.num_workers=1",
            "collect.num_workers=1", "ecf.num_workers=1", "sft.val_fraction=0.25"]
    env = {**os.environ, "WANDB_MODE": "disabled", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "decovln", *args], capture_output=True, text=True, env=env,
                          timeout=900)


@pytest.mark.slow
@pytest.mark.timeout(900)  # the end-to-end job: minutes on 2 busy cores
def test_pipeline_runs_end_to_end_then_skips_every_cached_stage(tmp_path):
    first = run_pipeline(tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    log = first.stdout + first.stderr
    assert all(word in log for word in ("pretraining it", "collected", "sft:")), log[-3000:]
    tables = list(tmp_path.glob("pipeline/*/*/results.md"))
    assert len(tables) == 1
    text = tables[0].read_text()
    for row in ("random", "forward-until-collision", "seq2seq (RGB-D)", "vlm + uniform", "vlm + AMR", "AMR + CF", "expert (upper bound)"):
        assert f"| {row} |" in text
    assert "inputs ablated" in log and len(list(tmp_path.glob("cache/sft/*/input_ablation.json"))) == 3

    second = run_pipeline(tmp_path)
    assert second.returncode == 0, second.stderr[-3000:]
    log = second.stdout + second.stderr
    assert not [w for w in STAGE_WORK if w in log], "a cached stage ran again"
    again = sorted(tmp_path.glob("pipeline/*/*/results.md"))
    assert len(again) == 2 and again[0].read_text().split("\n", 1)[1] == again[1].read_text().split("\n", 1)[1]


def summary(sr: list[float]) -> dict:
    from decovln.core.metrics import aggregate

    records = [{"episode_id": f"e{i}", "ne": 1.0, "os": v, "sr": v, "spl": v, "ndtw": v, "sdtw": v} for i, v in enumerate(sr)]
    return {**aggregate(records, ("ne", "os", "sr", "spl", "ndtw", "sdtw")), "ended_by_stop": {"mean": 1.0},
            "records": records}


def test_the_table_compares_every_row_with_the_baseline_by_episode():
    from decovln.pipeline.stages.pipeline import header, table_rows

    rows = [("base", summary([0, 1, 0, 1])), ("better", summary([1, 1, 1, 1]))]
    assert header("base")[-2:] == ["ΔSR vs base", "ΔSPL vs base"]
    body = table_rows(rows, "base")
    assert body[0][-2:] == ["—", "—"] and body[1][-2].startswith("+50.0 [")
    assert len(table_rows(rows, None)[0]) == len(header(None))
    with pytest.raises(ValueError, match="task.baseline='nope' is not a row; valid: base, better"):
        table_rows(rows, "nope")


def test_a_table_without_rows_is_refused_before_any_work(tmp_path):
    from pathlib import Path

    from decovln.pipeline.loggers import NoLogger
    from decovln.pipeline.stages.pipeline import pipeline
    from decovln.pipeline.tasks import RunContext
    from tests.conftest import compose_config

    cfg = compose_config(["task=table", "scale=smoke", "logger=none"], runs_dir=tmp_path)
    with pytest.raises(ValueError, match="task.rows is empty"):
        pipeline(cfg, RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger()))
    assert not (tmp_path / "cache").exists()

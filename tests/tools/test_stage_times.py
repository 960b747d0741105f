"""``decovln.tools.stage_times``: the stages of checked-in cold jobs, side by side, from their job.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from decovln.tools.stage_times import main, stage_times

JOBS = Path(__file__).resolve().parents[2] / "runs" / "jobs"
A, B = JOBS / "main_small_cold_2026-12-24_a4f3bc9", JOBS / "main_small_cold_2026-12-25_64938da"


def test_a_job_splits_into_its_stages_in_build_order():
    stages, reused, wall = stage_times(B)
    built = json.loads((B / "job.json").read_text())["cache"]["built"]
    assert list(stages)[:3] == ["episodes 1", "encoder 1", "demos 1"]
    assert [k for k in stages if k.startswith("sft")] == ["sft 1", "sft 2", "sft 3"]
    assert sum(stages.values()) == pytest.approx(sum(built.values()))
    assert reused == 0 and wall == pytest.approx(1657.4995741844177)


def test_two_jobs_line_up_with_the_ratio_to_the_first(capsys):
    assert main([str(A), str(B)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"| stage | {A.name} (s) | {B.name} (s) | × {A.name} |")
    sft = next(line for line in lines if line.startswith("| sft 1 |")).rstrip(" |").split(" | ")
    a, b = stage_times(A)[0]["sft 1"], stage_times(B)[0]["sft 1"]
    assert sft[1:4] == [f"{a:.0f}", f"{b:.0f}", f"{b / a:.2f}"]
    assert lines[-1].startswith("| **job wall time** |")


def test_a_job_without_a_ledger_is_named(tmp_path):
    (tmp_path / "job.json").write_text(json.dumps({"seed": 0}))
    with pytest.raises(SystemExit, match="no cache ledger"):
        stage_times(tmp_path)

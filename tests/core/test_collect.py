"""task=collect at smoke scale: demos on disk, their size per step, and the collection rate."""

from __future__ import annotations

import pytest

from decovln.run import run_task


@pytest.mark.slow
def test_collect_reports_size_per_step_and_rate(make_cfg, tmp_path, capsys):
    cfg = make_cfg("task=collect", "collect.num_workers=1")
    first = run_task(cfg, tmp_path / "collect")
    assert first["episodes"] > 0 and first["frames"] > first["episodes"]
    assert first["bytes_per_step"] > 64 * 64 * 3 * 0.05 and first["episodes_per_second"] > 0
    assert "episodes/s" in capsys.readouterr().out
    again = run_task(cfg, tmp_path / "collect_again")  # cached: no rate, the same demos
    assert "episodes_per_second" not in again and again["bytes_per_step"] == first["bytes_per_step"]

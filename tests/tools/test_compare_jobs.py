"""decovln/tools/compare_jobs.py: two jobs of one seed paired by episode; jobs of different episodes refused."""

from __future__ import annotations

from importlib import import_module

import pytest

from tests.core.test_report import job, records


@pytest.fixture(scope="module")
def compare_jobs():
    return import_module("decovln.tools.compare_jobs")


def test_shared_rows_are_paired_by_episode(tmp_path, compare_jobs):
    job(tmp_path / "a", [], 0, {"vlm": records([0, 0, 1, 1]), "only in a": records([1])})
    job(tmp_path / "b", [], 0, {"vlm": records([1, 1, 1, 0])})
    [row] = compare_jobs.compare(tmp_path / "a", tmp_path / "b")
    assert row[0] == "vlm"
    assert row[1].startswith("50.0 → 75.0, +25.0 [")


def test_jobs_of_other_episodes_are_refused(tmp_path, compare_jobs):
    job(tmp_path / "a", [], 0, {"vlm": records([0, 1], lengths=[10.0, 12.0])})
    job(tmp_path / "b", [], 1, {"vlm": records([0, 1], lengths=[10.0, 9.0])})
    with pytest.raises(SystemExit, match="different episodes"):
        compare_jobs.compare(tmp_path / "a", tmp_path / "b")

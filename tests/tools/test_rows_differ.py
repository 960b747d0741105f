"""decovln/tools/rows_differ.py: per row, the episodes whose trajectory differs from a reference row and whose success flips."""

from __future__ import annotations

from importlib import import_module

import pytest

from tests.core.test_report import job, records


@pytest.fixture(scope="module")
def rows_differ():
    return import_module("decovln.tools.rows_differ")


def with_steps(recs: list[dict], steps: list[int]) -> list[dict]:
    return [{**r, "steps": s} for r, s in zip(recs, steps)]


def test_moved_won_and_lost_episodes_are_counted_against_the_reference_row(tmp_path, rows_differ):
    job(tmp_path, [], 0, {
        "default": with_steps(records([1, 0, 0, 1]), [10, 20, 30, 40]),
        "variant": with_steps(records([0, 1, 0, 1]), [12, 20, 31, 40]),
    })
    table = rows_differ.differ(rows_differ.rows_of(tmp_path), "default")
    assert table[0] == ["default", "50.0", "0 / 4", "0", "0"]
    assert table[1] == ["variant", "50.0", "3 / 4", "1", "1"]


def test_an_unknown_reference_row_is_named_with_the_rows_there_are(tmp_path, rows_differ):
    job(tmp_path, [], 0, {"default": records([1, 0])})
    with pytest.raises(SystemExit, match="'nope' is not a row of the job \\(rows: default\\)"):
        rows_differ.differ(rows_differ.rows_of(tmp_path), "nope")

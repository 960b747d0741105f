"""Development and test worlds (``decovln.core.protocol``): the tuning tools refuse a test world unless
forced, and say how to declare it."""

from __future__ import annotations

import runpy
import sys

import pytest

from decovln.core.protocol import check_tuning_world, development_seeds, is_development, seed_of
from tests.conftest import REPO


def test_seeds_below_100_and_the_bases_world_are_development_worlds():
    assert all(is_development(s) for s in (0, 1, 2, 99, 1000))
    assert not any(is_development(s) for s in (100, 101, 999, 1001))
    assert development_seeds([101, 2, 1000, 2, 150]) == [2, 1000]
    assert seed_of(["dataset=rxr_style", "seed=105"]) == 105 and seed_of(["+seed=3"]) == 3 and seed_of([]) == 0
    with pytest.raises(ValueError, match="seed must be an integer"):
        seed_of(["seed=abc"])


def test_a_tuning_tool_refuses_a_test_world_unless_forced():
    check_tuning_world(2, "tool")
    check_tuning_world(150, "tool", force=True)
    with pytest.raises(SystemExit, match=r"tool: seed=150 is a test world .* --force-test-world"):
        check_tuning_world(150, "tool")


@pytest.mark.parametrize("script, arguments", [
    (str(REPO / "benchmarks" / "learning_bench.py"), ["--runs", "{tmp}", "--world", "seed=123 dataset=rxr_style"]),
    ("decovln.tools.swap_gap", ["--runs", "{tmp}", "seed=123"]),
])
def test_the_learning_bench_and_swap_gap_refuse_a_test_world_before_building_anything(
        tmp_path, monkeypatch, script, arguments):
    monkeypatch.setattr(sys, "argv", [script, *(a.format(tmp=tmp_path) for a in arguments)])
    with pytest.raises(SystemExit, match="seed=123 is a test world"):
        if script.endswith(".py"):
            runpy.run_path(script, run_name="__main__")
        else:
            runpy.run_module(script, run_name="__main__")
    assert not any(tmp_path.iterdir())  # nothing built

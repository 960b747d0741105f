"""decovln/tools/selection_margins.py: how far apart the candidates of each held-out weight choice were."""

from __future__ import annotations

import json
from importlib import import_module

import pytest


@pytest.fixture(scope="module")
def margins():
    return import_module("decovln.tools.selection_margins")


def selection(cache, key: str, start: list[int], tuned: list[int], kept: str) -> None:
    folder = cache / "sft" / key
    folder.mkdir(parents=True)
    candidates = {"starting weights": {"sr": sum(start) / len(start), "successes": start},
                  "fine-tuned": {"sr": sum(tuned) / len(tuned), "successes": tuned}}
    (folder / "selection.json").write_text(json.dumps({"kept": kept, "candidates": candidates}))


def test_the_sign_test_is_exact_and_two_sided(margins):
    assert margins.sign_test(0, 0) == 1.0
    assert margins.sign_test(3, 3) == 1.0
    assert margins.sign_test(6, 0) == pytest.approx(2 / 64)
    assert margins.sign_test(0, 6) == pytest.approx(2 / 64)
    assert margins.sign_test(1, 9) == pytest.approx(2 * 11 / 1024)


def test_each_choice_counts_won_and_lost_episodes_and_the_margin_rule_turns_close_ones(tmp_path, margins):
    selection(tmp_path, "a", [0] * 10, [1] * 10, "fine-tuned")          # won 10: separated
    selection(tmp_path, "b", [1, 0, 0, 1], [0, 1, 1, 1], "fine-tuned")  # won 2, lost 1: a margin of 3 turns it
    selection(tmp_path, "c", [1, 1, 0, 0], [0, 0, 0, 0], "starting weights")
    rows = margins.choices([tmp_path])
    assert [(r["sft"], r["won"], r["lost"], r["start"], r["tuned"]) for r in rows] == [
        ("a", 10, 0, 0.0, 100.0), ("b", 2, 1, 50.0, 75.0), ("c", 0, 2, 50.0, 0.0)]
    text = margins.summary(rows, margin=3)
    assert text.startswith("3 choices; the held-out houses separate the candidates (sign test, p < 0.05) in 1, "
                           "the fine-tuning the better one in 1; 2 kept the fine-tuned weights")
    assert text.endswith("would keep the starting weights in 1")


def test_a_cache_without_selections_is_named(tmp_path, margins):
    with pytest.raises(SystemExit, match="no sft/\\*/selection.json under"):
        margins.choices([tmp_path])

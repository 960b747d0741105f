"""decovln/tools/swap_gap.py: the held-out swap gap split by kind of decision adds up to the whole gap."""

from __future__ import annotations

from importlib import import_module

import numpy as np
import pytest

from decovln.core.actions import Action
from decovln.core.types import Decision

F, L, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.STOP


@pytest.fixture(scope="module")
def swap_gap():
    return import_module("decovln.tools.swap_gap")


def test_each_decision_has_one_kind(swap_gap):
    decisions = [Decision(0, [F, F, F, F]), Decision(0, [S]), Decision(3, [F, F, F, F]), Decision(9, [F, F]),
                 Decision(5, [F, L, L, F]), Decision(9, [F, S])]
    kinds = [[name for name, test in swap_gap.KINDS.items() if test(d)] for d in decisions]
    assert kinds == [["first decision (t = 0)"]] * 2 + [["later, all forward"]] * 2 + [["later, a turn"], ["later, ends with STOP"]]


def test_the_kinds_shares_of_the_gap_add_up_to_the_whole(swap_gap):
    decisions = [Decision(0, [L, L, F, F]), Decision(4, [F, F, F, F]), Decision(8, [F, L, F, F]), Decision(12, [F, S])] * 5
    own = (np.array([1, 1, 1, 0] * 5, bool), np.tile([-1.0, -2.0, -3.0, -4.0], 5))
    swapped = (np.array([0, 1, 0, 0] * 5, bool), np.tile([-3.0, -2.0, -3.5, -4.5], 5))
    rows = {r[0]: r for r in swap_gap.gap_table(decisions, own, swapped)}
    assert rows["all"][1:5] == ["20 (100.0 %)", "75.0 / 25.0", "+50.0", "100 %"]
    assert rows["first decision (t = 0)"][3:] == ["+100.0", "50 %", "+2.000"]
    assert rows["later, all forward"][3:] == ["+0.0", "0 %", "+0.000"]
    assert rows["later, a turn"][3:] == ["+100.0", "50 %", "+0.500"]
    assert rows["later, ends with STOP"][3:] == ["+0.0", "0 %", "+0.500"]
    kinds = [r for name, r in rows.items() if name != "all"]
    assert sum(float(r[4].rstrip(" %")) for r in kinds) == pytest.approx(100)

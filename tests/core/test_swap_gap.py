"""docs/swap_gap.py: the held-out swap gap split by kind of decision adds up to the whole gap."""

from __future__ import annotations

import numpy as np
import pytest

from decovln.core.actions import Action
from decovln.core.types import Decision
from tests.conftest import docs_script

F, L, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.STOP


@pytest.fixture(scope="module")
def swap_gap():
    return docs_script("swap_gap")


def test_each_decision_has_one_kind(swap_gap):
    decisions = [Decision(0, [F, F, F, F]), Decision(3, [F, F, F, F]), Decision(5, [F, L, L, F]), Decision(9, [F, S])]
    kinds = [[name for name, test in swap_gap.KINDS.items() if test(d)] for d in decisions]
    assert kinds == [["first decision (t = 0)"], ["later, all forward"], ["later, a turn"], ["later, ends with STOP"]]


def test_the_kinds_shares_of_the_gap_add_up_to_the_whole(swap_gap):
    decisions = [Decision(0, [L, L, F, F]), Decision(4, [F, F, F, F]), Decision(8, [F, L, F, F]), Decision(12, [F, S])] * 5
    own = (np.array([1, 1, 1, 0] * 5, bool), np.full(20, -1.0))
    swapped = (np.array([0, 1, 0, 0] * 5, bool), np.full(20, -1.5))
    rows = {r[0]: r for r in swap_gap.gap_table(decisions, own, swapped)}
    assert rows["all"][2:5] == ["75.0 / 25.0", "+50.0", "100 %"]
    assert rows["first decision (t = 0)"][3:5] == ["+100.0", "50 %"]
    assert rows["later, all forward"][3:5] == ["+0.0", "0 %"]
    assert rows["later, ends with STOP"][5] == "+0.500"

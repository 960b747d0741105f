"""Instruction generation on a hand-built scene: rooms, turns, ordinals, sides, stop landmark."""

import math

import numpy as np
import pytest

from decovln.plugins.datasets.instructions import InstructionGenerator, count_words
from decovln.plugins.datasets.path_analysis import analyse_path, describe_object

from hand_built_house import house, kitchen_to_bedroom

SOUTH = -math.pi / 2


def test_path_facts():
    f = analyse_path(house(), kitchen_to_bedroom(), SOUTH)
    assert f.length == pytest.approx(10.7)
    assert abs(f.start_turn) < 1e-9  # already facing the way out
    assert [t.direction for t in f.turns] == ["left", "left", "right"]
    assert [e.room.room_type for e in f.entries] == ["hallway", "bedroom"]
    bedroom = f.entries[1]
    assert (bedroom.side, bedroom.ordinal) == ("left", 2)  # the bathroom door comes first
    assert [(m.obj.category, m.side) for m in f.landmarks] == [("plant", "right")]
    assert f.goal_object.object_id == 4


def test_reference_disambiguates_repeated_categories():
    scene = house()
    names = {r.room_id: r.room_type for r in scene.rooms}
    by_id = {o.object_id: o for o in scene.objects}
    assert describe_object(by_id[3], scene, names) == "the bed"
    assert describe_object(by_id[4], scene, names) == "the chair in the bedroom"  # two red chairs


@pytest.mark.parametrize("style", ["r2r", "rxr"])
def test_instruction_mentions_rooms_turns_and_stop_landmark(style):
    writer = InstructionGenerator(house(), style)
    rng = np.random.default_rng(0)
    texts = [writer.generate(kitchen_to_bedroom(), SOUTH, rng) for _ in range(20)]
    lo, hi = {"r2r": (25, 40), "rxr": (60, 120)}[style]
    for text in texts:
        low = text.lower()
        assert "hallway" in low and "bedroom" in low
        assert "second door" in low or "second doorway" in low
        assert "left" in low and "right" in low
        assert "chair in the bedroom" in low
        assert lo <= count_words(text) <= hi, text
    assert len(set(texts)) == len(texts)  # paraphrase variety
    if style == "rxr":
        assert any("plant" in t for t in texts) and any("kitchen" in t.lower() for t in texts)


def test_reverse_direction_instruction():
    writer = InstructionGenerator(house(), "r2r")
    back = kitchen_to_bedroom()[::-1]
    f = analyse_path(house(), back, 0.0)  # facing east, the way back starts west
    assert [e.room.room_type for e in f.entries] == ["hallway", "kitchen"]
    assert (f.entries[1].side, f.entries[1].ordinal) == ("right", 2)
    text = writer.generate(back, 0.0, np.random.default_rng(1)).lower()
    assert "kitchen" in text and ("around" in text or "back" in text)


def test_same_seed_same_instruction():
    a = InstructionGenerator(house(), "r2r").generate(kitchen_to_bedroom(), SOUTH, np.random.default_rng(5))
    b = InstructionGenerator(house(), "r2r").generate(kitchen_to_bedroom(), SOUTH, np.random.default_rng(5))
    assert a == b


def test_unknown_style_is_rejected():
    with pytest.raises(ValueError, match="unknown instruction style 'x'; valid"):
        InstructionGenerator(house(), "x")

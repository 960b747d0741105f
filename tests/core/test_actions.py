import math

import pytest

from decovln.core.actions import Action, ActionChunk, chunk_to_pose, parse_actions, render_actions

F, L, R, S = Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP
CHUNKS = [(F, F, L, S), (R, R, R, R), (S,), (F, L, F, R), (L,)]


@pytest.mark.parametrize("vocabulary", ["words", "symbols"])
@pytest.mark.parametrize("actions", CHUNKS)
def test_round_trip(vocabulary, actions):
    text = render_actions(actions, vocabulary)
    chunk = parse_actions(text, vocabulary)
    assert chunk.actions == actions
    assert not chunk.malformed


def test_rendered_forms():
    assert render_actions((F, F, L, S), "words") == (
        "Move Forward 25cm, Move Forward 25cm, Turn Left 15 degrees, Stop"
    )
    assert render_actions((F, L, R, S), "symbols") == "↑ ← → STOP"


@pytest.mark.parametrize(
    ("text", "vocabulary", "expected", "malformed"),
    [
        ("", "words", (S,), True),
        ("fly to the moon", "words", (S,), True),
        ("Move Forward 25cm, jump", "words", (F,), True),
        ("move forward 25cm turn left 15 degrees", "words", (F, L), False),
        ("↑ ↑ ?", "symbols", (F, F), True),
        ("↑↑←→↑", "symbols", (F, F, L, R), True),  # more than 4 actions: the rest is reported
        ("STOP ↑", "symbols", (S,), True),  # nothing is executed after a STOP
        ("Move Forward 25cm, Move Forward 25cm.", "words", (F, F), False),
    ],
)
def test_malformed_text_parses_to_valid_prefix(text, vocabulary, expected, malformed):
    chunk = parse_actions(text, vocabulary)
    assert chunk.actions == expected
    assert chunk.malformed is malformed


def test_unknown_vocabulary_names_valid_ones():
    with pytest.raises(ValueError, match="symbols"):
        render_actions((F,), "emoji")


def test_paper_example_pose():
    dx, dy, dtheta = chunk_to_pose((F, F, L, S))
    assert (dx, dy) == pytest.approx((0.5, 0.0))
    assert dtheta == pytest.approx(math.radians(15))


def test_pose_composes_in_se2():
    # Turn left 6 x 15 = 90 degrees, then forward: the motion is along +y (left).
    dx, dy, dtheta = chunk_to_pose((L,) * 6 + (F,))
    assert (dx, dy, dtheta) == pytest.approx((0.0, 0.25, math.pi / 2), abs=1e-12)
    dx, dy, dtheta = chunk_to_pose((F, R, R, F), forward_step=1.0, turn_angle_deg=45)
    assert (dx, dy, dtheta) == pytest.approx((1.0, -1.0, -math.pi / 2))


def test_pose_stops_at_stop():
    assert chunk_to_pose((F, S, F, F)) == pytest.approx((0.25, 0.0, 0.0))


def test_chunk_validation():
    with pytest.raises(ValueError):
        ActionChunk(())
    assert ActionChunk((1, 2)).actions == (F, L)

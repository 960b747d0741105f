"""VLN-CE discrete actions, action chunks, their text forms and their SE(2) pose.

Actions follow VLN-CE: STOP=0, MOVE_FORWARD=1 (0.25 m), TURN_LEFT=2, TURN_RIGHT=3 (15 degrees).
A chunk renders to text in one of two vocabularies and parses back; parsing never raises, it
returns the valid prefix (or a single STOP) and says whether the text was malformed.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from enum import IntEnum

FORWARD_STEP_M = 0.25
TURN_ANGLE_DEG = 15.0
CHUNK_SIZE = 4


class Action(IntEnum):
    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3


# Each vocabulary maps an action to its word; the separator joins the words of one chunk.
VOCABULARIES: dict[str, dict[Action, str]] = {
    "words": {
        Action.MOVE_FORWARD: "Move Forward 25cm",
        Action.TURN_LEFT: "Turn Left 15 degrees",
        Action.TURN_RIGHT: "Turn Right 15 degrees",
        Action.STOP: "Stop",
    },
    "symbols": {
        Action.MOVE_FORWARD: "↑",
        Action.TURN_LEFT: "←",
        Action.TURN_RIGHT: "→",
        Action.STOP: "STOP",
    },
}
SEPARATORS = {"words": ", ", "symbols": " "}


def _vocabulary(name: str) -> dict[Action, str]:
    if name not in VOCABULARIES:
        raise ValueError(f"unknown action vocabulary {name!r}; valid: {sorted(VOCABULARIES)}")
    return VOCABULARIES[name]


@dataclass(frozen=True)
class ActionChunk:
    """Up to ``CHUNK_SIZE`` actions emitted by one policy decision.

    ``malformed`` is set when the chunk came from text that did not parse cleanly.
    """

    actions: tuple[Action, ...]
    malformed: bool = False
    text: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "actions", tuple(Action(int(a)) for a in self.actions))
        if not self.actions:
            raise ValueError("an ActionChunk needs at least one action")

    def __len__(self) -> int:
        return len(self.actions)

    def __iter__(self):
        return iter(self.actions)

    def to_pose(
        self, forward_step: float = FORWARD_STEP_M, turn_angle_deg: float = TURN_ANGLE_DEG
    ) -> tuple[float, float, float]:
        return chunk_to_pose(self.actions, forward_step, turn_angle_deg)


def render_actions(actions, vocabulary: str = "words") -> str:
    """Render actions as text, e.g. ``"Move Forward 25cm, Turn Left 15 degrees"``."""
    words = _vocabulary(vocabulary)
    return SEPARATORS[vocabulary].join(words[Action(int(a))] for a in actions)


def _token_pattern(vocabulary: str) -> re.Pattern[str]:
    words = _vocabulary(vocabulary)
    alternatives = sorted(words.values(), key=len, reverse=True)
    return re.compile("|".join(re.escape(w) for w in alternatives), re.IGNORECASE)


_PATTERNS = {name: _token_pattern(name) for name in VOCABULARIES}
_SEPARATOR_CHARS = re.compile(r"[\s,;.]*")


def parse_actions(text: str, vocabulary: str = "words", max_actions: int = CHUNK_SIZE) -> ActionChunk:
    """Parse chunk text; never raises on content.

    Reads action words from the start, allowing separators (spaces, commas, full stops) between
    them, and stops at the first thing that is not an action, at a STOP, or after ``max_actions``.
    Anything left over marks the chunk ``malformed``; no valid action at all gives ``(STOP,)``.
    """
    words = _vocabulary(vocabulary)
    lookup = {w.lower(): a for a, w in words.items()}
    pattern = _PATTERNS[vocabulary]
    actions: list[Action] = []
    pos = _SEPARATOR_CHARS.match(text).end()
    while pos < len(text) and len(actions) < max_actions:
        match = pattern.match(text, pos)
        if match is None:
            break
        actions.append(lookup[match.group(0).lower()])
        pos = _SEPARATOR_CHARS.match(text, match.end()).end()
        if actions[-1] == Action.STOP:
            break
    rest = text[pos:].strip()
    if not actions:
        return ActionChunk((Action.STOP,), malformed=True, text=text)
    return ActionChunk(tuple(actions), malformed=bool(rest), text=text)


def chunk_to_pose(
    actions, forward_step: float = FORWARD_STEP_M, turn_angle_deg: float = TURN_ANGLE_DEG
) -> tuple[float, float, float]:
    """Compose actions in SE(2); returns (dx forward, dy left, dtheta in radians, CCW positive).

    Execution ends at the first STOP. ``[F, F, L, STOP]`` gives ``(0.5, 0.0, radians(15))``.
    """
    x = y = theta = 0.0
    turn = math.radians(turn_angle_deg)
    for a in actions:
        a = Action(int(a))
        if a == Action.STOP:
            break
        if a == Action.MOVE_FORWARD:
            x += forward_step * math.cos(theta)
            y += forward_step * math.sin(theta)
        elif a == Action.TURN_LEFT:
            theta += turn
        elif a == Action.TURN_RIGHT:
            theta -= turn
    return x, y, theta

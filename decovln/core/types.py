"""Shared dataclasses: episodes in the VLN-CE schema, frame records, memory selections, pairs.

Coordinates follow habitat / VLN-CE: a position is ``[x, y, z]`` with ``y`` up; a rotation is a
quaternion ``[x, y, z, w]``. Simulators work in the ground plane; ``core.geometry`` converts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from decovln.core.actions import Action


class EpisodeError(ValueError):
    """An episode (or an episode file) is malformed; the message names the episode and field."""


@dataclass
class Goal:
    position: list[float]
    radius: float = 3.0


@dataclass
class Instruction:
    instruction_text: str
    instruction_tokens: list[int] = field(default_factory=list)


@dataclass
class Episode:
    """One VLN-CE episode; ``to_dict``/``from_dict`` read and write the json.gz schema."""

    episode_id: str
    trajectory_id: int
    scene_id: str
    start_position: list[float]
    start_rotation: list[float]
    goals: list[Goal]
    reference_path: list[list[float]]
    instruction: Instruction
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def goal_position(self) -> list[float]:
        return self.goals[0].position

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> "Episode":
        """Build from a VLN-CE record; raises ``EpisodeError`` naming source, episode and field."""
        eid = data.get("episode_id", "?") if isinstance(data, dict) else "?"

        def fail(field_name: str, why: str) -> EpisodeError:
            return EpisodeError(f"{source}: episode {eid}: field '{field_name}' {why}")

        if not isinstance(data, dict):
            raise fail("<record>", f"must be an object, got {type(data).__name__}")
        for name in ("episode_id", "scene_id", "start_position", "start_rotation", "goals", "instruction"):
            if name not in data:
                raise fail(name, "is missing")

        def vector(name: str, value: Any, size: int) -> list[float]:
            try:
                out = [float(v) for v in value]
            except (TypeError, ValueError):
                raise fail(name, f"must be a list of {size} numbers, got {value!r}") from None
            if len(out) != size or not all(np.isfinite(out)):
                raise fail(name, f"must be a list of {size} finite numbers, got {value!r}")
            return out

        goals_raw = data["goals"]
        if not isinstance(goals_raw, list) or not goals_raw:
            raise fail("goals", "must be a non-empty list of {position, radius}")
        goals = []
        for i, g in enumerate(goals_raw):
            if not isinstance(g, dict) or "position" not in g:
                raise fail(f"goals[{i}]", "must be an object with a 'position'")
            radius = g.get("radius", 3.0)
            goals.append(Goal(vector(f"goals[{i}].position", g["position"], 3), float(3.0 if radius is None else radius)))
        instr = data["instruction"]
        if isinstance(instr, str):
            instr = {"instruction_text": instr}
        if not isinstance(instr, dict) or not isinstance(instr.get("instruction_text"), str):
            raise fail("instruction", "must be an object with a string 'instruction_text'")
        path_raw = data.get("reference_path") or [data["start_position"], goals[0].position]
        path = [vector(f"reference_path[{i}]", p, 3) for i, p in enumerate(path_raw)]
        return cls(
            episode_id=str(data["episode_id"]),
            trajectory_id=int(data.get("trajectory_id", 0) or 0),
            scene_id=str(data["scene_id"]),
            start_position=vector("start_position", data["start_position"], 3),
            start_rotation=vector("start_rotation", data["start_rotation"], 4),
            goals=goals,
            reference_path=path,
            instruction=Instruction(instr["instruction_text"], list(instr.get("instruction_tokens") or [])),
            info=dict(data.get("info") or {}),
        )


@dataclass
class AgentState:
    """Ground-plane pose: ``position`` (x, y) in metres, ``heading`` in radians CCW from +x."""

    position: np.ndarray
    heading: float

    def copy(self) -> "AgentState":
        return AgentState(np.array(self.position, dtype=np.float64), float(self.heading))


@dataclass
class FrameRecord:
    """One observed frame as the memory bank holds it.

    ``pose`` is ``(x, y, heading)``; ``embedding`` is the encoder's unit-norm vector, computed once;
    ``depth_estimate`` the encoder's depth from the RGB alone, metres ``[g, g]`` (see
    ``Encoder.encode_frames``), where the encoder estimates depth.
    """

    t: int
    rgb: np.ndarray
    depth: np.ndarray | None = None
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    embedding: np.ndarray | None = None
    depth_estimate: np.ndarray | None = None


@dataclass
class MemorySelection:
    """Frames chosen for the policy's historical memory, in time order.

    ``indices`` index the episode's frame history; ``token_mask`` (optional, one boolean row of
    patch tokens per selected frame) says which tokens of each frame to keep.
    """

    indices: list[int]
    token_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        if any(b <= a for a, b in zip(self.indices, self.indices[1:])):
            raise ValueError(f"memory indices must be strictly increasing, got {self.indices}")
        if self.token_mask is not None and len(self.token_mask) != len(self.indices):
            raise ValueError(
                f"token_mask has {len(self.token_mask)} rows for {len(self.indices)} selected frames"
            )


@dataclass
class StateActionPair:
    """A labelled decision point: the agent's state, the expert's action and what the policy saw."""

    episode_id: str
    t: int
    state: AgentState
    expert_action: Action
    frame_index: int
    memory: list[int]
    recent: list[int]
    distance_to_path: float = 0.0
    target: list[Action] = field(default_factory=list)
    token_mask: np.ndarray | None = None


@dataclass
class TrainingSample:
    """One supervised decision for policy training (SFT demos, correction data, replay).

    ``memory_rgb`` ``[K, H, W, 3]`` are the memory strategy's frames in time order (K may be 0),
    ``memory_token_mask`` ``[K, tokens]`` optional; ``recent_rgb`` ``[<=4, H, W, 3]`` ends with the
    current frame; ``target`` holds the next expert actions (<= 4, a STOP ends it early).
    ``answer``: a free-text answer instead of actions (visual-language QA samples; ``instruction``
    then holds the question and ``target`` is empty). ``target_weights``: optional loss weight of
    each target action (inflection weighting); ``None`` weighs every action 1. ``history``: the
    actions executed before ``t``, oldest first. ``memory_features`` / ``recent_features``: a
    policy's cached per-frame features of the same frames (a frozen vision tower's output, see
    ``TrainablePolicy.frame_features``); when set, the RGB arrays may be empty.
    """

    instruction: str
    memory_rgb: np.ndarray
    recent_rgb: np.ndarray
    target: list[Action]
    memory_token_mask: np.ndarray | None = None
    episode_id: str = ""
    t: int = 0
    answer: str | None = None
    target_weights: np.ndarray | None = None
    history: tuple[int, ...] = ()
    memory_features: np.ndarray | None = None
    recent_features: np.ndarray | None = None


@dataclass
class Decision:
    """One supervised decision of an ``EpisodeSequence``: at step ``t`` the policy sees the
    instruction, the frames ``memory`` (``token_mask``: one keep row per frame, optional), the recent
    frames ``t-3..t`` and the actions executed before ``t``. ``target``: the expert's next actions
    (``target_weights``: optional loss weight per action), or ``answer``: a free text (VL QA)."""

    t: int
    target: list[Action]
    memory: list[int] = field(default_factory=list)
    token_mask: np.ndarray | None = None
    target_weights: np.ndarray | None = None
    answer: str | None = None


@dataclass
class EpisodeSequence:
    """One episode as a stream-packed training sample (policies that ``trains_on`` ``"sequences"``):
    the instruction once, every frame ``0..T`` once (``features``, a policy's cached frame features,
    or ``rgb`` uint8 ``[T+1, H, W, 3]``), the executed actions (``history``, ``T`` of them, the same
    field as ``TrainingSample.history``) and the decisions supervised inside it."""

    instruction: str
    history: tuple[int, ...]
    decisions: list[Decision]
    rgb: np.ndarray | None = None
    features: np.ndarray | None = None
    episode_id: str = ""

    def __post_init__(self) -> None:
        if (self.rgb is None) == (self.features is None):
            raise ValueError(f"EpisodeSequence {self.episode_id}: give exactly one of rgb and features")
        frames = len(self.rgb if self.features is None else self.features)
        for d in self.decisions:
            if not 0 <= d.t < frames or any(not 0 <= m <= d.t for m in d.memory):
                raise ValueError(f"EpisodeSequence {self.episode_id}: decision at t={d.t} with memory {d.memory} "
                                 f"names a frame outside 0..{frames - 1} (memory frames are frames up to t)")

"""What a path does in a scene: turns, rooms entered, doorways and objects passed, the goal's object.

Everything is measured along the path's arc length ``s`` (metres from the start), so the
instruction generator can order events. Sides use the ground-plane convention (heading CCW from
+x): positive cross product of the walking direction and the offset means *left*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from decovln.core.geometry import wrap_angle
from decovln.core.interfaces import Doorway, Room, SceneObject, SceneSemantics

SAMPLE_STEP_M = 0.25
TURN_MIN_DEG = 35.0
AROUND_MIN_DEG = 135.0
DOOR_THROUGH_M = 0.7
DOOR_SIDE_M = 2.5
LANDMARK_NEAR_M = 1.6
GOAL_OBJECT_M = 2.5


@dataclass
class Turn:
    s: float
    angle: float  # radians, CCW positive (left)
    room: Room | None
    end_of_room: bool  # the walk straight ahead would hit the room's wall within ~1.5 m

    @property
    def direction(self) -> str:
        deg = math.degrees(abs(self.angle))
        if deg >= AROUND_MIN_DEG:
            return "around"
        side = "left" if self.angle > 0 else "right"
        return f"slight {side}" if deg < 60 else side


@dataclass
class RoomEntry:
    s: float
    room: Room
    doorway: Doorway | None
    ordinal: int  # 1-based index of this door among doors on the same side passed since the last event
    side: str | None  # side the door lay on just before it was taken (None: straight ahead)


@dataclass
class Landmark:
    s: float
    obj: SceneObject
    side: str
    distance: float


@dataclass
class PathFacts:
    path: np.ndarray
    length: float
    start_heading: float
    start_turn: float  # radians from the start heading to the first walking direction
    start_room: Room | None
    goal_room: Room | None
    turns: list[Turn] = field(default_factory=list)
    entries: list[RoomEntry] = field(default_factory=list)
    landmarks: list[Landmark] = field(default_factory=list)
    goal_object: SceneObject | None = None
    facing_object: SceneObject | None = None
    end_heading: float = 0.0


def resample(path: np.ndarray, step: float = SAMPLE_STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres along a polyline and their arc lengths."""
    path = np.asarray(path, dtype=np.float64)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    path = path[keep]
    if len(path) < 2:
        return path[:1], np.zeros(1)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    s = np.append(np.arange(0.0, cum[-1], step), cum[-1])
    points = np.stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])], axis=1)
    return points, s


def simplify(path: np.ndarray, tolerance: float) -> np.ndarray:
    """Ramer-Douglas-Peucker polyline simplification (keeps the end points)."""
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 3:
        return path
    keep = np.zeros(len(path), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(path) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = path[i], path[j]
        ab = b - a
        norm = np.linalg.norm(ab)
        pts = path[i + 1 : j]
        if norm < 1e-9:
            dist = np.linalg.norm(pts - a, axis=1)
        else:
            dist = np.abs(ab[0] * (pts[:, 1] - a[1]) - ab[1] * (pts[:, 0] - a[0])) / norm
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return path[keep]


def _heading(v: np.ndarray) -> float:
    return math.atan2(v[1], v[0])


def _side(direction: np.ndarray, offset: np.ndarray) -> str:
    return "left" if direction[0] * offset[1] - direction[1] * offset[0] > 0 else "right"


def _project(points: np.ndarray, s: np.ndarray, q: np.ndarray) -> tuple[int, float]:
    d = np.linalg.norm(points - np.asarray(q, dtype=np.float64), axis=1)
    k = int(np.argmin(d))
    return k, float(d[k])


def _direction_at(points: np.ndarray, k: int) -> np.ndarray:
    a, b = points[max(k - 1, 0)], points[min(k + 1, len(points) - 1)]
    v = b - a
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def _wall_ahead(room: Room, xy: np.ndarray, heading: float) -> float:
    """Distance from ``xy`` straight along ``heading`` to the room's boundary."""
    x0, y0, x1, y1 = room.bounds
    c, sn = math.cos(heading), math.sin(heading)
    ts = []
    if abs(c) > 1e-9:
        ts.append(((x1 if c > 0 else x0) - xy[0]) / c)
    if abs(sn) > 1e-9:
        ts.append(((y1 if sn > 0 else y0) - xy[1]) / sn)
    return max(0.0, min(ts)) if ts else math.inf


def _along_long_axis(room: Room, heading: float) -> bool:
    x0, y0, x1, y1 = room.bounds
    along_x = abs(math.cos(heading)) > 0.7
    return (x1 - x0 >= y1 - y0) == along_x


def analyse_path(semantics: SceneSemantics, path: np.ndarray, start_heading: float) -> PathFacts:
    """Extract the instruction-relevant facts of ``path`` ``[N, 2]`` walked from ``start_heading``."""
    points, s = resample(path)
    length = float(s[-1])
    corners = simplify(np.asarray(path, dtype=np.float64), tolerance=0.35)
    first_dir = corners[1] - corners[0] if len(corners) > 1 else np.array([math.cos(start_heading), math.sin(start_heading)])
    facts = PathFacts(
        path=points,
        length=length,
        start_heading=start_heading,
        start_turn=wrap_angle(_heading(first_dir) - start_heading),
        start_room=semantics.room_at(points[0]),
        goal_room=semantics.room_at(points[-1]),
    )
    last_dir = corners[-1] - corners[-2] if len(corners) > 1 else first_dir
    facts.end_heading = _heading(last_dir)

    # turns at the corners of the simplified path; close corners of one sign merge
    corner_s = [_project(points, s, c)[0] for c in corners]
    merged: list[list] = []  # [s, angle, corner, incoming heading]
    for i in range(1, len(corners) - 1):
        incoming = _heading(corners[i] - corners[i - 1])
        a = wrap_angle(_heading(corners[i + 1] - corners[i]) - incoming)
        si = float(s[corner_s[i]])
        if merged and si - merged[-1][0] < 1.0 and np.sign(a) == np.sign(merged[-1][1]):
            merged[-1][1] += a
        else:
            merged.append([si, a, corners[i], incoming])
    for si, a, c, incoming in merged:
        if math.degrees(abs(a)) < TURN_MIN_DEG:
            continue
        room = semantics.room_at(c)
        end = room is not None and _along_long_axis(room, incoming) and _wall_ahead(room, c, incoming) < 1.5
        facts.turns.append(Turn(si, wrap_angle(a), room, end))

    # rooms along the path; runs shorter than 0.5 m (door gaps, boundary noise) are ignored
    rooms = [semantics.room_at(p) for p in points]
    runs: list[tuple[int, Room]] = []
    for k, r in enumerate(rooms):
        if r is None:
            continue
        if not runs or runs[-1][1].room_id != r.room_id:
            runs.append((k, r))
    runs = [
        (k, r) for i, (k, r) in enumerate(runs)
        if (runs[i + 1][0] if i + 1 < len(runs) else len(points)) - k >= 2 or i == len(runs) - 1
    ]
    dedup: list[tuple[int, Room]] = []
    for k, r in runs:
        if not dedup or dedup[-1][1].room_id != r.room_id:
            dedup.append((k, r))

    # doorways: traversed (on the path) or passed at the side
    door_hits = []
    for d in semantics.doorways:
        k, dist = _project(points, s, d.position)
        door_hits.append((k, dist, d))
    previous_event_k = 0
    for k, r in dedup[1:]:
        through = [h for h in door_hits if h[1] <= DOOR_THROUGH_M and abs(h[0] - k) <= 8]
        door = min(through, key=lambda h: abs(h[0] - k))[2] if through else None
        door_k = min(through, key=lambda h: abs(h[0] - k))[0] if through else k
        before = max(door_k - 6, 0)
        direction = _direction_at(points, before)
        offset = (np.asarray(door.position) if door else points[k]) - points[before]
        lateral = abs(direction[0] * offset[1] - direction[1] * offset[0])
        side = _side(direction, offset) if lateral > 0.5 else None
        ordinal = 1
        if side is not None:
            for hk, hdist, hd in door_hits:
                if hd is door or not (previous_event_k <= hk < door_k) or not (DOOR_THROUGH_M < hdist <= DOOR_SIDE_M):
                    continue
                if _side(_direction_at(points, hk), np.asarray(hd.position) - points[hk]) == side:
                    ordinal += 1
        facts.entries.append(RoomEntry(float(s[k]), r, door, ordinal, side))
        previous_event_k = door_k

    # objects: the goal's object, the object faced at the start, landmarks passed
    goal = points[-1]
    near_goal = [
        (float(np.linalg.norm(np.asarray(o.position) - goal)) - 0.5 * max(o.size[0], o.size[1]), o)
        for o in semantics.objects
    ]
    near_goal = [(d, o) for d, o in near_goal if d <= GOAL_OBJECT_M]
    if near_goal:
        in_room = [(d, o) for d, o in near_goal if facts.goal_room and o.room_id == facts.goal_room.room_id]
        facts.goal_object = min(in_room or near_goal, key=lambda t: t[0])[1]
    facing = []
    for o in semantics.objects:
        v = np.asarray(o.position) - points[0]
        dist = float(np.linalg.norm(v))
        if 0.5 < dist < 5.0 and abs(wrap_angle(_heading(v) - start_heading)) < math.radians(35):
            if facts.start_room is None or o.room_id == facts.start_room.room_id:
                facing.append((dist, o))
    if facing:
        facts.facing_object = min(facing, key=lambda t: t[0])[1]
    for o in semantics.objects:
        if o is facts.goal_object:
            continue
        k, dist = _project(points, s, o.position)
        dist -= 0.5 * max(o.size[0], o.size[1])
        if dist > LANDMARK_NEAR_M or k == 0 or k >= len(points) - 2 or length - s[k] < 1.0:
            continue
        side = _side(_direction_at(points, k), np.asarray(o.position) - points[k])
        facts.landmarks.append(Landmark(float(s[k]), o, side, max(dist, 0.0)))
    facts.landmarks.sort(key=lambda m: m.s)
    return facts


def describe_object(obj: SceneObject, semantics: SceneSemantics, room_names: dict[int, str]) -> str:
    """Shortest reference that picks out ``obj`` in the scene: category, colour, room, or both."""
    same = [o for o in semantics.objects if o.category == obj.category]
    cat = obj.category.replace("_", " ")
    if len(same) == 1:
        return f"the {cat}"
    if sum(o.color == obj.color for o in same) == 1:
        return f"the {obj.color} {cat}"
    room = room_names.get(obj.room_id)
    if room and sum(o.room_id == obj.room_id for o in same) == 1:
        return f"the {cat} in the {room}"
    if room:
        return f"the {obj.color} {cat} in the {room}"
    return f"the {obj.color} {cat}"

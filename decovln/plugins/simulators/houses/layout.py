"""Seeded house layouts: rooms, doorways and furniture as a JSON-serialisable ``HouseSpec``.

Rooms tile a rectangle: houses of five or more rooms get a hallway strip along their long axis with
a row of rooms on each side; smaller ones are split recursively. Doorways join a random spanning
tree of adjacent rooms (so leaves are dead ends) plus extra doors that close loops. Furniture is
placed per room type, against walls or free-standing, clear of doorways and of each other so that
the agent can walk between pieces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from decovln.core.interfaces import Doorway, Room, SceneObject, SceneSemantics
from decovln.plugins.simulators.houses.furniture import CATEGORIES, ROOM_CONTENTS

DOOR_WIDTH = 1.0
WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.6
MIN_ROOM = 2.6
OBJECT_GAP = 0.6  # free space between two pieces of furniture (agent diameter plus a margin)
DOOR_CLEARANCE = 1.2  # depth kept free in front of a doorway


@dataclass
class HouseSpec:
    """Everything needed to rebuild a scene; walls are derived from rooms and doorways."""

    scene_id: str
    seed: int
    rooms: list[Room]
    doorways: list[Doorway]
    objects: list[SceneObject]
    yaws: list[float] = field(default_factory=list)  # degrees, one per object (multiples of 90)
    wall_height: float = WALL_HEIGHT
    wall_thickness: float = WALL_THICKNESS

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        b = np.array([r.bounds for r in self.rooms])
        return float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max())

    def semantics(self) -> SceneSemantics:
        return SceneSemantics(self.scene_id, list(self.rooms), list(self.doorways), list(self.objects))



def _q(v: float) -> float:
    """Quantise to 10 cm so that room boundaries coincide exactly."""
    return round(v * 10) / 10


# --------------------------------------------------------------------------- room geometry
def _split(rect: tuple[float, ...], n: int, rng: np.random.Generator, axis: int | None = None) -> list[tuple]:
    """Split ``rect`` into ``n`` rooms (recursive bisection; ``axis`` forces a row of rooms)."""
    if n == 1:
        return [rect]
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    ax = axis if axis is not None else (0 if w > h * rng.uniform(0.8, 1.25) else 1)
    n1 = n // 2 if axis is None else 1
    span = w if ax == 0 else h
    frac = float(np.clip(n1 / n + rng.uniform(-0.12, 0.12), MIN_ROOM * n1 / span, 1 - MIN_ROOM * (n - n1) / span))
    if ax == 0:
        c = _q(x0 + frac * w)
        a, b = (x0, y0, c, y1), (c, y0, x1, y1)
    else:
        c = _q(y0 + frac * h)
        a, b = (x0, y0, x1, c), (x0, c, x1, y1)
    return _split(a, n1, rng, axis) + _split(b, n - n1, rng, axis)


def _room_rects(n: int, rng: np.random.Generator) -> tuple[list[tuple], int | None]:
    """Room rectangles and the index of the hallway (or None)."""
    if n >= 5:
        left = (n - 1) // 2 + int(rng.integers(0, 2)) * ((n - 1) % 2)
        right = n - 1 - left
        length = _q(max(left, right) * rng.uniform(3.2, 4.2))
        hall = _q(rng.uniform(1.6, 2.0))
        d1, d2 = _q(rng.uniform(3.2, 4.6)), _q(rng.uniform(3.2, 4.6))
        rects = _split((0.0, 0.0, length, d1), left, rng, axis=0)
        hall_rect = (0.0, d1, length, _q(d1 + hall))
        rects += _split((0.0, hall_rect[3], length, _q(hall_rect[3] + d2)), right, rng, axis=0)
        return [*rects, hall_rect], len(rects)
    area = n * rng.uniform(14.0, 20.0)
    aspect = rng.uniform(1.0, 1.6)
    w, h = _q(math.sqrt(area * aspect)), _q(math.sqrt(area / aspect))
    return _split((0.0, 0.0, w, h), n, rng), None


def _shared_edge(a: tuple, b: tuple) -> tuple[int, float, float, float] | None:
    """(axis of the wall normal, wall coordinate, lo, hi) of the wall ``a`` and ``b`` share."""
    for ax in (0, 1):
        o = 1 - ax
        for wall in ({a[ax + 2], a[ax]} & {b[ax], b[ax + 2]}):
            if not (math.isclose(a[ax + 2], b[ax]) or math.isclose(b[ax + 2], a[ax])):
                continue
            lo, hi = max(a[o], b[o]), min(a[o + 2], b[o + 2])
            if hi - lo >= DOOR_WIDTH + 0.6:
                return ax, wall, lo, hi
    return None


def _assign_types(rects: list[tuple], hallway: int | None, rng: np.random.Generator) -> list[str]:
    others = [i for i in range(len(rects)) if i != hallway]
    pool = ["living room", "kitchen", "bedroom", "bathroom", "bedroom", "office", "dining room", "bathroom"]
    chosen = pool[: len(others)]
    typical = {"living room": 5, "dining room": 4, "bedroom": 3, "kitchen": 3, "office": 2, "bathroom": 1}
    chosen.sort(key=lambda t: typical[t] + rng.uniform(-1.2, 1.2), reverse=True)
    area = lambda i: (rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1])  # noqa: E731
    types = ["hallway"] * len(rects)
    for i, t in zip(sorted(others, key=area, reverse=True), chosen):
        types[i] = t
    return types


def _doorways(rects: list[tuple], types: list[str], hallway: int | None, rng: np.random.Generator) -> list[Doorway]:
    n = len(rects)
    edges = {(i, j): e for i in range(n) for j in range(i + 1, n) if (e := _shared_edge(rects[i], rects[j]))}
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    keys = list(edges)
    order = rng.permutation(len(keys))
    # Hallway doors first (a hallway serves most rooms), then a random spanning tree.
    ranked = sorted((keys[k] for k in order), key=lambda e: hallway not in e)
    chosen, extra = [], []
    for i, j in ranked:
        if find(i) != find(j):
            parent[find(i)] = find(j)
            chosen.append((i, j))
        else:
            extra.append((i, j))
    for i, j in extra:  # loops; bathrooms stay dead ends
        if "bathroom" not in (types[i], types[j]) and rng.random() < (0.6 if hallway in (i, j) else 0.35):
            chosen.append((i, j))
    doors = []
    for i, j in sorted(chosen):
        ax, wall, lo, hi = edges[(i, j)]
        margin = DOOR_WIDTH / 2 + 0.3
        t = _q(rng.uniform(lo + margin, hi - margin))
        pos = (wall, t) if ax == 0 else (t, wall)
        doors.append(Doorway((float(pos[0]), float(pos[1])), (i, j), DOOR_WIDTH))
    return doors


# --------------------------------------------------------------------------- furniture
def _overlap(a: tuple, b: tuple, gap: float) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _door_zones(room: Room, doors: list[Doorway]) -> list[tuple]:
    x0, y0, x1, y1 = room.bounds
    zones = []
    for d in doors:
        if room.room_id not in d.rooms:
            continue
        px, py = d.position
        half = d.width / 2 + 0.3
        if math.isclose(px, x0) or math.isclose(px, x1):
            zones.append((px - DOOR_CLEARANCE, py - half, px + DOOR_CLEARANCE, py + half))
        else:
            zones.append((px - half, py - DOOR_CLEARANCE, px + half, py + DOOR_CLEARANCE))
    return zones


def _footprint(cx: float, cy: float, w: float, d: float, yaw: float) -> tuple:
    if round(yaw) % 180 == 90:
        w, d = d, w
    return (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)


def _wall_pose(room: Room, w: float, d: float, rng: np.random.Generator) -> tuple[float, float, float] | None:
    """A centre and yaw that put an object's back against a random wall of ``room``."""
    x0, y0, x1, y1 = room.bounds
    t = WALL_THICKNESS / 2
    side = int(rng.integers(0, 4))
    if side in (0, 1):  # south / north wall: width runs along x
        if x1 - x0 - 2 * t < w or x1 - t - w / 2 < x0 + t + w / 2:
            return None
        cx = rng.uniform(x0 + t + w / 2, x1 - t - w / 2)
        return (cx, y0 + t + d / 2, 0.0) if side == 0 else (cx, y1 - t - d / 2, 180.0)
    if y1 - y0 - 2 * t < w or y1 - t - w / 2 < y0 + t + w / 2:
        return None
    cy = rng.uniform(y0 + t + w / 2, y1 - t - w / 2)
    return (x0 + t + d / 2, cy, -90.0) if side == 2 else (x1 - t - d / 2, cy, 90.0)


def _free_pose(room: Room, w: float, d: float, rng: np.random.Generator,
               margin: float = 0.9) -> tuple[float, float, float] | None:
    """A free-standing pose ``margin`` metres or more from every wall (a walkable corridor)."""
    x0, y0, x1, y1 = room.bounds
    yaw = float(rng.choice([0.0, 90.0]))
    fw, fd = (w, d) if yaw == 0.0 else (d, w)
    m = margin
    xs, ys = (x0 + m + fw / 2, x1 - m - fw / 2), (y0 + m + fd / 2, y1 - m - fd / 2)
    # an exact fit can round to an empty range (high < low), which numpy refuses
    if x1 - x0 - 2 * m < fw or y1 - y0 - 2 * m < fd or xs[1] < xs[0] or ys[1] < ys[0]:
        return None
    return rng.uniform(*xs), rng.uniform(*ys), yaw


def _chair_poses(anchor: SceneObject, anchor_yaw: float, rng: np.random.Generator) -> list[tuple]:
    """Chair poses around a table (both long sides) or in front of a desk, facing it."""
    cx, cy = anchor.position
    w, d, _ = CATEGORIES[anchor.category].size
    cd = CATEGORIES["chair"].size[1]
    off = d / 2 + cd / 2 + 0.05
    poses = []
    if anchor.category == "desk":
        sides = [1.0]
    else:
        sides = [1.0, -1.0]
    for s in sides:
        for shift in ((0.0,) if anchor.category == "desk" else (-w / 4, w / 4)):
            # local (shift, s*off) rotated by the anchor's yaw; the chair faces the anchor.
            a = math.radians(anchor_yaw)
            lx, ly = shift, s * off
            px = cx + lx * math.cos(a) - ly * math.sin(a)
            py = cy + lx * math.sin(a) + ly * math.cos(a)
            poses.append((px, py, (anchor_yaw + (180.0 if s > 0 else 0.0)) % 360))
    order = rng.permutation(len(poses))
    return [poses[k] for k in order]


def _furnish(rooms: list[Room], doors: list[Doorway], rng: np.random.Generator) -> tuple[list[SceneObject], list[float]]:
    objects: list[SceneObject] = []
    yaws: list[float] = []
    for room in rooms:
        zones = _door_zones(room, doors)
        taken: list[tuple] = []  # footprints in this room (gap rule applies)
        for category, prob, max_count in ROOM_CONTENTS[room.room_type]:
            if rng.random() >= prob:
                continue
            count = int(rng.integers(1, max_count + 1))
            cat = CATEGORIES[category]
            w, d, h = cat.size
            anchors = [(o, y) for o, y in zip(objects, yaws) if o.room_id == room.room_id
                       and o.category in ("table", "desk")]
            candidates = _chair_poses(*anchors[0], rng) if category == "chair" and anchors else None
            placed = 0
            for attempt in range(40 if candidates is None else len(candidates)):
                if placed >= count:
                    break
                if candidates is not None:
                    pose = candidates[attempt]
                elif cat.against_wall:
                    pose = _wall_pose(room, w, d, rng)
                else:  # tables leave room for their chairs and a corridor behind them
                    pose = _free_pose(room, w, d, rng, margin=1.4 if category == "table" else 0.9)
                if pose is None:
                    continue
                cx, cy, yaw = pose
                fp = _footprint(cx, cy, w, d, yaw)
                x0, y0, x1, y1 = room.bounds
                inside = fp[0] >= x0 and fp[1] >= y0 and fp[2] <= x1 and fp[3] <= y1
                # Chairs sit right at their table or desk; anything else keeps a walkable gap.
                gap = 0.0 if candidates is not None else OBJECT_GAP
                if not inside or any(_overlap(fp, z, 0.0) for z in zones) or any(_overlap(fp, t, gap) for t in taken):
                    continue
                size = (round(fp[2] - fp[0], 3), round(fp[3] - fp[1], 3), h)
                objects.append(SceneObject(len(objects), category, str(rng.choice(cat.colors)), room.room_id,
                                           (round(float(cx), 3), round(float(cy), 3)), size))
                yaws.append(float(yaw))
                taken.append(fp)
                placed += 1
    return objects, yaws


def generate_house(scene_id: str, seed: int, min_rooms: int = 3, max_rooms: int = 8) -> HouseSpec:
    """The house of ``scene_id``: a pure function of ``seed`` and the room-count range."""
    if not 3 <= min_rooms <= max_rooms <= 8:
        raise ValueError(f"houses need 3 <= min_rooms <= max_rooms <= 8, got {min_rooms}, {max_rooms}")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(min_rooms, max_rooms + 1))
    rects, hallway = _room_rects(n, rng)
    types = _assign_types(rects, hallway, rng)
    rooms = [Room(i, t, tuple(float(v) for v in r)) for i, (r, t) in enumerate(zip(rects, types))]
    doors = _doorways(rects, types, hallway, rng)
    objects, yaws = _furnish(rooms, doors, rng)
    return HouseSpec(scene_id, int(seed), rooms, doors, objects, yaws)


def wall_boxes(spec: HouseSpec) -> list[tuple[int, tuple[float, float, float, float]]]:
    """``(room_id, (x0, y0, x1, y1))`` wall boxes: each room lines its four sides with half a wall,
    leaving gaps at its doorways, so that each side of a wall shows its own room's colour."""
    t = spec.wall_thickness / 2
    boxes = []
    for room in spec.rooms:
        x0, y0, x1, y1 = room.bounds
        sides = [  # (axis along which the side runs, fixed coordinate, lo, hi, inward box offset sign)
            (0, y0, x0, x1, +1), (0, y1, x0, x1, -1), (1, x0, y0, y1, +1), (1, x1, y0, y1, -1),
        ]
        for along, fixed, lo, hi, sign in sides:
            gaps = []
            for d in spec.doorways:
                if room.room_id not in d.rooms:
                    continue
                px, py = d.position
                on_side = math.isclose(py, fixed) if along == 0 else math.isclose(px, fixed)
                if on_side:
                    c = px if along == 0 else py
                    gaps.append((c - d.width / 2, c + d.width / 2))
            cuts = [lo]
            for g0, g1 in sorted(gaps):
                cuts += [g0, g1]
            cuts.append(hi)
            for a, b in zip(cuts[::2], cuts[1::2]):
                if b - a < 1e-6:
                    continue
                f0, f1 = sorted((fixed, fixed + sign * t))
                boxes.append((room.room_id, (a, f0, b, f1) if along == 0 else (f0, a, f1, b)))
    return boxes

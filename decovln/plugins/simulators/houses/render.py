"""PyBullet scene building and egocentric rendering (DIRECT mode, tiny renderer, visual shapes only).

Each room is one multi-link body (floor plus its wall boxes, in the room's colours); each piece of
furniture is one multi-link body of its parts, so that the segmentation buffer's body id maps to the
``SceneObject``. No collision shapes are made: motion is checked on the navigation grid.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterator

import numpy as np

from decovln.plugins.simulators.houses.furniture import ACCENTS, CATEGORIES, COLORS, ROOM_STYLES
from decovln.plugins.simulators.houses.layout import HouseSpec, wall_boxes


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence what C code writes to file descriptors 1 and 2 (pybullet's banners)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


with quiet_native_output():
    import pybullet as pb

CEILING_RGB = (0.93, 0.93, 0.90)


class HouseRenderer:
    """One pybullet DIRECT client showing one house at a time.

    Rooms are single-sided quads (floor, inner wall faces, door jambs, ceiling); before every frame
    only the rooms visible from the camera through doorways (2-D portal culling) and their
    furniture are drawn. The others get alpha 0, which the tiny renderer skips before any vertex
    work (a body moved out of the view would still be transformed and clipped every frame).
    """

    def __init__(self, resolution: int, hfov: float, camera_height: float, max_depth: float = 10.0,
                 near: float = 0.05) -> None:
        with quiet_native_output():
            self.client = pb.connect(pb.DIRECT)
        self.resolution = int(resolution)
        self.camera_height = float(camera_height)
        self.half_fov = math.radians(float(hfov)) / 2
        self.near, self.far = float(near), float(max_depth)
        # Square images: the vertical field of view equals the horizontal one.
        self._projection = pb.computeProjectionMatrixFOV(float(hfov), 1.0, self.near, self.far)
        self.scene_id: str | None = None
        self._spec: HouseSpec | None = None
        self._portals: RoomPortals | None = None
        self._seg_lookup = np.full(1, -1, dtype=np.int32)
        self._room_links: dict[int, list[tuple[int, int, list[float]]]] = {}  # room: (body, link, rgba)
        self._shown: set[int] = set()
        self.shape_count = 0

    # ------------------------------------------------------------------ building
    def build(self, spec: HouseSpec) -> None:
        with quiet_native_output():
            pb.resetSimulation(physicsClientId=self.client)
        self.shape_count = 0
        self._room_links = {room.room_id: [] for room in spec.rooms}
        body_to_object: dict[int, int] = {}
        walls_by_room: dict[int, list] = {}
        for room_id, box in wall_boxes(spec):
            walls_by_room.setdefault(room_id, []).append(box)
        h = spec.wall_height
        for room in spec.rooms:
            wall_rgb, floor_rgb = ROOM_STYLES[room.room_type]
            x0, y0, x1, y1 = room.bounds
            floor = [_quad((x0, y0, 0.0), (x1 - x0, 0, 0), (0, y1 - y0, 0))]
            ceiling = [_quad((x0, y0, h), (0, y1 - y0, 0), (x1 - x0, 0, 0))]
            walls = [q for box in walls_by_room.get(room.room_id, []) for q in _wall_faces(box, room.bounds, h)]
            for quads, rgb in ((floor, floor_rgb), (walls, wall_rgb), (ceiling, CEILING_RGB)):
                if quads:
                    self._add(room.room_id, self._mesh_body(quads, rgb))
        for obj, yaw in zip(spec.objects, spec.yaws):
            body = self._parts_body(list(_object_parts(obj.category, obj.color, obj.position, yaw)))
            self._add(obj.room_id, body)
            body_to_object[body] = obj.object_id
        lookup = np.full(max(body_to_object, default=0) + 2, -1, dtype=np.int32)
        for body, oid in body_to_object.items():
            lookup[body] = oid
        self._seg_lookup = lookup
        self._shown = set(self._room_links)
        self._spec = spec
        self._portals = RoomPortals(spec)
        self.scene_id = spec.scene_id

    def _add(self, room_id: int, body: int) -> None:
        for shape in pb.getVisualShapeData(body, physicsClientId=self.client):
            self._room_links[room_id].append((body, shape[1], list(shape[7])))

    def _mesh_body(self, quads: list[np.ndarray], rgb) -> int:
        vertices, normals, indices = [], [], []
        for q in quads:
            n = np.cross(q[1] - q[0], q[3] - q[0])
            n = n / np.linalg.norm(n)
            b = len(vertices)
            vertices += q.tolist()
            normals += [n.tolist()] * 4
            indices += [b, b + 1, b + 2, b, b + 2, b + 3]
        shape = pb.createVisualShape(pb.GEOM_MESH, vertices=vertices, indices=indices, normals=normals,
                                     rgbaColor=[*rgb, 1.0], physicsClientId=self.client)
        self.shape_count += 1
        return pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shape,
                                  physicsClientId=self.client)

    def _parts_body(self, parts: list) -> int:
        shapes = []
        for shape, dims, _, rgb in parts:
            color = [*rgb, 1.0]
            if shape == "box":
                sid = pb.createVisualShape(pb.GEOM_BOX, halfExtents=dims, rgbaColor=color, physicsClientId=self.client)
            elif shape == "cylinder":
                sid = pb.createVisualShape(pb.GEOM_CYLINDER, radius=dims[0], length=2 * dims[1], rgbaColor=color,
                                           physicsClientId=self.client)
            else:
                sid = pb.createVisualShape(pb.GEOM_SPHERE, radius=dims[0], rgbaColor=color, physicsClientId=self.client)
            shapes.append(sid)
        self.shape_count += len(shapes)
        base = np.array(parts[0][2])
        n = len(parts) - 1
        return pb.createMultiBody(
            baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=shapes[0], basePosition=base.tolist(),
            linkMasses=[0] * n, linkCollisionShapeIndices=[-1] * n, linkVisualShapeIndices=shapes[1:],
            linkPositions=[(np.array(p[2]) - base).tolist() for p in parts[1:]],
            linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n, physicsClientId=self.client,
        )

    def _show(self, rooms: set[int]) -> None:
        for room_id in rooms ^ self._shown:
            shown = room_id in rooms
            for body, link, rgba in self._room_links[room_id]:
                pb.changeVisualShape(body, link, rgbaColor=rgba if shown else [*rgba[:3], 0.0],
                                     physicsClientId=self.client)
        self._shown = set(rooms)

    # ------------------------------------------------------------------ rendering
    def render(self, position: np.ndarray, heading: float, segmentation: bool = False) -> dict[str, np.ndarray]:
        """``rgb`` uint8 [H, W, 3], ``depth`` float32 [H, W, 1] metres (z-depth, ``max_depth`` where
        nothing is hit) and, if asked, ``segmentation`` int32 [H, W] (object id, -1 elsewhere)."""
        if self._spec is None:
            raise RuntimeError("HouseRenderer.render before build(): load a scene first")
        self._show(self._portals.visible(position, heading, self.half_fov))
        eye = [float(position[0]), float(position[1]), self.camera_height]
        target = [eye[0] + math.cos(heading), eye[1] + math.sin(heading), self.camera_height]
        view = pb.computeViewMatrix(eye, target, [0.0, 0.0, 1.0])
        flags = 0 if segmentation else pb.ER_NO_SEGMENTATION_MASK
        _, _, rgba, zbuf, seg = pb.getCameraImage(
            self.resolution, self.resolution, view, self._projection, renderer=pb.ER_TINY_RENDERER,
            flags=flags, physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.resolution, self.resolution, 4)[:, :, :3].copy()
        z = np.asarray(zbuf, dtype=np.float32).reshape(self.resolution, self.resolution)
        depth = self.far * self.near / (self.far - (self.far - self.near) * z)
        out = {"rgb": rgb, "depth": np.minimum(depth, self.far).astype(np.float32)[:, :, None]}
        if segmentation:
            ids = np.asarray(seg, dtype=np.int64).reshape(self.resolution, self.resolution)
            valid = (ids >= 0) & (ids < len(self._seg_lookup))
            out["segmentation"] = np.where(valid, self._seg_lookup[np.clip(ids, 0, len(self._seg_lookup) - 1)],
                                           -1).astype(np.int32)
        return out

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None


def _quad(p0, u, v) -> np.ndarray:
    """Corners of the quad ``p0, p0+u, p0+u+v, p0+v``; its front side faces ``u x v``."""
    p0, u, v = np.asarray(p0, float), np.asarray(u, float), np.asarray(v, float)
    return np.array([p0, p0 + u, p0 + u + v, p0 + v])


def _wall_faces(box: tuple, room_bounds: tuple, height: float) -> list[np.ndarray]:
    """The faces of a wall box seen from its room: the inner face and both ends (door jambs)."""
    bx0, by0, bx1, by1 = box
    rx0, ry0, rx1, ry1 = room_bounds
    up = (0.0, 0.0, height)
    faces = []

    def face(x, y, nx, ny, length):  # a vertical face at (x, y) with normal (nx, ny)
        faces.append(_quad((x, y, 0.0), (-ny * length, nx * length, 0.0), up))

    if bx1 - bx0 >= by1 - by0:  # runs along x
        inner_y, ny = (by1, 1.0) if math.isclose(by0, ry0) else (by0, -1.0)
        face(bx1 if ny > 0 else bx0, inner_y, 0.0, ny, bx1 - bx0)
        face(bx0, by1, -1.0, 0.0, by1 - by0)
        face(bx1, by0, 1.0, 0.0, by1 - by0)
    else:
        inner_x, nx = (bx1, 1.0) if math.isclose(bx0, rx0) else (bx0, -1.0)
        face(inner_x, by0 if nx > 0 else by1, nx, 0.0, by1 - by0)
        face(bx0, by0, 0.0, -1.0, bx1 - bx0)
        face(bx1, by1, 0.0, 1.0, bx1 - bx0)
    return faces


def _door_segment(spec: HouseSpec, door) -> tuple[tuple[float, float], tuple[float, float]]:
    px, py = door.position
    x0, _, x1, _ = spec.rooms[door.rooms[0]].bounds
    half = door.width / 2
    if math.isclose(px, x0) or math.isclose(px, x1):
        return (px, py - half), (px, py + half)
    return (px - half, py), (px + half, py)


class RoomPortals:
    """A house's rooms and the doorways between them, for 2-D portal culling (``visible``)."""

    def __init__(self, spec: HouseSpec) -> None:
        self.bounds = [(r.room_id, *r.bounds) for r in spec.rooms]
        self.doors: dict[int, list[tuple[int, tuple[float, float], tuple[float, float]]]] = {
            r.room_id: [] for r in spec.rooms}
        for d in spec.doorways:
            a, b = _door_segment(spec, d)
            self.doors[d.rooms[0]].append((d.rooms[1], a, b))
            self.doors[d.rooms[1]].append((d.rooms[0], a, b))

    def visible(self, position, heading: float, half_fov: float, margin: float = math.radians(4.0),
                max_depth: int = 8) -> set[int]:
        """Rooms seen from ``position`` through doorways (conservative: a doorway's angular interval,
        widened by ``margin``, narrows the view into the room behind it); every room when the
        position is in none."""
        px, py = float(position[0]), float(position[1])
        here = next((rid for rid, x0, y0, x1, y1 in self.bounds if x0 <= px <= x1 and y0 <= py <= y1), None)
        if here is None:
            return set(self.doors)
        seen = {here}

        def rel(q: tuple[float, float]) -> float:  # bearing of q from the camera axis, in [-pi, pi)
            return math.pi - (math.pi - (math.atan2(q[1] - py, q[0] - px) - heading)) % (2 * math.pi)

        def visit(room: int, lo: float, hi: float, chain: tuple[int, ...]) -> None:
            if len(chain) > max_depth:
                return
            for other, a, b in self.doors[room]:
                if other in chain:
                    continue
                abx, aby = b[0] - a[0], b[1] - a[1]
                t = min(1.0, max(0.0, ((px - a[0]) * abx + (py - a[1]) * aby) / (abx * abx + aby * aby)))
                if math.hypot(px - a[0] - t * abx, py - a[1] - t * aby) < 0.4:  # standing in (or at) the doorway
                    nlo, nhi = lo, hi
                else:
                    r1, r2 = rel(a), rel(b)
                    if abs(r1 - r2) > math.pi:  # the doorway is behind the camera
                        continue
                    nlo, nhi = max(lo, min(r1, r2) - margin), min(hi, max(r1, r2) + margin)
                if nhi > nlo:
                    seen.add(other)
                    visit(other, nlo, nhi, (*chain, other))

        visit(here, -half_fov - margin, half_fov + margin, (here,))
        return seen


def _object_parts(category: str, color: str, position: tuple[float, float], yaw: float):
    """World-frame parts ``(shape, dims, centre, rgb)`` of one object; yaw is a multiple of 90 deg."""
    cat = CATEGORIES[category]
    a = math.radians(yaw)
    c, s = round(math.cos(a)), round(math.sin(a))
    for part in cat.parts:
        lx, ly, lz = part.center
        center = (position[0] + c * lx - s * ly, position[1] + s * lx + c * ly, lz)
        dims = part.dims
        if part.shape == "box" and c == 0:
            dims = (dims[1], dims[0], dims[2])
        rgb = COLORS[color] if part.color == "main" else ACCENTS[part.color]
        yield part.shape, dims, center, rgb

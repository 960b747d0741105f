"""2-D navigation grid: occupancy inflated by the agent radius, fast-marching geodesic fields.

Cell ``(i, j)`` is the point ``(xmin + j * res, ymin + i * res)``. A cell is *navigable* when it is
free after inflation and lies in the largest 4-connected free region (the house's walkable floor;
pockets behind furniture are not). A field holds the geodesic distance from every cell to a goal
(or to the nearest point of a path), ``inf`` where unreachable; lookups interpolate bilinearly.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import skfmm
from scipy import ndimage

SEED_RADIUS_CELLS = 1.5  # the fast-marching front starts on a circle this wide around the goal


class NavGrid:
    def __init__(self, blocked: np.ndarray, origin: tuple[float, float], resolution: float,
                 agent_radius: float, cache_size: int = 128) -> None:
        self.res = float(resolution)
        self.origin = (float(origin[0]), float(origin[1]))
        self.blocked_raw = blocked
        clearance = ndimage.distance_transform_edt(~blocked) * self.res
        self.free = clearance > agent_radius
        labels, count = ndimage.label(self.free)
        if count == 0:
            raise ValueError("the navigation grid has no free cell; is agent_radius larger than the rooms?")
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        self.navigable = labels == int(np.argmax(sizes))
        # For snapping: index of the nearest navigable cell of every cell.
        _, (self._near_i, self._near_j) = ndimage.distance_transform_edt(~self.navigable, return_indices=True)
        h, w = blocked.shape
        self.ys = self.origin[1] + np.arange(h) * self.res
        self.xs = self.origin[0] + np.arange(w) * self.res
        self._bounds = (self.origin[0], self.origin[1], float(self.xs[-1]), float(self.ys[-1]))
        self._fields: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self._cache_size = cache_size
        self.field_builds = 0

    # ------------------------------------------------------------------ cells
    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self._bounds

    def cell(self, xy: Sequence[float]) -> tuple[int, int]:
        """Nearest cell, clipped to the grid."""
        h, w = self.free.shape
        j = min(max(int(round((xy[0] - self.origin[0]) / self.res)), 0), w - 1)
        i = min(max(int(round((xy[1] - self.origin[1]) / self.res)), 0), h - 1)
        return i, j

    def point(self, i: int, j: int) -> np.ndarray:
        return np.array([self.xs[j], self.ys[i]])

    def _inside(self, xy: Sequence[float]) -> bool:
        x0, y0, x1, y1 = self._bounds
        return x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1

    def is_free(self, xy: Sequence[float]) -> bool:
        return self._inside(xy) and bool(self.free[self.cell(xy)])

    def is_navigable(self, xy: Sequence[float]) -> bool:
        return self._inside(xy) and bool(self.navigable[self.cell(xy)])

    def snap(self, xy: Sequence[float]) -> np.ndarray:
        """The nearest navigable cell's point (``xy`` itself when navigable)."""
        if self.is_navigable(xy):
            return np.asarray(xy, dtype=np.float64)[:2].copy()
        i, j = self.cell(xy)
        return self.point(self._near_i[i, j], self._near_j[i, j])

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        idx = np.flatnonzero(self.navigable)
        k = int(idx[rng.integers(len(idx))])
        i, j = divmod(k, self.shape[1])
        return self.point(i, j)

    # ------------------------------------------------------------------ fields
    def _march(self, seed_distance: np.ndarray) -> np.ndarray:
        """Fast marching (2nd order) from the zero level set of ``seed_distance - r0``."""
        r0 = SEED_RADIUS_CELLS * self.res
        phi = np.ma.MaskedArray(seed_distance - r0, mask=~self.navigable)
        self.field_builds += 1
        try:
            d = skfmm.distance(phi, dx=self.res, order=2)
        except ValueError:  # no zero contour inside the navigable region
            return np.full(self.shape, np.inf)
        out = np.ma.filled(d.astype(np.float64), np.inf) + r0
        out[~self.navigable] = np.inf
        return np.maximum(out, 0.0)

    def _cached(self, key: tuple, build) -> np.ndarray:
        field = self._fields.get(key)
        if field is None:
            field = build()
            self._fields[key] = field
            if len(self._fields) > self._cache_size:
                self._fields.popitem(last=False)
        else:
            self._fields.move_to_end(key)
        return field

    def goal_field(self, goal: Sequence[float]) -> np.ndarray:
        """Geodesic distance to ``goal``; a goal inside an obstacle is snapped to the nearest
        navigable cell, a goal on a free island (cut off from the house) is unreachable."""
        if self._inside(goal) and self.free[self.cell(goal)] and not self.navigable[self.cell(goal)]:
            return self._cached(("island",), lambda: np.full(self.shape, np.inf))
        g = self.snap(goal)
        key = ("goal", round(float(g[0]), 4), round(float(g[1]), 4))

        def build() -> np.ndarray:
            X, Y = np.meshgrid(self.xs, self.ys)
            return self._march(np.hypot(X - g[0], Y - g[1]))

        return self._cached(key, build)

    def path_field(self, path: np.ndarray) -> np.ndarray:
        path = np.asarray(path, dtype=np.float64).reshape(-1, 2)
        if len(path) == 0:
            raise ValueError("distance_to_path needs a path of at least one point")
        key = ("path", np.round(path, 4).tobytes())

        def build() -> np.ndarray:
            X, Y = np.meshgrid(self.xs, self.ys)
            return self._march(_distance_to_polyline(X, Y, path))

        return self._cached(key, build)

    def lookup(self, field: np.ndarray, xy: Sequence[float]) -> float:
        """Bilinear interpolation over the finite corners of the cell square around ``xy``."""
        x, y = float(xy[0]), float(xy[1])
        if not self._inside((x, y)):
            return math.inf
        fx = (x - self.origin[0]) / self.res
        fy = (y - self.origin[1]) / self.res
        h, w = self.free.shape
        j0, i0 = min(int(fx), w - 2), min(int(fy), h - 2)
        tx, ty = fx - j0, fy - i0
        total = weight = 0.0
        for di, dj, wt in ((0, 0, (1 - ty) * (1 - tx)), (0, 1, (1 - ty) * tx), (1, 0, ty * (1 - tx)), (1, 1, ty * tx)):
            v = field[i0 + di, j0 + dj]
            if v != math.inf:
                total += wt * v
                weight += wt
        if weight < 1e-9:
            return float(field[self.cell((x, y))])
        return float(total / weight)

    # ------------------------------------------------------------------ paths
    def shortest_path(self, start: Sequence[float], goal: Sequence[float], spacing: float = 0.5) -> np.ndarray:
        """Taut shortest path ``[N, 2]`` (points at most ``spacing`` apart); empty if unreachable."""
        field = self.goal_field(goal)
        s, g = self.snap(start), self.snap(goal)
        i, j = self.cell(s)
        if not np.isfinite(field[i, j]) or not np.isfinite(field[self.cell(g)]):
            return np.zeros((0, 2))
        cells = [(i, j)]
        h, w = self.shape
        steps = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
        for _ in range(h * w):
            if field[i, j] <= SEED_RADIUS_CELLS * self.res:
                break
            best, nxt = field[i, j], None
            for di, dj in steps:
                a, b = i + di, j + dj
                if 0 <= a < h and 0 <= b < w and field[a, b] < best:
                    best, nxt = field[a, b], (a, b)
            if nxt is None:  # numerical plateau: the field has no lower neighbour
                break
            i, j = nxt
            cells.append(nxt)
        points = [s] + [self.point(a, b) for a, b in cells[1:]] + [g]
        return _resample(self._string_pull(np.array(points)), spacing)

    def line_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * self.res))) + 1)
        pts = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        h, w = self.shape
        jj = np.clip(np.rint((pts[:, 0] - self.origin[0]) / self.res).astype(int), 0, w - 1)
        ii = np.clip(np.rint((pts[:, 1] - self.origin[1]) / self.res).astype(int), 0, h - 1)
        return bool(self.navigable[ii, jj].all())

    def _string_pull(self, points: np.ndarray) -> np.ndarray:
        out = [points[0]]
        k = 0
        while k < len(points) - 1:
            nxt = k + 1
            while nxt + 1 < len(points) and self.line_free(points[k], points[nxt + 1]):
                nxt += 1
            out.append(points[nxt])
            k = nxt
        return np.array(out)


def _distance_to_polyline(X: np.ndarray, Y: np.ndarray, path: np.ndarray) -> np.ndarray:
    best = np.hypot(X - path[0, 0], Y - path[0, 1])
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        denom = float(ab @ ab)
        if denom < 1e-12:
            continue
        t = np.clip(((X - a[0]) * ab[0] + (Y - a[1]) * ab[1]) / denom, 0.0, 1.0)
        best = np.minimum(best, np.hypot(X - a[0] - t * ab[0], Y - a[1] - t * ab[1]))
    return best


def _resample(corners: np.ndarray, spacing: float) -> np.ndarray:
    """Split each straight segment into equal pieces at most ``spacing`` long (corners kept)."""
    out = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    pts = np.array(out)
    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
    return pts[keep]


def rasterize(boxes: Sequence[tuple[float, float, float, float]], bounds: tuple[float, float, float, float],
              resolution: float, margin: float = 0.5) -> tuple[np.ndarray, tuple[float, float]]:
    """Occupancy of axis-aligned ``(x0, y0, x1, y1)`` boxes on a grid covering ``bounds`` + margin;
    everything outside ``bounds`` is blocked. Returns ``(blocked, origin)``."""
    x0, y0, x1, y1 = bounds
    origin = (x0 - margin, y0 - margin)
    w = int(np.ceil((x1 - x0 + 2 * margin) / resolution)) + 1
    h = int(np.ceil((y1 - y0 + 2 * margin) / resolution)) + 1
    xs = origin[0] + np.arange(w) * resolution
    ys = origin[1] + np.arange(h) * resolution
    blocked = np.ones((h, w), dtype=bool)
    blocked[np.ix_((ys > y0) & (ys < y1), (xs > x0) & (xs < x1))] = False

    def span(lo: float, hi: float, axis: np.ndarray) -> slice:
        a = int(np.searchsorted(axis, lo - 1e-9))
        b = int(np.searchsorted(axis, hi + 1e-9, side="right"))
        if b <= a:  # thinner than a cell: block the nearest one
            a = int(np.clip(np.argmin(np.abs(axis - (lo + hi) / 2)), 0, len(axis) - 1))
            b = a + 1
        return slice(a, b)

    for bx0, by0, bx1, by1 in boxes:
        blocked[span(by0, by1, ys), span(bx0, bx1, xs)] = True
    return blocked, origin

"""Pictures of episodes: a top-down scene map (PNG) and frame videos (gif / mp4).

Generic over ``SceneSemantics``: any simulator that describes its rooms, doorways and objects can be
drawn. Paths and trajectories are ground-plane ``[N, 2]`` arrays (see ``core.geometry``).
"""

from __future__ import annotations

import itertools
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import numpy as np

from decovln.core.atomic import FILE_MODE
from decovln.core.interfaces import SceneSemantics

ROOM_COLORS = {
    "bedroom": "#b9cbe8", "kitchen": "#f3ecb3", "living room": "#ecdcc7", "bathroom": "#b5e9e4",
    "office": "#cfe1b8", "dining room": "#f2c8be", "hallway": "#dddddd",
}


def plot_topdown(semantics: SceneSemantics, out_path: str | os.PathLike, reference_path: np.ndarray | None = None,
                 trajectory: np.ndarray | None = None,
                 occupancy: tuple[np.ndarray, tuple[float, float, float, float]] | None = None,
                 title: str | None = None) -> Path:
    """Write a top-down map: rooms (coloured, labelled), doorways, objects (labelled), the reference
    path (with start and goal markers) and the agent trajectory.

    ``occupancy`` is ``(blocked, (xmin, ymin, xmax, ymax))`` with ``blocked[i, j]`` the cell at
    ``(xmin + j * res, ymin + i * res)``; it is drawn as a grey underlay.
    """
    import matplotlib.pyplot as plt

    fig, _ = _draw_topdown(semantics, reference_path, trajectory, occupancy, title)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp{out.suffix}")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, out)
    return out


def topdown_video_frames(semantics: SceneSemantics, frames: Sequence[np.ndarray], trajectory: np.ndarray,
                         reference_path: np.ndarray | None = None,
                         occupancy: tuple[np.ndarray, tuple[float, float, float, float]] | None = None,
                         title: str | None = None, dpi: int = 45) -> Iterator[np.ndarray]:
    """One uint8 ``[H, W, 3]`` picture per step: the agent's view (scaled to the map's height) beside
    the top-down map with the trajectory so far and the agent's position at that step.

    A generator: the map is drawn once and each step adds the trajectory in pixels, so a 500-step
    episode costs one matplotlib figure, not 500, and one picture in memory at a time."""
    import matplotlib.pyplot as plt

    if len(frames) == 0:
        raise ValueError("topdown_video_frames: no frames")
    fig, ax = _draw_topdown(semantics, reference_path, None, occupancy, title)
    fig.set_dpi(dpi)
    fig.canvas.draw()
    base = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    xy = np.asarray(trajectory, dtype=float).reshape(-1, 2)
    pixels = ax.transData.transform(xy) if len(xy) else np.zeros((0, 2))
    plt.close(fig)
    height = base.shape[0]
    cols = np.round(pixels[:, 0]).astype(int)
    rows = np.round(height - pixels[:, 1]).astype(int)  # display y grows upwards, image rows downwards
    path = base.copy()
    for t, frame in enumerate(frames):
        i = min(t, len(xy) - 1)
        if i >= 1:
            _line(path, rows[i - 1], cols[i - 1], rows[i], cols[i], (214, 39, 40))
        view = np.asarray(frame, dtype=np.uint8)
        k = max(1, height // view.shape[0])
        view = np.repeat(np.repeat(view, k, axis=0), k, axis=1)
        picture = np.full((height, view.shape[1] + path.shape[1], 3), 255, np.uint8)
        top = (height - view.shape[0]) // 2
        picture[top: top + view.shape[0], : view.shape[1]] = view
        picture[:, view.shape[1]:] = path
        if i >= 0:
            _dot(picture[:, view.shape[1]:], rows[i], cols[i], 3, (214, 39, 40))
        yield picture


def _line(image: np.ndarray, r0: int, c0: int, r1: int, c1: int, color: tuple[int, int, int]) -> None:
    """A 2-pixel-wide segment, in place (points clipped to the image)."""
    n = max(abs(r1 - r0), abs(c1 - c0), 1)
    rr = np.round(np.linspace(r0, r1, n + 1)).astype(int)
    cc = np.round(np.linspace(c0, c1, n + 1)).astype(int)
    h, w = image.shape[:2]
    for dr, dc in ((0, 0), (1, 0), (0, 1), (1, 1)):
        r, c = np.clip(rr + dr, 0, h - 1), np.clip(cc + dc, 0, w - 1)
        image[r, c] = color


def _dot(image: np.ndarray, r: int, c: int, radius: int, color: tuple[int, int, int]) -> None:
    """A filled disc, in place, drawn in its own bounding box."""
    r0, c0 = max(0, r - radius), max(0, c - radius)
    box = image[r0: r + radius + 1, c0: c + radius + 1]
    rr, cc = np.ogrid[r0: r0 + box.shape[0], c0: c0 + box.shape[1]]
    box[(rr - r) ** 2 + (cc - c) ** 2 <= radius ** 2] = color


def _draw_topdown(semantics: SceneSemantics, reference_path: np.ndarray | None, trajectory: np.ndarray | None,
                  occupancy: tuple[np.ndarray, tuple[float, float, float, float]] | None, title: str | None):
    """The map's figure and axes (see ``plot_topdown``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    rooms = semantics.rooms
    if not rooms:
        raise ValueError(f"scene {semantics.scene_id}: no rooms to draw")
    b = np.array([r.bounds for r in rooms])
    x0, y0, x1, y1 = b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max()
    scale = 0.9
    fig, ax = plt.subplots(figsize=(max(4.0, (x1 - x0) * scale), max(3.5, (y1 - y0) * scale + 0.6)))
    for room in rooms:
        rx0, ry0, rx1, ry1 = room.bounds
        ax.add_patch(Rectangle((rx0, ry0), rx1 - rx0, ry1 - ry0, facecolor=ROOM_COLORS.get(room.room_type, "#eeeeee"),
                               edgecolor="black", linewidth=2.0, zorder=1))
        ax.text(rx0 + 0.12, ry1 - 0.12, f"{room.room_type} ({room.room_id})", ha="left", va="top", fontsize=8,
                fontweight="bold", zorder=5)
    if occupancy is not None:
        blocked, (ox0, oy0, ox1, oy1) = occupancy
        ax.imshow(np.ma.masked_where(~np.asarray(blocked, bool), np.ones_like(blocked, dtype=float)),
                  origin="lower", extent=(ox0, ox1, oy0, oy1), cmap="Greys", vmin=0, vmax=2.5, alpha=0.35, zorder=2)
    for door in semantics.doorways:
        ax.plot(*door.position, marker="s", color="white", markeredgecolor="black", markersize=7, zorder=4)
    for obj in semantics.objects:
        (cx, cy), (sx, sy) = obj.position, obj.size[:2]
        ax.add_patch(Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, facecolor=_mpl_color(obj.color),
                               edgecolor="black", linewidth=0.6, zorder=3))
        ax.text(cx, cy, obj.category, ha="center", va="center", fontsize=6, zorder=6,
                bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "alpha": 0.7, "linewidth": 0})
    handles = []
    if reference_path is not None and len(reference_path):
        ref = np.asarray(reference_path, dtype=float).reshape(-1, 2)
        handles += ax.plot(ref[:, 0], ref[:, 1], "-", color="tab:blue", linewidth=2.5, alpha=0.8,
                           label="reference path", zorder=7)
        handles += ax.plot(*ref[0], "o", color="tab:green", markersize=10, markeredgecolor="black",
                           label="start", zorder=9)
        handles += ax.plot(*ref[-1], "*", color="gold", markersize=16, markeredgecolor="black", label="goal", zorder=9)
    if trajectory is not None and len(trajectory):
        tr = np.asarray(trajectory, dtype=float).reshape(-1, 2)
        handles += ax.plot(tr[:, 0], tr[:, 1], "--", color="tab:red", linewidth=1.8, label="agent", zorder=8)
        handles += ax.plot(*tr[-1], "X", color="tab:red", markersize=9, markeredgecolor="black",
                           label="agent end", zorder=9)
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=len(handles), fontsize=7,
                  frameon=False)
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_title(f"{title or 'scene ' + semantics.scene_id}  (metres)", fontsize=10)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    return fig, ax


VIDEO_FORMATS = ("mp4", "gif")


def video_format(value: object) -> str | None:
    """``eval.video``: ``mp4`` (default), ``gif``, or null / false for no video."""
    if value is None or value is False:
        return None
    if value not in VIDEO_FORMATS:
        raise ValueError(f"eval.video={value!r}; valid: {', '.join(VIDEO_FORMATS)}, null (no video)")
    return str(value)


def save_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: int = 10) -> Path:
    """Write uint8 ``[H, W, 3]`` frames as ``.gif`` or ``.mp4`` (by the suffix of ``path``). An mp4 goes
    through ``imageio[ffmpeg]`` (H.264, an odd side padded by one pixel) and is streamed: the frames
    may come from a generator and are never all in memory."""
    import imageio.v2 as imageio

    out = Path(path)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise ValueError(f"save_video: {out} must end in .gif or .mp4")
    arrays = _checked_frames(frames)
    first = next(arrays, None)
    if first is None:
        raise ValueError("save_video: no frames")
    shape = first.shape
    same = itertools.chain([first], arrays)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=out.suffix)
    os.fchmod(fd, FILE_MODE)
    os.close(fd)
    try:
        if out.suffix.lower() == ".gif":
            imageio.mimsave(tmp, list(same), duration=1.0 / fps, loop=0)
        else:
            try:
                writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=1)
            except ValueError as exc:
                raise RuntimeError(f"save_video: writing {out} needs an mp4 backend "
                                   "(pip install imageio[ffmpeg]); or use a .gif path") from exc
            with writer:
                pad = ((0, shape[0] % 2), (0, shape[1] % 2), (0, 0))  # yuv420p needs even sides
                for a in same:
                    writer.append_data(np.pad(a, pad, mode="edge") if any(p[1] for p in pad) else a)
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out


def _checked_frames(frames: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
    """The frames as uint8 ``[H, W, 3]`` arrays, all of the first one's size (checked as they come)."""
    shape = None
    for i, frame in enumerate(frames):
        a = np.asarray(frame, dtype=np.uint8)
        if a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"save_video: frames must be uint8 [H, W, 3]; frame {i} is {a.shape}")
        if shape is not None and a.shape != shape:
            raise ValueError(f"save_video: frames must all be one size; the first is {shape}, frame {i} {a.shape}")
        shape = a.shape
        yield a


def _mpl_color(name: str) -> str:
    named = {"grey": "grey", "teal": "teal", "brown": "saddlebrown"}
    return named.get(name, name)

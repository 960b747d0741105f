"""VLN-CE episode metrics, per-episode JSONL records and aggregation with confidence intervals.

Definitions follow VLN-CE (``habitat_extensions/measures.py``):

* ``ne``: geodesic distance from the final position to the goal.
* ``os``: the agent was ever closer than ``success_distance`` to the goal (geodesic).
* ``sr``: the agent called STOP closer than ``success_distance`` (strict ``<`` as in habitat).
* ``spl``: ``sr * d0 / max(d0, path_length)``, ``d0`` the geodesic distance start -> goal and
  ``path_length`` the summed Euclidean step lengths of the trajectory.
* ``ndtw``: ``exp(-DTW(locations, reference) / (len(reference) * success_distance))`` with the
  Euclidean point distance; a location is recorded only when it differs from the previous one
  (turns add nothing). DTW here is exact; VLN-CE uses the ``fastdtw`` approximation.
* ``sdtw``: ``sr * ndtw``.

Edge cases, so that no metric is ever NaN or infinite:

* a one-point trajectory (the agent stopped at once) has ``path_length = 0``;
  ``spl`` is ``sr`` when ``max(d0, path_length) == 0`` (start on the goal);
* an agent that never stopped has ``sr = spl = sdtw = 0`` (``os`` and ``ndtw`` still count);
* an agent that ends where the goal is unreachable (``distance_to_goal`` is ``inf``) gets the
  Euclidean distance to the goal as ``ne`` (a lower bound of any geodesic) and
  ``ne_unreachable = 1``; an unreachable *start* means the episode itself is invalid: ValueError.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from decovln.core.evidence import per_repeat_differences

METRIC_KEYS = ("ne", "os", "sr", "spl", "ndtw", "sdtw", "path_length", "steps")
SUCCESS_DISTANCE_M = 3.0


def dedupe_locations(points: np.ndarray) -> np.ndarray:
    """Keep a location only when it differs from the previous kept one (VLN-CE's nDTW rule)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 2:
        return points
    changed = np.any(points[1:] != points[:-1], axis=1)
    return np.concatenate([points[:1], points[1:][changed]])


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Exact dynamic-time-warping cost between point sequences ``[T, d]`` and ``[N, d]``.

    Row recursion ``D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1])`` solved per row
    with prefix sums and a running minimum, so the cost is O(T*N) in vectorised numpy.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"DTW needs two non-empty sequences, got lengths {len(a)} and {len(b)}")
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    prev = np.cumsum(cost[0])
    for i in range(1, len(a)):
        row = cost[i]
        best_above = prev.copy()
        best_above[1:] = np.minimum(prev[1:], prev[:-1])
        entry = row + best_above  # paths entering row i at column j from row i-1
        prefix = np.cumsum(row)
        # D[i, j] = min_k<=j (entry[k] + sum_{m=k+1..j} row[m]) = prefix[j] + min_k<=j (entry[k] - prefix[k])
        prev = prefix + np.minimum.accumulate(entry - prefix)
    return float(prev[-1])


def path_length(trajectory: np.ndarray) -> float:
    trajectory = np.asarray(trajectory, dtype=np.float64)
    if len(trajectory) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(trajectory, axis=0), axis=1).sum())


def ndtw(trajectory: np.ndarray, reference: np.ndarray, success_distance: float = SUCCESS_DISTANCE_M) -> float:
    locations = dedupe_locations(trajectory)
    reference = np.asarray(reference, dtype=np.float64)
    return float(math.exp(-dtw_distance(locations, reference) / (len(reference) * success_distance)))


def episode_metrics(
    trajectory: np.ndarray,
    reference_path: np.ndarray,
    distance_to_goal: Callable[[np.ndarray], float],
    stopped: bool,
    success_distance: float = SUCCESS_DISTANCE_M,
    steps: int | None = None,
    goal: Sequence[float] | None = None,
) -> dict[str, float]:
    """All VLN-CE metrics of one episode.

    ``trajectory`` ``[T, 2]`` holds the agent's position at the start and after every step;
    ``reference_path`` ``[N, 2]`` the reference (ideally the dense expert locations of the
    ``_gt.json.gz`` file); ``distance_to_goal(xy)`` the geodesic distance to the goal (``inf`` when
    unreachable). ``steps`` defaults to ``T - 1``; ``goal`` (for the unreachable-end fallback)
    defaults to the last reference point.
    """
    trajectory = np.asarray(trajectory, dtype=np.float64)
    reference = np.asarray(reference_path, dtype=np.float64)
    if trajectory.ndim != 2 or len(trajectory) == 0:
        raise ValueError(f"trajectory must be a non-empty [T, 2] array, got shape {trajectory.shape}")
    if reference.ndim != 2 or len(reference) == 0:
        raise ValueError(f"reference_path must be a non-empty [N, 2] array, got shape {reference.shape}")
    if not (success_distance > 0):
        raise ValueError(f"success_distance must be > 0, got {success_distance}")
    distances = np.array([float(distance_to_goal(p)) for p in trajectory])
    if np.isnan(distances).any():
        raise ValueError("distance_to_goal returned NaN; it must return metres or inf")
    d0 = distances[0]
    if not np.isfinite(d0):
        raise ValueError(f"the goal is unreachable from the episode start {trajectory[0].tolist()}: invalid episode")
    final = distances[-1]
    unreachable_end = not np.isfinite(final)
    if unreachable_end:
        target = reference[-1] if goal is None else np.asarray(goal, dtype=np.float64)
        final = float(np.linalg.norm(trajectory[-1] - target))
    length = path_length(trajectory)
    success = float(bool(stopped) and final < success_distance)
    denominator = max(d0, length)
    spl = success * (d0 / denominator if denominator > 0 else 1.0)
    n = ndtw(trajectory, reference, success_distance)
    return {
        "ne": float(final),
        "os": float(bool(np.any(distances < success_distance))),
        "sr": success,
        "spl": float(spl),
        "ndtw": n,
        "sdtw": success * n,
        "path_length": length,
        "steps": float(len(trajectory) - 1 if steps is None else steps),
        "ne_unreachable": float(unreachable_end),
    }


# --------------------------------------------------------------------------- per-episode records
class MetricsWriter:
    """Appends one JSON line per episode to ``path``: ``{"episode_id": ..., <metric>: ...}``.

    Episode ids must be unique within the file; an existing file is resumed (its ids count), so an
    interrupted evaluation continues where it stopped. Every line is flushed when written; a last
    line a kill cut short (no newline) is dropped on resume.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            _drop_unfinished_line(self.path)
        self.ids: set[str] = {r["episode_id"] for r in read_metrics(self.path)} if self.path.exists() else set()
        self._file = self.path.open("a", encoding="utf-8")

    def write(self, episode_id: str, metrics: Mapping[str, Any]) -> None:
        episode_id = str(episode_id)
        if episode_id in self.ids:
            raise ValueError(f"{self.path}: duplicate episode_id {episode_id!r}; each episode is recorded once")
        if "episode_id" in metrics:
            raise ValueError(f"{self.path}: metrics of episode {episode_id!r} must not contain 'episode_id'")
        self.ids.add(episode_id)
        self._file.write(json.dumps({"episode_id": episode_id, **metrics}, default=float) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "MetricsWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _drop_unfinished_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def read_metrics(path: str | os.PathLike, whole_lines: bool = False) -> list[dict[str, Any]]:
    """Read a per-episode JSONL file; malformed lines and duplicate ids raise naming file and line.
    ``whole_lines``: a last line without its newline (cut by a kill) is left out instead."""
    records: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    with Path(path).open(encoding="utf-8") as f:
        for lineno, line in enumerate(f, 1):
            if whole_lines and not line.endswith("\n"):
                break
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{lineno}: not valid JSON ({exc.msg})") from None
            if not isinstance(record, dict) or "episode_id" not in record:
                raise ValueError(f"{path}:{lineno}: a record must be an object with an 'episode_id'")
            eid = str(record["episode_id"])
            if eid in seen:
                raise ValueError(f"{path}:{lineno}: duplicate episode_id {eid!r} (first on line {seen[eid]})")
            seen[eid] = lineno
            records.append(record)
    return records


# --------------------------------------------------------------------------- aggregation
def bootstrap_ci(
    values: Sequence[float], n_boot: int = 1000, seed: int = 0, confidence: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    if len(x) == 1:
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return float(low), float(high)


def aggregate(
    records: Iterable[Mapping[str, Any]],
    keys: Sequence[str] = METRIC_KEYS,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, dict[str, float]]:
    """Per metric: ``{"mean", "ci_low", "ci_high", "n"}`` with a percentile bootstrap CI."""
    records = list(records)
    if not records:
        raise ValueError("aggregate needs at least one episode record")
    out: dict[str, dict[str, float]] = {}
    for key in keys:
        values = []
        for r in records:
            if key not in r:
                raise ValueError(f"episode {r.get('episode_id', '?')}: metric {key!r} is missing")
            v = float(r[key])
            if not math.isfinite(v):
                raise ValueError(f"episode {r.get('episode_id', '?')}: metric {key!r} is {v}, must be finite")
            values.append(v)
        low, high = bootstrap_ci(values, n_boot, seed, confidence)
        out[key] = {"mean": float(np.mean(values)), "ci_low": low, "ci_high": high, "n": float(len(values))}
    return out


def paired_difference(
    baseline: Iterable[Mapping[str, Any]],
    other: Iterable[Mapping[str, Any]],
    key: str,
    n_boot: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, float]:
    """``other - baseline`` of metric ``key`` over the same episodes, paired by ``episode_id``:
    ``{"mean", "ci_low", "ci_high", "n"}`` with a percentile bootstrap CI of the mean difference."""
    base = {r["episode_id"]: float(r[key]) for r in baseline}
    pairs = {r["episode_id"]: float(r[key]) for r in other}
    if set(base) != set(pairs):
        missing, extra = sorted(set(base) - set(pairs)), sorted(set(pairs) - set(base))
        raise ValueError(f"paired_difference({key!r}): the runs cover different episodes "
                         f"(missing {missing[:3]}, extra {extra[:3]}); evaluate both on the same split")
    if not base:
        raise ValueError("paired_difference needs at least one episode")
    diffs = [pairs[e] - base[e] for e in sorted(base)]
    low, high = bootstrap_ci(diffs, n_boot, seed, confidence)
    return {"mean": float(np.mean(diffs)), "ci_low": low, "ci_high": high, "n": float(len(diffs))}


def mean_ci_over_seeds(seed_means: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t interval over per-seed means (half-width 0 for 1 seed)."""
    x = np.asarray(seed_means, dtype=np.float64)
    if len(x) == 0:
        raise ValueError("mean_ci_over_seeds needs at least one seed")
    if not np.isfinite(x).all():
        raise ValueError(f"seed means must be finite, got {x.tolist()}")
    if len(x) == 1:
        return float(x[0]), 0.0
    half = stats.t.ppf(0.5 + confidence / 2, df=len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean()), float(half)


def format_mean_ci(mean: float, half_width: float, scale: float = 1.0, digits: int = 1) -> str:
    """``"52.3 ± 1.2"``; ``scale=100`` turns rates into percentages."""
    return f"{mean * scale:.{digits}f} ± {half_width * scale:.{digits}f}"


def paired_difference_over_seeds(
    baseline: Mapping[Any, Sequence[Mapping[str, Any]]],
    other: Mapping[Any, Sequence[Mapping[str, Any]]],
    key: str,
    n_boot: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, float]:
    """``other - baseline`` of metric ``key``, paired by episode id within each seed (both map a
    seed to its records; the seeds of both are used): ``{"mean", "ci_low", "ci_high", "n",
    "seeds"}``. The mean is the mean over seeds of each seed's mean difference, as a cell's mean is
    the mean of its seeds; the CI is a percentile bootstrap that resamples the episodes within each
    seed (the seeds are strata), so it covers the episode sample, not the spread between seeds."""
    per_seed = list(per_repeat_differences(baseline, other, key).values())
    rng = np.random.default_rng(seed)
    boot = np.mean([d[rng.integers(0, len(d), size=(n_boot, len(d)))].mean(axis=1) for d in per_seed], axis=0)
    alpha = (1.0 - confidence) / 2
    low, high = np.quantile(boot, [alpha, 1.0 - alpha])
    return {"mean": float(np.mean([d.mean() for d in per_seed])), "ci_low": float(low),
            "ci_high": float(high), "n": float(sum(len(d) for d in per_seed)), "seeds": float(len(per_seed))}

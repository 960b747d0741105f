"""How much the trust region's labels depend on what ``DM`` is measured to.

The paper's Algorithm 1 takes ``DM(s_t) = min_{s* in P_exp} d_g(s_t, s*)`` over the expert's
states; the framework measures the geodesic distance to the episode's reference polyline
(``pipeline/graph/correction.py``: one distance field per episode, waypoints every 2 m). This script replays
every step a cached trust-region collection recorded and measures ``DM`` both ways: to the
reference polyline (as recorded) and to the expert's own states (its ground-truth trajectory, the
dense polyline of its distinct locations, 0.25 m apart). It prints the share of steps whose label
(store / skip / abort) differs, and how far the two distances lie apart::

    python -m decovln.tools.dm_reference --runs runs_job      # after a main job (its AMR + CF row)

Steps after an abort were never taken, so only the recorded steps are compared.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from decovln.core.episode_io import read_ground_truth
from decovln.core.geometry import position_to_xy
from decovln.core.interfaces import SIMULATORS
from decovln.plugins.correction.trust_region import TrustRegion


def collections(cache: Path) -> list[tuple[Path, dict]]:
    """The cached correction collections of the trust region: ``(folder, its key)``."""
    out = []
    for marker in sorted(cache.glob("correction/*/_complete.json")):
        key = json.loads(marker.read_text())["key"]
        if key["correction"]["name"] == "trust_region":
            out.append((marker.parent, key))
    return out


def ground_truth(cache: Path, episodes_key: dict, split: str) -> dict[str, np.ndarray]:
    """The expert's distinct locations per episode of ``split``, from the episodes artifact whose
    key is ``episodes_key`` (the world the collection ran in)."""
    for marker in cache.glob("episodes/*/_complete.json"):
        if json.loads(marker.read_text())["key"] == episodes_key:
            gt = read_ground_truth(marker.parent / f"{split}_gt.json.gz")
            return {i: np.array([position_to_xy(p) for p in g["locations"]], dtype=np.float64) for i, g in gt.items()}
    raise SystemExit(f"{cache}: no episodes artifact of the collection's world (its ground truth is needed)")


def compare(folder: Path, key: dict, experts: dict[str, np.ndarray], simulator) -> dict[str, float]:
    region = TrustRegion(**{k: v for k, v in key["correction"].items() if k != "name"})
    changes, gaps, steps, skipped = Counter(), [], 0, 0
    for record_path in sorted((folder / "records").glob("*.json")):
        record = json.loads(record_path.read_text())
        episode = folder / "episodes" / record_path.stem
        if not (episode / "poses.npy").is_file() or record["episode_id"] not in experts:
            skipped += 1
            continue
        poses = np.load(episode / "poses.npy")
        meta = json.loads((episode / "meta.json").read_text())
        simulator.load_scene(meta["scene_id"])
        expert = experts[record["episode_id"]]
        for t, (dm_path, label) in enumerate(zip(record["dm"], record["labels"])):
            dm_states = float(simulator.distance_to_path(poses[t, :2], expert))
            gaps.append(dm_states - dm_path)
            steps += 1
            other = region.label(dm_states).value
            if other != label:
                changes[f"{label} -> {other}"] += 1
    gaps_arr = np.abs(np.asarray(gaps))
    return {"steps": steps, "episodes_skipped": skipped, "differ": sum(changes.values()) / max(1, steps),
            "changes": dict(changes), "gap_median": float(np.median(gaps_arr)) if steps else float("nan"),
            "gap_p95": float(np.percentile(gaps_arr, 95)) if steps else float("nan"),
            "gap_max": float(gaps_arr.max()) if steps else float("nan")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, required=True, help="the runs folder of a main job (paths.runs)")
    args = parser.parse_args()
    cache = args.runs / "cache"
    found = collections(cache)
    if not found:
        raise SystemExit(f"{cache}: no trust-region correction collection; run a main job (its AMR + CF row) first")
    for folder, key in found:
        world = key["policy"]["demos"]["episodes"]
        experts = ground_truth(cache, world, key["collect"]["split"])
        simulator = SIMULATORS.build(world["simulator"])
        result = compare(folder, key, experts, simulator)
        print(f"{folder.name} ({key['correction']}): {result['steps']} recorded steps "
              f"({result['episodes_skipped']} episodes without poses left out); "
              f"labels that differ with DM to the expert's states: {100 * result['differ']:.2f} % {result['changes']}; "
              f"|DM_states - DM_path| median {result['gap_median']:.3f} m, 95th percentile {result['gap_p95']:.3f} m, "
              f"max {result['gap_max']:.3f} m")


if __name__ == "__main__":
    main()

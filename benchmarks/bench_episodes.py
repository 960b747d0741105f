"""Episode generation rate (episodes/s) per style on `houses` scenes, and expert ground-truth rate.

    python benchmarks/bench_episodes.py [--episodes 100] [--scenes 4]

Generation covers sampling, geodesic fields, shortest paths and instruction writing; the scene
layouts are built once beforehand so that their cost is not counted.
"""

from __future__ import annotations

import argparse
import time

from decovln.core.interfaces import DATASETS, EXPERTS, SIMULATORS
from decovln.core.progress import print_table
from decovln.pipeline.graph.episodes import expert_ground_truth, split_statistics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sim = SIMULATORS.build({"name": "houses", "seed": args.seed, "num_train_scenes": args.scenes,
                            "num_val_unseen_scenes": 1, "resolution": 64})
    for scene in sim.scene_ids("train"):
        sim.load_scene(scene)
    rows = []
    for name in ("r2r_style", "rxr_style"):
        dataset = DATASETS.build({"name": name, "seed": args.seed, "num_episodes": {"train": args.episodes}})
        t0 = time.perf_counter()
        episodes = dataset.episodes("train", sim)
        seconds = time.perf_counter() - t0
        stats = split_statistics(episodes)
        row = [name, len(episodes), len(episodes) / seconds, stats["path_length_m"], stats["instruction_words"],
               int(stats["vocab_size"])]
        if "shortest_path" in EXPERTS.names():
            expert = EXPERTS.build({"name": "shortest_path"})
            t0 = time.perf_counter()
            steps = sum(len(gt["actions"]) for gt in expert_ground_truth(sim, expert, episodes).values())
            seconds = time.perf_counter() - t0
            row += [len(episodes) / seconds, steps / seconds]
        else:
            row += ["n/a", "n/a"]
        rows.append(row)
    print_table(f"Episode generation ({args.episodes} train episodes on {args.scenes} scenes, 1 process)",
                ["style", "episodes", "episodes/s", "mean path (m)", "mean words", "vocabulary",
                 "gt episodes/s", "gt steps/s"], rows)
    sim.close()


if __name__ == "__main__":
    main()

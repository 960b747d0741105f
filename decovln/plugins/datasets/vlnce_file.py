"""Real VLN-CE episode files (R2R-CE, RxR-CE) read through the core json.gz reader.

``path_template`` names the file of a split, e.g.
``data/datasets/R2R_VLNCE_v1-3_preprocessed/{split}/{split}.json.gz``. ``num_episodes`` maps each
split to a cap (``null``: every episode); a capped split is a seeded random subset in file order.
The scenes (``scene_id`` such as ``mp3d/<scan>/<scan>.glb``) must be served by the simulator used
for evaluation; this dataset does not need one.
"""

from __future__ import annotations

from collections.abc import Mapping

from decovln.core.episode_io import read_episodes
from decovln.core.interfaces import DATASETS, EpisodeDataset, Simulator
from decovln.core.types import Episode
from decovln.plugins.datasets.generated import split_rng


@DATASETS.register("vlnce_file")
class VLNCEFileEpisodes(EpisodeDataset):
    def __init__(self, path_template: str, num_episodes: Mapping[str, int | None], seed: int = 0) -> None:
        if "{split}" not in path_template:
            raise ValueError(f"dataset vlnce_file: path_template must contain '{{split}}', got {path_template!r}")
        self.path_template = path_template
        self.num_episodes = dict(num_episodes)
        self.seed = seed

    def source(self, split: str) -> str:
        return self.path_template.format(split=split)

    def episodes(self, split: str, simulator: Simulator | None = None) -> list[Episode]:
        if split not in self.num_episodes:
            raise ValueError(f"dataset vlnce_file: split {split!r} is not in num_episodes ({sorted(self.num_episodes)})")
        episodes = read_episodes(self.source(split))
        cap = self.num_episodes[split]
        if cap is None or cap >= len(episodes):
            return episodes
        keep = sorted(split_rng(self.seed, "vlnce_file", split).choice(len(episodes), size=int(cap), replace=False))
        return [episodes[i] for i in keep]

"""R2R-style and RxR-style episodes generated on a simulator's scenes.

Per split, episodes are spread evenly over ``simulator.scene_ids(split)``; a start is sampled with
``sample_navigable_point`` and goals are tried until the geodesic distance falls in
``[min_length, max_length]``; a scene too small for that range hands its share to the others.
Everything is drawn from one generator seeded by
``(seed, dataset name, split)``, so the same seed gives the same episodes; ``val_seen`` uses the
train scenes with its own stream (its start/goal pairs are not train's). With ``reverse`` the
train split also holds every path walked backwards, with an instruction written for that direction.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping

import numpy as np

from decovln.core.geometry import heading_to_quaternion, position_to_xy, xy_to_position
from decovln.core.interfaces import DATASETS, EpisodeDataset, Simulator
from decovln.core.progress import track
from decovln.core.types import Episode, Goal, Instruction
from decovln.plugins.datasets.instructions import InstructionGenerator
from decovln.plugins.datasets.path_analysis import simplify

REVERSE_SUFFIX = "_rev"


def split_rng(seed: int, *names: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), *(zlib.crc32(n.encode()) for n in names)])


def reference_waypoints(path: np.ndarray, spacing: float) -> np.ndarray:
    """Corner-preserving waypoints no farther apart than ``spacing`` (like R2R's graph nodes)."""
    corners = simplify(path, tolerance=0.05)
    out = [corners[0]]
    for a, b in zip(corners, corners[1:]):
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing)))
        out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
    return np.array(out)


def path_xy(episode: Episode) -> np.ndarray:
    return np.array([position_to_xy(p) for p in episode.reference_path])


class GeneratedEpisodes(EpisodeDataset):
    """Shortest-path episodes with template instructions in one style (``r2r`` or ``rxr``)."""

    name = ""
    style = ""
    lengths = (7.0, 15.0)  # default geodesic path-length range (m) of the style

    def __init__(
        self,
        num_episodes: Mapping[str, int],
        seed: int = 0,
        min_length: float | None = None,
        max_length: float | None = None,
        reverse: bool = False,
        success_distance: float = 3.0,
        waypoint_spacing: float = 2.0,
        goals_per_start: int = 20,
        max_starts_per_episode: int = 50,
    ) -> None:
        min_length = self.lengths[0] if min_length is None else min_length
        max_length = self.lengths[1] if max_length is None else max_length
        if not 0 < min_length < max_length:
            raise ValueError(f"dataset {self.name}: need 0 < min_length < max_length, got {min_length}, {max_length}")
        for split, n in dict(num_episodes).items():
            if not isinstance(n, int) or n < 0:
                raise ValueError(f"dataset {self.name}: num_episodes.{split} must be a count >= 0, got {n!r}")
        self.num_episodes = dict(num_episodes)
        self.seed = seed
        self.min_length = float(min_length)
        self.max_length = float(max_length)
        self.reverse = reverse
        self.success_distance = float(success_distance)
        self.waypoint_spacing = float(waypoint_spacing)
        self.goals_per_start = int(goals_per_start)
        self.max_starts_per_episode = int(max_starts_per_episode)

    def episodes(self, split: str, simulator: Simulator | None = None) -> list[Episode]:
        if simulator is None:
            raise ValueError(f"dataset {self.name} generates episodes on a simulator's scenes; none was given")
        if split not in self.num_episodes:
            raise ValueError(f"dataset {self.name}: no episode count for split {split!r}; num_episodes has {sorted(self.num_episodes)}")
        scenes = simulator.scene_ids(split)
        total = self.num_episodes[split]
        if total and not scenes:
            raise ValueError(f"dataset {self.name}: the simulator has no scenes for split {split!r}")
        rng = split_rng(self.seed, self.name, split)
        wanted = {s: total // len(scenes) + (i < total % len(scenes)) for i, s in enumerate(scenes)} if scenes else {}
        made = {s: 0 for s in scenes}
        usable = list(scenes)
        out: list[Episode] = []
        progress = iter(track(range(total), f"{self.name} {split}", unit="ep"))
        while sum(made.values()) < total:
            if not usable:
                raise ValueError(
                    f"dataset {self.name}: no scene of split {split!r} has a start/goal pair with geodesic distance in "
                    f"[{self.min_length}, {self.max_length}] m; widen dataset.min_length/max_length or use larger scenes"
                )
            for scene_id in list(usable):
                writer = InstructionGenerator(simulator.load_scene(scene_id), self.style)
                first = len(out)
                while made[scene_id] < wanted[scene_id]:
                    sample = self.sample_path(simulator, rng)
                    if sample is None:  # too small for the length range: its share goes to the others
                        usable.remove(scene_id)
                        break
                    index = sum(made.values())
                    out.append(self.make_episode(f"{self.name}/{split}/{index:06d}", index, scene_id, *sample, writer, rng))
                    made[scene_id] += 1
                    next(progress)
                self._add_reverse(out, out[first:], writer, rng, split)
            missing = total - sum(made.values())
            for i, scene_id in enumerate(usable):
                wanted[scene_id] = made[scene_id] + missing // len(usable) + (i < missing % len(usable))
        for _ in progress:
            pass
        return out

    def _add_reverse(self, out: list[Episode], new: list[Episode], writer: InstructionGenerator,
                     rng: np.random.Generator, split: str) -> None:
        if self.reverse and split == "train":
            out += [self.reversed_episode(e, writer, rng) for e in new]

    def sample_path(self, sim: Simulator, rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
        """A shortest path in the length range on the current scene, or None when none was found."""
        for _ in range(self.max_starts_per_episode):
            start = np.asarray(sim.sample_navigable_point(rng), dtype=np.float64)
            for _ in range(self.goals_per_start):
                goal = np.asarray(sim.sample_navigable_point(rng), dtype=np.float64)
                geodesic = sim.geodesic_distance(goal, start)  # one field per start, lookups after
                if not (self.min_length <= geodesic <= self.max_length):
                    continue
                # descend the start's field (already built) from the goal, then walk it forwards
                path = np.asarray(sim.shortest_path(goal, start), dtype=np.float64)[::-1]
                if len(path) >= 2:
                    return path, float(geodesic)
        return None

    def make_episode(self, episode_id: str, trajectory_id: int, scene_id: str, path: np.ndarray, geodesic: float,
                     writer: InstructionGenerator, rng: np.random.Generator, heading: float | None = None,
                     final: bool = True, info: dict | None = None) -> Episode:
        heading = float(rng.uniform(-math.pi, math.pi)) if heading is None else heading
        text = writer.generate(path, heading, rng, final=final)
        waypoints = reference_waypoints(path, self.waypoint_spacing)
        return Episode(
            episode_id=episode_id,
            trajectory_id=trajectory_id,
            scene_id=scene_id,
            start_position=xy_to_position(path[0]),
            start_rotation=heading_to_quaternion(heading),
            goals=[Goal(xy_to_position(path[-1]), self.success_distance)],
            reference_path=[xy_to_position(p) for p in waypoints],
            instruction=Instruction(text),
            info={"geodesic_distance": geodesic, "style": self.style, **(info or {})},
        )

    def reversed_episode(self, ep: Episode, writer: InstructionGenerator, rng: np.random.Generator) -> Episode:
        """The same path walked backwards, starting facing back along the path it arrived on."""
        path = path_xy(ep)[::-1].copy()
        arrival = path[0] - path[1]
        heading = math.atan2(arrival[1], arrival[0]) + float(rng.uniform(-math.pi / 2, math.pi / 2))
        return self.make_episode(ep.episode_id + REVERSE_SUFFIX, ep.trajectory_id, ep.scene_id, path,
                                 float(ep.info["geodesic_distance"]), writer, rng, heading=heading,
                                 info={"reverse_of": ep.episode_id})


@DATASETS.register("r2r_style")
class R2RStyleEpisodes(GeneratedEpisodes):
    """Paths of about 7-15 m; 2-4 sentences, 25-40 words (rooms, turns, landmarks, stop landmark)."""

    name = "r2r_style"
    style = "r2r"


@DATASETS.register("rxr_style")
class RxRStyleEpisodes(GeneratedEpisodes):
    """Paths of about 10-20 m; detailed instructions of 60-120 words."""

    name = "rxr_style"
    style = "rxr"
    lengths = (10.0, 20.0)

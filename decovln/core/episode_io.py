"""VLN-CE episode files, and the checks an episode must pass to be scored.

Files, as R2R-CE / RxR-CE ship them:

* ``{split}.json.gz``: ``{"episodes": [...], "instruction_vocab": {...}}``; the reader ignores
  extra fields, defaults missing optional ones (``trajectory_id``, ``reference_path``, ``info``,
  ``instruction_tokens``) and names the file, episode and field of anything malformed.
* ``{split}_gt.json.gz``: ``{episode_id: {"locations": [[x, y, z], ...], "actions": [...],
  "forward_steps": n}}`` from rolling the expert with noise off; a location is recorded only when it
  changed (VLN-CE's nDTW rule), so ``locations`` is the nDTW reference.

``validate_split`` keeps the episodes of a split that can be scored in a simulator (the episode
cache, ``decovln.pipeline.graph.episodes``); ``check_episode`` applies the same checks to one
episode (a robot's streamed episode, ``decovln.serve``).
"""

from __future__ import annotations

import gzip
import itertools
import json
import logging
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from decovln.core.atomic import atomic_write_bytes
from decovln.core.geometry import position_to_xy
from decovln.core.interfaces import Simulator
from decovln.core.types import Episode, EpisodeError

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- files
def _read_json_gz(path: str | os.PathLike) -> Any:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise EpisodeError(f"{path}: episode file not found") from None
    except (OSError, EOFError) as exc:
        raise EpisodeError(f"{path}: not a readable gzip file ({exc})") from None
    except json.JSONDecodeError as exc:
        raise EpisodeError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError as exc:
        raise EpisodeError(f"{path}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start} of the "
                           "unzipped file); VLN-CE episode files are UTF-8 JSON, re-encode it") from None


def _write_json_gz(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, gzip.compress(json.dumps(obj).encode("utf-8"), mtime=0))


def read_episodes(path: str | os.PathLike) -> list[Episode]:
    """Episodes of a VLN-CE ``{split}.json.gz`` (ours or the real R2R-CE / RxR-CE files)."""
    data = _read_json_gz(path)
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise EpisodeError(f"{path}: field 'episodes' must be a list of episode records")
    episodes = [Episode.from_dict(record, source=str(path)) for record in data["episodes"]]
    seen: set[str] = set()
    for ep in episodes:
        if ep.episode_id in seen:
            raise EpisodeError(f"{path}: episode {ep.episode_id}: field 'episode_id' is not unique")
        seen.add(ep.episode_id)
    return episodes


def read_ground_truth(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """``{episode_id: {"locations", "actions", "forward_steps"}}`` of a ``{split}_gt.json.gz``."""
    data = _read_json_gz(path)
    if not isinstance(data, dict):
        raise EpisodeError(f"{path}: must map episode ids to {{locations, actions}}")
    for eid, entry in data.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("locations"), list) or not entry["locations"]:
            raise EpisodeError(f"{path}: episode {eid}: field 'locations' must be a non-empty list of [x, y, z]")
    return data


def write_split(
    directory: str | os.PathLike,
    split: str,
    episodes: Sequence[Episode],
    vocab: dict[str, Any] | None = None,
    ground_truth: dict[str, dict[str, Any]] | None = None,
) -> None:
    """Write ``{split}.json.gz`` (and ``{split}_gt.json.gz`` when ``ground_truth`` is given)."""
    directory = Path(directory)
    ids = [e.episode_id for e in episodes]
    if len(set(ids)) != len(ids):
        duplicate = next(i for i in ids if ids.count(i) > 1)
        raise EpisodeError(f"split {split}: episode {duplicate}: field 'episode_id' is not unique")
    _write_json_gz(directory / f"{split}.json.gz", {"episodes": [e.to_dict() for e in episodes], "instruction_vocab": vocab or {}})
    if ground_truth is not None:
        _write_json_gz(directory / f"{split}_gt.json.gz", ground_truth)


# --------------------------------------------------------------------------- checks
def _scene_problems(simulator: Simulator, scene_id: str, episodes: Sequence[Episode]) -> Iterator[tuple[Episode, str, str]]:
    """``(episode, field, why)`` for each episode of one scene that cannot be scored."""
    try:
        semantics = simulator.load_scene(scene_id)
    except (KeyError, ValueError) as exc:
        for e in episodes:
            yield e, "scene_id", f"{scene_id!r} is not a scene of the simulator ({exc})"
        return
    extent = simulator.navigation_map()  # once per scene: the map's bounds
    for e in episodes:
        start, goal = position_to_xy(e.start_position), position_to_xy(e.goal_position)
        if not e.instruction.instruction_text.strip():
            yield e, "instruction.instruction_text", "is empty"
        elif not simulator.is_navigable(start):
            yield e, "start_position", f"{list(e.start_position)} is not on the navigable area of {scene_id}"
        elif extent is not None and not _inside(extent[1], goal):
            x0, y0, x1, y1 = extent[1]
            yield e, "goals[0].position", (f"{list(e.goal_position)} lies outside scene {scene_id} "
                                           f"(x in [{x0:.1f}, {x1:.1f}], z in [{-y1:.1f}, {-y0:.1f}])")
        elif semantics.rooms and semantics.room_at(goal) is None:
            yield e, "goals[0].position", f"{list(e.goal_position)} lies in no room of scene {scene_id} (outside the house)"
        elif not np.isfinite(simulator.geodesic_distance(start, goal)):
            yield e, "goals[0].position", f"{list(e.goal_position)} cannot be reached from the start"


def check_episode(simulator: Simulator, episode: Episode, source: str) -> None:
    """The checks ``validate_split`` applies, on one episode (a robot's streamed ``hello.episode``):
    raises ``EpisodeError`` naming ``source``, the episode and the field, with the dataset's words."""
    for e, field, why in _scene_problems(simulator, episode.scene_id, [episode]):
        raise EpisodeError(f"{source}: {_problem(e, field, why)}")


def _problem(episode: Episode, field: str, why: str) -> str:
    return f"episode {episode.episode_id}: field '{field}' {why}"


def _inside(bounds: Sequence[float], xy: Sequence[float]) -> bool:
    x0, y0, x1, y1 = bounds
    return x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1


def validate_split(simulator: Simulator, split: str, episodes: Sequence[Episode], source: str,
                   invalid: str = "error") -> list[Episode]:
    """The episodes that can be scored. An invalid one (empty instruction, a start off the navigable
    area, a goal outside the scene's map, in no room of the house or unreachable from the start)
    raises ``EpisodeError`` naming the split, episode and field with ``invalid="error"``; with
    ``"skip"`` it is dropped and the count is warned about. An empty split always raises."""
    if not episodes:
        raise EpisodeError(f"{source}: split {split} has no episodes (check its count in dataset.num_episodes)")
    bad: dict[str, str] = {}
    by_scene = itertools.groupby(sorted(episodes, key=lambda e: e.scene_id), key=lambda e: e.scene_id)
    for scene_id, scene_episodes in by_scene:
        for e, field, why in _scene_problems(simulator, scene_id, list(scene_episodes)):
            problem = _problem(e, field, why)
            if invalid != "skip":
                raise EpisodeError(f"{source}: split {split}: {problem} "
                                   "(dataset.invalid=skip drops such episodes with a warning)")
            bad[e.episode_id] = problem
    if bad:
        log.warning("%s: split %s: skipped %d of %d invalid episodes (dataset.invalid=skip), first: %s",
                    source, split, len(bad), len(episodes), next(iter(bad.values())))
    kept = [e for e in episodes if e.episode_id not in bad]
    if not kept:
        raise EpisodeError(f"{source}: split {split}: every one of its {len(episodes)} episodes is invalid")
    return kept

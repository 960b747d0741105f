"""The visual-language QA set mixed into corrective fine-tuning: a general QA set rendered from the
simulator (the stand-in for LLaVA-Video-178K), cached in ``<cache>/vlqa/<hash>``.

Frames come from random navigable poses of the train scenes
(``render_frame``); questions are answered from ``SceneSemantics`` and the instance segmentation:

* "Which room is this?" → the room type at the pose;
* "What colour is the sofa in the kitchen?" → the colour of the largest visible object;
* "What is the largest object in view?" → "<colour> <category>".

A sample is a ``TrainingSample`` with the question as ``instruction``, the frame as the only recent
frame, no memory and the text as ``answer``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig
from torch.utils.data import Dataset

from decovln.core.atomic import atomic_write_json
from decovln.core.interfaces import SIMULATORS, SceneSemantics, Simulator
from decovln.core.progress import track
from decovln.core.types import AgentState, FrameRecord, TrainingSample
from decovln.pipeline.cache import artifact_path, build_once, building
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.tasks import RunContext


def question_answer(segmentation: np.ndarray, semantics: SceneSemantics, xy: np.ndarray, min_fraction: float,
                    rng: np.random.Generator) -> tuple[str, str]:
    """One question about the frame and its answer."""
    room = semantics.room_at(xy)
    room_name = room.room_type if room is not None else "hallway"
    objects = {o.object_id: o for o in semantics.objects}
    ids, counts = np.unique(np.asarray(segmentation).reshape(-1), return_counts=True)
    seen = sorted(((c, objects[i]) for i, c in zip(ids.tolist(), counts.tolist())
                   if i in objects and c >= min_fraction * segmentation.size), key=lambda pair: -pair[0])
    kind = int(rng.integers(3)) if seen else 0
    if kind == 0:
        return "Which room is this?", room_name
    largest = seen[0][1]
    if kind == 1:
        return f"What colour is the {largest.category} in the {room_name}?", largest.color
    return "What is the largest object in view?", f"{largest.color} {largest.category}"


def write_qa_set(simulator: Simulator, root: Path, frames_per_scene: int, seed: int, min_fraction: float = 0.02) -> int:
    """Render ``frames_per_scene`` QA frames per train scene into ``root`` (frames.npy, qa.json)."""
    rng = np.random.default_rng([seed, 178])
    frames, qa = [], []
    for scene_id in track(simulator.scene_ids("train"), "render VL QA", unit="scene"):
        semantics = simulator.load_scene(scene_id)
        for _ in range(frames_per_scene):
            xy = np.asarray(simulator.sample_navigable_point(rng), dtype=np.float64)
            frame = simulator.render_frame(AgentState(xy, float(rng.uniform(-math.pi, math.pi))))
            frames.append(frame["rgb"])
            question, answer = question_answer(frame["segmentation"], semantics, xy, min_fraction, rng)
            qa.append({"scene_id": scene_id, "question": question, "answer": answer})
    np.save(root / "frames.npy", np.stack(frames))
    atomic_write_json(root / "qa.json", qa)
    return len(qa)


class QASamples(Dataset):
    """The QA set of ``write_qa_set`` as ``TrainingSample``s (frames memory-mapped).

    ``frame_features`` (a policy's, e.g. a frozen vision tower's) turns every frame into its cached
    features once; the samples then carry those instead of pixels, like the SFT and correction samples."""

    def __init__(self, root: str | Path,
                 frame_features: Callable[[Sequence[FrameRecord]], np.ndarray | None] | None = None) -> None:
        root = Path(root)
        self.frames = np.load(root / "frames.npy", mmap_mode="r")
        self.qa: list[dict[str, Any]] = json.loads((root / "qa.json").read_text())
        records = [FrameRecord(i, np.asarray(f)) for i, f in enumerate(self.frames)] if frame_features else []
        self.features = frame_features(records) if frame_features else None

    def __len__(self) -> int:
        return len(self.qa)

    def __getitem__(self, i: int) -> TrainingSample:
        item = self.qa[i]
        empty = np.zeros((0, *self.frames.shape[1:]), np.uint8)
        features = None if self.features is None else self.features[i: i + 1]
        frame = empty if features is not None else np.array(self.frames[i: i + 1])  # a copy out of the memory map
        return TrainingSample(
            instruction=item["question"], memory_rgb=empty, recent_rgb=frame, target=[],
            episode_id=f"vlqa/{item['scene_id']}/{i}", answer=item["answer"],
            memory_features=None if features is None else features[:0], recent_features=features,
        )


# --------------------------------------------------------------------------- the artifact
def key(cfg: DictConfig) -> dict[str, Any]:
    return {"simulator": resolved_dict(cfg.simulator), "frames_per_scene": int(cfg.ecf.vlqa_frames_per_scene), "seed": int(cfg.seed)}


def artifact(cfg: DictConfig, ctx: RunContext) -> Path:
    path = artifact_path(ctx.cache_dir, "vlqa", key(cfg))

    def build() -> None:
        with building(path, key(cfg)) as tmp:
            count = write_qa_set(SIMULATORS.build(resolved_dict(cfg.simulator)), tmp, int(cfg.ecf.vlqa_frames_per_scene), int(cfg.seed))
            print(f"VL QA set: {count} questions")

    return build_once(path, build)

"""Issue 14's catalogue of bad inputs: each fails with one clear message naming the option or file,
before any stage works, and leaves nothing half-written in the cache.

Each case runs ``run_task`` as ``python -m decovln`` does; the app turns a ``ValueError`` or
``RegistryError`` into that message and rc 2 without a traceback (checked once, in a subprocess).
Damaged cache entries and checkpoints: tests/core/test_hardening.py.
"""

from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from decovln.core.geometry import xy_to_position
from decovln.core.interfaces import SIMULATORS
from decovln.core.registry import RegistryError
from decovln.run import run_task
from tests.conftest import compose_config

SMOKE = ["scale=smoke", "logger=none"]
SPLITS = ("train", "val_seen", "val_unseen")

# overrides -> what the message must name
OPTIONS = {
    ("task=pipeline", "memory.k=abc"): "memory 'amr': option 'k' must be an integer",
    ("task=pipeline", "memory.k=0"): "memory 'amr': option 'k' must be an integer >= 1",  # it hung the pool
    ("task=eval", "eval.shard=3/2"): "eval.shard='3/2'",
    ("task=eval", "eval.ablate=eyes"): "eval.ablate='eyes'",
    ("task=generate", "dataset.invalid=maybe"): "dataset.invalid='maybe'",
    ("task=eval", "policy=seq2seq", "policy.hidden=abc"): "policy 'seq2seq': option hidden='abc' must be int",
    ("task=eval", "simulator.resolution=big"): "simulator 'houses': option resolution='big' must be int",
    ("task=eval", "+simulator.resoluton=32"): "unknown option(s) resoluton",
    ("task=eval", "correction=trust_region", "correction.tau=far"): "correction 'trust_region': option tau='far'",
    ("task=sft", "trainer.max_epochs=-3"): "trainer.max_epochs=-3: must be a whole number >= 1, or -1 to train until "
                                           "trainer.max_steps",
    ("task=sft", "trainer.max_epochs=-1"): "trainer.max_epochs=-1 sets no epoch limit, so training would never end: "
                                           "set trainer.max_steps >= 1",  # it died in the LR schedule (infinity)
    ("task=ecf", "+ecf.trainer.max_epochs=0"): "ecf.trainer.max_epochs=0: must be a whole number >= 1",
}


def leftovers(cache: Path) -> list[Path]:
    """Temporary names, and cache entries without their completion marker."""
    if not cache.exists():
        return []
    temp = [p for p in cache.rglob("*") if ".tmp-" in p.name]
    entries = [p for stage in cache.iterdir() if stage.is_dir() for p in stage.iterdir()
               if p.is_dir() and stage.name != "eval" and not (p / "_complete.json").exists()]
    return temp + entries


def failure(tmp_path: Path, *overrides: str) -> str:
    cfg = compose_config([*SMOKE, *overrides], runs_dir=tmp_path / "runs")
    with pytest.raises((ValueError, RegistryError)) as err:
        run_task(cfg, tmp_path / "run")
    assert not leftovers(tmp_path / "runs" / "cache")
    return str(err.value)


@pytest.mark.parametrize("overrides", list(OPTIONS), ids=[" ".join(o) for o in OPTIONS])
def test_a_bad_option_is_named_before_any_work(tmp_path, overrides):
    assert OPTIONS[overrides] in failure(tmp_path, *overrides)
    assert not (tmp_path / "runs" / "cache").exists()  # nothing ran: no episodes, no encoder


@pytest.fixture(scope="module")
def episodes() -> dict[str, list[dict]]:
    """Two valid VLN-CE records per split on the smoke houses (start and goal navigable, connected)."""
    sim = SIMULATORS.build({"name": "houses", "seed": 0, "num_train_scenes": 3, "num_val_unseen_scenes": 2,
                            "resolution": 16, "render_observations": False})
    rng = np.random.default_rng(0)
    out = {}
    for split in SPLITS:
        scene = sim.scene_ids(split)[0]
        sim.load_scene(scene)
        records = []
        while len(records) < 2:
            start, goal = sim.sample_navigable_point(rng), sim.sample_navigable_point(rng)
            if np.isfinite(sim.geodesic_distance(start, goal)):
                records.append({"episode_id": f"{split}-{len(records)}", "scene_id": scene,
                                "start_position": xy_to_position(start), "start_rotation": [0, 0, 0, 1],
                                "goals": [{"position": xy_to_position(goal), "radius": 3.0}],
                                "instruction": {"instruction_text": "walk to the goal"}})
        out[split] = records
    sim.close()
    return out


def write(folder: Path, episodes: dict[str, list[dict]], raw: bytes | None = None) -> list[str]:
    """One file per split (``val_unseen``'s bytes replaced by ``raw``); the dataset overrides."""
    folder.mkdir(parents=True, exist_ok=True)
    for split, records in episodes.items():
        data = json.dumps({"episodes": records}).encode()
        (folder / f"{split}.json.gz").write_bytes(gzip.compress(raw if raw is not None and split == "val_unseen" else data))
    return ["task=generate", "dataset=vlnce_file", f"dataset.path_template='{folder}/{{split}}.json.gz'"]


def broken(episodes: dict[str, list[dict]], **changes) -> dict[str, list[dict]]:
    first = {**episodes["val_unseen"][0], **changes}
    return {**episodes, "val_unseen": [first, *episodes["val_unseen"][1:]]}


FILES = {
    "goal outside the house": (lambda e: broken(e, goals=[{"position": [-0.3, 0.0, -1.0]}]),
                               "val_unseen.json.gz: split val_unseen: episode val_unseen-0: field 'goals[0].position'"),
    "start off the map": (lambda e: broken(e, start_position=[500.0, 0.0, 0.0]),
                          "episode val_unseen-0: field 'start_position'"),
    "empty instruction": (lambda e: broken(e, instruction={"instruction_text": " "}),
                          "episode val_unseen-0: field 'instruction.instruction_text' is empty"),
    "empty split": (lambda e: {**e, "val_unseen": []}, "val_unseen.json.gz: split val_unseen has no episodes"),
    "unknown scene": (lambda e: broken(e, scene_id="unseen_999x"), "field 'scene_id' 'unseen_999x'"),
}


@pytest.mark.parametrize("case", list(FILES))
def test_a_bad_episode_file_is_named_with_episode_and_field(tmp_path, episodes, case):
    make, message = FILES[case]
    assert message in failure(tmp_path, *write(tmp_path / "data", make(episodes)))


def test_an_unreadable_episode_file_is_named(tmp_path, episodes):
    overrides = write(tmp_path / "data", episodes, raw='{"episodes": [{"instruction": "caf\u00e9"}]}'.encode("latin-1"))
    assert f"{tmp_path / 'data' / 'val_unseen.json.gz'}: not UTF-8 text" in failure(tmp_path, *overrides)


@pytest.mark.slow
def test_invalid_episodes_are_skipped_with_a_count_by_option(tmp_path, episodes, caplog):
    overrides = write(tmp_path / "data", broken(episodes, goals=[{"position": [-0.3, 0.0, -1.0]}]))
    cfg = compose_config([*SMOKE, *overrides, "dataset.invalid=skip"], runs_dir=tmp_path / "runs")
    run_task(cfg, tmp_path / "run")
    assert "split val_unseen: skipped 1 of 2 invalid episodes" in caplog.text


@pytest.mark.slow
def test_the_cli_prints_the_message_and_exits_2_without_a_traceback(tmp_path):
    env = {**os.environ, "WANDB_MODE": "disabled"}
    out = subprocess.run([sys.executable, "-m", "decovln", *SMOKE, "task=pipeline", "memory.k=abc",
                          f"paths.runs={tmp_path}"], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 2
    assert "memory 'amr': option 'k' must be an integer" in out.stderr + out.stdout
    assert "Traceback" not in out.stderr + out.stdout and not (tmp_path / "cache").exists()

"""Issue 14 items 5 and 7: load errors name the file and what to do, damaged cache entries are
rebuilt, killed runs leave no temporary folders and no orphan workers."""

from __future__ import annotations

import gzip
import json
import logging
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import DictConfig

from decovln.core.atomic import TMP_INFIX, owner_tag
from decovln.core.entries import is_complete
from decovln.core.episode_io import read_episodes
from decovln.core.types import EpisodeError
from decovln.pipeline.builders import build_policy
from decovln.pipeline.cache import ArtifactError, building, clean_cache, clean_stale
from decovln.pipeline.graph.demos import EpisodeStore
from decovln.pipeline.graph.eval import evaluate
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext
from decovln.pipeline.training.fit import set_aside_unreadable
from tests.conftest import compose_config


def entry(tmp_path: Path) -> Path:
    path = tmp_path / "stage" / "abc123"
    with building(path, {"k": 1}) as tmp:
        (tmp / "weights.bin").write_bytes(b"\x01" * 64)
        (tmp / "sub").mkdir()
        (tmp / "sub" / "data.npy").write_bytes(b"\x02" * 32)
    return path


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete"])
def test_a_damaged_cache_entry_is_named_and_not_complete(tmp_path, caplog, damage):
    path = entry(tmp_path)
    marker = json.loads((path / "_complete.json").read_text())
    assert set(marker["files"]) == {"weights.bin", "sub/data.npy"} and is_complete(path)
    target = path / "sub" / "data.npy"
    if damage == "truncate":
        target.write_bytes(b"\x02" * 8)
    elif damage == "flip":
        target.write_bytes(b"\x03" * 32)
        path.joinpath("_complete.json").touch()  # a new marker time: digests are checked again
    else:
        target.unlink()
    with caplog.at_level(logging.WARNING):
        assert not is_complete(path)
    assert str(target) in caplog.text and "rebuilt" in caplog.text


def test_an_entry_from_before_checksums_still_counts(tmp_path):
    path = tmp_path / "old"
    path.mkdir()
    (path / "_complete.json").write_text(json.dumps({"key": {}}))
    assert is_complete(path)


def test_a_truncated_demo_array_names_the_file_and_the_entry(tmp_path):
    episode = tmp_path / "demos" / "ep0"
    episode.mkdir(parents=True)
    (episode / "meta.json").write_text(json.dumps({"episode_id": "ep0", "instruction": "go"}))
    np.save(episode / "rgb.npy", np.zeros((10, 8, 8, 3), np.uint8))
    data = (episode / "rgb.npy").read_bytes()
    (episode / "rgb.npy").write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactError, match=rf"{episode / 'rgb.npy'}: cannot be read .*delete the cache entry"):
        EpisodeStore(tmp_path / "demos").load(0)


def test_a_corrupt_last_checkpoint_is_set_aside_with_a_warning(tmp_path, caplog):
    """Issue 31: every rerun failed on it until it was deleted by hand (training over it: tests/training)."""
    last = tmp_path / "last.ckpt"
    last.write_bytes(b"PK\x03\x04 not really a zip")
    with caplog.at_level(logging.WARNING):
        aside = set_aside_unreadable(last, "sft.resume")
    assert not last.exists() and aside.parent == tmp_path and aside.name.startswith("last.ckpt.unreadable-")
    assert aside.read_bytes() == b"PK\x03\x04 not really a zip"
    assert re.search(rf"{last}: cannot be read .*moved to {aside.name} .*starts from the beginning .*sft.resume=false",
                     caplog.text)
    torch.save({"global_step": 3}, last)
    assert set_aside_unreadable(last, "sft.resume") is None and last.exists()  # a whole one stays


@pytest.mark.slow
def test_an_eval_shard_that_lost_records_is_named_and_run_again(tmp_path, caplog):
    """Issue 31: a shard that lost its last whole line gave "merged shards miss 1 and add 0 episodes"
    with neither the file nor the fix; one cut mid-line was named but not re-run."""
    def shard(i: int) -> tuple[DictConfig, RunContext]:
        cfg = compose_config(["scale=smoke", "logger=none", "policy=forward", "policy.stop_after=8", "memory=recent",
                              "eval.maps=0", "eval.num_workers=1", f"eval.shard={i}/2"], runs_dir=tmp_path / "runs")
        return cfg, RunContext(tmp_path / "run", Path(cfg.paths.cache), NoLogger())

    assert "shard" in evaluate(*shard(0))
    whole = evaluate(*shard(1))["records"]
    path = next((tmp_path / "runs" / "cache" / "eval").glob("*/shard-1-of-2.jsonl"))
    lines = path.read_text().splitlines(keepends=True)
    lost = json.loads(lines[-1])["episode_id"]
    for damaged in ("".join(lines[:-1]), "".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2]):
        path.write_text(damaged)
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            again = evaluate(*shard(0))["records"]
        assert f"{path}: the records of 1 of its" in caplog.text and lost in caplog.text
        assert [r["episode_id"] for r in again] == [r["episode_id"] for r in whole]
        assert [r["spl"] for r in again] == [r["spl"] for r in whole]  # the same episode, run again
        assert path.read_text().endswith("\n") and not path.with_suffix(".jsonl.partial").exists()


def test_a_corrupt_policy_folder_names_the_folder(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "model.safetensors").write_bytes(b"\x00" * 100)
    with pytest.raises(ArtifactError, match=rf"{tmp_path}: cannot be read .*seq2seq policy folder"):
        build_policy({"name": "seq2seq"}, str(tmp_path))


def test_a_non_utf8_episode_file_is_named(tmp_path):
    path = tmp_path / "val_unseen.json.gz"
    path.write_bytes(gzip.compress('{"episodes": [{"instruction": "caf\u00e9"}]}'.encode("latin-1")))
    with pytest.raises(EpisodeError, match=rf"{path}: not UTF-8 text .*re-encode"):
        read_episodes(path)


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_stale_temporary_folders_of_gone_processes_are_removed(tmp_path):
    stage = tmp_path / "cache" / "sft"
    stage.mkdir(parents=True)
    host = owner_tag().split("@", 1)[1]
    dead = stage / f".abc{TMP_INFIX}{dead_pid()}@{host}-x1"
    live = stage / f".abd{TMP_INFIX}{owner_tag()}-x2"
    elsewhere = stage / f".abe{TMP_INFIX}{dead_pid()}@another-host-x3"
    dead_file = stage / f".summary.json{TMP_INFIX}{dead_pid()}@{host}-x4"
    for folder in (dead, live, elsewhere):
        folder.mkdir()
    dead_file.write_text("half")
    assert sorted(clean_cache(tmp_path / "cache")) == sorted([dead, dead_file])
    assert live.exists() and elsewhere.exists() and not clean_stale(stage)


WORKER_SCRIPT = """
import multiprocessing as mp, os, sys, time
from decovln.pipeline import parallel


def busy(flag):
    open(flag, "w").write(str(os.getpid()))
    time.sleep(600)


if __name__ == "__main__":
    pool = mp.get_context("spawn").Pool(1, initializer=parallel._init_worker)
    pool.apply_async(busy, (sys.argv[1],))  # the worker is busy when its parent dies
    while not os.path.exists(sys.argv[1]) or not open(sys.argv[1]).read():
        time.sleep(0.05)
    print(open(sys.argv[1]).read(), flush=True)
    time.sleep(600)
"""


def running(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status")
    try:
        return "zombie" not in status.read_text()
    except FileNotFoundError:
        return False


def test_a_rollout_worker_exits_when_its_parent_is_killed(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(WORKER_SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path / "busy")], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])})
    try:
        worker = int(parent.stdout.readline())
    finally:
        parent.kill()
        parent.wait()
    for _ in range(300):  # up to 30 s on a loaded machine; it takes ~PARENT_POLL_S
        if not running(worker):
            break
        time.sleep(0.1)
    assert not running(worker)

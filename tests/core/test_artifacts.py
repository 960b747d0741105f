import json
import logging
import multiprocessing
import socket
import subprocess
import sys
import time

import pytest

from decovln.core.atomic import atomic_write_text
from decovln.core.entries import config_hash, is_complete
from decovln.pipeline.cache import (
    STALE_ENV,
    LockError,
    artifact_lock,
    artifact_path,
    build_once,
    building,
    entry_id,
    ledger,
    lock_path,
    reset_ledger,
)


def test_config_hash_ignores_key_order():
    assert config_hash({"a": 1, "b": {"c": 2}}) == config_hash({"b": {"c": 2}, "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})


def test_building_is_atomic(tmp_path):
    target = artifact_path(tmp_path, "demos", {"n": 1})
    with pytest.raises(RuntimeError):
        with building(target, key={"n": 1}) as tmp:
            (tmp / "part.bin").write_bytes(b"half")
            raise RuntimeError("killed")
    assert not target.exists() and list(target.parent.iterdir()) == []
    with building(target, key={"n": 1}) as tmp:
        (tmp / "part.bin").write_bytes(b"whole")
    assert is_complete(target) and (target / "part.bin").read_bytes() == b"whole"


def test_the_ledger_names_what_was_built_and_what_was_found_built_with_own_build_times(tmp_path):
    outer, inner = artifact_path(tmp_path, "sft", {"n": 1}), artifact_path(tmp_path, "demos", {"n": 1})

    def build(path, seconds, inside=None):
        time.sleep(seconds)  # work before the folder is written (an encoder trains, then saves) counts too
        with building(path, {"n": 1}) as tmp:
            if inside is not None:
                build_once(inside, lambda: build(inside, 0.5))
            (tmp / "data").write_text("x")

    reset_ledger()
    build_once(outer, lambda: build(outer, 0.1, inside=inner))
    built = ledger()["built"]
    assert set(built) == {entry_id(outer), entry_id(inner)} and ledger()["reused"] == {}
    assert built[entry_id(inner)] >= 0.5 and 0.1 <= built[entry_id(outer)] < 0.45  # less the nested build
    assert json.loads((outer / "_complete.json").read_text())["build_s"] == built[entry_id(outer)]
    reset_ledger()
    with pytest.raises(RuntimeError):  # a failed build is not entered and leaves no open nesting
        with building(artifact_path(tmp_path, "ecf", {"n": 2})):
            raise RuntimeError("boom")
    build_once(outer, lambda: pytest.fail("a complete entry is not built again"))
    assert ledger() == {"built": {}, "reused": {entry_id(outer): built[entry_id(outer)]}}


def test_atomic_write_leaves_no_temp(tmp_path):
    atomic_write_text(tmp_path / "x.json", "{}")
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_atomic_writes_give_the_modes_open_and_mkdir_give(tmp_path):
    """Not mkstemp's private 0600: a job.json on shared storage stays readable by the group, as Hydra's files."""
    atomic_write_text(tmp_path / "job.json", "{}")
    (tmp_path / "plain.json").write_text("{}")
    assert (tmp_path / "job.json").stat().st_mode & 0o777 == (tmp_path / "plain.json").stat().st_mode & 0o777
    with building(tmp_path / "artifact") as tmp:
        (tmp / "data.txt").write_text("x")
    (tmp_path / "plain").mkdir()
    assert (tmp_path / "artifact").stat().st_mode & 0o777 == (tmp_path / "plain").stat().st_mode & 0o777


def _build_slowly(path, counter, holding) -> None:
    from decovln.pipeline.cache import build_once

    def build() -> None:
        holding.set()
        time.sleep(0.5)
        with open(counter, "a") as f:
            f.write("built\n")
        with building(path, key={"n": 1}) as tmp:
            (tmp / "data.txt").write_text("1")

    build_once(path, build)


def test_two_jobs_needing_one_missing_artifact_build_it_once(tmp_path, capfd):
    """The second job waits for the first one's lock, then finds the entry complete and loads it."""
    ctx = multiprocessing.get_context("fork")  # the children only touch files
    target, counter, holding = artifact_path(tmp_path, "demos", {"n": 1}), tmp_path / "count", ctx.Event()
    first = ctx.Process(target=_build_slowly, args=(target, counter, holding))
    first.start()
    assert holding.wait(10)
    second = ctx.Process(target=_build_slowly, args=(target, counter, ctx.Event()))
    second.start()
    first.join(10)
    second.join(10)
    assert first.exitcode == second.exitcode == 0
    assert counter.read_text() == "built\n" and is_complete(target)
    assert "is building it (lock" in capfd.readouterr().out and not lock_path(target).exists()


def test_a_stale_lock_is_taken_over_with_a_warning(tmp_path, monkeypatch, caplog):
    """A lock whose process is gone (this host), or not refreshed for DECOVLN_LOCK_STALE_S (any host)."""
    target = artifact_path(tmp_path, "demos", {"n": 1})
    target.parent.mkdir(parents=True)
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True)
    lock_path(target).write_text(json.dumps({"owner": f"{gone.stdout.strip()}@{socket.gethostname()}"}))
    with caplog.at_level(logging.WARNING), artifact_lock(target):
        pass
    assert "on this host is gone" in caplog.text and not lock_path(target).exists()

    monkeypatch.setenv(STALE_ENV, "0.3")
    lock_path(target).write_text(json.dumps({"owner": "1@another-host"}))  # refreshed now, then never again
    start = time.monotonic()
    with artifact_lock(target, poll=0.05):
        assert lock_path(target).exists()
    assert time.monotonic() - start >= 0.3 and "was not refreshed for" in caplog.text


def test_a_lock_held_by_this_process_is_an_error_not_a_hang(tmp_path):
    target = artifact_path(tmp_path, "demos", {"n": 1})
    with artifact_lock(target), pytest.raises(LockError, match="already holds the build lock"):
        with artifact_lock(target):
            pass

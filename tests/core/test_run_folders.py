"""Run folders that cannot be written stop ``python -m decovln`` at start-up: exit 2, the folder and
the option named, what to do, no traceback, nothing written.

The suite runs as root, whom mode bits do not stop (``CAP_DAC_OVERRIDE``): a folder made read-only
with ``chmod`` stays writable for it. So the command runs with that override dropped
(``setpriv --bounding-set -dac_override,-dac_read_search``: the process is still root, but the
kernel now applies the mode bits to it, as it does to every other user), and the folder is really
unwritable for the process under test; the check itself writes a probe, so it holds for any user."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from decovln.pipeline.folders import PROBE_PREFIX, folder_problems, unwritable

NO_OVERRIDE = ["--bounding-set", "-dac_override,-dac_read_search"]


def run_unprivileged(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m decovln <args>`` for which mode bits hold (root: with its file-permission override dropped)."""
    command = [sys.executable, "-m", "decovln", *args]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv (util-linux): cannot drop the file-permission override")
        command = [setpriv, *NO_OVERRIDE, *command]
    env = {**os.environ, "WANDB_MODE": "disabled"}
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


def read_only(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    folder.chmod(0o555)
    return folder


def test_a_read_only_runs_folder_is_named_at_start_up(tmp_path):
    runs = read_only(tmp_path / "runs")
    out = run_unprivileged("task=info", "logger=none", f"paths.runs={runs}", cwd=tmp_path)
    said = out.stdout + out.stderr
    assert out.returncode == 2 and "Traceback" not in said, said
    assert f"cannot write in {runs} (Permission denied)" in said and f"paths.runs={runs}" in said
    assert "set paths.runs to a folder this user can write" in said
    assert f"hydra.run.dir={runs}/info/" in said  # Hydra's output folder is in it, and named
    assert list(runs.iterdir()) == []


def test_a_read_only_cache_is_named_at_start_up(tmp_path):
    cache = read_only(tmp_path / "runs" / "cache")
    out = run_unprivileged("task=info", "logger=none", f"paths.runs={tmp_path / 'runs'}", cwd=tmp_path)
    said = out.stdout + out.stderr
    assert out.returncode == 2 and "Traceback" not in said, said
    assert f"cannot write in {cache} (Permission denied), where paths.cache={cache} would be written" in said
    assert "set paths.cache to a folder this user can write" in said and "paths.runs=" not in said
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["cache"]  # no run folder was made


def test_a_folder_to_be_made_is_checked_where_it_would_be_made(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    assert unwritable(tmp_path / "new" / "deeper") is None  # its nearest existing parent is writable
    assert unwritable(tmp_path / "file" / "runs") == (tmp_path / "file", "not a folder")
    (problem,) = folder_problems({"hydra.sweep.dir": str(tmp_path / "file" / "sweep")})
    assert f"cannot write in {tmp_path / 'file'} (not a folder)" in problem and "set hydra.sweep.dir" in problem
    assert not any(p.name.startswith(PROBE_PREFIX) for p in tmp_path.iterdir())  # the probes were removed

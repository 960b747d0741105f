"""``python -m decovln`` in a subprocess, as a user runs it."""

import os
import subprocess
import sys

import pytest


def run(*args: str, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "WANDB_MODE": "disabled"}
    return subprocess.run(
        [sys.executable, "-m", "decovln", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


@pytest.mark.slow
def test_info_lists_families(tmp_path):
    out = run("task=info", "logger=none", f"paths.runs={tmp_path}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for family in ("simulator", "dataset", "encoder", "memory", "policy", "expert", "correction", "logger", "task"):
        assert family in out.stdout
    assert any((tmp_path / "info").rglob(".hydra/config.yaml")), "the run dir lives under paths.runs"


def test_mistyped_override_gives_clear_error(tmp_path):
    out = run("task=info", "memry=amr", cwd=tmp_path)
    assert out.returncode != 0
    assert "memry" in out.stderr and "Traceback" not in out.stderr


def test_unknown_option_lists_available(tmp_path):
    out = run("task=nope", cwd=tmp_path)
    assert out.returncode != 0
    assert "Available options in 'task'" in out.stderr and "info" in out.stderr

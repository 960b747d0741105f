"""Configs ship inside the package (``pkg://decovln.conf``), and a plugin package's ``conf/`` is found
through its ``decovln.plugins`` entry point without a ``hydra.searchpath`` flag."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from importlib.resources import files
from pathlib import Path

import pytest

from tests.conftest import CONF_DIR, REPO


def test_configs_are_package_data_and_conf_links_to_them() -> None:
    conf = files("decovln.conf")
    assert conf.joinpath("config.yaml").is_file()
    assert (REPO / "conf").is_symlink() and (REPO / "conf").resolve() == CONF_DIR.resolve()
    pyproject = (REPO / "pyproject.toml").read_text()
    assert '"decovln.conf" = ["*.yaml", "**/*.yaml"]' in pyproject, "pyproject.toml must ship decovln/conf/**/*.yaml"


def test_plugin_conf_found_through_entry_point(tmp_path: Path) -> None:
    """Composition from another directory, with a plugin package whose conf/ only the search-path plugin adds."""
    pkg = tmp_path / "acme_vln"
    (pkg / "conf" / "memory").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "conf" / "memory" / "acme.yaml").write_text("name: uniform\nk: 3\n")
    dist = tmp_path / "acme_vln-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-vln\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[decovln.plugins]\nacme = acme_vln\n")
    code = textwrap.dedent("""
        from hydra import compose, initialize_config_module
        from decovln.pipeline.config import CONFIG_MODULE, register_configs
        register_configs()
        with initialize_config_module(CONFIG_MODULE, version_base="1.3"):
            print(compose(config_name="config", overrides=["scale=smoke", "memory=acme"]).memory.k)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("3")


@pytest.mark.slow
def test_a_wheel_without_the_source_tree_runs_task_info(tmp_path: Path) -> None:
    """The built wheel alone (installed into a folder, run from elsewhere) has its configs, its
    packaged base and every plugin: ``task=info`` lists them."""
    dist, site = tmp_path / "dist", tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(dist), str(REPO)], check=True,
                   capture_output=True)
    wheel = next(dist.glob("decovln-*.whl"))
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True, capture_output=True)
    assert (site / "decovln" / "bases" / "vlm_small_contrast_05" / "_complete.json").is_file()
    env = {**os.environ, "PYTHONPATH": str(site), "WANDB_MODE": "disabled"}
    out = subprocess.run([sys.executable, "-c", "import decovln; print(decovln.__file__)"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == str(site / "decovln" / "__init__.py")
    info = subprocess.run([sys.executable, "-m", "decovln", "task=info", "logger=none", f"paths.runs={tmp_path / 'runs'}"],
                          cwd=tmp_path, env=env, capture_output=True, text=True)
    assert info.returncode == 0, info.stderr[-2000:]
    assert "trust_region" in info.stdout and "pretrain_policy" in info.stdout

"""The worked plugin examples of docs/plugins.md run as written.

A ```text block whose first line is ``<package>/`` lists a package's files; every later fenced block
whose preceding paragraph starts with one of those paths in backticks (``every_other/__init__.py``:)
is that file. The test writes each package under ``tmp_path`` and, in subprocesses (a plugin
registered in this process would stay registered, and a second import would register its name
twice), runs the package's own ``tests/test_contracts.py`` (``check_config`` + ``check_behaviour``
over each of its configs) and composes every example with ``python -m decovln task=info``, the
package advertised in the ``decovln.plugins`` entry-point group by its ``pyproject.toml``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parents[2]
PAGE = REPO / "docs" / "plugins.md"
FENCE = re.compile(r"^```(\w*)\s*$")
NAMED = re.compile(r"^`([\w./-]+\.\w+)`.*:$", re.DOTALL)
LANGUAGE = {".py": "python", ".yaml": "yaml", ".toml": "toml"}
FAMILIES = {"memory", "correction", "policy", "expert"}  # the families the page has a worked example of


def packages(text: str) -> dict[str, dict[str, str]]:
    """``{package folder: {path in it: file text}}``: every listed path with the block naming it."""
    found: dict[str, dict[str, str]] = {}
    listed: dict[str, list[str]] = {}
    lines, i, paragraph, blank, current = text.splitlines(), 0, [], True, None
    while i < len(lines):
        fence = FENCE.match(lines[i])
        if fence is None:  # the paragraph before a block, with the blank line between them
            line = lines[i].strip()
            paragraph = paragraph if not line else [line] if blank else [*paragraph, line]
            blank, i = not line, i + 1
            continue
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        body, language, lead = lines[i + 1: end], fence.group(1), " ".join(paragraph)
        i, paragraph = end + 1, []
        if language == "text" and body and body[0].endswith("/"):
            current = body[0].rstrip("/")
            listed[current] = [line.split("#", 1)[0].strip() for line in body[1:] if line.split("#", 1)[0].strip()]
            found[current] = {}
            continue
        named = NAMED.match(lead)
        if named is None or current is None:
            continue
        path = named.group(1)
        assert path in listed[current], f"{path} is named before a block but not in {current}/'s file list"
        assert path not in found[current], f"{current}/{path} has two blocks"
        assert LANGUAGE.get(Path(path).suffix) == language, f"{path}: a ```{language} block"
        found[current][path] = "\n".join(body) + "\n"
    for package, paths in listed.items():
        missing = sorted(set(paths) - set(found[package]))
        assert not missing, f"{package}/: no block for {', '.join(missing)}"
    return found


PACKAGES = packages(PAGE.read_text())


def write(root: Path, package: str, installed: bool = False) -> Path:
    """The package's files under ``root``; ``installed``: with the ``.dist-info`` an install would give
    (its ``decovln.plugins`` entry points, as its ``pyproject.toml`` writes them)."""
    folder = root / package
    for path, text in PACKAGES[package].items():
        (folder / path).parent.mkdir(parents=True, exist_ok=True)
        (folder / path).write_text(text)
    if not installed:
        return folder
    project = tomllib.loads(PACKAGES[package]["pyproject.toml"])["project"]
    points = project["entry-points"]["decovln.plugins"]
    dist = folder / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n")
    (dist / "entry_points.txt").write_text("[decovln.plugins]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()))
    return folder


def configs(folder: Path) -> list[tuple[str, str]]:
    """``(group, option)`` of every yaml the package ships."""
    return sorted((p.parent.name, p.stem) for p in folder.glob("*/conf/*/*.yaml"))


def run(args: list[str], cwd: Path, pythonpath: list[Path] = ()) -> str:
    paths = [*map(str, pythonpath), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**os.environ, "WANDB_MODE": "disabled", "PYTHONPATH": os.pathsep.join(paths)}
    if not paths:
        del env["PYTHONPATH"]
    out = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, f"{' '.join(args)} in {cwd.name}/ failed:\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
    return out.stdout


def test_the_page_has_a_worked_example_per_family():
    groups = {group for package in PACKAGES.values() for path in package for group in re.findall(r"/conf/(\w+)/", path)}
    assert FAMILIES <= groups, f"no worked example for {sorted(FAMILIES - groups)}"
    for package, files in PACKAGES.items():
        test = files.get("tests/test_contracts.py", "")
        assert "check_config(" in test and "check_behaviour(" in test, f"{package}/tests/test_contracts.py"


@pytest.mark.slow
@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_the_example_package_passes_its_contract_tests(tmp_path: Path, package: str):
    folder = write(tmp_path, package)
    expected = configs(folder)
    assert expected, f"{package}/ ships no config"
    out = run(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"], folder)
    assert re.search(rf"\b{len(expected)} passed\b", out), out[-2000:]


def test_every_example_composes_with_task_info(tmp_path: Path):
    folders = [write(tmp_path, package, installed=True) for package in sorted(PACKAGES)]
    chosen = [c for folder in folders for c in configs(folder)]
    assert len({group for group, _ in chosen}) == len(chosen), "one option per group, for one composition"
    out = run(["-m", "decovln", "task=info", "logger=none", *(f"{g}={o}" for g, o in chosen)], REPO, folders)
    for group, option in chosen:
        node = out.split(f"\n{group}:\n", 1)[-1]
        assert node.startswith(f"  name: {option}\n"), f"{group}={option} not composed:\n{out[-3000:]}"
        assert re.search(rf"│ {group}\s+│[^\n]*\b{option}\b", out), f"{option} not registered as a {group}"

"""The docs site's generated pages are what their scripts render from conf/ and runs/sweeps/, the
README stays short and carries its generated main table, and no checked-in page or result names an
absolute path of the machine that wrote it."""

from __future__ import annotations

import re
import subprocess
from importlib import import_module
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
TEXT = {".md", ".csv", ".json", ".yaml", ".yml"}
ABSOLUTE = re.compile(r"(?<![\w.~-])/(?:tmp|work|home|root)/")


def checked_in(*roots: str) -> list[Path]:
    """Tracked and not-ignored files under ``roots`` (git's view; the file system without git)."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", *roots],
                             cwd=REPO, capture_output=True, text=True, check=True, timeout=30).stdout
        return [REPO / line for line in out.splitlines() if (REPO / line).is_file()]
    except (OSError, subprocess.SubprocessError):
        files = []
        for root in roots:
            path = REPO / root
            files += [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
        return [p for p in files if not any(part in ("cache", "multirun", "pipeline") for part in p.parts)]


def test_the_config_reference_is_what_conf_renders():
    gen = import_module("decovln.tools.gen_config_reference")
    assert gen.PAGE.read_text() == gen.render(), "run: python -m decovln.tools.gen_config_reference"


def test_the_config_reference_covers_every_group_and_option():
    text = (REPO / "docs" / "reference" / "config.md").read_text()
    conf = REPO / "conf"
    for path in conf.rglob("*.yaml"):
        rel = path.relative_to(conf)
        assert f"File `conf/{rel.as_posix()}`" in text, rel


def test_the_experiment_pages_are_what_runs_sweeps_renders():
    gen = import_module("decovln.tools.gen_experiments")
    pages = gen.render()
    stale = [p.relative_to(REPO).as_posix() for p, text in pages.items() if not p.is_file() or p.read_text() != text]
    assert not stale, f"{stale} differ from what the jobs give: run python -m decovln.tools.gen_experiments"
    names = {p.stem for p in (REPO / "conf" / "experiment").glob("*.yaml")}
    assert {p.stem for p in pages} == names | {"index"}


def test_every_page_is_in_the_site_navigation():
    nav = yaml.safe_load((REPO / "mkdocs.yml").read_text().replace("!!python", "#"))["nav"]
    listed: set[str] = set()

    def walk(node):
        if isinstance(node, str):
            listed.add(node)
        elif isinstance(node, list):
            for item in node:
                walk(item)
        elif isinstance(node, dict):
            for value in node.values():
                walk(value)

    walk(nav)
    docs = REPO / "docs"
    pages = {p.relative_to(docs).as_posix() for p in docs.rglob("*.md") if "notes" not in p.relative_to(docs).parts}
    assert pages <= listed, f"pages missing from mkdocs.yml's nav: {sorted(pages - listed)}"


def test_the_readme_is_short_and_its_main_table_is_generated():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    gen = import_module("decovln.tools.readme_table")
    assert text.count(gen.START) == 1 and text.count(gen.END) == 1
    block = text[text.index(gen.START): text.index(gen.END)]
    assert "| method |" in block and "python -m decovln.tools.readme_table" in block
    assert "pip install torch==2.13.0 -e '.[dev]'" in text


@pytest.mark.parametrize("root", ["README.md", "docs", "runs"])
def test_no_checked_in_file_holds_an_absolute_machine_path(root):
    offenders = []
    for path in checked_in(root):
        if path.suffix not in TEXT and root != "README.md":
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if ABSOLUTE.search(line):
                offenders.append(f"{path.relative_to(REPO)}:{number}: {line.strip()[:120]}")
    assert not offenders, "absolute paths (write them relative to the sweep or the repo):\n" + "\n".join(offenders[:20])

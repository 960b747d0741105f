"""Write the configuration reference of the docs site from ``conf/``: every group, option, key,
default and the YAML comment that explains it, so that the page cannot drift from the configs.

    python -m decovln.tools.gen_config_reference            # rewrite docs/reference/config.md
    python -m decovln.tools.gen_config_reference --check    # exit 1 when the checked-in page differs

``tests/docs/test_docs.py`` fails when the checked-in page is not what ``render()`` gives.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"
PAGE = REPO / "docs" / "reference" / "config.md"

KEY = re.compile(r"^(?P<indent>\s*)(?P<dash>-\s+)?(?P<key>[^\s#'\"{\[-][^:#]*?|\"[^\"]*\"|'[^']*'):(?=\s|$)(?P<rest>.*)$")
ITEM = re.compile(r"^(?P<indent>\s*)-\s+(?P<rest>.*)$")


@dataclass
class Entry:
    key: str  # dotted path inside the file
    value: str  # the default as written ("" for a mapping)
    comment: str  # the comment beside it, or the comment lines just above it
    items: list[str] = field(default_factory=list)  # a block list's items


@dataclass
class OptionFile:
    group: str  # "" for config.yaml
    option: str
    header: str  # the file's leading comment
    package: str | None  # "# @package <x>"
    entries: list[Entry]


def split_comment(text: str) -> tuple[str, str]:
    """``"value   # comment"`` -> ``("value", "comment")``; a ``#`` inside quotes is part of the value."""
    quote = None
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or text[i - 1].isspace()):
            return text[:i].strip(), text[i + 1 :].strip()
    return text.strip(), ""


def parse(path: Path) -> tuple[str, str | None, list[Entry]]:
    """``(header comment, package, entries)`` of one YAML file, read line by line (PyYAML drops the
    comments)."""
    lines = path.read_text().splitlines()
    header: list[str] = []
    package = None
    i = 0
    while i < len(lines) and lines[i].lstrip().startswith("#"):
        raw = lines[i].strip()[1:]
        text = raw.strip()
        if text.startswith("@package"):
            package = text.split(None, 1)[1] if " " in text else ""
        else:
            header.append(raw.removeprefix(" "))
        i += 1
    entries: list[Entry] = []
    stack: list[tuple[int, str]] = []  # (indent, key) of the open mappings
    above: list[str] = []  # comment lines since the last key
    last: Entry | None = None
    item_of: Entry | None = None  # the entry whose last list item is a block mapping still open
    item_dash = 0
    for line in lines[i:]:
        stripped = line.strip()
        if not stripped:
            above = []
            continue
        if stripped.startswith("#"):
            indent = len(line) - len(line.lstrip())
            if last is not None and not above and last.comment and indent > (stack[-1][0] if stack else 0) + 2:
                last.comment = f"{last.comment} {stripped[1:].strip()}"  # a continuation of the comment beside a key
            else:
                above.append(stripped[1:].strip())
            continue
        indent = len(line) - len(line.lstrip())
        if item_of is not None and indent > item_dash:  # a key of a block mapping inside a list item
            key, _, value = stripped.partition(":")
            value, comment = split_comment(value)
            item_of.items[-1] += f", {key.strip()}: {value}" + (f"  # {comment}" if comment else "")
            continue
        item_of = None
        match = KEY.match(line)
        if match and not match.group("dash"):
            while stack and stack[-1][0] >= indent:
                stack.pop()
            key = match.group("key").strip()
            value, comment = split_comment(match.group("rest"))
            dotted = ".".join([k for _, k in stack] + [key])
            last = Entry(dotted, value, " ".join([*above, comment]).strip())
            entries.append(last)
            above = []
            if not value:
                stack.append((indent, key))
            continue
        item = ITEM.match(line)
        if item and last is not None:
            text, comment = split_comment(item.group("rest"))
            last.items.append(text + (f"  # {comment}" if comment else ""))
            if KEY.match(item.group("rest")) and not text.startswith("{"):
                item_of, item_dash = last, indent  # the item is a block mapping: its other keys follow
            above = []
            continue
        if last is not None:  # a continuation line of a flow value
            last.value = f"{last.value} {stripped}".strip()
    return header_markdown(header), package, entries


def header_markdown(lines: list[str]) -> str:
    """The leading comment as Markdown: prose lines joined into a paragraph, indented lines (commands)
    as a code block."""
    out: list[str] = []
    prose: list[str] = []
    block: list[str] = []
    for line in lines:
        if line.startswith("  "):
            if prose:
                out.append(" ".join(prose))
                prose = []
            block.append(line.strip())
        else:
            if block:
                out.append("```bash\n" + "\n".join(block) + "\n```")
                block = []
            if line.strip():
                prose.append(line.strip())
    if prose:
        out.append(" ".join(prose))
    if block:
        out.append("```bash\n" + "\n".join(block) + "\n```")
    return "\n\n".join(out)


def option_files() -> list[OptionFile]:
    files = [CONF / "config.yaml", *sorted(p for p in CONF.rglob("*.yaml") if p.parent != CONF)]
    out = []
    for path in files:
        rel = path.relative_to(CONF)
        group = rel.parent.as_posix() if rel.parent != Path(".") else ""
        header, package, entries = parse(path)
        out.append(OptionFile(group, rel.stem, header, package, entries))
    return out


def cell(text: str) -> str:
    return text.replace("|", "\\|")


def code(text: str) -> str:
    return f"`{cell(text)}`" if text else ""


def entry_rows(entries: list[Entry]) -> list[str]:
    rows = []
    for e in entries:
        if e.items:
            shown = "<br>".join(code(item) for item in e.items)
        else:
            shown = code(e.value)
        rows.append(f"| `{cell(e.key)}` | {shown} | {cell(e.comment)} |")
    return rows


def render() -> str:
    files = option_files()
    groups: dict[str, list[OptionFile]] = {}
    for f in files:
        groups.setdefault(f.group, []).append(f)
    out = [
        "# Configuration reference",
        "",
        "<!-- generated by `python -m decovln.tools.gen_config_reference` from conf/; do not edit by hand -->",
        "",
        "Every group of `conf/` (a link to `decovln/conf/`, shipped in the package as `pkg://decovln.conf`),",
        "every option of a group (a YAML file, chosen with `group=option`), and every key with its",
        "default and the comment beside it in the file. Override a key on the command line with",
        "`group.key=value` (`memory.k=12`); a key of an `# @package _global_` file (`scale`, `experiment`)",
        "is a top-level key (`trainer.max_epochs=2`). `decovln_schema` (`decovln/pipeline/config.py`) is the",
        "structured schema the composition is checked against: a mistyped key or value fails there.",
        "",
        f"{len(groups) - 1} groups and {len(files)} files. The groups:",
        "",
        "| group | options |",
        "|---|---|",
    ]
    for group, members in groups.items():
        name = group or "(top level)"
        anchor = "top-level" if not group else "group-" + group.replace("/", "-")
        out.append(f"| [`{name}`](#{anchor}) | {', '.join(f'`{m.option}`' for m in members)} |")
    out.append("")
    for group, members in groups.items():
        if not group:
            out += ["## `config.yaml` (top level) {#top-level}", ""]
        else:
            out += [f"## `{group}` {{#group-{group.replace('/', '-')}}}", ""]
            out += [f"Select with `{group.split('/')[0]}={members[0].option}`" +
                    (" (a plugin's sizes per scale, chosen by `scale`)" if group.startswith("sizes/") else "") +
                    ("; an experiment is added with `+experiment=<name>`" if group == "experiment" else "") + ".", ""]
        for f in members:
            path = f"conf/{f.group + '/' if f.group else ''}{f.option}.yaml"
            if f.group:
                out += [f"### `{f.group}/{f.option}`", ""]
            out.append(f"File `{path}`" + (f" · `# @package {f.package}`" if f.package is not None else "") + ".")
            out.append("")
            if f.header:
                out += [f.header, ""]
            if f.entries:
                out += ["| key | default | comment |", "|---|---|---|", *entry_rows(f.entries), ""]
            else:
                out += ["(no keys)", ""]
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the checked-in page differs")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        same = PAGE.is_file() and PAGE.read_text() == text
        print(f"{PAGE.relative_to(REPO)}: {'up to date' if same else 'differs: run python -m decovln.tools.gen_config_reference'}")
        return 0 if same else 1
    PAGE.parent.mkdir(parents=True, exist_ok=True)
    PAGE.write_text(text)
    print(f"wrote {PAGE.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

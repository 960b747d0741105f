"""Where the wall time of finished jobs went, stage by stage, side by side (from their ``job.json``).

    python -m decovln.tools.stage_times runs/jobs/A runs/jobs/B [...]     # a markdown table

A job's ``cache.built`` ledger lists every artifact it built, in build order, with its build time
(``decovln.pipeline.cache.ledger``). Entries of one stage kind are numbered in that order (``sft 1``
is the first SFT the job built: in the main job, the rows' order), so two jobs of the same
experiment line up entry for entry; each later job's column is followed by its ratio to the first.
The last rows are what the jobs read already built (with the build times recorded beside them), the
stages' total and the job's own wall time (``wall_s``: the stages plus the table and evaluation
setup between them).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from decovln.pipeline.jobs import JOB_FILE
from decovln.pipeline.report.render import markdown_table


def stage_times(folder: Path) -> tuple[dict[str, float], float, float | None]:
    """``({"<stage> <n>": seconds, ...}, seconds of what it read already built, wall_s)`` of the job in ``folder``."""
    path = folder / JOB_FILE
    try:
        job = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a readable job record ({exc})") from None
    cache = job.get("cache") or {}
    if "built" not in cache:
        raise SystemExit(f"{path}: records no cache ledger (a job.json from before the ledger); nothing to split")
    seen: Counter[str] = Counter()
    out = {}
    for entry, seconds in cache["built"].items():
        kind = entry.split("/", 1)[0]
        seen[kind] += 1
        out[f"{kind} {seen[kind]}"] = float(seconds)
    reused = sum(float(s) for s in (cache.get("reused") or {}).values() if s is not None)
    wall = job.get("wall_s")
    return out, reused, None if wall is None else float(wall)


def table(folders: list[Path]) -> str:
    jobs = [stage_times(f) for f in folders]
    names = list(dict.fromkeys(name for stages, _, _ in jobs for name in stages))
    header = ["stage"]
    for i, folder in enumerate(folders):
        header += [f"{folder.name} (s)"] + ([f"× {folders[0].name}"] if i else [])

    def cells(values: list[float | None]) -> list[str]:
        out = []
        for i, v in enumerate(values):
            out.append("—" if v is None else f"{v:.0f}")
            if i:
                first = values[0]
                out.append("—" if v is None or not first else f"{v / first:.2f}")
        return out

    rows = [[name, *cells([stages.get(name) for stages, _, _ in jobs])] for name in names]
    rows.append(["read already built", *cells([reused for _, reused, _ in jobs])])
    rows.append(["**stages built, total**", *cells([sum(stages.values()) for stages, _, _ in jobs])])
    rows.append(["**job wall time**", *cells([wall for _, _, wall in jobs])])
    return markdown_table(header, rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("jobs", type=Path, nargs="+", help="job folders (each with a job.json)")
    args = parser.parse_args(argv)
    print(table(args.jobs), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""How many episodes each row of a job changes against one of its rows: where the trajectory differs
and where the success flips.

    python -m decovln.tools.rows_differ "runs/sweeps/ablation_memory_weights/0_seed=0" --against "default (lambda_R = 0.5, w_V = 0.5)"

A paired ΔSR near zero can hide two very different things: a setting that leaves the policy's
behaviour alone, or one that changes many episodes with wins and losses that cancel. Per row this
prints its SR, the episodes whose trajectory differs from the reference row's (another step count,
path length, final error or success), and the episodes it wins and loses against it, as a markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from decovln.pipeline.report.render import markdown_table
from decovln.tools.compare_jobs import rows_of  # a job's rows by label, as compare_jobs reads them

TRAJECTORY = ("steps", "path_length", "ne", "sr")  # a flipped success is a changed trajectory too


def differ(rows: dict[str, list[dict]], against: str) -> list[list[str]]:
    if against not in rows:
        sys.exit(f"--against {against!r} is not a row of the job (rows: {', '.join(rows)})")
    reference = {r["episode_id"]: r for r in rows[against]}
    table = []
    for label, records in rows.items():
        if {r["episode_id"] for r in records} != set(reference):
            sys.exit(f"row {label!r} evaluated other episodes than {against!r}")
        moved = won = lost = 0
        for r in records:
            ref = reference[r["episode_id"]]
            moved += any(abs(float(r.get(k, 0.0)) - float(ref.get(k, 0.0))) > 1e-6 for k in TRAJECTORY)
            won += r["sr"] > ref["sr"]
            lost += r["sr"] < ref["sr"]
        sr = 100.0 * sum(float(r["sr"]) for r in records) / len(records)
        table.append([label, f"{sr:.1f}", f"{moved} / {len(records)}", str(won), str(lost)])
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("job", type=Path, help="a job folder (with job.json)")
    parser.add_argument("--against", required=True, help="the label of the row every row is compared with")
    args = parser.parse_args()
    print(f"{args.job}: every row against {args.against!r}, episode by episode\n")
    header = ["row", "SR", "trajectory differs", "success won", "success lost"]
    print(markdown_table(header, differ(rows_of(args.job), args.against)))


if __name__ == "__main__":
    main()

"""Two finished jobs side by side: every row they share, paired by episode (``B - A``).

For jobs that evaluated the same episodes under different settings, for example the main job at
``scale=small`` and at ``scale=medium`` on one seed (the ``val_unseen`` episodes of a seed do not
depend on the number of train houses or episodes)::

    python -m decovln.tools.compare_jobs runs/sweeps/main_results/0_dataset=r2r_style,seed=0 runs/jobs/scale_medium_seed_0

Each cell is the row's mean over episodes in A and in B, then the paired difference with its 95 %
bootstrap CI, printed as a markdown table. A row whose episodes differ between the jobs (other ids,
or the same ids with other reference paths, as the same split of another seed) is refused by name.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from decovln.core.metrics import paired_difference
from decovln.pipeline.jobs import read_job
from decovln.pipeline.report.render import markdown_table

METRICS = (("sr", 100.0, "SR"), ("spl", 100.0, "SPL"), ("os", 100.0, "OS"), ("ne", 1.0, "NE (m)"))


def rows_of(folder: Path) -> dict[str, list[dict]]:
    job = read_job(folder)
    if job is None:
        sys.exit(f"{folder}: no job.json (the job did not finish, or this is not a job folder)")
    return {row.label or "(one configuration)": row.records for row in job.rows}


def check_same_episodes(label: str, a: list[dict], b: list[dict]) -> None:
    reference = {r["episode_id"]: float(r["reference_length"]) for r in a}
    for r in b:
        ref = reference.get(r["episode_id"])
        if ref is not None and abs(ref - float(r["reference_length"])) > 1e-6:
            sys.exit(f"row {label!r}: episode {r['episode_id']} has a reference path of {ref:.2f} m in A and "
                     f"{float(r['reference_length']):.2f} m in B: the jobs evaluated different episodes "
                     "(another seed or dataset?); compare jobs of one seed and split")


def compare(a: Path, b: Path) -> list[list[str]]:
    rows_a, rows_b = rows_of(a), rows_of(b)
    shared = [label for label in rows_a if label in rows_b]
    if not shared:
        sys.exit(f"{a} and {b} share no row label (A: {', '.join(rows_a)}; B: {', '.join(rows_b)})")
    table = []
    for label in shared:
        check_same_episodes(label, rows_a[label], rows_b[label])
        cells = [label]
        for key, scale, _ in METRICS:
            mean_a = sum(float(r[key]) for r in rows_a[label]) / len(rows_a[label])
            mean_b = sum(float(r[key]) for r in rows_b[label]) / len(rows_b[label])
            try:
                d = paired_difference(rows_a[label], rows_b[label], key)
            except ValueError as exc:
                sys.exit(f"row {label!r}: {exc}")
            digits = 1 if scale > 1 else 2
            cells.append(f"{mean_a * scale:.{digits}f} → {mean_b * scale:.{digits}f}, "
                         f"{d['mean'] * scale:+.{digits}f} [{d['ci_low'] * scale:+.{digits}f}, "
                         f"{d['ci_high'] * scale:+.{digits}f}]")
        table.append(cells)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="job folder A (with job.json)")
    parser.add_argument("b", type=Path, help="job folder B (with job.json)")
    args = parser.parse_args()
    header = ["row"] + [f"{name}: A → B, B − A [95 % CI]" for _, _, name in METRICS]
    print(f"B = {args.b} against A = {args.a}, paired by episode\n")
    print(markdown_table(header, compare(args.a, args.b)))


if __name__ == "__main__":
    main()

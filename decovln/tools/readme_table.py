"""Write the README's main table from a finished main job's folder, between the markers
``<!-- main-table:start -->`` and ``<!-- main-table:end -->``: the table, the date, the git commit,
the machine and the wall time, so that the README's headline numbers are never edited by hand.

    python -m decovln.tools.readme_table JOB_DIR            # rewrite the README's block
    python -m decovln.tools.readme_table JOB_DIR --check    # exit 1 when the README's block differs

JOB_DIR is the run folder of a finished ``python -m decovln`` (``runs/pipeline/<date>/<time>``:
``results.md`` beside ``job.json``) or a job folder of ``+experiment=main_results``
(``runs/sweeps/main_results/<job>``: ``job.json`` and ``records/``, from which the same table is
computed). The date is ``job.json``'s ``finished`` (UTC), the commit its ``code``, the wall time its
``wall_s``; what a job predating a field does not record is said so.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
START, END = "<!-- main-table:start -->", "<!-- main-table:end -->"
MACHINE = "this project's 2-core CPU machine, no GPU"  # for a job.json that predates its "machine" field


def shown(path: Path) -> str:
    try:
        return path.resolve().relative_to(REPO).as_posix()
    except ValueError:
        return path.name


def table_from_results(job_dir: Path) -> list[str]:
    """The Markdown table of the job's own ``results.md`` (as ``task=pipeline`` wrote it)."""
    return [line for line in (job_dir / "results.md").read_text().splitlines() if line.startswith("|")]


def table_from_records(job_dir: Path, job: dict) -> list[str]:
    """The table ``task=pipeline`` prints, computed from the job's per-episode records."""
    from omegaconf import OmegaConf

    from decovln.core.metrics import METRIC_KEYS, aggregate, read_metrics
    from decovln.pipeline.graph.eval import ENDINGS
    from decovln.pipeline.stages.pipeline import table_text

    config = job_dir / ".hydra" / "config.yaml"
    baseline = OmegaConf.select(OmegaConf.load(config), "task.baseline", default=None) if config.is_file() else None
    results = []
    for row in job["rows"]:
        records = read_metrics(job_dir / row["records"])
        summary = aggregate(records, METRIC_KEYS, seed=int(job["seed"]))
        for ending in ENDINGS:
            summary[f"ended_by_{ending}"] = {"mean": sum(r.get("ended_by") == ending for r in records) / len(records)}
        summary["records"] = records
        results.append((row["label"], summary))
    labels = [label for label, _ in results]
    return table_text(results, True, baseline if baseline in labels else None).splitlines()


def houses_text(job_dir: Path, job: dict) -> str:
    """`` over N houses`` when the job's records name their house (``scene_id``), else empty."""
    from decovln.core.metrics import read_metrics

    records = read_metrics(job_dir / job["rows"][0]["records"]) if job["rows"] else []
    if not records or not all("scene_id" in r for r in records):
        return ""
    return f" over {len({r['scene_id'] for r in records})} houses"


def render_block(job_dir: str | Path) -> str:
    """The README's block, markers included."""
    job_dir = Path(job_dir)
    job_file = job_dir / "job.json"
    if not job_file.is_file():
        raise SystemExit(f"{job_dir}: no job.json, so not a finished job (run the main job to its end first)")
    job = json.loads(job_file.read_text())
    table = table_from_results(job_dir) if (job_dir / "results.md").is_file() else table_from_records(job_dir, job)
    episodes = sorted({row.get("episodes") for row in job["rows"]})
    houses = houses_text(job_dir, job)
    date = dt.datetime.fromtimestamp(float(job["finished"]), dt.timezone.utc).strftime("%Y-%m-%d")
    code = f"`{job['code']}`" if job.get("code") else "not recorded (its job.json predates the field)"
    wall = (f"{job['wall_s'] / 60:.1f} min" if job.get("wall_s") is not None
            else "not recorded (its job.json predates the field)")
    lines = [
        START,
        f"`{job.get('split', 'val_unseen')}`, {'/'.join(map(str, episodes))} episodes{houses}, seed {job['seed']}, "
        f"`{job.get('dataset')}`: NE in metres, the rest in %; each cell the mean and its 95 % bootstrap CI "
        "over episodes; \"ended by STOP\" the share of episodes the policy ended itself; the Δ columns "
        "each row's difference from forward-until-collision, paired by episode.",
        "",
        *table,
        "",
        f"Job folder `{shown(job_dir)}` · finished {date} (UTC) · commit {code} · machine: {job.get('machine') or MACHINE} · "
        f"wall time {wall}. Written by `python -m decovln.tools.readme_table {shown(job_dir)}`.",
        END,
    ]
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    if text.count(START) != 1 or text.count(END) != 1 or text.index(START) > text.index(END):
        raise SystemExit(f"README.md needs one {START} line and, after it, one {END} line")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return head + block + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("job_dir", type=Path)
    parser.add_argument("--readme", type=Path, default=README)
    parser.add_argument("--check", action="store_true", help="exit 1 when the README's block differs")
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    new = replace_block(text, render_block(args.job_dir))
    if args.check:
        print(f"{args.readme.name}: {'up to date' if new == text else 'differs'}")
        return 0 if new == text else 1
    args.readme.write_text(new)
    print(f"{args.readme.name}: main table written from {shown(args.job_dir)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

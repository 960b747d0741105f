"""A sweep's table as text: ``results.md`` (one table per section, the claims, what is missing),
``results.csv`` (one line per section, row and metric) and the terminal."""

from __future__ import annotations

import csv
import io
import shlex
from collections.abc import Sequence

from decovln.core import evidence
from decovln.core.metrics import format_mean_ci
from decovln.core.progress import print_table
from decovln.core.protocol import FIRST_TEST_WORLD, development_seeds
from decovln.pipeline.report.spec import metric_info
from decovln.pipeline.report.sweep import GridPoint, shown_path
from decovln.pipeline.report.table import Bins, Cell, Diff, Section, Table, Verdict, length_bins

METHOD = (
    "cells: mean over seeds ± half-width of the 95 % Student-t interval over the per-seed means "
    "(one seed: no interval); Δ: paired by episode within each seed, the mean over seeds with the 95 % "
    "Student-t interval over the per-seed differences, which covers what a seed draws anew (the world, "
    "its houses, training) and not only the episodes (one seed: the interval over its episodes, marked); "
    "a claim holds when that interval excludes 0 in the paper's direction, is reversed when it excludes 0 "
    "the other way, and is not separable at this scale otherwise; MDE: the |Δ| a two-sided 5 % paired "
    "t-test over these seeds finds with 80 % power at the observed spread of the per-seed Δ, and the seeds "
    "the paper's Δ would need; P(improvement): the share of seeds in which the claim's row is ahead "
    "(ties half; rliable's probability of improvement with each seed a task). decovln.core.evidence."
)
CSV_COLUMNS = [
    "section",
    "row",
    "metric",
    "seeds",
    "mean",
    "ci_half_width",
    "paper",
    "baseline",
    "diff_mean",
    "diff_ci_low",
    "diff_ci_high",
    "diff_episode_ci_low",
    "diff_episode_ci_high",
    "diff_mde",
]


def format_cell(c: Cell | None, metric: str) -> str:
    if c is None:
        return "not recorded"
    digits = metric_info(metric, "report").digits
    if c.seeds == 1:
        return f"{c.mean:.{digits}f} (1 seed)"
    return format_mean_ci(c.mean, c.half, digits=digits)


def format_diff(d: Diff | None, metric: str) -> str:
    if d is None:
        return "—"
    digits = metric_info(metric, "report").digits
    text = f"{d.mean:+.{digits}f} [{d.low:+.{digits}f}, {d.high:+.{digits}f}]"
    return text if d.over_repeats else text + " (1 seed: episodes only)"


def format_mde(v: Verdict) -> str:
    """``±MDE`` at the seeds run, and the seeds the paper's Δ would need."""
    d = v.ours
    if d is None or d.mde is None:
        return "—"
    digits = metric_info(v.claim.metric, "report").digits
    if v.paper is None:
        needed = "no paper Δ"
    elif v.seeds_for_paper is None:
        needed = f"paper's Δ: more than {evidence.MAX_WORLDS} seeds" if v.paper else "paper's Δ is 0"
    else:
        needed = f"paper's Δ: {v.seeds_for_paper} seeds"
    return f"{d.mde:.{digits}f} ({needed})"


def format_paper(value: float | None, metric: str, signed: bool = False) -> str:
    """A paper value (in shown units already) with the metric's digits."""
    if value is None:
        return "—"
    digits = metric_info(metric, "report").digits
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def section_columns(table: Table, section: Section) -> list[tuple[str, str, str]]:
    """``(header, kind, metric)`` of a section's columns: each metric, then its paper value where the
    paper gives one in this section, then the paired differences."""
    spec = table.spec
    columns = [("row", "row", ""), ("seeds", "seeds", "")]
    paper = spec.paper.get(section.name, {})
    for metric in spec.metrics:
        columns.append((metric_info(metric, "report").title, "cell", metric))
        if any(metric in values for values in paper.values()):
            columns.append(("paper", "paper", metric))
    if spec.baseline is not None:
        for metric in spec.paired:
            columns.append((f"Δ{metric_info(metric, 'report').title} vs {spec.baseline}", "diff", metric))
    return columns


def section_body(table: Table, section: Section) -> list[list[str]]:
    columns = section_columns(table, section)
    body = []
    for label, row in section.rows.items():
        line = []
        for _, kind, metric in columns:
            if kind == "row":
                line.append(label)
            elif kind == "seeds":
                line.append(", ".join(str(s) for s in sorted(row.seeds, key=str)))
            elif kind == "cell":
                line.append(format_cell(row.cells.get(metric), metric))
            elif kind == "paper":
                line.append(format_paper(table.paper(section.name, label, metric), metric))
            else:
                line.append(
                    "—" if label == table.spec.baseline else format_diff(row.diffs.get(metric), metric)
                )
        body.append(line)
    return body


def verdict_rows(table: Table) -> list[list[str]]:
    def row(v: Verdict) -> list[str]:
        return [
            v.claim.claim,
            v.section,
            str(v.ours.repeats) if v.ours is not None else "—",
            format_diff(v.ours, v.claim.metric),
            f"{v.improvement:.2f}" if v.improvement is not None else "—",
            format_mde(v),
            format_paper(v.paper, v.claim.metric, signed=True),
            v.verdict,
        ]

    return [row(v) for v in table.verdicts]


VERDICT_HEADER = ["claim", "section", "seeds", "ours: Δ [95 % CI over seeds]", "P(improvement)",
                  "MDE (80 % power)", "paper: Δ", "verdict"]


def bins_tables(table: Table) -> list[tuple[str, list[str], list[list[str]]]]:
    """``(title, header, body)`` of every path-length-bins panel, per section."""
    figure = table.spec.figure
    out = []
    for panel in figure.panels if figure is not None else []:
        if panel.bins is None:
            continue
        for section in table.sections:
            bins: Bins = length_bins(section, figure.metric, panel.bins)
            ranges = [f"{a:.1f}–{b:.1f} m" for a, b in zip(bins.edges[:-1], bins.edges[1:])]
            body = [
                [label, *[format_cell(c, figure.metric) if c is not None else "—" for c in cells]]
                for label, cells in bins.cells.items()
            ]
            out.append((f"{panel.title} — {section.name}", ["row", *ranges], body))
    return out


def missing_lines(table: Table) -> list[str]:
    """One line per missing job: its swept values, why it is missing, and the command that runs it."""
    sweep = table.sweep
    lines = []
    for i, point in enumerate(sweep.missing):
        unfinished = sweep.unfinished.get(point)
        why = (
            f"started but not finished (no job.json in {', '.join(map(shown_path, unfinished))})"
            if unfinished
            else "not run (no job folder)"
        )
        command = " ".join(
            [
                "python -m decovln",
                *map(shlex.quote, point.overrides),
                shlex.quote(f"hydra.run.dir={shown_path(sweep.folder)}/missing_{i}"),
            ]
        )
        lines.append(f"{point.describe(sweep.swept)}: {why}; run it: `{command}`")
    return lines


def wall_time_line(table: Table) -> str | None:
    """The finished jobs' wall time, summed and per job (None when no job.json records it)."""
    walls = sorted(j.result.wall_s for j in table.sweep.jobs.values() if j.result.wall_s is not None)
    if not walls:
        return None
    unknown = len(table.sweep.jobs) - len(walls)
    note = f" ({unknown} job(s) without a recorded wall time)" if unknown else ""
    return (f"wall time: {sum(walls) / 3600:.2f} h over {len(walls)} job(s), "
            f"{walls[0] / 60:.1f} to {walls[-1] / 60:.1f} min each{note}{cached_stages_note(table)}")


def cached_stages_note(table: Table) -> str:
    """``; besides, ...``: the cache entries the jobs read that none of them built (built by a job
    outside the sweep, e.g. the main job whose demos and SFT an ablation reuses), each counted once,
    with the build time their markers recorded; empty when there are none or no job.json keeps its ledger."""
    ledgers = [j.result.cache for j in table.sweep.jobs.values() if j.result.cache is not None]
    if not ledgers:
        return ""
    built = {entry for ledger in ledgers for entry in ledger.get("built", {})}
    outside = {entry: seconds for ledger in ledgers for entry, seconds in ledger.get("reused", {}).items()
               if entry not in built}
    if not outside:
        return ""
    known = [s for s in outside.values() if s is not None]
    unknown = len(outside) - len(known)
    time_text = f"{sum(known) / 3600:.2f} h to build" + (f" where recorded ({unknown} not)" if unknown else "")
    return f"; besides, they read {len(outside)} cached stage(s) built outside the sweep ({time_text})"


def markdown_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def variation(sweep) -> str:
    """What the sweep's repeats vary: the world and training (``seed``), or training only (``train_seed``)."""
    results = [j.result for j in sweep.jobs.values() if j.result is not None]
    worlds = {r.seed for r in results}
    trains = {r.seed if r.train_seed is None else r.train_seed for r in results}
    if len(worlds) <= 1 and len(trains) > 1:
        return "training only (train_seed; one world)"
    if any(r.train_seed not in (None, r.seed) for r in results):
        return "world and training (seed/train_seed)"
    return "world and training (seed)"


def recipes(table: Table) -> list[str]:
    """The recipes (``Job.recipe``) of the finished jobs, most common first."""
    counts: dict[str, int] = {}
    for job in table.sweep.jobs.values():
        recipe = job.recipe(table.sweep.swept)
        counts[recipe] = counts.get(recipe, 0) + 1
    return sorted(counts, key=lambda r: -counts[r])


def worlds_line(table: Table) -> str:
    """Which worlds the jobs ran on (test or development, ``decovln.core.protocol``) and their recipe."""
    worlds = sorted({j.result.seed for j in table.sweep.jobs.values()})
    development = development_seeds(worlds)
    test = [w for w in worlds if w not in development]
    if development:
        kind = (f"**{len(development)} of {len(worlds)} worlds are development worlds** (seeds {', '.join(map(str, development))}: "
                f"recipes were tuned there, so these verdicts are not evidence; test worlds are seeds >= {FIRST_TEST_WORLD}, "
                "decovln/core/protocol.py)")
    else:
        kind = f"worlds: {len(test)} test worlds (seeds {', '.join(map(str, test))}), none a development world"
    found = recipes(table)
    recipe = (f"recipe: {found[0]}" if len(found) == 1
              else f"**the jobs ran {len(found)} recipes** ({'; '.join(found)}): see the notes")
    return f"{kind} · {recipe}"


def markdown(table: Table) -> str:
    sweep, spec = table.sweep, table.spec
    done, total = len(sweep.jobs), len(sweep.grid)
    seeds = sorted({sweep.seed(p) for p in sweep.jobs}, key=str)
    swept = ", ".join(sweep.swept) or "nothing"
    source = f" · paper: {spec.paper_source}" if spec.paper_source else ""
    out = [
        f"# {sweep.experiment}: the table of the sweep\n",
        f"sweep: `{shown_path(sweep.folder)}` · jobs: {done} of {total} declared (swept: {swept}) · "
        f"seeds: {', '.join(map(str, seeds))} (they vary {variation(sweep)}){source}\n",
    ]
    out.append(worlds_line(table) + "\n")
    wall = wall_time_line(table)
    if wall:
        out.append(wall + "\n")
    if sweep.missing:
        out.append(
            f"**Incomplete: {len(sweep.missing)} of {total} jobs are missing; the table below is partial** "
            "(a cell counts the seeds in its seeds column).\n"
        )
        out += [f"- {line}" for line in missing_lines(table)]
        out.append("")
    for section in table.sections:
        episodes = sorted({len(rs) for row in section.rows.values() for rs in row.seeds.values()})
        out.append(f"## {section.name} ({'/'.join(map(str, episodes))} episodes per seed)\n")
        out.append(
            markdown_table([h for h, _, _ in section_columns(table, section)], section_body(table, section))
        )
    for title, header, body in bins_tables(table):
        out.append(f"## {title}\n")
        out.append(markdown_table(header, body))
    if table.verdicts:
        out.append("## Claims of the paper\n")
        out.append(markdown_table(VERDICT_HEADER, verdict_rows(table)))
    if sweep.notes:
        out.append("## Notes\n")
        out += [f"- {note}" for note in sweep.notes]
        out.append("")
    out.append(f"_{METHOD}_\n")
    return "\n".join(out)


def csv_rows(table: Table) -> list[list[object]]:
    """One line per section, row and metric (``CSV_COLUMNS``, shown units; ``None`` where empty)."""
    spec = table.spec
    rows: list[list[object]] = []
    for section in table.sections:
        for label, row in section.rows.items():
            for metric in dict.fromkeys([*spec.metrics, *spec.paired]):
                c, d = row.cells.get(metric), row.diffs.get(metric)
                paper = table.paper(section.name, label, metric)
                rows.append(
                    [
                        section.name,
                        label,
                        metric,
                        c.seeds if c else None,
                        c.mean if c else None,
                        c.half if c else None,
                        paper,
                        spec.baseline if d else None,
                        d.mean if d else None,
                        d.low if d else None,
                        d.high if d else None,
                        d.episode_low if d else None,
                        d.episode_high if d else None,
                        d.mde if d else None,
                    ]
                )
    return rows


def csv_text(table: Table) -> str:
    out = io.StringIO()
    csv.writer(out).writerows([CSV_COLUMNS, *csv_rows(table)])
    return out.getvalue()


def print_report(table: Table) -> None:
    sweep = table.sweep
    for section in table.sections:
        print_table(
            f"{sweep.experiment} — {section.name}",
            [h for h, _, _ in section_columns(table, section)],
            section_body(table, section),
        )
    for title, header, body in bins_tables(table):
        print_table(title, header, body)
    if table.verdicts:
        print_table(f"{sweep.experiment}: claims of the paper", VERDICT_HEADER, verdict_rows(table))
    for note in sweep.notes:
        print(f"note: {note}")
    print(worlds_line(table).replace("**", ""))
    wall = wall_time_line(table)
    if wall:
        print(wall)
    if sweep.missing:
        print(
            f"INCOMPLETE: {len(sweep.missing)} of {len(sweep.grid)} jobs of {sweep.folder} are missing; "
            "the table above is partial:"
        )
        for line in missing_lines(table):
            print(f"  - {line}")


def describe_missing(points: Sequence[GridPoint], swept: Sequence[str]) -> str:
    return "; ".join(p.describe(swept) for p in points)

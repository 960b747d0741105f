"""The fast learning bench of the small-scale VLM: one SFT variant at a time on a cached job's world.

Each variant is a list of overrides on top of ``policy=vlm memory=amr`` (the main job's ``vlm +
AMR`` row); the bench fine-tunes it on the job's cached demos and frame features (every stage is
cached, so an unchanged variant costs nothing), then prints per variant

- held-out chunk accuracy on the SFT's held-out houses with the episode's own instruction, with
  another episode's (``instructions swapped``) and the majority chunk's,
- closed-loop SR [95 % CI], OS and the share of episodes ended by STOP on the job's ``eval.split``
  episodes, and with ``--swap`` the closed-loop SR with another episode's instruction,
- the variant's wall time (a one-pass variant takes about 6 min on 2 cores, 8 with ``--swap``).

A variant that sets ``eval.checkpoint`` evaluates that policy as it is (no SFT: no held-out cells).

The world is the job's: its command-line overrides (``seed=1``, ``dataset=rxr_style``, ...; read
from the newest ``<runs>/pipeline/*/*/.hydra/overrides.yaml``) come first in every variant. The
baseline (no further overrides) is the job's own ``vlm + AMR`` row, so its cells cost one read.
``--world "seed=1"`` names the world's overrides instead, with no main job needed: the baseline then
builds only what the ``vlm + AMR`` row needs (world, encoder, demos, its SFT; about 13 min cold)::

    python -m decovln paths.runs=runs_job                       # once: the cached world
    python benchmarks/learning_bench.py --runs runs_job --swap \\
        --variant "no selection=sft.select_episodes=0" \\
        --variant "2 passes=trainer.max_epochs=2" \\
        --variant "the base alone=eval.checkpoint=decovln/bases/vlm_small_weighted_10"

``--variant "NAME=OVERRIDE OVERRIDE ..."`` (overrides split on spaces). Each variant's table row
gives its SR difference from the baseline, paired by episode. ``--out`` appends one JSON line per
variant (its overrides, figures, per-episode successes and minutes) for the learning log; after
runs on several worlds into one file, ``--pooled FILE`` prints each variant's SR per world, its mean
and its paired ΔSR over the worlds (episodes resampled within each world)::

    python benchmarks/learning_bench.py --runs runs_seed1 --world seed=1 --swap --out bench.jsonl \
        --variant "batch 1=sft.sequence_batch_size=1"                  # and again for seed=2, ...
    python benchmarks/learning_bench.py --pooled bench.jsonl
    python benchmarks/learning_bench.py --pooled bench.jsonl --against "batch 1"   # pair with a variant instead

A variant may set ``correction=...`` (and ``ecf.*``): it is then the ``vlm + AMR`` row's corrective
fine-tuning, evaluated the same way (its held-out cells are those of the SFT it starts from).

The bench is a tuning tool: it runs on development worlds (``decovln/core/protocol.py``: seeds below
100) and refuses a test world unless ``--force-test-world`` is given (which then makes it a
development world: declare it so). Pooled over several worlds, ΔSR's interval is the t-interval over
the per-world paired differences (``decovln.core.evidence``); one world gives the one over its episodes.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import yaml
from hydra import compose, initialize_config_dir

from decovln.core import evidence
from decovln.core.progress import print_table
from decovln.core.protocol import FORCE_FLAG, check_tuning_world, seed_of
from decovln.pipeline.config import register_configs
from decovln.pipeline.graph import selection, sft
from decovln.pipeline.graph.eval import evaluate
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext

CONF = Path(__file__).resolve().parent.parent / "conf"
ROW = ["policy=vlm", "memory=amr"]


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``"NAME=OVERRIDE OVERRIDE ..."`` as ``(NAME, overrides)``."""
    name, sep, overrides = text.partition("=")
    if not sep or not name.strip() or "=" not in overrides:
        raise argparse.ArgumentTypeError(f"--variant {text!r}: expected 'NAME=key=value [key=value ...]'")
    return name.strip(), overrides.split()


def job_overrides(runs: Path, job: Path | None = None) -> list[str]:
    """The command-line overrides of ``job`` (a job folder; default: the newest main job under
    ``runs``) that choose what it computes (its ``paths.``, ``logger.`` and ``hydra.`` ones dropped)."""
    found = [job / ".hydra" / "overrides.yaml"] if job is not None else sorted(runs.glob("pipeline/*/*/.hydra/overrides.yaml"))
    if not found or not found[-1].is_file():
        raise SystemExit(f"--runs {runs}: no main job under pipeline/ (or --job's .hydra/overrides.yaml); "
                         f"run `python -m decovln paths.runs={runs}` first")
    overrides = yaml.safe_load(found[-1].read_text()) or []
    return [o for o in overrides if not o.lstrip("+~").startswith(("paths.", "logger", "hydra."))]


def measure(runs: Path, world: list[str], overrides: list[str], swap: bool) -> dict[str, Any]:
    """Train (or read) the variant's SFT, evaluate it closed loop, and collect its figures."""
    started = time.time()
    common = [*world, f"paths.runs={runs}", "logger=none", *ROW, *overrides]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=common)
        swapped_cfg = compose(config_name="config", overrides=[*common, "eval.ablate=instruction"]) if swap else None
    ctx = RunContext(runs / "learning_bench", Path(cfg.paths.cache), NoLogger())
    summary = evaluate(cfg, ctx, label="vlm + AMR " + " ".join(overrides))
    out = {
        "sr": summary["sr"]["mean"], "sr_low": summary["sr"]["ci_low"], "sr_high": summary["sr"]["ci_high"],
        "os": summary["os"]["mean"], "stop": summary["ended_by_stop"]["mean"],
        "own": math.nan, "swapped": math.nan, "majority": math.nan,
        "episodes": {r["episode_id"]: r["sr"] for r in summary["records"]},
    }
    if cfg.eval.checkpoint is None:  # (a given checkpoint has no SFT of this world, so no held-out ablation)
        ablation = json.loads((sft.path(cfg, ctx) / sft.ABLATION_FILE).read_text())
        out.update(own=ablation["as recorded"]["chunk_accuracy"], swapped=ablation["instructions swapped"]["chunk_accuracy"],
                   majority=ablation["majority chunk (baseline)"]["chunk_accuracy"])
        chosen = sft.path(cfg, ctx) / selection.SELECTION_FILE
        if chosen.is_file():  # sft.select_episodes: which weights the SFT kept, and their held-out SR
            record = json.loads(chosen.read_text())
            out.update(kept=record["kept"], heldout_sr={k: c["sr"] for k, c in record["candidates"].items()})
    if swapped_cfg is not None:
        swapped = evaluate(swapped_cfg, ctx, label="vlm + AMR, instruction swapped " + " ".join(overrides))
        out.update(sr_swapped=swapped["sr"]["mean"], sr_swapped_low=swapped["sr"]["ci_low"], sr_swapped_high=swapped["sr"]["ci_high"],
                   episodes_swapped={r["episode_id"]: r["sr"] for r in swapped["records"]})
    out["minutes"] = (time.time() - started) / 60
    return out


def _records(episodes: dict[str, float]) -> list[dict[str, Any]]:
    return [{"episode_id": e, "sr": v} for e, v in episodes.items()]


def paired_delta(baselines: dict[Any, dict[str, Any]], results: dict[Any, dict[str, Any]]) -> str:
    """ΔSR of ``results`` against ``baselines`` (both: world -> bench result), paired by episode
    within each world, mean over worlds [95 % t-interval over the worlds' differences; one world: over
    its episodes]."""
    d = evidence.compare({w: _records(b["episodes"]) for w, b in baselines.items()},
                         {w: _records(r["episodes"]) for w, r in results.items()}, "sr").scaled(100)
    return f"{d.mean:+.1f} [{d.low:+.1f}, {d.high:+.1f}]" + ("" if d.over_repeats else " (episodes)")


def pooled(path: Path, against: str | None = None) -> None:
    """Every variant of an ``--out`` file against the baseline of each world it ran on (or against
    the variant named ``against``): SR per world, the mean over worlds and the paired ΔSR (the same
    episodes, world by world)."""
    lines = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if not lines or any("episodes" not in r for r in lines):
        raise SystemExit(f"--pooled {path}: needs the bench's --out lines with per-episode results (this version's)")
    by_variant: dict[str, dict[str, dict[str, Any]]] = {}
    for r in lines:  # the newest line of a variant on a world wins
        by_variant.setdefault("baseline" if not r["overrides"] else r["variant"], {})[" ".join(r["world"]) or "defaults"] = r
    reference = against or "baseline"
    if reference not in by_variant:
        raise SystemExit(f"--against {against!r}: no such variant in {path}; its variants: {', '.join(by_variant)}")
    baselines = by_variant[reference]
    worlds = sorted({w for runs in by_variant.values() for w in runs})
    columns = ["variant", *[f"SR {w}" for w in worlds], "mean SR", f"ΔSR vs {reference}, paired [95 % CI]",
               "SR swapped / own", "weights kept"]
    rows = []
    for name, runs in by_variant.items():
        shared = {w: r for w, r in runs.items() if w in baselines}
        delta = "—" if name == reference or not shared else paired_delta({w: baselines[w] for w in shared}, shared)
        own = [r["sr"] for r in runs.values()]
        swapped = [r["sr_swapped"] for r in runs.values() if "sr_swapped" in r]
        ratio = f"{sum(swapped) / sum(own):.2f}" if len(swapped) == len(own) and sum(own) > 0 else "—"
        kept = " / ".join(runs[w]["kept"] if "kept" in runs[w] else "—" for w in worlds if w in runs)
        rows.append([name, *[f"{100 * runs[w]['sr']:.0f}" if w in runs else "—" for w in worlds],
                     f"{100 * sum(own) / len(own):.1f}", delta, ratio, kept])
    print_table(f"learning bench, pooled over worlds ({path})", columns, rows)


def _pct(value: float) -> str:
    return "—" if math.isnan(value) else f"{100 * value:.1f}"


def _ci(r: dict[str, float], key: str) -> str:
    return f"{100 * r[key]:.0f} [{100 * r[key + '_low']:.0f}, {100 * r[key + '_high']:.0f}]"


def _kept(r: dict[str, Any]) -> str:
    """Which weights ``sft.select_episodes`` kept, with the held-out SR of the start and the fine-tuned."""
    if "kept" not in r:
        return "—"
    start, tuned = (100 * r["heldout_sr"][c] for c in selection.CANDIDATES)
    return f"{r['kept']} ({start:.0f} / {tuned:.0f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, help="the runs folder of a main job (paths.runs)")
    parser.add_argument("--variant", type=parse_variant, action="append", default=[],
                        help="'NAME=OVERRIDE ...' (repeatable); the baseline without overrides always runs first")
    parser.add_argument("--job", type=Path, help="the job folder whose overrides choose the world (default: the newest "
                        "main job under --runs/pipeline/; e.g. a hydra.run.dir of +experiment=main_results)")
    parser.add_argument("--world", help="the world's overrides, space-separated (e.g. 'seed=1'), instead of a "
                        "main job's: --runs may then be empty, and the baseline builds the vlm + AMR row's stages")
    parser.add_argument("--swap", action="store_true", help="also evaluate closed loop with another episode's instruction")
    parser.add_argument("--out", type=Path, help="append one JSON line per variant here")
    parser.add_argument("--pooled", type=Path, help="print the variants of this --out file against each world's "
                        "baseline (paired ΔSR over the worlds) and exit; runs nothing")
    parser.add_argument("--against", help="with --pooled: pair every variant with this one instead of the baseline")
    parser.add_argument(FORCE_FLAG, action="store_true", help="run on a test world (seed >= 100) anyway; it is then "
                        "a development world (decovln/core/protocol.py)")
    args = parser.parse_args()
    if args.pooled is not None:
        return pooled(args.pooled, args.against)
    if args.runs is None:
        parser.error("--runs is required (unless --pooled)")
    if args.world is not None and args.job is not None:
        parser.error("--world and --job both choose the world: give one")
    if args.world is None and not (args.runs / "cache").is_dir():
        parser.error(f"--runs {args.runs}: no cache/ folder; run `python -m decovln paths.runs={args.runs}` first "
                     "(or name the world with --world)")
    register_configs()
    runs = args.runs.resolve()
    world = args.world.split() if args.world is not None else job_overrides(runs, args.job)
    check_tuning_world(seed_of(world), "learning bench", args.force_test_world)
    print(f"learning bench: the world of {runs}: {' '.join(world) or '(defaults)'}")
    results = []
    baseline = "baseline (the default recipe)" if args.world is not None else "baseline (the job's row)"
    for name, overrides in [(baseline, []), *args.variant]:
        result = {"variant": name, "world": world, "overrides": overrides, **measure(runs, world, overrides, args.swap)}
        results.append(result)
        if args.out:
            with args.out.open("a") as f:
                f.write(json.dumps(result) + "\n")
    columns = ["variant", "SR [95 % CI]", "OS", "ended by STOP", "held-out own", "swapped", "own − swapped", "majority"]
    rows = [[r["variant"], _ci(r, "sr"), f"{100 * r['os']:.0f}", f"{100 * r['stop']:.0f} %", _pct(r["own"]),
             _pct(r["swapped"]), _pct(r["own"] - r["swapped"]), _pct(r["majority"])] for r in results]
    if args.swap:
        columns.append("SR, swapped")
        for row, r in zip(rows, results):
            row.append(_ci(r, "sr_swapped"))
    if any("kept" in r for r in results):
        columns.append("kept (held-out SR: start / tuned)")
        for row, r in zip(rows, results):
            row.append(_kept(r))
    columns.append("ΔSR vs baseline, paired")
    for row, r in zip(rows, results):
        row.append("—" if r is results[0] else paired_delta({0: results[0]}, {0: r}))
    columns.append("min")
    for row, r in zip(rows, results):
        row.append(f"{r['minutes']:.1f}")
    print_table(f"learning bench: vlm + AMR, {' '.join(world) or 'defaults'} ({runs})", columns, rows)


if __name__ == "__main__":
    main()

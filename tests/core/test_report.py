"""The table of a sweep directory over made-up jobs (the folders Hydra and ``decovln.pipeline.jobs`` write):
cells over seeds, differences paired by episode and seed, the paper's values and verdicts, rows
of a swept axis with the experiment's labels, sections, what is missing or left out, the figure and
the wandb summary run. ``test_sweep.py`` runs a real sweep."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from decovln.core.evidence import minimal_detectable_effect, t_interval
from decovln.core.metrics import mean_ci_over_seeds
from decovln.pipeline.cache import reset_ledger
from decovln.pipeline.jobs import write_job
from decovln.pipeline.report.make import IncompleteSweep, make_report, summary_logger_options
from decovln.pipeline.report.spec import SpecError
from decovln.pipeline.report.table import HOLDS, NOT_SEPARABLE, REVERSED

METRICS = ("ne", "os", "sr", "spl", "ndtw", "sdtw")


def records(sr: list[float], seed: int = 0, lengths: list[float] | None = None) -> list[dict]:
    lengths = lengths or [10.0] * len(sr)
    return [
        {
            "episode_id": f"s{seed}e{i}",
            **{m: (5.0 if m == "ne" else v) for m in METRICS},
            "memory_bytes": 2048 * (1 + v),
            "reference_length": length,
        }
        for i, (v, length) in enumerate(zip(sr, lengths))
    ]


def job(folder: Path, overrides: list[str], seed: int, rows: dict, dataset: str = "r2r_style",
        started: float | None = None, train_seed: int | None = None) -> None:
    (folder / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(overrides), folder / ".hydra" / "overrides.yaml")
    OmegaConf.save(
        OmegaConf.create({"hydra": {"runtime": {"choices": {"dataset": dataset}}}}),
        folder / ".hydra" / "hydra.yaml",
    )
    OmegaConf.save(OmegaConf.create({"seed": seed}), folder / ".hydra" / "config.yaml")
    cfg = OmegaConf.create(
        {
            "experiment_name": "exp",
            "task": {"name": "table"},
            "seed": seed,
            "dataset": {"name": dataset},
            "eval": {"split": "val_unseen"},
            **({} if train_seed is None else {"train_seed": train_seed}),
        }
    )
    reset_ledger()  # a made-up job used no cache entry (not those of the tests before it)
    write_job(folder, cfg, [(label, recs, folder) for label, recs in rows.items()], started)


def sweep_dir(root: Path, params: dict, overrides: list[str], report: dict) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(
        OmegaConf.create(
            {
                "experiment_name": "exp",
                "report": report,
                "hydra": {"sweeper": {"params": params}, "overrides": {"task": overrides}},
            }
        ),
        root / "multirun.yaml",
    )
    return root


TABLE_REPORT = {
    "baseline": "base",
    "paper_source": "tab:test",
    "paper": {"r2r_style": {"base": {"sr": 40.0}, "better": {"sr": 50.0}}},
    "claims": [
        {"claim": "better > base on SR", "row": "better", "than": "base"},
        {"claim": "worse > base on SR", "row": "worse", "than": "base"},
        {"claim": "noisy > base on SR", "row": "noisy", "than": "base"},
        {"claim": "better < base on memory", "row": "better", "than": "base", "metric": "memory_bytes"},
    ],
}


@pytest.fixture
def table_sweep(tmp_path) -> Path:
    """Three seeds of a ``task.rows`` job: base succeeds in half the episodes, better in all, worse in
    none, noisy in all at seed 0, none at seed 1 and half at seed 2 (its Δ moves with the seed)."""
    root = sweep_dir(tmp_path / "sweep", {"seed": "0,1,2"}, ["+experiment=exp"], TABLE_REPORT)
    for seed in range(3):
        job(
            root / f"{seed}_seed={seed}",
            ["+experiment=exp", f"seed={seed}"],
            seed,
            {
                "base": records([0, 1, 0, 1] * 5, seed),
                "better": records([1, 1, 1, 1] * 5, seed),
                "worse": records([0, 0, 0, 0] * 5, seed),
                "noisy": records([[1] * 20, [0] * 20, [1, 0, 1, 0] * 5][seed], seed),
            },
            started=time.time() - 60 * (seed + 1),  # seed s took s + 1 minutes
        )
    return root


def test_cells_differences_paper_values_and_verdicts(table_sweep):
    report = make_report(table_sweep)
    table = report.table
    (section,) = table.sections
    assert section.name == "r2r_style" and list(section.rows) == ["base", "better", "worse", "noisy"]
    base, better, noisy = section.rows["base"], section.rows["better"], section.rows["noisy"]
    assert base.cells["sr"].mean == pytest.approx(50.0) and base.cells["sr"].seeds == 3
    assert (noisy.cells["sr"].mean, noisy.cells["sr"].half) == pytest.approx(mean_ci_over_seeds([100.0, 0.0, 50.0]))
    assert better.diffs["sr"].mean == pytest.approx(50.0) and better.diffs["sr"].low > 0
    # the interval of a difference is the t-interval over the per-seed differences (+50, -50, 0) ...
    noisy_diff = noisy.diffs["sr"]
    assert noisy_diff.per_repeat == pytest.approx((50.0, -50.0, 0.0))
    assert (noisy_diff.low, noisy_diff.high) == pytest.approx(t_interval([50.0, -50.0, 0.0]))
    # ... far wider than the one over episodes, which treats the seeds as fixed
    assert noisy_diff.low < noisy_diff.episode_low < 0 < noisy_diff.episode_high < noisy_diff.high
    assert [v.verdict for v in table.verdicts] == [HOLDS, REVERSED, NOT_SEPARABLE, REVERSED]
    noisy_claim = table.verdicts[2]
    assert noisy_claim.improvement == pytest.approx(0.5)  # ahead at seed 0, behind at 1, tied at 2
    assert noisy_claim.ours.mde == pytest.approx(minimal_detectable_effect(50.0, 3))
    text = report.files[0].read_text()
    assert (
        "| better | 0, 1, 2 | 5.00 ± 0.00 | 100.0 ± 0.0 | 100.0 ± 0.0 | 50.0 |" in text
    )  # NE, OS, SR, paper SR
    assert "| better > base on SR | r2r_style | 3 | +50.0 [+50.0, +50.0] | 1.00 | 0.0 (paper's Δ: 2 seeds) | +10.0 | holds |" in text
    assert "**3 of 3 worlds are development worlds** (seeds 0, 1, 2" in text
    csv_lines = report.files[1].read_text().splitlines()
    assert "r2r_style,better,sr,3,100.0,0.0,50.0,base,50.0," in "\n".join(csv_lines)
    assert len(csv_lines) == 1 + 4 * len(METRICS)
    assert "wall time: 0.10 h over 3 job(s), 1.0 to 3.0 min each" in text


def test_the_wall_time_names_cached_stages_built_outside_the_sweep_once_each(table_sweep):
    ledgers = [  # seed 0 builds the demos the others read; all read an encoder, one an entry of unknown time
        {"built": {"demos/a": 600.0}, "reused": {"encoder/e": 1800.0}},
        {"built": {}, "reused": {"demos/a": 600.0, "encoder/e": 1800.0}},
        {"built": {"eval/x": 60.0}, "reused": {"encoder/e": 1800.0, "episodes/p": None}},
    ]
    for seed, cache in enumerate(ledgers):
        path = table_sweep / f"{seed}_seed={seed}" / "job.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "cache": cache}))
    text = make_report(table_sweep).files[0].read_text()
    assert ("wall time: 0.10 h over 3 job(s), 1.0 to 3.0 min each; besides, they read 2 cached stage(s) built "
            "outside the sweep (0.50 h to build where recorded (1 not))") in text


def test_a_swept_axis_makes_labelled_rows_and_a_section_key_splits_the_table(tmp_path):
    report = {
        "baseline": "tau = 3 m",
        "labels": {"correction.tau=1.0": "tau = 1 m", "correction.tau=3.0": "tau = 3 m"},
        "paper": {"rxr_style": {"tau = 1 m": {"sr": 52.3}}},
    }
    params = {"correction.tau": "1.0,3.0", "dataset": "r2r_style,rxr_style", "seed": "0,1"}
    root = sweep_dir(tmp_path / "sweep", params, ["+experiment=exp"], report)
    i = 0
    for tau in ("1.0", "3.0"):
        for dataset in ("r2r_style", "rxr_style"):
            for seed in (0, 1):
                sr = [1, 1, 0, 0] if tau == "3.0" else [1, 0, 0, 0]
                job(
                    root / str(i),
                    ["+experiment=exp", f"correction.tau={tau}", f"dataset={dataset}", f"seed={seed}"],
                    seed,
                    {None: records(sr, seed)},
                    dataset,
                )
                i += 1
    table = make_report(root).table
    assert [s.name for s in table.sections] == ["r2r_style", "rxr_style"]
    assert all(list(s.rows) == ["tau = 1 m", "tau = 3 m"] for s in table.sections)
    assert table.sections[0].rows["tau = 1 m"].diffs["sr"].mean == pytest.approx(-25.0)
    assert "| tau = 1 m | 0, 1 | 5.00 ± 0.00 |" in (root / "results.md").read_text()
    assert table.paper("rxr_style", "tau = 1 m", "sr") == 52.3


def test_a_train_seed_sweep_repeats_training_on_one_world(tmp_path):
    """Jobs that differ only in ``train_seed`` are repeats of one grid point (paired by episode),
    named ``seed/train_seed``, and the page says the intervals cover training variation only."""
    root = sweep_dir(tmp_path / "sweep", {"train_seed": "0,1,2"}, ["+experiment=exp"], {"baseline": "base"})
    for t in range(3):
        job(root / str(t), ["+experiment=exp", f"train_seed={t}"], 0,
            {"base": records([0, 1, 0, 1]), "better": records([1, 1, 1, t % 2])}, train_seed=t)
    report = make_report(root)
    (section,) = report.table.sections
    assert list(section.rows) == ["base", "better"]
    assert sorted(section.rows["better"].seeds, key=str) == [0, "0/1", "0/2"]
    assert section.rows["better"].diffs["sr"].mean == pytest.approx(100 * (3 + 4 + 3) / 12 - 50)
    text = report.files[0].read_text()
    assert "seeds: 0, 0/1, 0/2 (they vary training only (train_seed; one world))" in text
    assert "| better | 0, 0/1, 0/2 |" in text


def test_missing_unfinished_duplicate_and_foreign_jobs_are_named(table_sweep):
    (table_sweep / "2_seed=2" / "job.json").unlink()  # started, never finished
    job(
        table_sweep / "again" / "0",
        ["+experiment=exp", "seed=0"],
        0,
        {
            "base": records([0] * 20),
            "better": records([1] * 20),
            "worse": records([0] * 20),
            "noisy": records([1] * 20),
        },
    )
    job(table_sweep / "other", ["+experiment=other", "seed=0"], 0, {"base": records([0])})
    with pytest.raises(IncompleteSweep, match=r"1 of 3 jobs are missing \(seed=2\)"):
        make_report(table_sweep)
    text = (table_sweep / "results.md").read_text()
    assert "seed=2: started but not finished (no job.json in" in text
    assert f"seed=0: 2 finished jobs; the newest, {table_sweep / 'again' / '0'}, is used" in text
    assert f"{table_sweep / 'other'} is not a job of the declared grid" in text
    assert "| base | 0, 1 |" in text


def test_jobs_run_one_by_one_without_a_multirun_file(tmp_path):
    """No multirun.yaml: the grid is the first job's declared sweep, every job's own overrides less
    the swept ones make the missing job's command, and paths do not count when matching."""
    root = tmp_path / "by_hand"
    for seed, runs in ((0, "/here"), (1, "/elsewhere")):
        folder = root / f"seed{seed}"
        job(folder, ["+experiment=exp", f"seed={seed}", f"paths.runs={runs}"], seed,
            {"base": records([0, 1] * 10, seed), "better": records([1, 1] * 10, seed)})
        config = OmegaConf.load(folder / ".hydra" / "config.yaml")
        OmegaConf.save(OmegaConf.merge(config, {"experiment_name": "exp", "report": {"baseline": "base"}}),
                       folder / ".hydra" / "config.yaml")
        hydra = OmegaConf.load(folder / ".hydra" / "hydra.yaml")
        OmegaConf.save(OmegaConf.merge(hydra, {"hydra": {"sweeper": {"params": {"seed": "0,1,2"}}}}),
                       folder / ".hydra" / "hydra.yaml")
    with pytest.raises(IncompleteSweep, match=r"1 of 3 jobs are missing \(seed=2\)"):
        make_report(root)
    text = (root / "results.md").read_text()
    assert "| base | 0, 1 |" in text  # both jobs matched, whatever their paths.runs
    assert f"run it: `python -m decovln seed=2 +experiment=exp hydra.run.dir={root}/missing_0`" in text


def test_jobs_of_different_recipes_are_noted(table_sweep):
    """A recipe is the code and the config less the seeds: one per table, else a note and the header say so."""
    text = make_report(table_sweep).files[0].read_text()
    assert "ran different recipes" not in text and "· recipe: " in text  # one commit, configs alike but the seed
    path = table_sweep / "2_seed=2" / "job.json"
    path.write_text(path.read_text().replace('"code": "', '"code": "0ld', 1))
    text = make_report(table_sweep).files[0].read_text()
    note = next(line for line in text.splitlines() if "jobs ran different recipes (code · config digest" in line)
    assert "0ld" in note and "(2 jobs)" in note and "(1 jobs)" in note and "**the jobs ran 2 recipes**" in text
    path.write_text(path.read_text().replace('"code": "0ld', '"code": "', 1))
    config = table_sweep / "1_seed=1" / ".hydra" / "config.yaml"
    OmegaConf.save(OmegaConf.create({"seed": 1, "sft": {"lr": 2.0}}), config)  # another recipe, same code
    assert "**the jobs ran 2 recipes**" in make_report(table_sweep).files[0].read_text()


def test_jobs_on_different_machines_are_noted(table_sweep):
    job = json.loads((table_sweep / "2_seed=2" / "job.json").read_text())
    assert "threads), torch " in job["machine"]  # write_job recorded where it ran
    assert "different machines" not in make_report(table_sweep).files[0].read_text()
    job["machine"] = "Another CPU (AVX512, 2 threads), torch 2.13.0+cpu, no GPU"
    (table_sweep / "2_seed=2" / "job.json").write_text(json.dumps(job))
    text = make_report(table_sweep).files[0].read_text()
    note = next(line for line in text.splitlines() if "jobs ran on different machines (job.json's machine): " in line)
    assert "Another CPU (AVX512, 2 threads), torch 2.13.0+cpu, no GPU (1 jobs)" in note and "(2 jobs)" in note


def test_a_report_block_that_names_no_row_is_refused(table_sweep):
    spec = OmegaConf.load(table_sweep / "multirun.yaml")
    spec.report.claims[0].than = "nope"
    OmegaConf.save(spec, table_sweep / "multirun.yaml")
    with pytest.raises(
        SpecError, match=r"report.claims\[0\].than='nope' is not a row of the table; rows: base, better"
    ):
        make_report(table_sweep)


def test_figure_panels_over_rows_and_over_path_length_bins(tmp_path):
    report = {
        "baseline": "K = 8",
        "figure": {
            "metric": "sr",
            "reference": "uniform",
            "panels": [
                {"title": "SR against K", "xlabel": "K", "x": {"K = 2": 2, "K = 8": 8}},
                {"title": "SR against length", "bins": 2},
            ],
        },
    }
    root = sweep_dir(tmp_path / "sweep", {"seed": "0,1"}, [], report)
    for seed in (0, 1):
        lengths = [10.0, 12.0, 20.0, 22.0]
        job(
            root / str(seed),
            [f"seed={seed}"],
            seed,
            {
                "uniform": records([0, 0, 0, 1], seed, lengths),
                "K = 2": records([1, 0, 0, 0], seed, lengths),
                "K = 8": records([1, 1, 0, 1], seed, lengths),
            },
        )
    made = make_report(root)
    png = root / "results.png"
    assert png in made.files and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = made.files[0].read_text()
    assert "## SR against length — r2r_style" in text and "| row | 10.0–16.0 m | 16.0–22.0 m |" in text
    assert "| K = 8 | 100.0 ± 0.0 | 50.0 ± 0.0 |" in text


def test_the_summary_run_is_one_offline_wandb_run_in_the_experiment_group(table_sweep, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    options = {
        "name": "wandb",
        "project": "decovln-test",
        "save_dir": str(tmp_path / "wandb-runs"),
        "mode": "offline",
        "group": "default",
        "job_type": "eval",
        "run_name": None,
    }
    assert summary_logger_options(options, "exp") == {
        **options,
        "group": "exp",
        "job_type": "report",
        "run_name": "exp (table)",
    }
    make_report(table_sweep, options)
    (run,) = (tmp_path / "wandb-runs" / "wandb").glob("offline-run-*")
    assert any(run.glob("*.wandb"))

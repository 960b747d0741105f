import csv

from decovln.pipeline.loggers import LOGGERS


def test_csv_logger_writes_metrics_and_tables(tmp_path):
    logger = LOGGERS.build({"name": "csv", "save_dir": str(tmp_path), "experiment": "exp", "version": "eval"})
    logger.log_metrics({"sr": 0.5}, step=0)
    logger.log_metrics({"sr": 0.75, "spl": 0.5}, step=1)
    logger.log_table("results", ["method", "sr"], [["amr", 0.75]])
    logger.finish()
    rows = list(csv.DictReader(open(tmp_path / "exp" / "eval" / "metrics.csv")))
    assert [r["sr"] for r in rows] == ["0.5", "0.75"] and rows[1]["spl"] == "0.5"
    assert (tmp_path / "exp" / "eval" / "results.csv").read_text().startswith("method,sr")


def test_wandb_offline_run_per_job(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    runs = []
    for job in range(2):
        logger = LOGGERS.build(
            {"name": "wandb", "project": "decovln-test", "save_dir": str(tmp_path), "group": "ablation_tau",
             "job_type": "eval", "run_name": f"job{job}"}
        )
        logger.log_metrics({"sr": 0.1 * job}, step=0)
        runs.append(logger.run.id)
        logger.finish()
    offline = sorted((tmp_path / "wandb").glob("offline-run-*"))
    assert len(offline) == 2 and len(set(runs)) == 2
    assert all(any(d.glob("*.wandb")) for d in offline)

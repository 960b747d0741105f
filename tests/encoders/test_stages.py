"""task=pretrain_encoder and task=memory_demo end to end at smoke scale (real simulator, real encoder)."""

from __future__ import annotations

import json

from decovln.pipeline.graph.encoder import encoder_artifact, load_encoder_from
from decovln.run import run_task


def test_pretrain_then_memory_demo(make_cfg, tmp_path) -> None:
    cfg = make_cfg("task=pretrain_encoder")
    report = run_task(cfg, tmp_path / "pretrain")
    trained = report["trained"]
    assert trained["frames"] > 0 and 0.0 <= trained["R@1"] <= trained["R@5"] <= 1.0
    assert trained["chance R@1"] < trained["chance R@5"] < 1.0
    probe = report["depth_probe"]  # smoke tiny_clip: depth_weight 1, one cell per patch
    assert probe["trained"]["cells"] == 16 and probe["trained"]["frames"] == trained["frames"]
    assert probe["trained"]["MAE"] > 0 and probe["trained"]["constant MAE"] == probe["untrained"]["constant MAE"]
    path = encoder_artifact(cfg)
    assert json.loads((tmp_path / "pretrain" / "encoder_report.json").read_text())["artifact"] == str(path)
    encoder = load_encoder_from(path)
    assert encoder.encode_texts(["kitchen: red table"]).shape == (1, cfg.encoder.embed_dim)

    again = run_task(cfg, tmp_path / "pretrain_again")  # cached: re-reported, not retrained
    assert again["trained"] == trained

    demo = run_task(make_cfg("task=memory_demo", "memory=amr", "memory.k=4"), tmp_path / "demo")
    assert (tmp_path / "demo" / "memory_strip.png").stat().st_size > 10_000
    assert set(demo["selections"]) == {"uniform", "amr"}
    assert all(len(s) == 4 and s == sorted(s) for s in demo["selections"].values())

"""The small-scale learning curve: closed-loop SR and held-out chunk accuracy of ``vlm + AMR``
against the number of demonstrations (and houses), at equal SFT compute.

Each point takes the first N train episodes (``collect.num_episodes``; episodes are spread evenly
over houses in id order, so fewer episodes also means fewer houses) and trains for
``1000 / N`` epochs, so every point sees about the same number of sample passes; the 1,000-episode
point is the main job's own SFT. Every stage is cached, so a rerun only prints and plots::

    python -m decovln.tools.learning_curve --runs runs          # after `python -m decovln`
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from hydra import compose, initialize_config_dir

from decovln.core.progress import print_table
from decovln.pipeline.config import register_configs
from decovln.pipeline.graph import demos, sft
from decovln.pipeline.graph.demos import EpisodeStore
from decovln.pipeline.graph.eval import evaluate
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.tasks import RunContext

CONF = Path(__file__).resolve().parents[1] / "conf"
POINTS = ((250, 4), (500, 2), (1000, 1))  # (train episodes, epochs): equal compute


def measure(runs: Path, episodes: int, epochs: int) -> dict[str, float]:
    overrides = [f"paths.runs={runs}", "logger=none", "memory=amr", "policy=vlm", f"trainer.max_epochs={epochs}"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
        if episodes < int(cfg.dataset.num_episodes.train):  # every train episode: the main job's own demos
            cfg = compose(config_name="config", overrides=[*overrides, f"collect.num_episodes={episodes}"])
    ctx = RunContext(runs / "learning_curve", Path(cfg.paths.cache), NoLogger())
    summary = evaluate(cfg, ctx, label=f"vlm + AMR, {episodes} demos")
    ablation = json.loads((sft.path(cfg, ctx) / sft.ABLATION_FILE).read_text())
    store = EpisodeStore(demos.artifact(cfg, ctx))
    houses = len({store.load(i).meta["scene_id"] for i in range(len(store))})
    return {"episodes": episodes, "epochs": epochs, "sr": summary["sr"]["mean"], "sr_low": summary["sr"]["ci_low"],
            "sr_high": summary["sr"]["ci_high"], "os": summary["os"]["mean"],
            "chunk_accuracy": ablation["as recorded"]["chunk_accuracy"],
            "majority": ablation["majority chunk (baseline)"]["chunk_accuracy"], "houses": houses}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path("runs"))
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[2] / "docs" / "learning_curve.png")
    parser.add_argument("--points", nargs="+", default=[f"{n}:{e}" for n, e in POINTS],
                        help="train episodes:epochs per point (default: %(default)s)")
    args = parser.parse_args()
    register_configs()
    points = [measure(args.runs.resolve(), *(int(v) for v in p.split(":"))) for p in args.points]
    print_table("vlm + AMR on val_unseen against demonstrations (equal SFT compute)",
                ["demos", "houses", "epochs", "SR [95 % CI]", "OS", "held-out chunk acc.", "majority chunk"],
                [[p["episodes"], p["houses"], p["epochs"], f"{100 * p['sr']:.1f} [{100 * p['sr_low']:.1f}, {100 * p['sr_high']:.1f}]",
                  f"{100 * p['os']:.1f}", f"{100 * p['chunk_accuracy']:.1f}", f"{100 * p['majority']:.1f}"] for p in points])
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    x = [p["episodes"] for p in points]
    left.errorbar(x, [100 * p["sr"] for p in points],
                  yerr=[[100 * (p["sr"] - p["sr_low"]) for p in points], [100 * (p["sr_high"] - p["sr"]) for p in points]],
                  marker="o", capsize=4)
    left.set(xscale="log", xlabel="train demonstrations (houses: " + ", ".join(str(p["houses"]) for p in points) + ")", ylabel="SR on val_unseen (%)", title="closed loop")
    right.plot(x, [100 * p["chunk_accuracy"] for p in points], marker="o", label="policy")
    right.plot(x, [100 * p["majority"] for p in points], marker="x", linestyle="--", label="majority chunk")
    right.set(xscale="log", xlabel="train demonstrations", ylabel="chunk accuracy (%)", title="held-out houses, teacher-forced")
    right.legend()
    for ax in (left, right):
        ax.set_xticks(x, [str(v) for v in x])
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"learning curve: {args.out}")


if __name__ == "__main__":
    main()

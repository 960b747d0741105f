"""Packaged policy bases: ``task=pretrain_policy`` exports one, ``policy.pretrained=base:<name>``
starts SFT from it, and every base shipped in the package matches the recipe that rebuilds it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from safetensors.torch import load_file

from decovln.core import bases
from decovln.core.entries import COMPLETE_MARKER, config_hash
from decovln.core.interfaces import POLICIES
from decovln.pipeline.graph import demos, selection
from decovln.pipeline.graph import sft as sft_module
from decovln.pipeline.graph.demos import EpisodeStore, SampleIndex
from decovln.pipeline.graph.episodes import for_split
from decovln.pipeline.graph.sft import key as sft_key
from decovln.pipeline.graph.sft import split_by_scene
from decovln.pipeline.loggers import NoLogger
from decovln.pipeline.stages.pretrain_policy import recipe, recipe_config
from decovln.pipeline.tasks import RunContext
from decovln.run import run_task
from tests.conftest import compose_config

pytestmark = pytest.mark.slow  # builds a base / runs a sweep per module

SMOKE = ["scale=smoke", "logger=none", "sft.val_fraction=0.25", "collect.num_workers=1"]


@pytest.fixture(scope="module")
def built_base(tmp_path_factory):
    """A smoke-scale base exported into a private bases folder: (bases folder, run dir)."""
    root = tmp_path_factory.mktemp("base")
    cfg = compose_config([*SMOKE, "task=pretrain_policy", f"task.output={root / 'bases' / 'tiny'}",
                          "task.common=[]", "task.recipe=['policy=vlm','memory=uniform','seed=7']"], runs_dir=root / "runs")
    out = run_task(cfg, root / "run")
    return root / "bases", root, out


def test_the_export_is_a_checked_base_with_half_precision_weights(built_base, monkeypatch):
    folder, _, out = built_base
    base = folder / "tiny"
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    assert bases.available_bases() == ["tiny"]
    info = bases.base_info("tiny")
    assert info["recipe"] == ["policy=vlm", "memory=uniform", "seed=7"] and "held_out_houses" in info
    key = json.loads((base / COMPLETE_MARKER).read_text())["key"]
    assert key["seed"] == 7 and key["memory"]["name"] == "uniform" and key["policy"]["pretrained"] is None
    assert {str(v.dtype) for v in load_file(base / "model.safetensors").values()} == {"torch.float16"}
    assert (base / "model.safetensors").stat().st_size < (
        Path(out["sft_artifact"]) / "model.safetensors").stat().st_size


def test_sft_starts_from_the_base_and_keys_on_it(built_base, monkeypatch):
    folder, root, _ = built_base
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    cfg = compose_config([*SMOKE, "task=sft", "policy.pretrained=base:tiny"], runs_dir=root / "runs")
    key = sft_key(cfg)
    assert key["base"] == config_hash(bases.base_key("tiny"))
    assert "base" not in sft_key(compose_config([*SMOKE, "task=sft"], runs_dir=root / "runs"))
    out = run_task(cfg, root / "run-sft")
    trained = POLICIES.build(cfg.policy, pretrained=out["path"])
    base = POLICIES.build(cfg.policy)
    assert trained.tokenizer.get_vocab() == base.tokenizer.get_vocab()  # the base's tokenizer, not a new one
    assert trained.model.config.text_config.hidden_size == base.model.config.text_config.hidden_size


def test_options_that_differ_from_the_base_and_damaged_bases_are_refused(built_base, monkeypatch, tmp_path):
    folder, root, _ = built_base
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    cfg = compose_config([*SMOKE, "policy.pretrained=base:tiny", "policy.history=5"], runs_dir=root / "runs")
    with pytest.raises(ValueError, match=r"policy.history=5: the base 'base:tiny' was trained with history="):
        POLICIES.build(cfg.policy)
    with pytest.raises(ValueError, match=r"no such base .* valid: base:tiny"):
        bases.resolve_pretrained("base:nope")
    damaged = tmp_path / "bases"
    shutil.copytree(folder, damaged)
    (damaged / "tiny" / bases.BASE_INFO).write_text("{}")
    monkeypatch.setattr(bases, "BASES_DIR", damaged)
    with pytest.raises(ValueError, match="do not match their _complete.json"):
        bases.resolve_pretrained("base:tiny")


def test_a_recipe_continues_the_base_it_names_and_otherwise_starts_from_scratch():
    def start(recipe_overrides: str) -> object:
        cfg = compose_config(["scale=small", "logger=none", "task=pretrain_policy", "task.base=x",
                              f"task.recipe={recipe_overrides}"])
        return recipe_config(cfg).policy.pretrained
    assert start("['policy=vlm','seed=7']") is None  # scale=small's vlm would start from its base
    assert start("['policy=vlm','policy.pretrained=base:vlm_small_weighted']") == "base:vlm_small_weighted"
    with pytest.raises(ValueError, match=r"task.base='x': its recipe sets policy.pretrained=base:x, the base it would overwrite"):
        start("['policy=vlm','policy.pretrained=base:x']")


def recipe_key(name: str, scale: str, monkeypatch) -> dict:
    """The SFT key ``task=pretrain_policy task.base=<name>`` builds under today; a parent base that is
    not packaged enters it by the key its own recipe builds (what rebuilding it first would give)."""
    def fingerprint(pretrained):
        parent = bases.base_name(pretrained)
        if parent is None or parent in bases.available_bases():
            return bases.base_fingerprint(pretrained)
        return config_hash(recipe_key(parent, scale, monkeypatch))

    monkeypatch.setattr(sft_module, "base_fingerprint", fingerprint)
    cfg = compose_config([f"scale={scale}", "logger=none", "task=pretrain_policy", f"task.base={name}"])
    return sft_key(recipe_config(cfg))


@pytest.mark.parametrize("name", bases.available_bases())
def test_packaged_base_matches_its_recipe_and_loads(name, monkeypatch):
    """The shipped base is what ``task=pretrain_policy`` builds today: same SFT key (so the recipe,
    the data and the code's defaults that enter the key are unchanged), and it loads. Today's recipe
    holds every override the base was built with; it may add pins that keep the key (the key says)."""
    info = bases.base_info(name)
    cfg = compose_config([f"scale={info['scale']}", "logger=none", "task=pretrain_policy", f"task.base={name}"])
    assert set(info["recipe"]) <= set(recipe(cfg)), f"conf/task/pretrain_policy.yaml's recipe of {name} changed"
    assert config_hash(recipe_key(name, info["scale"], monkeypatch)) == config_hash(bases.base_key(name))
    policy = POLICIES.build(compose_config([f"scale={info['scale']}", f"policy.pretrained=base:{name}"]).policy)
    assert policy.model.config.text_config.num_hidden_layers == bases.base_key(name)["policy"]["text_layers"]


def test_selection_keeps_the_weights_that_succeed_on_the_held_out_houses(built_base, monkeypatch):
    """``sft.select_episodes``: both candidates are rolled out on train episodes of the held-out
    houses only, and the artifact holds the kept candidate's weights (here the starting ones: a
    fine-tuning that ends worse than it started is undone)."""
    kept = "starting weights"
    folder, root, _ = built_base
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    monkeypatch.setattr(selection, "choose", lambda scores: kept)
    n = 3
    cfg = compose_config([*SMOKE, "task=sft", "policy.pretrained=base:tiny", f"sft.select_episodes={n}", "eval.num_workers=1"],
                         runs_dir=root / "runs")
    out = run_task(cfg, root / "run-select")
    record = json.loads((Path(out["path"]) / selection.SELECTION_FILE).read_text())
    assert record["kept"] == kept and set(record["candidates"]) == set(selection.CANDIDATES)
    assert all(len(c["successes"]) == n for c in record["candidates"].values())
    ctx = RunContext(root / "ctx", Path(cfg.paths.cache), NoLogger())
    scene_of = {e.episode_id: e.scene_id for e in for_split(cfg, ctx, "train")}
    store = EpisodeStore(demos.artifact(cfg, ctx))
    recorded = [store.load(i) for i in range(len(store))]
    by_demo = SimpleNamespace(scenes=[r.meta["scene_id"] for r in recorded],
                              index=[SampleIndex(i, 0, [], None) for i in range(len(recorded))])
    train, _ = split_by_scene(by_demo, float(cfg.sft.val_fraction))
    trained_on = {by_demo.scenes[i] for i in train.indices}
    assert len(record["episodes"]) == n and not {scene_of[i] for i in record["episodes"]} & trained_on
    weights = load_file(Path(out["path"]) / "model.safetensors")
    start = load_file(folder / "tiny" / "model.safetensors")
    assert all(torch.equal(weights[k].half(), start[k]) for k in start)


def test_selection_reads_the_starting_weights_rollouts_another_sft_made(built_base, monkeypatch):
    """A second ``train_seed`` fine-tunes again but rolls out only its own fine-tuned weights: the
    starting weights' successes on the same held-out episodes come from the cache."""
    folder, root, _ = built_base
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    rolled, real = [], selection.run_rollouts

    def recording(job, split, workers, description):
        rolled.append(description)
        return real(job, split, workers, description=description)

    monkeypatch.setattr(selection, "run_rollouts", recording)
    common = [*SMOKE, "task=sft", "policy.pretrained=base:tiny", "sft.select_episodes=2", "eval.num_workers=1"]
    records = []
    for seed in (11, 12):
        out = run_task(compose_config([*common, f"train_seed={seed}"], runs_dir=root / "runs"), root / f"run-seed-{seed}")
        records.append(json.loads((Path(out["path"]) / selection.SELECTION_FILE).read_text()))
    assert rolled == ["sft: select, starting weights", "sft: select, fine-tuned", "sft: select, fine-tuned"]
    assert records[0]["candidates"]["starting weights"] == records[1]["candidates"]["starting weights"]


def test_selection_keeps_the_higher_success_rate_and_the_fine_tuned_weights_on_a_tie():
    def scores(start: float, tuned: float) -> dict:
        return {"starting weights": {"sr": start}, "fine-tuned": {"sr": tuned}}

    assert selection.choose(scores(0.4, 0.3)) == "starting weights"
    assert selection.choose(scores(0.3, 0.4)) == "fine-tuned"
    assert selection.choose(scores(0.3, 0.3)) == "fine-tuned"


def test_selection_enters_the_key_only_when_it_selects(built_base, monkeypatch):
    folder, root, _ = built_base
    monkeypatch.setattr(bases, "BASES_DIR", folder)
    assert "select_episodes" not in sft_key(compose_config([*SMOKE, "policy.pretrained=base:tiny"]))["sft"]
    assert "select_episodes" not in sft_key(compose_config([*SMOKE, "sft.select_episodes=5"]))["sft"]  # from scratch
    selecting = [*SMOKE, "policy.pretrained=base:tiny", "sft.select_episodes=5"]
    assert sft_key(compose_config(selecting))["sft"]["select_episodes"] == 5
    assert "selection" not in sft_key(compose_config([*SMOKE, "policy.pretrained=base:tiny"]))
    # the selection rolls out under the evaluation's step limit and chunk execution: they key it
    keys = [sft_key(compose_config([*selecting, *extra]))["selection"]
            for extra in ([], ["eval.step_limit_factor=2.0"], ["eval.action_steps=2"])]
    assert keys[0] != keys[1] != keys[2] != keys[0] and keys[2]["action_steps"] == 2
    with pytest.raises(ValueError, match=r"sft.select_episodes=-1: must be a whole number >= 0"):
        sft_key(compose_config([*SMOKE, "policy.pretrained=base:tiny", "sft.select_episodes=-1"]))


def test_each_base_has_its_recipe_and_an_unknown_base_is_named():
    def recipe_of(*overrides: str) -> list[str]:
        return recipe(compose_config(["scale=small", "logger=none", "task=pretrain_policy", *overrides]))

    assert "sft.inflection_weight=1.0" in recipe_of("task.base=vlm_small")
    assert "sft.inflection_weight=3.2" in recipe_of("task.base=vlm_small_weighted")
    common = recipe_of("task.base=vlm_small")[:-2]  # every recipe starts with task.common
    assert "seed=1000" in common and recipe_of("task.base=mine", "task.recipe=['seed=5']") == [*common, "seed=5"]
    with pytest.raises(ValueError, match=r"task.base='nope': no recipe .*\(valid: vlm_small, vlm_small_weighted, vlm_small_weighted_10, vlm_small_contrast, vlm_small_contrast_05\)"):
        recipe_of("task.base=nope")

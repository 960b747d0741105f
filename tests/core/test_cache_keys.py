"""Cache keys: every option that changes an artifact's content changes its key, resolved, for every
cached artifact (the set is read from the code); options of how a run goes change none."""

from __future__ import annotations

import copy
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from omegaconf import DictConfig, OmegaConf

import decovln
from decovln.core.entries import config_hash
from decovln.pipeline.graph import demos, ecf, selection, sft, vlqa
from decovln.pipeline.graph import eval as evaluation
from decovln.pipeline.graph.encoder import STAGE as ENCODER_STAGE
from decovln.pipeline.graph.encoder import key as encoder_key
from decovln.pipeline.graph.episodes import STAGE as EPISODES_STAGE
from decovln.pipeline.graph.episodes import key as episodes_key
from decovln.pipeline.training import strategy
from tests.conftest import compose_config

# A trainable policy with a correction strategy, so every artifact of the graph has a key.
BASE = ["scale=smoke", "logger=none", "policy=seq2seq", "memory=amr", "correction=trust_region"]
KeyFn = Callable[[DictConfig, Path], Any]


def weights(tmp: Path) -> Path:
    """A candidate's weights folder for the selection's rollouts key (its files' digest enters it)."""
    folder = tmp / "weights"
    folder.mkdir(exist_ok=True)
    (folder / "model.safetensors").write_bytes(b"weights")
    return folder


KEYS: dict[str, KeyFn] = {
    EPISODES_STAGE: lambda cfg, tmp: episodes_key(cfg),
    ENCODER_STAGE: lambda cfg, tmp: encoder_key(cfg),
    "demos": lambda cfg, tmp: demos.key(cfg),
    "sft": lambda cfg, tmp: sft.key(cfg),
    "correction": lambda cfg, tmp: ecf.correction_key(cfg, 1),
    "ecf": lambda cfg, tmp: ecf.key(cfg),
    "vlqa": lambda cfg, tmp: vlqa.key(cfg),
    "eval": lambda cfg, tmp: evaluation.key(cfg, ["ep0", "ep1"], 100, None),
    "selection-rollouts": lambda cfg, tmp: selection.rollouts_key(cfg, weights(tmp), ["ep0", "ep1"], 100),
}
ALL = tuple(KEYS)
TRAINED = ("sft", "correction", "ecf", "eval")
ROLLED = "selection-rollouts"  # a candidate's held-out rollouts: its weights' digest holds what training drew
FROM_EPISODES = ("episodes", "encoder", "demos", *TRAINED, ROLLED)

# override -> the artifacts whose content it changes (and so whose key must change); every other
# artifact's key must stay (a key covers what changes the content, and nothing else).
CHANGES: dict[str, tuple[str, ...]] = {
    "seed=1": ALL,                                   # the seed (and every ${seed} of the nodes)
    "train_seed=1": TRAINED,                         # training's seed: the world's artifacts are reused
    "train_seed=0": (),                              # = seed: the keys of one-seed runs stay as they were
    "dataset.min_length=5.0": FROM_EPISODES,        # dataset options
    "dataset=rxr_style": FROM_EPISODES,
    "dataset.invalid=skip": FROM_EPISODES,
    "simulator.num_train_scenes=4": ALL,             # simulator options that change the scenes
    "simulator.forward_noise=0.1": ("eval", "vlqa", ROLLED),  # step noise: only runs that step with it
    "expert.goal_radius=0.4": ("episodes", "demos", *TRAINED, ROLLED),  # ground truth, demos, labels
    "encoder.hidden_size=64": ("encoder", "demos", *TRAINED, ROLLED),
    "collect.noise=0.1": ("demos", *TRAINED),
    "memory.k=4": (*TRAINED, ROLLED),                # memory options
    "memory=uniform": (*TRAINED, ROLLED),
    "policy.hidden=64": (*TRAINED, ROLLED),          # policy options
    "sft.inflection_weight=2.0": TRAINED,
    "trainer.max_epochs=3": TRAINED,
    "correction.tau=1.0": ("correction", "ecf", "eval"),
    "ecf.budget=10": ("correction", "ecf", "eval"),
    "ecf.mix.replay=0.1": ("ecf", "eval"),
    "ecf.lr_scale=0.5": ("ecf", "eval"),
    "ecf.vlqa_frames_per_scene=5": ("vlqa", "ecf", "eval"),
    "eval.split=val_seen": ("eval",),
    # how a run goes, not what it computes
    "eval.num_workers=1": (),
    "collect.num_workers=1": (),
    "ecf.num_workers=1": (),
    "sft.resume=false": (),
    "trainer.enable_progress_bar=false": (),
}


def cached_stages() -> set[str]:
    """Every stage folder the code keys by a config hash: ``artifact_path(root, "<stage>" | STAGE, key)``
    and ``<cache_dir> / "<stage>" / config_hash(key)`` (checkpoint folders of a build aside)."""
    stages: set[str] = set()
    for path in Path(decovln.__file__).parent.rglob("*.py"):
        text = path.read_text()
        module_stage = re.search(r'^STAGE = "([\w-]+)"', text, re.M)
        for literal, constant in re.findall(r'artifact_path\([^,]+,\s*(?:"([\w-]+)"|(STAGE))', text):
            if literal or module_stage:
                stages.add(literal or module_stage.group(1))
        stages.update(re.findall(r'cache_dir\s*/\s*"([\w-]+)"\s*/\s*config_hash', text))
    return {s for s in stages if not s.endswith("-checkpoints")}


def test_every_cached_artifact_has_a_key_test():
    assert cached_stages() == set(KEYS)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[Path, DictConfig]:
    tmp = tmp_path_factory.mktemp("keys")
    return tmp, compose_config(BASE, runs_dir=tmp)


def keys(cfg: DictConfig, tmp: Path) -> dict[str, str]:
    return {name: config_hash(fn(cfg, tmp)) for name, fn in KEYS.items()}


def with_override(cfg: DictConfig, tmp: Path, override: str) -> DictConfig:
    """``key.path=value`` set on a copy (interpolations such as ``${seed}`` follow); a group choice
    (``dataset=rxr_style``) is composed."""
    name, value = override.split("=", 1)
    if "." not in name and name != "seed":
        return compose_config([*BASE, override], runs_dir=tmp)
    out = copy.deepcopy(cfg)
    OmegaConf.update(out, name, yaml.safe_load(value), merge=False)
    return out


@pytest.mark.parametrize("override", list(CHANGES))
def test_an_option_changes_exactly_the_keys_of_the_artifacts_it_changes(base, override):
    tmp, cfg = base
    before, after = keys(cfg, tmp), keys(with_override(cfg, tmp, override), tmp)
    changed = {name for name in KEYS if after[name] != before[name]}
    assert changed == set(CHANGES[override])


def test_keys_hold_no_interpolation_text(base):
    tmp, cfg = base
    for name, fn in KEYS.items():
        assert "${" not in str(fn(cfg, tmp)), name


def test_ecf_lr_scale_1_keeps_the_keys_from_before_it_and_scales_both_rates(base):
    tmp, cfg = base
    without = copy.deepcopy(cfg)
    OmegaConf.set_struct(without, False)
    del without.ecf["lr_scale"]
    assert cfg.ecf.lr_scale == 1.0 and ecf.key(without) == ecf.key(cfg)
    scaled = ecf.optim(with_override(cfg, tmp, "ecf.lr_scale=0.1"))
    assert scaled["lr_lm"] == cfg.sft.optim.lr_lm * 0.1 and scaled["lr_vision"] == cfg.sft.optim.lr_vision * 0.1
    with pytest.raises(ValueError, match="ecf.lr_scale=0"):
        ecf.optim(with_override(cfg, tmp, "ecf.lr_scale=0"))


@pytest.mark.parametrize("option", ["history_dropout", "instruction_contrast"])
def test_a_training_option_enters_the_training_keys_only_when_set(tmp_path, option):
    """A ``training_options`` entry of ``vlm``: unset, the keys are those from before the option
    existed; set, every trained artifact's key changes, and the selection's rollouts (the weights'
    digest holds what training did) keep theirs."""
    cfg = compose_config([*BASE[:2], "policy=vlm", "memory=amr", "correction=trust_region"], runs_dir=tmp_path)
    without = copy.deepcopy(cfg)
    OmegaConf.set_struct(without, False)
    del without.policy[option]
    assert cfg.policy[option] == 0.0 and keys(without, tmp_path) == keys(cfg, tmp_path)
    before, after = keys(cfg, tmp_path), keys(with_override(cfg, tmp_path, f"policy.{option}=0.3"), tmp_path)
    assert {name for name in KEYS if after[name] != before[name]} == set(TRAINED)


@pytest.mark.parametrize("has_bf16, resolved", [(True, "bf16-mixed"), (False, "32-true")])
def test_precision_auto_enters_the_keys_as_the_precision_it_resolves_to(base, monkeypatch, has_bf16, resolved):
    """``trainer.precision: auto`` is bf16-mixed on a CPU with bf16 kernels and 32-true on one without:
    the training keys hold what it resolved to, so the two machines' weights never share a cache entry."""
    tmp, cfg = base
    monkeypatch.setattr(strategy, "cpu_has_bf16", lambda: has_bf16)
    cfg = with_override(cfg, tmp, "trainer.precision=auto")
    assert keys(cfg, tmp) == keys(with_override(cfg, tmp, f"trainer.precision={resolved}"), tmp)
    assert sft.key(cfg)["trainer"]["precision"] == resolved
    assert ecf.trainer(cfg)["precision"] == resolved

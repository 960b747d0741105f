"""The memory plan (``task=plan``, ``decovln.pipeline.training.plan``): the policy built on the meta device
from its config alone, per-GPU bytes under DDP and FSDP, and a training task on GPUs whose plan cannot
fit stopped at start-up, before any download."""

from __future__ import annotations

import pytest
import torch
from training_helpers import INSTRUCTIONS, TINY

from decovln.core.model_shape import ModelShape, Stack
from decovln.pipeline.config import resolved_dict
from decovln.pipeline.training.plan import memory_plan
from decovln.plugins.policies.vlm import VLMPolicy
from decovln.run import run_task
from tests.conftest import compose_config

# lmms-lab/LLaVA-Video-7B-Qwen2's parameters as the Hugging Face Hub gives them for its safetensors
# (https://huggingface.co/lmms-lab/LLaVA-Video-7B-Qwen2: 8.03 B, 8,030,348,832); the plan counts the same
# number today, and is held to the 2 % that another transformers version's module layout may move it.
PUBLISHED_7B = 8_030_348_832
PAPER_8_GPUS = ["scale=paper", "policy=llava_video_7b", "trainer.devices=8", "logger=none"]


def unique_parameters(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in {id(p): p for p in module.parameters()}.values())


@pytest.fixture(scope="module")
def paper_cfg():
    return compose_config(["task=plan", "trainer=fsdp", *PAPER_8_GPUS])


def test_the_7b_model_plans_from_its_config_alone_with_the_published_parameter_count(paper_cfg, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # no download: the architecture is written out in the package
    shape = VLMPolicy.model_shape(resolved_dict(paper_cfg.policy), int(paper_cfg.memory.k), 100)
    assert abs(shape.total - PUBLISHED_7B) / PUBLISHED_7B < 0.02
    assert 0.39e9 < shape.parts["vision tower"] < 0.41e9 and 7.5e9 < shape.parts["language model"] + shape.parts["lm head"] < 7.7e9
    visual = 8 * 14 ** 2 + 4 * 27 ** 2  # the per-decision prompt: K=8 memory frames pooled 2x2, 4 recent whole
    assert shape.sample_tokens >= visual + 512 and "8 memory frames x 196 + 4 recent x 729" in shape.sample


def test_the_paper_plan_needs_fsdp_on_eight_80_gb_gpus(tmp_path):
    out = run_task(compose_config(["task=plan", "trainer=fsdp", *PAPER_8_GPUS], runs_dir=tmp_path), tmp_path / "run")
    ddp, fsdp = out["plans"]["ddp"], out["plans"]["fsdp"]
    states = ddp["weights_gb"] + ddp["gradients_gb"] + ddp["optimizer_gb"]
    assert states == pytest.approx(16 * out["parameters"] / 1e9)  # fp32 master, grads and two AdamW moments
    assert out["configured"] == "fsdp" and fsdp["fits"] and not ddp["fits"]
    assert fsdp["weights_gb"] + fsdp["gradients_gb"] + fsdp["optimizer_gb"] < states / 4
    assert not (tmp_path / "cache").exists()


def test_ddp_at_paper_scale_stops_at_start_up_naming_fsdp(tmp_path):
    cfg = compose_config(["task=sft", "trainer=ddp", *PAPER_8_GPUS], runs_dir=tmp_path)
    with pytest.raises(ValueError, match=r"strategy ddp on 8 GPU\(s\) it needs .* trainer=fsdp fits"):
        run_task(cfg, tmp_path / "run")
    assert not (tmp_path / "cache").exists()  # nothing built, nothing downloaded


def test_a_tiny_plan_that_cannot_fit_names_what_would_help(tmp_path):
    cfg = compose_config(["task=sft", "scale=smoke", "logger=none", "trainer=fsdp", "trainer.devices=2",
                          "plan.gpu_memory_gb=0.001", "plan.reserve_gb=0"], runs_dir=tmp_path)
    with pytest.raises(ValueError, match="more GPUs .*trainer.accumulate_grad_batches"):
        run_task(cfg, tmp_path / "run")


def test_a_saved_policy_plans_its_exact_parameters_and_a_fresh_one_from_its_options(tmp_path):
    policy = VLMPolicy(corpus=INSTRUCTIONS, **TINY)
    policy.save(tmp_path)
    saved = VLMPolicy.model_shape({**TINY, "pretrained": str(tmp_path)}, 2, 10)
    fresh = VLMPolicy.model_shape(TINY, 2, 10)
    assert saved.total == unique_parameters(policy.model)
    assert saved.parts["vision tower"] == fresh.parts["vision tower"] == unique_parameters(policy.model.model.vision_tower)
    assert fresh.total >= saved.total  # a fresh vocabulary is planned at its largest
    with pytest.raises(ValueError, match="pretrained='nobody/nothing' has no config here without a download"):
        VLMPolicy.model_shape({**TINY, "pretrained": "nobody/nothing"}, 2, 10)


def test_the_plan_counts_states_per_strategy():
    shape = ModelShape(parts={"model": 1000}, vision=100, frozen=0, largest_unit=100, root=200, weight_bytes=4,
                       stacks=(Stack("lm", 2, 10, 8, 32),), logits=50, sample_tokens=10, sample="", packed=False)
    ddp = memory_plan(shape, "ddp", 4, "bf16-mixed", 2, False, False, None)
    fsdp = memory_plan(shape, "fsdp", 4, "bf16-mixed", 2, True, False, None)
    assert (ddp.weights, ddp.gradients, ddp.optimizer) == (4000, 4000, 8000)
    assert (fsdp.weights, fsdp.gradients, fsdp.optimizer) == (1000 + 400 * 2, 1000 + 300 * 2, 2000)
    assert ddp.activations == 2 * (8 * 50 + 10 * 2 * 32 * 2) and fsdp.activations == 2 * (8 * 50 + 10 * (2 * 8 + 32) * 2)
    frozen = memory_plan(shape, "ddp", 1, "32-true", 1, False, True, None)
    assert frozen.gradients == 900 * 4 and frozen.activations == 8 * 50 + 10 * 2 * 32 * 4  # a frozen tower: no grads

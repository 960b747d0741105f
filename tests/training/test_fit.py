"""SFT through Lightning on a tiny VLM: a step lowers the loss, overfitting, resume, frozen vision."""

from __future__ import annotations

import logging

import lightning as L
import pytest
import torch
from training_helpers import make_samples

from decovln.pipeline.loggers import CSVRunLogger
from decovln.pipeline.training.fit import fit
from decovln.pipeline.training.module import OptimConfig

TRAINER = dict(accelerator="cpu", devices=1, enable_progress_bar=False, enable_model_summary=False,
               log_every_n_steps=1)


@pytest.fixture(autouse=True)
def one_thread():
    """Two shared cores: one thread is faster and steadier for these tiny models."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_one_optimiser_step_lowers_the_loss(tiny_vlm, samples):
    policy = tiny_vlm()
    batch = policy.collate(samples)
    optimizer = torch.optim.AdamW(policy.parameter_groups(1e-3, 2.5e-4))
    policy.model.train()
    before, _ = policy.loss(batch)
    before.backward()
    optimizer.step()
    with torch.no_grad():
        after, _ = policy.loss(batch)
    assert after < before


def test_overfits_a_handful_of_samples_and_logs(tiny_vlm, tmp_path):
    policy = tiny_vlm(image_size=16)
    samples = make_samples(memory=1)
    logger = CSVRunLogger(str(tmp_path / "logs"), "sft")
    fit(policy, samples * 4, samples, {**TRAINER, "max_steps": 150, "check_val_every_n_epoch": 19},
        {"lr_lm": 5e-3, "lr_vision": 1.25e-3, "warmup_ratio": 0.1}, {"batch_size": 4, "augment": False},
        logger=logger, ckpt_dir=tmp_path / "ckpt", save_dir=tmp_path / "policy")
    with torch.no_grad():
        _, accuracy = policy.loss(policy.collate(samples))
    assert accuracy == 1.0
    metrics = (next((tmp_path / "logs").rglob("metrics.csv"))).read_text()
    assert "train/loss" in metrics and "val/chunk_accuracy" in metrics
    assert (tmp_path / "ckpt" / "last.ckpt").exists() and (tmp_path / "policy" / "model.safetensors").exists()


def test_resume_continues_from_the_last_checkpoint(tiny_vlm, samples, tmp_path):
    policy = tiny_vlm()
    run = dict(cfg_optim={"lr_lm": 1e-3}, cfg_data={"batch_size": 2}, ckpt_dir=tmp_path / "ckpt")
    fit(policy, samples, None, {**TRAINER, "max_steps": 2}, **run)
    trained = {k: v.clone() for k, v in policy.model.state_dict().items()}
    fresh = tiny_vlm()
    fit(fresh, samples, None, {**TRAINER, "max_steps": 2}, resume=True, **run)  # already done: loads only
    assert all(torch.equal(trained[k], v) for k, v in fresh.model.state_dict().items())
    fit(fresh, samples, None, {**TRAINER, "max_steps": 4}, resume=True, **run)
    ckpt = torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=True)
    assert ckpt["global_step"] == 4


def test_an_unreadable_last_checkpoint_is_set_aside_and_training_starts_over(tiny_vlm, samples, tmp_path, caplog):
    """Issue 31: a truncated last.ckpt failed every rerun until it was deleted by hand."""
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "last.ckpt").write_bytes(b"PK\x03\x04 cut short by a kill")
    with caplog.at_level(logging.WARNING):
        fit(tiny_vlm(), samples, None, {**TRAINER, "max_steps": 2}, {"lr_lm": 1e-3}, {"batch_size": 2},
            ckpt_dir=tmp_path / "ckpt", resume=True, resume_option="sft.resume")
    [aside] = (tmp_path / "ckpt").glob("last.ckpt.unreadable-*")
    assert aside.read_bytes() == b"PK\x03\x04 cut short by a kill"
    assert "last.ckpt: cannot be read" in caplog.text and "sft.resume=false" in caplog.text
    assert torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 2


def test_no_epoch_limit_trains_to_max_steps_under_the_lr_schedule(tiny_vlm, samples, tmp_path):
    """``max_epochs=-1`` with ``max_steps``: Lightning's "until max_steps" (it died with OverflowError
    in the schedule when max_steps was unset too; that case is refused at start-up, tests/core/test_catalogue)."""
    fit(tiny_vlm(), samples, None, {**TRAINER, "max_epochs": -1, "max_steps": 3}, {"lr_lm": 1e-3}, {"batch_size": 2},
        ckpt_dir=tmp_path / "ckpt")
    assert torch.load(tmp_path / "ckpt" / "last.ckpt", weights_only=True)["global_step"] == 3


def test_frozen_vision_tower_gets_no_updates(tiny_vlm, samples, tmp_path):
    policy = tiny_vlm()
    tower = policy.model.model.vision_tower
    vision = {k: v.clone() for k, v in tower.state_dict().items()}
    lm = policy.model.model.multi_modal_projector.linear_1.weight.clone()
    assert [g["name"] for g in policy.parameter_groups(1e-3, None)] == ["language"]
    fit(policy, samples, None, {**TRAINER, "max_steps": 2}, {"freeze_vision": True}, {"batch_size": 2},
        ckpt_dir=tmp_path / "ckpt")
    assert all(torch.equal(vision[k], v) for k, v in tower.state_dict().items())
    assert not torch.equal(lm, policy.model.model.multi_modal_projector.linear_1.weight)
    assert not any(p.requires_grad for p in tower.parameters())


def test_bad_options_are_named():
    with pytest.raises(ValueError, match="lr_lmm"):
        OptimConfig.from_mapping({"lr_lmm": 1.0})


def test_a_trainer_logs_no_cloud_logger_advertisement(caplog):
    with caplog.at_level(logging.INFO, logger="lightning.pytorch"):
        L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    assert "GPU available" in caplog.text  # Lightning's own messages still pass
    assert "litlogger" not in caplog.text

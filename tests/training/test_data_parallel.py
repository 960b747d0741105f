"""Data parallel on two CPU processes over gloo (``data_parallel.py`` spawns them once for the module):
two ranks with half a batch each step as one process on the whole batch (DDP, and FSDP2 with
activation checkpointing and a resume from its sharded checkpoint), each sample is read once an
epoch across the ranks, the smoke SFT (packed and per-decision) and ECF build every cache entry once,
on rank 0, and an evaluation shards its episodes over the ranks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from data_parallel import fit_job, fit_samples, run_ranks, tiny_policy

from decovln.core.atomic import TMP_INFIX
from decovln.core.entries import COMPLETE_MARKER, is_complete, mismatch

pytestmark = pytest.mark.slow  # two gloo ranks spawned for the module

FITS = {
    "ddp_packed": dict(packing=True, strategy="ddp"),
    "ddp_decision": dict(packing=False, strategy="ddp"),
    "fsdp_packed": dict(packing=True, strategy="fsdp", activation_checkpointing=True, resume=True),
}
FSDP_BF16 = dict(packing=True, strategy="fsdp", precision="bf16-mixed", activation_checkpointing=True, save=True)
COUNT, HALF = 8, 2  # samples per epoch; per-rank batch (the one-process reference takes 2 x HALF)
CPU = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2", "trainer.precision=32-true",
       "dataset.num_episodes.train=4", "encoder.pretrain.epochs=1", "ecf.budget=8", "ecf.round_episodes=1",
       "ecf.max_pairs_per_episode=8", "eval.step_limit_factor=1.0", "eval.maps=0", "eval.num_workers=1",
       "collect.num_workers=1", "ecf.num_workers=1"]  # smaller than smoke: seconds a stage
STAGES = {
    "sft_packed": (["task=sft"], {"sft"}),
    "sft_decision": (["task=sft", "policy.packing=false", "sft.sample_stride=8"], {"sft"}),
    "ecf": (["task=ecf", "correction=trust_region"], {"correction", "ecf"}),
    "eval": (["task=eval", "correction=trust_region"], {"eval"}),
}


@pytest.fixture(scope="module")
def ranks(tmp_path_factory) -> tuple[Path, list[dict]]:
    runs = tmp_path_factory.mktemp("ranks")
    jobs = [("fit", name, {**options, "count": COUNT, "batch_size": HALF}) for name, options in FITS.items()]
    jobs.append(("fit", "fsdp_bf16", {**FSDP_BF16, "count": COUNT, "batch_size": HALF}))
    jobs += [("stage", name, [*overrides, *CPU]) for name, (overrides, _) in STAGES.items()]
    return runs, run_ranks(runs, jobs)


@pytest.mark.parametrize("name", FITS)
def test_two_ranks_with_half_the_batch_step_as_one_with_all_of_it(ranks, name):
    runs, out = ranks
    torch.set_num_threads(1)
    fit_job(runs, name, {**FITS[name], "count": COUNT}, devices=1, batch_size=2 * HALF)
    one, two = torch.load(runs / f"{name}-1.pt"), torch.load(runs / f"{name}-2.pt")
    start = tiny_policy(FITS[name]["packing"]).model.state_dict()
    assert one.keys() == two.keys() == start.keys()
    assert max(float((one[k] - two[k]).abs().max()) for k in one) < 1e-5
    assert max(float((one[k] - start[k]).abs().max()) for k in one) > 1e-4  # the steps moved the weights
    shares = [set(r[name]["seen"]) for r in out]
    assert [len(r[name]["seen"]) for r in out] == [COUNT // 2] * 2 and sorted(shares[0] | shares[1]) == list(range(COUNT))


def test_fsdp_resumes_from_its_sharded_checkpoint(ranks):
    runs, out = ranks
    assert [r["fsdp_packed"]["resumed_reads"] for r in out] == [COUNT // 2] * 2  # only the second epoch ran
    last = runs / "ckpt-fsdp_packed-2" / "last.ckpt"
    assert last.is_dir() and (last / "meta.pt").is_file() and len(list(last.glob("*.distcp"))) == 2


def test_fsdp_in_bf16_mixed_saves_weights_the_policy_loads(ranks):
    from decovln.plugins.policies.vlm import VLMPolicy

    runs, _ = ranks
    policy = VLMPolicy.load(runs / "policy-fsdp_bf16", device="cpu")
    loss, _ = policy.loss(policy.collate(fit_samples(True, 2)))
    assert torch.isfinite(loss)
    start, loaded = tiny_policy(True).model.state_dict(), policy.model.state_dict()
    assert loaded.keys() == start.keys() and max(float((loaded[k] - start[k]).abs().max()) for k in start) > 1e-4


@pytest.mark.parametrize("name", [n for n in STAGES if n != "eval"])
def test_stages_build_each_cache_entry_once_on_rank_0(ranks, name):
    runs, (zero, one) = ranks
    built = zero[name]["ledger"]["built"]
    assert STAGES[name][1] <= {entry.split("/")[0] for entry in built}  # (the first also builds what it needs)
    assert one[name]["ledger"]["built"] == {}  # rank 1 joined the training and waited for the entries
    assert zero[name]["result"]["path"] == one[name]["result"]["path"]
    for entry in built:
        folder = runs / "cache" / entry
        files = json.loads((folder / COMPLETE_MARKER).read_text())["files"]
        assert is_complete(folder) and files and mismatch(folder, files) is None, entry
    assert not [p for p in (runs / "cache").rglob("*") if TMP_INFIX in p.name or p.suffix == ".lock"]


def test_evaluation_shards_its_episodes_over_the_ranks(ranks):
    _, (zero, one) = ranks
    assert one["eval"]["result"]["shard"].endswith("shard-1-of-2.jsonl")
    folder = Path(zero["eval"]["result"]["folder"])
    shards = [[json.loads(line)["episode_id"] for line in (folder / f"shard-{i}-of-2.jsonl").read_text().splitlines()]
              for i in range(2)]
    ids = [r["episode_id"] for r in zero["eval"]["result"]["records"]]
    assert all(shards) and not set(shards[0]) & set(shards[1])
    assert len(ids) == len(set(ids)) == 4 and sorted(ids) == sorted(shards[0] + shards[1])
    assert set(zero["eval"]["ledger"]["built"]) == set(one["eval"]["ledger"]["built"])  # each rank its own shard

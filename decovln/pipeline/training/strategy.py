"""The Lightning strategy of a fit, from the ``trainer`` group.

``strategy: ddp`` (and Lightning's other strategy names) pass through: every process holds the
whole model, its gradients and its AdamW state. ``strategy: fsdp`` shards all three over the
processes with FSDP2 (torch's ``fully_shard``) through Lightning's ``ModelParallelStrategy`` with
every process in one data-parallel group: each of the policy's ``shard_units()`` (its transformer
layers) is one unit, gathered only for its own forward and backward, and the rest of the model is
the root unit. Lightning's own ``strategy="fsdp"`` is FSDP1, which torch runs on CUDA only; FSDP2
runs over gloo on CPU as well, so the sharded path is the same on a laptop and on eight GPUs.
Under ``fsdp`` Lightning's training checkpoints are sharded (a folder per checkpoint, a file per
rank); the trained weights are gathered once to rank 0 (``decovln.pipeline.training.fit``).

``activation_checkpointing: true`` recomputes each layer's activations in the backward pass instead
of keeping them (``TrainablePolicy.checkpoint_activations``), under any strategy. With a
``*-mixed`` precision the weights train in float32 (the master copy) whatever the policy's
``dtype``; under ``fsdp`` its units compute in the 16-bit type (FSDP2's mixed-precision policy).
``precision: auto`` (an option; the default is ``32-true``) is ``bf16-mixed`` where the fit's device
has bfloat16 matmul kernels (a CUDA GPU with bf16; a CPU with AVX512-BF16 or AMX, where a bf16 matmul
runs at about 4.2x fp32's rate) and ``32-true`` elsewhere; ``trainer_options`` resolves it, so cache
keys, Lightning and ``job.json`` all see the precision that ran.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from omegaconf import DictConfig

from decovln.pipeline.config import resolved_dict

SHARDED = "fsdp"
OWN_OPTIONS = ("activation_checkpointing",)
COMPUTE_DTYPES = {"bf16-mixed": torch.bfloat16, "16-mixed": torch.float16}
AUTO = "auto"


def trainer_options(cfg_trainer: Mapping[str, Any] | DictConfig) -> dict[str, Any]:
    """The ``trainer`` group as a plain dict, ``precision: auto`` resolved (``resolve_precision``)."""
    options = resolved_dict(cfg_trainer)
    return {**options, "precision": resolve_precision(options)}


def resolve_precision(options: Mapping[str, Any]) -> str:
    """``options["precision"]`` as Lightning takes it: ``auto`` is ``bf16-mixed`` where the fit's
    accelerator computes bfloat16 natively, else ``32-true``; any other value passes through."""
    precision = str(options.get("precision", "32-true"))
    if precision != AUTO:
        return precision
    if uses_gpus(options):
        return "bf16-mixed" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "32-true"
    return "bf16-mixed" if cpu_has_bf16() else "32-true"


def uses_gpus(options: Mapping[str, Any]) -> bool:
    """Whether the trainer group trains on GPUs (``accelerator: gpu | cuda``, or ``auto`` where CUDA is)."""
    accelerator = str(options.get("accelerator", "auto"))
    return accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available())


def cpu_has_bf16() -> bool:
    """Whether this CPU has native bfloat16 matmul kernels (oneDNN: AVX512-BF16 or AMX)."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def is_sharded(options: Mapping[str, Any]) -> bool:
    return options.get("strategy") == SHARDED


def is_mixed(options: Mapping[str, Any]) -> bool:
    """Whether the precision keeps float32 master weights (``bf16-mixed``, ``16-mixed``)."""
    return str(options.get("precision", "32-true")) in COMPUTE_DTYPES


def devices_per_node(options: Mapping[str, Any]) -> int:
    """The processes per node that ``trainer.devices`` asks for: a count, a list of device ids, or
    ``-1`` / ``"auto"`` (every GPU this machine has, for a GPU accelerator; one CPU process)."""
    devices = options.get("devices", 1)
    if isinstance(devices, Sequence) and not isinstance(devices, str):
        return len(devices)
    text = str(devices).strip()
    if "," in text:
        return len([d for d in text.split(",") if d.strip()])
    if text in ("-1", "auto"):
        return torch.cuda.device_count() if uses_gpus(options) else 1
    if not text.isdigit():
        raise ValueError(f"trainer.devices={devices!r}: expected a count, a list of device ids, -1 or auto")
    return int(text)


def data_parallel_size(options: Mapping[str, Any]) -> int:
    """How many processes the fit runs on: devices per node times ``num_nodes``."""
    return devices_per_node(options) * int(options.get("num_nodes", 1) or 1)


def lightning_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The ``lightning.Trainer`` keyword arguments of the trainer group: our own options removed,
    ``strategy: fsdp`` as a ``ModelParallelStrategy`` over every process, and the samplers left to
    ``decovln.pipeline.training.data`` (each sample once an epoch across the ranks)."""
    out = {k: v for k, v in options.items() if k not in OWN_OPTIONS}
    if is_sharded(out):
        from lightning.pytorch.strategies import ModelParallelStrategy

        out["strategy"] = ModelParallelStrategy(data_parallel_size=data_parallel_size(out), tensor_parallel_size=1)
    return {**out, "use_distributed_sampler": False}


def shard(module: torch.nn.Module, units: Sequence[torch.nn.Module], mesh, precision: str) -> None:
    """FSDP2 over ``mesh``: each of ``units`` is one unit, then ``module`` is the root holding the
    rest; under a ``*-mixed`` precision the units gather and compute in its 16-bit type and reduce
    gradients in float32."""
    from torch.distributed.fsdp import MixedPrecisionPolicy, fully_shard

    compute = COMPUTE_DTYPES.get(precision)
    mixed = MixedPrecisionPolicy(param_dtype=compute, reduce_dtype=torch.float32) if compute else MixedPrecisionPolicy()
    for unit in units:
        fully_shard(unit, mesh=mesh, mp_policy=mixed)
    fully_shard(module, mesh=mesh, mp_policy=mixed)


def full_state_dict(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The whole weights of a sharded ``model`` on rank 0's CPU (empty on the other ranks); every
    rank must call it."""
    from torch.distributed.checkpoint.state_dict import StateDictOptions, get_model_state_dict

    return get_model_state_dict(model, options=StateDictOptions(full_state_dict=True, cpu_offload=True))

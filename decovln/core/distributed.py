"""The processes of a data-parallel job: this process's rank and how many there are.

A job runs on N processes when Lightning re-runs the command once per device (``trainer=ddp`` or
``trainer=fsdp`` with ``trainer.devices=N``), when torchrun starts them, or when SLURM starts one task
per GPU (``hydra/launcher=slurm``). Every process runs the same stage: rank 0 builds the cache
entries and writes the job's outputs, the others join its training (``decovln.pipeline.cache.build_once``)
and evaluate their share of the episodes (``decovln.pipeline.graph.eval``).

Once a fit has joined the processes into a torch process group, the group answers: Lightning's own
launcher removes ``WORLD_SIZE`` from the environment when a fit ends, though the job goes on (its
evaluation, the next fit) on the same processes.
"""

from __future__ import annotations

import os
import sys

RANK_VARIABLES = ("RANK", "LOCAL_RANK", "SLURM_PROCID")
LOCAL_RANK_VARIABLES = ("LOCAL_RANK", "SLURM_LOCALID")
WORLD_VARIABLES = ("WORLD_SIZE", "SLURM_NTASKS")


def _first_int(names: tuple[str, ...], default: int) -> int:
    for name in names:
        if os.environ.get(name, "").isdigit():
            return int(os.environ[name])
    return default


def _group():
    """``torch.distributed`` when this process is in an initialised process group, else ``None``
    (never imports torch: without it there is no group)."""
    torch = sys.modules.get("torch")
    if torch is None or not torch.distributed.is_available() or not torch.distributed.is_initialized():
        return None
    return torch.distributed


def rank() -> int:
    """This process's rank in a distributed job (its process group's, else ``RANK``, ``LOCAL_RANK`` or
    ``SLURM_PROCID``); 0 outside one."""
    group = _group()
    return group.get_rank() if group is not None else _first_int(RANK_VARIABLES, 0)


def world_size() -> int:
    """How many processes the job has (its process group's, else ``WORLD_SIZE`` or ``SLURM_NTASKS``);
    1 outside a distributed job."""
    group = _group()
    return group.get_world_size() if group is not None else max(1, _first_int(WORLD_VARIABLES, 1))


def local_rank() -> int:
    """This process's rank on its node (``LOCAL_RANK`` or ``SLURM_LOCALID``): the GPU it takes."""
    return _first_int(LOCAL_RANK_VARIABLES, 0)

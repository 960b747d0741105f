"""Training data: any torch ``Dataset`` of ``TrainingSample``s, augmented (train only) and batched
by the policy's ``collate``.

The train batches hold ``(index, augmentation seed, loss scale)`` keys drawn from ``(seed, epoch)``,
so a seed fixes the order and the augmentations of every epoch, with or without worker processes
and whatever the number of processes: ``N`` data-parallel ranks share each batch of ``batch_size x N``
samples, so every sample is seen once an epoch across them (Lightning's distributed sampler would
repeat samples to even out the ranks; it is turned off, ``decovln.pipeline.training.strategy``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from decovln.core.types import EpisodeSequence, TrainingSample
from decovln.pipeline.training.augment import PaperAugmentation


class AugmentedSamples(Dataset):
    """Wraps a sample dataset; an ``(index, seed)`` key gives the sample with its frames augmented
    (samples that carry cached frame features are returned as they are)."""

    def __init__(self, samples: Dataset, augment: Callable[..., torch.Tensor] | None) -> None:
        self.samples, self.augment = samples, augment

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key: int | tuple[int, int] | tuple[int, int, float]) -> TrainingSample | tuple[TrainingSample, float]:
        """An index gives the sample as recorded; ``(index, seed)`` it augmented with ``seed``;
        ``(index, seed, loss scale)`` that and the scale (``SeededEpochSampler``'s keys)."""
        if isinstance(key, tuple) and len(key) == 3:
            return self[key[:2]], key[2]
        index, seed = key if isinstance(key, tuple) else (key, None)
        sample = self.samples[index]
        if isinstance(sample, EpisodeSequence):
            if self.augment is None or seed is None or sample.features is not None:
                return sample
            return dataclasses.replace(sample, rgb=self.augment(sample.rgb, torch.Generator().manual_seed(seed)).numpy())
        if self.augment is None or seed is None or sample.recent_features is not None:
            return sample  # cached features were computed from the frames as recorded
        g = torch.Generator().manual_seed(seed)
        memory = self.augment(sample.memory_rgb, g).numpy()
        recent = self.augment(sample.recent_rgb, g).numpy()
        return dataclasses.replace(sample, memory_rgb=memory, recent_rgb=recent)


class SeededEpochSampler(Sampler):
    """Batches of ``(index, augmentation seed, loss scale)`` keys, a fresh shuffled draw each epoch
    from ``(seed, epoch)``, for rank ``rank`` of ``world`` processes.

    The epoch's order is cut into steps of ``batch_size x world`` samples (the last one may be
    shorter), and each step into ``world`` contiguous shares of at most ``batch_size``: rank ``r``
    takes share ``r``, so the ranks together see every sample once and step as one process would on
    each whole step (``PolicyModule`` normalises the loss over all of them); one process gets the
    batches it always had. A rank whose share of a short last step is empty takes that step's first
    sample at loss scale 0, since every rank must step.
    """

    def __init__(self, size: int, seed: int, batch_size: int, shuffle: bool = True, rank: int = 0, world: int = 1) -> None:
        if not 0 <= rank < world:
            raise ValueError(f"sampler: rank {rank} of {world} processes")
        self.size, self.seed, self.batch_size, self.shuffle, self.epoch = size, seed, batch_size, shuffle, 0
        self.rank, self.world = rank, world

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return math.ceil(self.size / (self.batch_size * self.world))

    def __iter__(self) -> Iterator[list[tuple[int, int, float]]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        self.epoch += 1
        order = rng.permutation(self.size) if self.shuffle else np.arange(self.size)
        seeds = rng.integers(0, 2**62, size=self.size)
        step = self.batch_size * self.world
        batches = []
        for start in range(0, self.size, step):
            share = np.array_split(order[start: start + step], self.world)[self.rank]
            keys, scale = (share, 1.0) if len(share) else (order[start: start + 1], 0.0)
            batches.append([(int(i), int(seeds[i]), scale) for i in keys])
        return iter(batches)


class ScaledBatch:
    """The DataLoader's collate of keyed samples: ``(policy batch, loss scale)``."""

    def __init__(self, collate: Callable[[Sequence[TrainingSample]], dict[str, Any]]) -> None:
        self.collate = collate

    def __call__(self, items: Sequence[tuple[TrainingSample, float]]) -> tuple[dict[str, Any], torch.Tensor]:
        return self.collate([s for s, _ in items]), torch.tensor(items[0][1])


class PolicyDataModule(L.LightningDataModule):
    def __init__(
        self,
        train: Dataset,
        val: Dataset | None,
        collate: Callable[[Sequence[TrainingSample]], dict[str, Any]],
        batch_size: int = 8,
        num_workers: int = 0,
        augment: bool = True,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if len(train) == 0:
            raise ValueError("training data: the train dataset is empty")
        self.train = AugmentedSamples(train, PaperAugmentation() if augment else None)
        self.val, self.collate = val, collate
        self.batch_size, self.num_workers, self.seed = batch_size, num_workers, seed

    def train_dataloader(self) -> DataLoader:
        """This rank's batches (``SeededEpochSampler``), each with its loss scale."""
        parallel = getattr(self.trainer.strategy, "distributed_sampler_kwargs", None) if self.trainer is not None else None
        rank, world = (parallel["rank"], parallel["num_replicas"]) if parallel else (0, 1)
        sampler = SeededEpochSampler(len(self.train), self.seed, self.batch_size, rank=rank, world=world)
        return DataLoader(self.train, batch_sampler=sampler, collate_fn=ScaledBatch(self.collate),
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0)

    def val_dataloader(self) -> DataLoader | list:
        """The whole validation set on every rank (its metrics are the mean over the ranks)."""
        if self.val is None or len(self.val) == 0:
            return []
        return DataLoader(self.val, batch_size=self.batch_size, collate_fn=self.collate,
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0)

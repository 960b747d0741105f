"""Training data: any torch ``Dataset`` of ``TrainingSample``s, augmented (train only) and batched
by the policy's ``collate``.

The train sampler yields ``(index, augmentation seed)`` pairs drawn from ``(seed, epoch)``, so a
seed fixes the order and the augmentations of every epoch, with or without worker processes.
Lightning calls ``set_epoch``; under DDP it wraps the sampler and each pass advances the epoch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from decovln.core.training.augment import PaperAugmentation
from decovln.core.types import EpisodeSequence, TrainingSample


class AugmentedSamples(Dataset):
    """Wraps a sample dataset; an ``(index, seed)`` key gives the sample with its frames augmented
    (samples that carry cached frame features are returned as they are)."""

    def __init__(self, samples: Dataset, augment: Callable[..., torch.Tensor] | None) -> None:
        self.samples, self.augment = samples, augment

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key: int | tuple[int, int]) -> TrainingSample:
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
    """Shuffled ``(index, augmentation seed)`` pairs, a fresh draw each epoch from ``(seed, epoch)``."""

    def __init__(self, size: int, seed: int, shuffle: bool = True) -> None:
        self.size, self.seed, self.shuffle, self.epoch = size, seed, shuffle, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.size

    def __iter__(self) -> Iterator[tuple[int, int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        self.epoch += 1
        order = rng.permutation(self.size) if self.shuffle else np.arange(self.size)
        seeds = rng.integers(0, 2**62, size=self.size)
        return iter([(int(i), int(seeds[i])) for i in order])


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

    def _loader(self, dataset: Dataset, sampler: Sampler | None) -> DataLoader:
        return DataLoader(
            dataset, batch_size=self.batch_size, sampler=sampler, collate_fn=self.collate,
            num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train, SeededEpochSampler(len(self.train), self.seed))

    def val_dataloader(self) -> DataLoader | list:
        if self.val is None or len(self.val) == 0:
            return []
        return self._loader(self.val, None)

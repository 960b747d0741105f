"""The paper's augmentations: seeded, uint8 in and out, each op does what its name says, train only."""

from __future__ import annotations

import numpy as np
import torch

from decovln.pipeline.training.augment import PaperAugmentation, autocontrast, posterize, random_mask
from decovln.pipeline.training.data import AugmentedSamples, PolicyDataModule, SeededEpochSampler


def frames(seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).integers(30, 200, (6, 32, 32, 3), dtype=np.uint8))


def test_seeded_and_shape_preserving():
    aug, x = PaperAugmentation(), frames()
    a = aug(x, torch.Generator().manual_seed(1))
    b = aug(x, torch.Generator().manual_seed(1))
    c = aug(x, torch.Generator().manual_seed(2))
    assert a.dtype == torch.uint8 and a.shape == x.shape
    assert torch.equal(a, b) and not torch.equal(a, c) and not torch.equal(a, x)
    assert aug(x[:0], torch.Generator()).shape == (0, 32, 32, 3)


def test_operations():
    x = frames().permute(0, 3, 1, 2)[0].float()
    assert (posterize(x, 4).to(torch.uint8) & 0x0F).sum() == 0
    stretched = autocontrast(x)
    assert stretched.amin(dim=(1, 2)).eq(0).all() and stretched.amax(dim=(1, 2)).eq(255).all()
    masked = random_mask(x + 1, torch.Generator().manual_seed(0))
    assert 0.02 <= (masked == 0).all(0).float().mean() <= 0.34
    always = PaperAugmentation(p_brightness=1, p_saturation=0, p_posterize=0, p_sharpness=0, p_autocontrast=0,
                               p_blur=0, p_mask=0)
    ratio = always(frames(), torch.Generator().manual_seed(0)).float().mean() / frames().float().mean()
    assert 0.79 < ratio < 1.21 and abs(ratio - 1) > 1e-3


def test_augmentation_is_on_in_training_only(samples):
    module = PolicyDataModule(samples, samples, collate=list, batch_size=4, seed=3)
    train, scale = next(iter(module.train_dataloader()))
    assert scale == 1.0
    val = next(iter(module.val_dataloader()))
    by_id = {s.episode_id: s for s in samples}
    assert any(not np.array_equal(s.recent_rgb, by_id[s.episode_id].recent_rgb) for s in train)
    assert all(np.array_equal(s.recent_rgb, by_id[s.episode_id].recent_rgb) for s in val)
    assert AugmentedSamples(samples, None)[(0, 5)] is samples[0]


def test_sampler_is_seeded_per_epoch():
    a, b = SeededEpochSampler(10, seed=0, batch_size=3), SeededEpochSampler(10, seed=0, batch_size=3)
    first, second = list(a), list(a)
    assert first == list(b) and first != second
    assert [len(batch) for batch in first] == [3, 3, 3, 1] == [len(batch) for batch in second]
    assert sorted(i for batch in first for i, _, _ in batch) == list(range(10))
    b.set_epoch(1)
    assert list(b) == second


def test_ranks_share_each_step_and_see_every_sample_once_an_epoch():
    """Two ranks of batch 2 take, step by step, the halves of one rank's batches of 4 (same order and
    augmentation seeds); the short last step's empty share is a stand-in at loss scale 0."""
    one = list(SeededEpochSampler(9, seed=4, batch_size=4))
    ranks = [list(SeededEpochSampler(9, seed=4, batch_size=2, rank=r, world=2)) for r in range(2)]
    assert len(ranks[0]) == len(ranks[1]) == len(one) == 3
    for whole, *shares in zip(one, *ranks):
        kept = [key for share in shares for key in share if key[2] == 1.0]
        assert kept == whole
    seen = [i for share in ranks for batch in share for i, _, scale in batch if scale]
    assert sorted(seen) == list(range(9))
    assert ranks[1][-1] == [(*ranks[0][-1][0][:2], 0.0)]

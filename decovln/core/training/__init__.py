"""Policy training, generic over ``TrainablePolicy``: augmentations, data, Lightning module, ``fit``."""

from decovln.core.training.augment import PaperAugmentation
from decovln.core.training.data import AugmentedSamples, PolicyDataModule, SeededEpochSampler
from decovln.core.training.fit import fit, score_samples
from decovln.core.training.module import OptimConfig, PolicyModule

__all__ = [
    "AugmentedSamples", "OptimConfig", "PaperAugmentation", "PolicyDataModule", "PolicyModule",
    "SeededEpochSampler", "fit", "score_samples",
]

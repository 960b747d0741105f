"""Fixtures over ``training_helpers``."""

from __future__ import annotations

import pytest
from training_helpers import INSTRUCTIONS, TINY, make_samples

from decovln.core.types import TrainingSample


@pytest.fixture
def samples() -> list[TrainingSample]:
    return make_samples()


@pytest.fixture
def tiny_vlm():
    from decovln.plugins.policies.vlm import VLMPolicy

    def build(**options):
        return VLMPolicy(corpus=INSTRUCTIONS, **{**TINY, **options})

    return build

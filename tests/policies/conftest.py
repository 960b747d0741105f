"""Fixtures over ``policy_helpers``."""

from __future__ import annotations

import pytest
from policy_helpers import INSTRUCTIONS, TINY


@pytest.fixture(scope="module")
def policy():
    from decovln.plugins.policies.vlm import VLMPolicy

    return VLMPolicy(corpus=INSTRUCTIONS, **TINY)

"""The plugin contract suite (``decovln.testing``) over every ``conf/<family>/*.yaml`` of every family."""

from __future__ import annotations

import pytest

from decovln.core.interfaces import FAMILIES
from decovln.testing import check_behaviour, check_config, compose_plugin, yaml_options
from tests.conftest import CONF_DIR

CONFIGS = [(group, option) for group in sorted(FAMILIES) for option in yaml_options(CONF_DIR, group)]
BEHAVIOUR = ("memory", "policy", "simulator", "correction")
# Built from a hub checkpoint of several GB (conf/policy/llava_video_7b.yaml): config contract only.
NEEDS_DOWNLOAD = {("policy", "llava_video_7b")}


@pytest.mark.parametrize(("group", "option"), CONFIGS, ids=[f"{g}={o}" for g, o in CONFIGS])
def test_config_contract(group: str, option: str) -> None:
    check_config(group, option, CONF_DIR / group / f"{option}.yaml")


BEHAVIOURS = [(g, o) for g, o in CONFIGS if g in BEHAVIOUR and (g, o) not in NEEDS_DOWNLOAD]


@pytest.mark.parametrize(("group", "option"), BEHAVIOURS, ids=[f"{g}={o}" for g, o in BEHAVIOURS])
def test_behaviour_contract(group: str, option: str) -> None:
    overrides = ["memory=uniform"] if group == "correction" else []  # a memory that needs no encoder
    check_behaviour(group, compose_plugin(group, option, overrides=overrides))


def test_every_family_has_configs() -> None:
    assert {g for g, _ in CONFIGS} == set(FAMILIES)

"""Packaged pretrained policy bases: ``policy.pretrained=base:<name>`` loads ``decovln/bases/<name>``.

A base is the SFT artifact of a recipe (``task=pretrain_policy``), stored in the package in its
cache form: the files, and the completion marker (``_complete.json``) holding the recipe's SFT key
and each file's size and SHA-256, so a damaged or hand-edited base is refused by name. ``base.json``
beside it says how it was built (recipe, scale, command) and what it scored on held-out houses.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from decovln.core.entries import COMPLETE_MARKER, config_hash, is_complete

BASE_PREFIX = "base:"
BASES_DIR = Path(__file__).resolve().parent.parent / "bases"
BASE_INFO = "base.json"


def base_name(pretrained: str | None) -> str | None:
    """``"base:<name>"`` -> ``<name>``; anything else (a folder, a hub name, None) -> None."""
    if isinstance(pretrained, str) and pretrained.startswith(BASE_PREFIX):
        return pretrained[len(BASE_PREFIX):]
    return None


def available_bases() -> list[str]:
    return sorted(p.name for p in BASES_DIR.iterdir() if (p / COMPLETE_MARKER).is_file()) if BASES_DIR.is_dir() else []


def base_path(name: str) -> Path:
    """The folder of the packaged base ``name``, checked against its marker."""
    path = BASES_DIR / name
    if not (path / COMPLETE_MARKER).is_file():
        valid = ", ".join(f"{BASE_PREFIX}{b}" for b in available_bases()) or "none is packaged"
        raise ValueError(f"policy.pretrained={BASE_PREFIX}{name}: no such base in {BASES_DIR}; valid: {valid} "
                         "(python -m decovln task=pretrain_policy builds one)")
    if not is_complete(path):
        raise ValueError(f"policy.pretrained={BASE_PREFIX}{name}: the files in {path} do not match their "
                         f"{COMPLETE_MARKER} (damaged or edited); rebuild it with python -m decovln task=pretrain_policy")
    return path


def resolve_pretrained(pretrained: str | None) -> str | None:
    """A packaged base's folder for ``base:<name>``; other values unchanged."""
    name = base_name(pretrained)
    return pretrained if name is None else str(base_path(name))


def base_key(name: str) -> dict[str, Any]:
    """The SFT key the base was trained under (its marker's)."""
    return json.loads((base_path(name) / COMPLETE_MARKER).read_text())["key"]


def base_fingerprint(pretrained: str | None) -> str | None:
    """What a config that starts from ``pretrained`` must hash: the base's own key (None when no base)."""
    name = base_name(pretrained)
    return None if name is None else config_hash(base_key(name))


def base_info(name: str) -> dict[str, Any]:
    return json.loads((base_path(name) / BASE_INFO).read_text())

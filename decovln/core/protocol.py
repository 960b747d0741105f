"""Development and test worlds: the one place that says which seeds a choice may look at.

A world is a ``seed``: it draws the houses (``r2r_style`` and ``rxr_style`` of one seed share them),
the episodes, the demos and every trained weight. On a *development* world anything may look at the
results: recipes are tuned there, the learning bench and every tuning tool run there. A *test* world
is scored once, with a frozen recipe, and a table that is evidence reports test worlds only; a
choice made after seeing a test world's results turns it into a development world, and it is then
added to ``DEVELOPMENT_WORLDS`` here (with the date and the choice in ``docs/protocol.md``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

DEVELOPMENT_WORLDS: frozenset[int] = frozenset({1000})
"""Development worlds outside the reserved range: 1000 is the world the packaged bases train on."""
FIRST_TEST_WORLD = 100
"""Every seed below this one is a development world (0, 1 and 2 carry the tuning of every recipe up
to 2026-12-25); test worlds are the seeds from here on, outside ``DEVELOPMENT_WORLDS``."""
FORCE_FLAG = "--force-test-world"


def is_development(seed: int) -> bool:
    return int(seed) < FIRST_TEST_WORLD or int(seed) in DEVELOPMENT_WORLDS


def development_seeds(seeds: Iterable[int]) -> list[int]:
    """The development worlds among ``seeds``, sorted and without repeats."""
    return sorted({int(s) for s in seeds if is_development(s)})


def seed_of(overrides: Sequence[str], default: int = 0) -> int:
    """The world ``seed=`` of a list of Hydra overrides (the config's default seed, 0, without one)."""
    for text in overrides:
        key, _, value = text.partition("=")
        if key.lstrip("+~") == "seed":
            try:
                return int(value)
            except ValueError:
                raise ValueError(f"override {text!r}: seed must be an integer") from None
    return default


def check_tuning_world(seed: int, tool: str, force: bool = False) -> None:
    """A tuning tool (one whose output informs a choice) refuses a test world unless ``force``d."""
    if not is_development(seed) and not force:
        raise SystemExit(
            f"{tool}: seed={seed} is a test world (seeds >= {FIRST_TEST_WORLD} other than "
            f"{sorted(DEVELOPMENT_WORLDS)}, decovln/core/protocol.py): tuning tools run on development worlds "
            f"(seed < {FIRST_TEST_WORLD}). Pass {FORCE_FLAG} to score it anyway, and then declare it a "
            "development world in decovln/core/protocol.py and docs/protocol.md"
        )

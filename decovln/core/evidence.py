"""The statistics behind a verdict: what a difference between two rows shows about the methods.

A claim ("AMR beats uniform sampling on SR") is about a method, so it generalises over what a
repeat of the experiment draws anew: the world (a ``seed``: its houses, episodes, demos and every
trained weight) and training (``train_seed``). A repeat's paired difference ``Δ_r`` (the mean over
its episodes of ``other − baseline``, paired by episode id) therefore varies with the world and the
training as well as with the episodes, and the interval of the mean ``Δ`` is the Student-t interval
over the per-repeat ``Δ_r`` (df = repeats − 1). It is analytic (no resampling, so no random seed
moves a verdict) and, with houses drawn anew in every world, covers worlds → houses → episodes: its
coverage is checked by ``simulate_coverage`` (``tests/metrics/test_evidence.py``).

Beside the interval:

* the *episode-only* interval, which treats the repeats as fixed strata and covers only the episode
  sample (normal approximation, what the bootstrap over episodes gave before): shown to say how much
  the worlds add;
* the *minimal detectable effect*: the |Δ| a two-sided 5 % paired t-test over this many repeats
  finds with 80 % power, at the observed SD of ``Δ_r`` (noncentral t);
* the repeats the paper's Δ would need for that power;
* the *probability of improvement* as rliable (Agarwal et al., 2021) defines it, with each repeat
  a task: the share of repeats in which the row beats the other (ties count half).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize, stats

CONFIDENCE, ALPHA, POWER = 0.95, 0.05, 0.8
MAX_WORLDS = 10_000  # the search bound of ``worlds_needed``


@dataclass(frozen=True)
class Difference:
    """``other − baseline`` over repeats (in the records' units)."""

    mean: float  # mean over repeats of each repeat's mean paired difference
    low: float  # the t-interval over repeats (one repeat: the episode-only interval)
    high: float
    repeats: int
    episodes: int
    per_repeat: tuple[float, ...]
    episode_low: float  # the episode-only interval
    episode_high: float
    sd: float | None  # SD of the per-repeat differences (None: one repeat)
    mde: float | None  # minimal detectable effect at these repeats (None: one repeat)

    @property
    def over_repeats(self) -> bool:
        """Whether ``low``/``high`` cover the variation between repeats (two or more of them)."""
        return self.repeats >= 2

    def scaled(self, factor: float) -> Difference:
        """The same difference in other units (e.g. rates as percentages)."""
        sd, mde = (None if v is None else factor * v for v in (self.sd, self.mde))
        return Difference(factor * self.mean, factor * self.low, factor * self.high, self.repeats, self.episodes,
                          tuple(factor * v for v in self.per_repeat), factor * self.episode_low,
                          factor * self.episode_high, sd, mde)


def per_repeat_differences(
    baseline: Mapping[Any, Sequence[Mapping[str, Any]]], other: Mapping[Any, Sequence[Mapping[str, Any]]], key: str
) -> dict[Any, np.ndarray]:
    """Per repeat shared by both (repeat -> records), the per-episode ``other − baseline`` of ``key``,
    paired by ``episode_id`` (in sorted id order); both must cover the same episodes."""
    repeats = [s for s in baseline if s in other]
    if not repeats:
        raise ValueError(f"paired difference of {key!r}: no repeat in both runs "
                         f"(baseline {sorted(map(str, baseline))}, other {sorted(map(str, other))})")
    out = {}
    for s in repeats:
        base = {r["episode_id"]: float(r[key]) for r in baseline[s]}
        pairs = {r["episode_id"]: float(r[key]) for r in other[s]}
        if set(base) != set(pairs) or not base:
            missing, extra = sorted(set(base) - set(pairs)), sorted(set(pairs) - set(base))
            raise ValueError(f"paired difference of {key!r}, repeat {s}: the runs cover different episodes "
                             f"(missing {missing[:3]}, extra {extra[:3]}); evaluate both on one split")
        out[s] = np.array([pairs[e] - base[e] for e in sorted(base)])
    return out


def t_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Student-t interval of the mean of ``values`` (at least two)."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) < 2:
        raise ValueError(f"a t-interval needs at least two values, got {len(x)}")
    half = stats.t.ppf(0.5 + confidence / 2, df=len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean() - half), float(x.mean() + half)


def episode_interval(per_repeat: Sequence[np.ndarray], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The interval of the mean over repeats that covers only the episodes (each repeat a fixed
    stratum, its episodes a sample): normal approximation with the repeats' sample variances."""
    means = np.array([d.mean() for d in per_repeat])
    variance = sum(d.var(ddof=1) / len(d) if len(d) > 1 else 0.0 for d in per_repeat) / len(per_repeat) ** 2
    half = stats.norm.ppf(0.5 + confidence / 2) * math.sqrt(variance)
    return float(means.mean() - half), float(means.mean() + half)


def power(effect: float, sd: float, repeats: int, alpha: float = ALPHA) -> float:
    """The power of the two-sided paired t-test at level ``alpha`` over ``repeats`` per-repeat
    differences of SD ``sd`` when the true mean difference is ``effect``."""
    if repeats < 2:
        return 0.0
    if sd <= 0:
        return 1.0 if effect != 0 else alpha
    df, nc = repeats - 1, abs(effect) * math.sqrt(repeats) / sd
    critical = stats.t.ppf(1 - alpha / 2, df)
    far = stats.nct.cdf(-critical, df, nc)  # the wrong-sign tail: negligible, and scipy's may be NaN there
    return float(stats.nct.sf(critical, df, nc) + (0.0 if math.isnan(far) else far))


def minimal_detectable_effect(sd: float, repeats: int, alpha: float = ALPHA, target: float = POWER) -> float | None:
    """The smallest |Δ| the test over ``repeats`` finds with power ``target`` (None below two repeats)."""
    if repeats < 2:
        return None
    if sd <= 0:
        return 0.0
    high = sd
    while power(high, sd, repeats, alpha) < target:
        high *= 2
    return float(optimize.brentq(lambda e: power(e, sd, repeats, alpha) - target, 0.0, high, xtol=1e-9 * sd))


def repeats_needed(effect: float, sd: float, alpha: float = ALPHA, target: float = POWER) -> int | None:
    """The fewest repeats at which the test finds ``effect`` with power ``target`` (None: more than
    ``MAX_WORLDS``, or no effect)."""
    if effect == 0:
        return None
    if sd <= 0:
        return 2
    for n in range(2, MAX_WORLDS + 1):
        if power(effect, sd, n, alpha) >= target:
            return n
    return None


def probability_of_improvement(better: Sequence[float], worse: Sequence[float]) -> float:
    """rliable's P(X > Y) with each repeat a task of one run each: the share of repeats in which
    ``better`` scores above ``worse`` (ties count half). Pass negated scores for lower-is-better."""
    x, y = np.asarray(better, dtype=np.float64), np.asarray(worse, dtype=np.float64)
    if len(x) != len(y) or not len(x):
        raise ValueError(f"probability of improvement: {len(x)} and {len(y)} repeats; need the same, at least one")
    return float(np.mean((x > y) + 0.5 * (x == y)))


def compare(
    baseline: Mapping[Any, Sequence[Mapping[str, Any]]],
    other: Mapping[Any, Sequence[Mapping[str, Any]]],
    key: str,
    confidence: float = CONFIDENCE,
) -> Difference:
    """``other − baseline`` of ``key`` over the repeats both have (each maps a repeat to its records)."""
    per = per_repeat_differences(baseline, other, key)
    diffs = list(per.values())
    means = [float(d.mean()) for d in diffs]
    e_low, e_high = episode_interval(diffs, confidence)
    if len(means) >= 2:
        low, high = t_interval(means, confidence)
        sd = float(np.std(means, ddof=1))
        mde = minimal_detectable_effect(sd, len(means))
    else:
        (low, high), sd, mde = (e_low, e_high), None, None
    return Difference(float(np.mean(means)), low, high, len(means), sum(len(d) for d in diffs), tuple(means),
                      e_low, e_high, sd, mde)


# --------------------------------------------------------------------------- the protocol's own check
def simulate_coverage(
    delta: float = 0.05,
    world_sd: float = 0.04,
    house_sd: float = 0.10,
    house_delta_sd: float = 0.05,
    worlds: int = 5,
    houses: int = 20,
    episodes_per_house: int = 15,
    base_rate: float = 0.4,
    draws: int = 1000,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> dict[str, float]:
    """How often each interval of ``compare`` covers the true Δ over ``draws`` simulated tables.

    A table: ``worlds`` worlds, each with its own effect ``delta + N(0, world_sd)`` (the world and the
    training it draws), ``houses`` houses of level ``N(0, house_sd)`` shared by both rows and an effect
    of their own ``N(0, house_delta_sd)``, and ``episodes_per_house`` paired Bernoulli episodes per
    house (both rows read one uniform per episode, as the same episode is hard or easy for both).
    Returns ``{"repeats": coverage of the t-interval over worlds, "episodes": of the episode-only one,
    "truth": the population's Δ}``.
    """
    rng = np.random.default_rng(seed)
    shape = (draws, worlds, houses, 1)
    world_level = rng.normal(0, 0.05, (draws, worlds, 1, 1))
    base = np.clip(base_rate + world_level + rng.normal(0, house_sd, shape), 0, 1)
    effect = delta + rng.normal(0, world_sd, (draws, worlds, 1, 1)) + rng.normal(0, house_delta_sd, shape)
    other = np.clip(base + effect, 0, 1)
    truth = float((other - base).mean())  # the population's Δ (the clip moves it from ``delta`` by < 0.001)
    u = rng.random((draws, worlds, houses, episodes_per_house))
    d = ((u < other).astype(np.float64) - (u < base)).reshape(draws, worlds, houses * episodes_per_house)
    hit_repeats = hit_episodes = 0
    for table in d:
        low, high = t_interval(table.mean(axis=1), confidence)
        hit_repeats += low <= truth <= high
        low, high = episode_interval(list(table), confidence)
        hit_episodes += low <= truth <= high
    return {"repeats": hit_repeats / draws, "episodes": hit_episodes / draws, "truth": truth}

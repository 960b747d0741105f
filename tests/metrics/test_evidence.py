"""The statistics behind a verdict (``decovln.core.evidence``): the interval over seeds covers the true
difference as often as it says, the episode-only one does not, the power figures are a t-test's, and
nothing in a verdict depends on a random seed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from decovln.core import evidence
from decovln.core.metrics import paired_difference_over_seeds


@pytest.mark.parametrize("worlds", [3, 10])
def test_the_interval_over_seeds_covers_the_true_difference_95_percent_of_the_time(worlds):
    """1,000 tables drawn with a known Δ, a between-world spread of Δ, houses (level and effect) and
    paired Bernoulli episodes: the t-interval over per-world Δ covers the true Δ in 93-97 % of them
    (at 3 worlds a normal interval would give about 88 %); the episode-only interval far less."""
    coverage = evidence.simulate_coverage(worlds=worlds, draws=1000, seed=worlds)
    print(f"{worlds} worlds: interval over seeds covers {coverage['repeats']:.1%}, over episodes only {coverage['episodes']:.1%}")
    assert 0.93 <= coverage["repeats"] <= 0.97
    assert coverage["episodes"] < 0.75


def test_without_world_or_house_effects_both_intervals_cover():
    """Then the episodes are all there is, and the episode-only interval is near nominal too (a little
    under: a normal approximation of a rare paired outcome, Δ of 0 or 1 in 5 % of episodes)."""
    coverage = evidence.simulate_coverage(world_sd=0.0, house_sd=0.0, house_delta_sd=0.0, worlds=5, draws=1000, seed=1)
    assert 0.93 <= coverage["repeats"] <= 0.97 and 0.91 <= coverage["episodes"] <= 0.97


def test_the_minimal_detectable_effect_is_the_t_tests_80_percent_power_point():
    """At the issue's spread (SD 4.5 SR points of a per-seed paired Δ): 3 seeds detect about 15
    points, and the paper's +3.6 and +5.4 need 15 and 8 seeds; a simulated t-test rejects at the MDE
    80 % of the time."""
    mde = evidence.minimal_detectable_effect(4.5, 3)
    assert mde == pytest.approx(14.7, abs=0.1)
    assert evidence.power(mde, 4.5, 3) == pytest.approx(0.8, abs=1e-6)
    assert evidence.repeats_needed(3.6, 4.5) == 15 and evidence.repeats_needed(5.4, 4.5) == 8
    assert evidence.repeats_needed(-5.4, 4.5) == 8  # two-sided
    rng = np.random.default_rng(0)
    mde5 = evidence.minimal_detectable_effect(1.0, 5)
    samples = rng.normal(mde5, 1.0, (20000, 5))
    rejected = stats.ttest_1samp(samples, 0.0, axis=1).pvalue < 0.05
    assert rejected.mean() == pytest.approx(0.8, abs=0.01)
    assert evidence.minimal_detectable_effect(4.5, 1) is None and evidence.repeats_needed(0.0, 4.5) is None


def test_probability_of_improvement_counts_the_seeds_a_row_is_ahead_ties_half():
    assert evidence.probability_of_improvement([1, 2, 3, 4], [0, 2, 5, 1]) == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    with pytest.raises(ValueError, match="same, at least one"):
        evidence.probability_of_improvement([1, 2], [1])


def _records(values, seed):
    return [{"episode_id": f"{seed}-{i}", "sr": float(v)} for i, v in enumerate(values)]


def test_compare_is_deterministic_and_its_episode_interval_matches_the_bootstrap():
    """No random draw: the same records give the same interval whatever numpy's global state; the
    episode-only interval is the normal approximation of the old stratified bootstrap."""
    rng = np.random.default_rng(3)
    base = {s: _records(rng.random(200) < 0.4, s) for s in range(4)}
    other = {s: _records(rng.random(200) < 0.45 + 0.05 * s, s) for s in range(4)}
    first = evidence.compare(base, other, "sr")
    np.random.seed(123)
    assert evidence.compare(base, other, "sr") == first
    boot = paired_difference_over_seeds(base, other, "sr", n_boot=20000)
    assert first.episode_low == pytest.approx(boot["ci_low"], abs=0.006)
    assert first.episode_high == pytest.approx(boot["ci_high"], abs=0.006)
    assert (first.low, first.high) == pytest.approx(evidence.t_interval(first.per_repeat))
    assert first.repeats == 4 and first.episodes == 800


def test_one_seed_has_no_interval_over_seeds():
    d = evidence.compare({0: _records([0, 1, 0, 1], 0)}, {0: _records([1, 1, 0, 1], 0)}, "sr")
    assert not d.over_repeats and d.sd is None and d.mde is None
    assert (d.low, d.high) == (d.episode_low, d.episode_high)
    with pytest.raises(ValueError, match="different episodes"):
        evidence.compare({0: _records([0, 1], 0)}, {0: _records([1], 0)}, "sr")

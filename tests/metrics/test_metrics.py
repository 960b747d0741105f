"""VLN-CE metrics on hand-built trajectories with known values, records and aggregation."""

import json
import math

import numpy as np
import pytest

from decovln.core.metrics import (
    paired_difference,
    MetricsWriter,
    aggregate,
    bootstrap_ci,
    dedupe_locations,
    dtw_distance,
    episode_metrics,
    format_mean_ci,
    mean_ci_over_seeds,
    read_metrics,
)

GOAL = np.array([10.0, 0.0])
REFERENCE = np.array([[x, 0.0] for x in np.arange(0.0, 10.01, 0.25)])


def euclid_to_goal(p):
    return float(np.linalg.norm(np.asarray(p) - GOAL))


def naive_dtw(a, b):
    d = np.full((len(a) + 1, len(b) + 1), np.inf)
    d[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            c = np.linalg.norm(a[i - 1] - b[j - 1])
            d[i, j] = c + min(d[i - 1, j], d[i, j - 1], d[i - 1, j - 1])
    return d[-1, -1]


def test_dtw_matches_naive_recursion():
    rng = np.random.default_rng(0)
    for t, n in [(1, 1), (1, 5), (7, 1), (13, 9), (20, 31)]:
        a, b = rng.normal(size=(t, 2)), rng.normal(size=(n, 2))
        assert dtw_distance(a, b) == pytest.approx(naive_dtw(a, b), rel=1e-12)


def test_exact_reference_follow_is_perfect():
    m = episode_metrics(REFERENCE, REFERENCE, euclid_to_goal, stopped=True)
    assert m["ndtw"] == 1.0 and m["sdtw"] == 1.0
    assert m["sr"] == 1.0 and m["os"] == 1.0 and m["ne"] == 0.0
    assert m["spl"] == pytest.approx(1.0)
    assert m["path_length"] == pytest.approx(10.0)
    assert m["steps"] == len(REFERENCE) - 1


def test_turns_in_place_do_not_change_ndtw():
    # each location repeated (turning in place) is recorded once, as VLN-CE does
    repeated = np.repeat(REFERENCE, 3, axis=0)
    assert len(dedupe_locations(repeated)) == len(REFERENCE)
    m = episode_metrics(repeated, REFERENCE, euclid_to_goal, stopped=True)
    assert m["ndtw"] == 1.0
    assert m["steps"] == len(repeated) - 1


def test_zero_length_path():
    m = episode_metrics(np.array([[0.0, 0.0]]), REFERENCE, euclid_to_goal, stopped=True)
    assert m["path_length"] == 0.0 and m["steps"] == 0
    assert m["ne"] == 10.0 and m["sr"] == 0.0 and m["spl"] == 0.0 and m["os"] == 0.0
    expected = math.exp(-np.linalg.norm(REFERENCE, axis=1).sum() / (len(REFERENCE) * 3.0))
    assert m["ndtw"] == pytest.approx(expected)


def test_start_on_goal_zero_length_is_full_spl():
    m = episode_metrics(np.array([[10.0, 0.0]]), np.array([[10.0, 0.0]]), euclid_to_goal, stopped=True)
    assert m["spl"] == 1.0 and m["sr"] == 1.0 and m["ndtw"] == 1.0


def test_never_stopping_keeps_oracle_success_only():
    m = episode_metrics(REFERENCE, REFERENCE, euclid_to_goal, stopped=False)
    assert m["sr"] == 0.0 and m["spl"] == 0.0 and m["sdtw"] == 0.0
    assert m["os"] == 1.0 and m["ndtw"] == 1.0


def test_spl_with_detour_and_success_boundary():
    # walk 5 m up, 5 m back, then 8 m along the reference: stops 2 m short of the goal
    up = np.array([[0.0, y] for y in np.arange(0.0, 5.01, 0.5)])
    back = up[::-1]
    along = np.array([[x, 0.0] for x in np.arange(0.5, 8.01, 0.5)])
    traj = np.concatenate([up, back, along])
    m = episode_metrics(traj, REFERENCE, euclid_to_goal, stopped=True)
    assert m["path_length"] == pytest.approx(18.0)
    assert m["ne"] == pytest.approx(2.0) and m["sr"] == 1.0
    assert m["spl"] == pytest.approx(10.0 / 18.0)
    # exactly 3 m away is not a success (habitat uses a strict '<')
    m3 = episode_metrics(np.array([[0.0, 0.0], [7.0, 0.0]]), REFERENCE, euclid_to_goal, stopped=True)
    assert m3["ne"] == pytest.approx(3.0) and m3["sr"] == 0.0 and m3["os"] == 0.0


def test_oracle_success_when_passing_the_goal():
    traj = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    m = episode_metrics(traj, REFERENCE, euclid_to_goal, stopped=True)
    assert m["os"] == 1.0 and m["sr"] == 0.0 and m["ne"] == 10.0


def test_unreachable_end_falls_back_to_euclidean_never_inf():
    def dist(p):
        return math.inf if p[1] > 4 else euclid_to_goal(p)

    m = episode_metrics(np.array([[0.0, 0.0], [6.0, 5.0]]), REFERENCE, dist, stopped=True)
    assert m["ne"] == pytest.approx(math.hypot(4.0, 5.0)) and m["ne_unreachable"] == 1.0
    assert all(math.isfinite(v) for v in m.values())
    with pytest.raises(ValueError, match="unreachable from the episode start"):
        episode_metrics(np.array([[0.0, 5.0]]), REFERENCE, dist, stopped=True)


def test_bad_inputs_are_rejected():
    with pytest.raises(ValueError, match="trajectory"):
        episode_metrics(np.zeros((0, 2)), REFERENCE, euclid_to_goal, stopped=True)
    with pytest.raises(ValueError, match="NaN"):
        episode_metrics(REFERENCE, REFERENCE, lambda p: math.nan, stopped=True)


def test_jsonl_writer_resumes_and_rejects_duplicates(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with MetricsWriter(path) as w:
        w.write("a", {"sr": 1.0})
        w.write(7, {"sr": 0.0})
        with pytest.raises(ValueError, match="duplicate episode_id '7'"):
            w.write("7", {"sr": 1.0})
    with MetricsWriter(path) as w:  # resumed: old ids still count
        with pytest.raises(ValueError, match="duplicate episode_id 'a'"):
            w.write("a", {"sr": 1.0})
        w.write("b", {"sr": 1.0})
    assert [r["episode_id"] for r in read_metrics(path)] == ["a", "7", "b"]
    path.write_text(path.read_text() + json.dumps({"episode_id": "b", "sr": 0}) + "\n")
    with pytest.raises(ValueError, match=r"metrics.jsonl:4: duplicate episode_id 'b' \(first on line 3\)"):
        read_metrics(path)


def test_aggregate_mean_and_bootstrap_ci():
    records = [{"episode_id": str(i), "sr": float(i % 2), "ne": float(i)} for i in range(100)]
    agg = aggregate(records, keys=("sr", "ne"), n_boot=2000, seed=0)
    assert agg["sr"]["mean"] == 0.5 and agg["sr"]["n"] == 100
    assert agg["sr"]["ci_low"] < 0.5 < agg["sr"]["ci_high"]
    # the bootstrap standard error of a Bernoulli(0.5) mean over 100 episodes is 0.05
    assert agg["sr"]["ci_high"] - agg["sr"]["ci_low"] == pytest.approx(2 * 1.96 * 0.05, rel=0.15)
    assert aggregate(records, keys=("sr",), seed=3) == aggregate(records, keys=("sr",), seed=3)
    assert bootstrap_ci([2.0]) == (2.0, 2.0)
    with pytest.raises(ValueError, match="episode 4: metric 'ne' is inf"):
        aggregate(records[:4] + [{"episode_id": "4", "ne": math.inf}], keys=("ne",))
    with pytest.raises(ValueError, match="metric 'spl' is missing"):
        aggregate(records, keys=("spl",))


def test_mean_ci_over_seeds_t_interval():
    mean, half = mean_ci_over_seeds([0.50, 0.52, 0.54])
    # t(0.975, 2) = 4.3027, std = 0.02, n = 3
    assert mean == pytest.approx(0.52)
    assert half == pytest.approx(4.302653 * 0.02 / math.sqrt(3), rel=1e-5)
    assert mean_ci_over_seeds([0.4]) == (0.4, 0.0)
    assert format_mean_ci(mean, half, scale=100) == "52.0 ± 5.0"


def test_paired_difference_pairs_by_episode():
    base = [{"episode_id": f"e{i}", "sr": float(i % 2)} for i in range(50)]
    better = [{"episode_id": f"e{i}", "sr": 1.0 if i < 40 else float(i % 2)} for i in reversed(range(50))]
    d = paired_difference(base, better, "sr", seed=0)
    assert d["mean"] == pytest.approx(0.4) and d["n"] == 50 and 0.0 < d["ci_low"] < 0.4 < d["ci_high"]
    same = paired_difference(base, base, "sr")
    assert same["mean"] == same["ci_low"] == same["ci_high"] == 0.0  # pairing removes the episodes' spread
    with pytest.raises(ValueError, match="different episodes"):
        paired_difference(base, better[:-1], "sr")

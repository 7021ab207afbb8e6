"""The field's statistics (rap.report.statistics, docs/STATISTICS.md) against hand-worked cases, and their tables
in a report."""

import itertools

import numpy as np
import pandas as pd
import pytest

from rap.report.statistics import (bootstrap_interval, improvement_interval, interquartile_mean, mean_score,
                                   performance_profile, probability_of_improvement, seeded_generator,
                                   stratified_resamples)
from rap.report.tables import improvement_table, score_matrix, setting_matrix, statistics_table


def column(*values):
    return np.array(values, dtype=float)[:, None]


def test_the_interquartile_mean_cuts_a_quarter_of_the_entries_at_each_end():
    # 10 entries: floor(10 / 4) = 2 cut at each end, the mean of 3, 4, 5, 6, 7, 100 -> 125 / 6
    assert interquartile_mean(column(-50, 1, 3, 4, 5, 6, 7, 100, 200, 300)) == pytest.approx((3 + 4 + 5 + 6 + 7 + 100) / 6)
    # 4 entries: one cut at each end
    assert interquartile_mean(column(0, 1, 2, 10)) == pytest.approx(1.5)
    # 3 entries: floor(3 / 4) = 0, nothing is cut: the mean
    assert interquartile_mean(column(0, 1, 8)) == pytest.approx(3.0)
    # over every entry of a [runs, tasks] matrix, not per column: 8 entries, 2 cut at each end
    matrix = np.array([[0, 10], [1, 11], [2, 12], [3, 13]], dtype=float)
    assert interquartile_mean(matrix) == pytest.approx((2 + 3 + 10 + 11) / 4)
    assert mean_score(matrix) == pytest.approx(6.5)
    # batched: [2, runs, tasks] -> [2]
    np.testing.assert_allclose(interquartile_mean(np.stack([matrix, matrix + 1])), [6.5, 7.5])


def test_the_probability_of_improvement_is_the_mann_whitney_statistic_averaged_over_tasks():
    assert probability_of_improvement(column(3, 4), column(1, 2)) == 1.0
    assert probability_of_improvement(column(1, 2), column(3, 4)) == 0.0
    # 1 > 2? no; 2 = 2: half; 3 > 2: yes -> (0 + 1/2 + 1) / 3 = 1/2
    assert probability_of_improvement(column(1, 2, 3), column(2, 2, 2)) == pytest.approx(0.5)
    # pairs (x, y): (1, 0) win, (1, 5) loss, (4, 0) win, (4, 5) loss, (6, 0) win, (6, 5) win -> 4/6
    assert probability_of_improvement(column(1, 4, 6), column(0, 5)) == pytest.approx(4 / 6)
    # two tasks, 1 and 0: their mean
    x = np.array([[3.0, 0.0], [4.0, 1.0]])
    y = np.array([[1.0, 5.0], [2.0, 6.0]])
    assert probability_of_improvement(x, y) == pytest.approx(0.5)


def test_the_bootstrap_of_two_seeds_has_the_hand_worked_distribution():
    """Two seeds scoring 0 and 1: a resample holds {0, 0}, {0, 1} or {1, 1} with probabilities 1/4, 1/2, 1/4, so
    its mean is 0, 0.5 or 1 in those proportions and the 95% interval is [0, 1]."""
    samples = np.concatenate(list(stratified_resamples(column(0, 1), 20_000, seeded_generator("two"))))
    means = samples.mean(axis=(1, 2))
    for value, probability in ((0.0, 0.25), (0.5, 0.5), (1.0, 0.25)):
        assert np.mean(means == value) == pytest.approx(probability, abs=0.015)
    point, low, high = bootstrap_interval(column(0, 1), mean_score, seeded_generator("two"))
    assert (point, low, high) == (0.5, 0.0, 1.0)


def test_each_task_is_resampled_on_its_own():
    """Rows (0, 0) and (1, 1): resampling whole rows gives means 0, 1/2, 1 only; resampling each task's column
    apart (rliable's stratified bootstrap) also gives 1/4 and 3/4, each with probability 1/4 (every way of
    drawing one column's {0, 0} or {1, 1} with the other's {0, 1} or {1, 0})."""
    matrix = np.array([[0.0, 0.0], [1.0, 1.0]])
    samples = np.concatenate(list(stratified_resamples(matrix, 20_000, seeded_generator("strata"))))
    means = samples.mean(axis=(1, 2))
    assert np.mean(means == 0.25) == pytest.approx(0.25, abs=0.015)
    assert np.mean(means == 0.75) == pytest.approx(0.25, abs=0.015)
    # each column keeps its own values: a resample of column 1 never holds a value only column 0 has
    shifted = np.array([[0.0, 10.0], [1.0, 11.0]])
    samples = np.concatenate(list(stratified_resamples(shifted, 1_000, seeded_generator("strata"))))
    assert set(np.unique(samples[..., 0])) <= {0.0, 1.0} and set(np.unique(samples[..., 1])) <= {10.0, 11.0}


def test_the_interval_of_the_probability_of_improvement_follows_the_enumerated_bootstrap():
    """X = {0, 2}, Y = {1}: every resample of X is {0, 0}, {0, 2} or {2, 2} (1/4, 1/2, 1/4), giving P(X > Y) = 0,
    1/2 or 1, so the interval is [0, 1] and the point 1/2; and the exact bootstrap mean of P is 1/2."""
    point, low, high = improvement_interval(column(0, 2), column(1), seeded_generator("poi"))
    assert (point, low, high) == (0.5, 0.0, 1.0)
    exact = np.mean([probability_of_improvement(column(*draw), column(1.0))
                     for draw in itertools.product((0.0, 2.0), repeat=2)])
    assert exact == 0.5
    # a method above every seed of the baseline: P = 1 on every resample
    assert improvement_interval(column(5, 6, 7), column(1, 2, 3), seeded_generator("poi")) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="same tasks"):
        improvement_interval(np.ones((2, 2)), np.ones((2, 3)), seeded_generator("poi"))


def test_the_same_names_draw_the_same_intervals_and_other_names_others():
    scores = np.random.default_rng(7).normal(size=(10, 1))  # distinct values: the percentiles move with the draw
    first = bootstrap_interval(scores, interquartile_mean, seeded_generator("hopper", "grid", "ppo", "iqm"))
    again = bootstrap_interval(scores, interquartile_mean, seeded_generator("hopper", "grid", "ppo", "iqm"))
    other = bootstrap_interval(scores, interquartile_mean, seeded_generator("hopper", "grid", "dr", "iqm"))
    assert first == again and first[0] == other[0] and first[1:] != other[1:]


def test_a_performance_profile_counts_the_entries_above_each_threshold_and_resamples_whole_runs():
    # runs (0, 10) and (20, 30): above 5 are 10, 20, 30 -> 3/4; above 25: 30 -> 1/4
    scores = np.array([[0.0, 10.0], [20.0, 30.0]])
    fraction, low, high = performance_profile(scores, [5.0, 25.0], seeded_generator("profile"))
    np.testing.assert_allclose(fraction, [0.75, 0.25])
    # resampling whole runs: {run 0, run 0} gives 1/2 and 0, {run 1, run 1} 1 and 1/2; never 1/4 above 5
    np.testing.assert_allclose(low, [0.5, 0.0])
    np.testing.assert_allclose(high, [1.0, 0.5])


def _episodes(method: str, per_seed: dict[int, dict[str, list[float]]]) -> pd.DataFrame:
    rows = [{"method": method, "seed": seed, "setting": setting, "return": value}
            for seed, settings in per_seed.items() for setting, values in settings.items() for value in values]
    return pd.DataFrame(rows)


def test_scores_are_each_seeds_mean_over_its_settings_or_its_worst_setting():
    episodes = _episodes("ppo", {0: {"A": [1, 3], "B": [10, 10]}, 1: {"A": [4, 4], "B": [0, 2]},
                                 2: {"A": [5, 5]}})  # seed 2 lacks B: left out
    np.testing.assert_allclose(setting_matrix(episodes, "ppo"), [[2, 10], [4, 1]])
    np.testing.assert_allclose(score_matrix(episodes, "ppo"), [[6], [2.5]])
    np.testing.assert_allclose(score_matrix(episodes, "ppo", worst_point=True), [[2], [1]])
    assert score_matrix(episodes, "dr").shape == (0, 1)


def test_the_tables_give_every_method_its_intervals_and_a_verdict_only_beyond_one_half():
    better = _episodes("rap-3", {s: {"A": [100 + s]} for s in range(5)})
    baseline = _episodes("ppo", {s: {"A": [s]} for s in range(5)})
    mixed = _episodes("dr", {s: {"A": [2 * s - 3]} for s in range(5)})
    measures = {"nominal": (pd.concat([better, baseline, mixed]), False)}
    stats = statistics_table("hopper", ["ppo", "rap-3", "dr"], measures)
    assert stats["method"].tolist() == ["ppo", "rap-3", "dr"] and (stats["seeds"] == 5).all()
    ppo = stats[stats["method"] == "ppo"].iloc[0]
    assert ppo["mean"] == pytest.approx(2.0) and ppo["iqm"] == pytest.approx(2.0)  # 0..4: the middle 1, 2, 3
    assert 0 <= ppo["mean_low"] < 2 < ppo["mean_high"] <= 4
    improvements = improvement_table("hopper", ["ppo", "rap-3", "dr"], measures).set_index("method")
    assert improvements.loc["rap-3", "probability"] == 1.0 and improvements.loc["rap-3", "verdict"] == "rap-3 better"
    # dr: -3, -1, 1, 3, 5 against 0, 1, 2, 3, 4: 1 > 0; 3 > 0, 1, 2; 5 > all five: 9 wins; ties 1 = 1 and 3 = 3:
    # P = (9 + 2 / 2) / 25
    assert improvements.loc["dr", "probability"] == pytest.approx(0.40)
    assert improvements.loc["dr", "verdict"] == "within the interval"
    assert improvements.loc["dr", "low"] < 0.5 < improvements.loc["dr", "high"]

"""The field's statistics (rap.report.statistics, docs/STATISTICS.md) against hand-worked cases, and their tables
in a report."""

import itertools

import numpy as np
import pandas as pd
import pytest

from rap.report.statistics import (bootstrap_interval, improvement_interval, interquartile_mean, mean_score,
                                   performance_profile, probability_of_improvement, run_resamples, seeded_generator,
                                   stratified_resamples)
from rap.report.tables import (ONE_SEED_VERDICT, improvement_table, population_improvements, score_matrix,
                               setting_matrix, single_adversary_of, statistics_table)


# test_the_reports_intervals_are_pinned_across_versions: IQM 1480.67 with its interval, at BOOTSTRAP_SEED 0 and
# 10,000 resamples (25 Dec 2026)
PINNED_IQM = (1480.6666666666667, 1150.0, 1766.666667)
PINNED_MEAN = (1180.250799, 1785.918697)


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
    assert setting_matrix(episodes, "dr").shape == (0, 0)  # a method without episodes: no seeds, no settings


def test_the_setting_matrix_keeps_seeds_and_settings_in_their_first_order():
    episodes = _episodes("ppo", {1: {"B": [10], "A": [1]}, 0: {"B": [20], "A": [2]}})
    np.testing.assert_allclose(setting_matrix(episodes, "ppo"), [[10, 1], [20, 2]])  # seed 1 first, B first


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


@pytest.mark.parametrize("method, single", [
    ("rap-3", "adversary"), ("rap-3-nominal-20", "adversary-nominal-20"), ("rap-5-worst-2", "adversary"),
    ("rap-force-3", "rarl"), ("rap-force-3-nominal-20", "rarl-nominal-20"),
    ("adversary", None), ("ppo", None), ("dr", None), ("rarl", None), ("rap-11-nominal-50", None)])
def test_a_population_is_set_against_the_one_adversary_that_differs_from_it_only_in_the_population(method, single):
    methods = ["ppo", "dr", "adversary", "adversary-nominal-20", "rarl", "rarl-nominal-20", method]
    assert single_adversary_of(method, methods) == single


def test_each_population_is_compared_with_its_own_one_adversary_and_nothing_else():
    # rap-3-nominal-20: 10, 20, 30 against adversary-nominal-20's 15, 25: wins 1 + 2 of 6, P = 0.5; rap-3: 100,
    # 101 against adversary's 0, 1: P = 1. rap-5-nominal-50 has no one adversary with its share: no row.
    episodes = pd.concat([_episodes("rap-3-nominal-20", {s: {"A": [v]} for s, v in enumerate((10, 20, 30))}),
                          _episodes("adversary-nominal-20", {s: {"A": [v]} for s, v in enumerate((15, 25))}),
                          _episodes("rap-3", {s: {"A": [100 + s]} for s in range(2)}),
                          _episodes("adversary", {s: {"A": [s]} for s in range(2)}),
                          _episodes("rap-5-nominal-50", {s: {"A": [s]} for s in range(2)}),
                          _episodes("ppo", {s: {"A": [s]} for s in range(2)})])
    methods = ["ppo", "adversary", "adversary-nominal-20", "rap-3", "rap-3-nominal-20", "rap-5-nominal-50"]
    table = population_improvements("hopper", methods, {"grid": (episodes, False)})
    assert table[["method", "baseline"]].values.tolist() == [["rap-3", "adversary"],
                                                              ["rap-3-nominal-20", "adversary-nominal-20"]]
    assert table.index.tolist() == [0, 1]  # one table, indexed afresh (the report writes it as one CSV)
    rows = table.set_index("method")
    assert rows.at["rap-3-nominal-20", "probability"] == pytest.approx(0.5)
    assert rows.at["rap-3", "probability"] == 1.0 and rows.at["rap-3", "verdict"] == "rap-3 better"
    assert not len(population_improvements("hopper", ["ppo", "rap-3"], {"grid": (episodes, False)}))


def test_a_method_without_scores_leaves_the_methods_after_it_in_the_statistics():
    episodes = pd.concat([_episodes("ppo", {s: {"A": [s]} for s in range(3)}),
                          _episodes("dr", {s: {"A": [10 + s]} for s in range(3)})])
    stats = statistics_table("hopper", ["ppo", "rap-3", "dr"], {"grid": (episodes, False)})
    assert stats["method"].tolist() == ["ppo", "dr"] and stats["mean"].tolist() == pytest.approx([1.0, 11.0])


def test_a_measure_without_the_baseline_is_skipped_and_the_next_still_compared():
    with_ppo = pd.concat([_episodes("ppo", {s: {"A": [s]} for s in range(3)}),
                          _episodes("dr", {s: {"A": [10 + s]} for s in range(3)})])
    without = with_ppo[with_ppo["method"] == "dr"]
    table = improvement_table("hopper", ["ppo", "dr"], {"grid": (without, False), "holdout": (with_ppo, False)})
    assert table[["measure", "method", "probability"]].values.tolist() == [["holdout", "dr", 1.0]]


def test_a_method_without_episodes_on_a_measure_gets_no_row():
    episodes = pd.concat([_episodes("ppo", {s: {"A": [s]} for s in range(3)}),
                          _episodes("dr", {s: {"A": [10 + s]} for s in range(3)})])
    table = improvement_table("hopper", ["ppo", "rap-3", "dr"], {"grid": (episodes, False)})
    assert table["method"].tolist() == ["dr"]


def test_an_interval_that_reaches_one_half_gives_no_verdict():
    # every seed of both scores 100: every pair ties, so every resample's probability is 1/2 exactly
    episodes = pd.concat([_episodes(m, {s: {"A": [100]} for s in range(3)}) for m in ("ppo", "dr")])
    row = improvement_table("hopper", ["ppo", "dr"], {"grid": (episodes, False)}).iloc[0]
    assert row["low"] == row["high"] == 0.5 and row["verdict"] == "within the interval"


def test_a_method_with_one_seed_gets_an_improvement_but_no_verdict():
    episodes = pd.concat([_episodes("rap-3", {0: {"A": [100]}}), _episodes("ppo", {s: {"A": [s]} for s in range(4)})])
    row = improvement_table("hopper", ["ppo", "rap-3"], {"grid": (episodes, False)}).iloc[0]
    assert row["probability"] == 1.0 and row["low"] == row["high"] == 1.0  # a point, not an interval
    assert row["verdict"] == ONE_SEED_VERDICT


def test_the_interval_is_the_2_5th_to_97_5th_percentile_of_the_enumerated_bootstrap():
    """Five seeds 0, 1, 2, 3, 10: the 5^5 = 3,125 equally likely resamples, enumerated, put the bootstrap mean's
    2.5th and 97.5th percentiles at 0.8 and 6.8 (the 5th-95th would be 1.0-6.2, the 1.5th-98.5th 0.6-7.0);
    10,000 drawn resamples land on the same two values, and the profile's and the improvement's bands use the
    same percentiles."""
    scores = column(0, 1, 2, 3, 10)
    means = [np.mean(draw) for draw in itertools.product(scores.ravel(), repeat=5)]
    assert np.percentile(means, [2.5, 97.5]) == pytest.approx([0.8, 6.8])
    # drawn, within one step (0.2) of the enumerated bounds: the 97.5th lies where the distribution's steps are
    # 0.97 and 0.98 apart, so a draw may land on the step below
    point, low, high = bootstrap_interval(scores, mean_score, seeded_generator("enumerated"))
    assert point == pytest.approx(3.2) and low == pytest.approx(0.8, abs=0.21) and high == pytest.approx(6.8, abs=0.21)
    # the levels themselves, free of the draw: a statistic that ignores its resample and counts 0, 1, ..., 999 in
    # each chunk of resamples gives the 2.5th and 97.5th percentiles of ten copies of that ramp
    def ramp_statistic(sample):  # [chunk, runs, tasks] -> [chunk]; the point estimate (one matrix) reads 0
        return np.arange(len(sample), dtype=float) if sample.ndim == 3 else np.float64(0)

    ramp = bootstrap_interval(scores, ramp_statistic, seeded_generator("ramp"))
    assert ramp[1:] == pytest.approx(tuple(np.percentile(np.tile(np.arange(1000.0), 10), [2.5, 97.5])))
    # the profile's band at a threshold of 3.1: the fraction of a resample's five scores above it (the seed
    # scoring 10) is k / 5, k ~ Binomial(5, 1/5): P(k = 0) = 0.33, P(k >= 3) = 0.058, P(k >= 4) = 0.0067
    _, low, high = performance_profile(scores, [3.1], seeded_generator("enumerated"))
    assert (low[0], high[0]) == (0.0, 0.6)


def test_resamples_come_in_the_number_asked_for_and_whole_runs_stay_together():
    matrix = np.arange(12, dtype=float).reshape(4, 3)  # run r holds 3r, 3r + 1, 3r + 2
    for reps in (1, 999, 1000, 2500):
        assert sum(len(chunk) for chunk in stratified_resamples(matrix, reps, seeded_generator("n"))) == reps
        assert sum(len(chunk) for chunk in run_resamples(matrix, reps, seeded_generator("n"))) == reps
    whole = np.concatenate(list(run_resamples(matrix, 500, seeded_generator("n"))))
    assert whole.shape == (500, 4, 3) and (whole[..., 1] == whole[..., 0] + 1).all()
    assert (whole[..., 2] == whole[..., 0] + 2).all() and set(np.unique(whole[..., 0])) == {0.0, 3.0, 6.0, 9.0}


def test_the_probability_of_improvement_compares_runs_within_each_task_before_averaging():
    """Three runs of X, two of Y, three tasks: per task P = (wins + ties / 2) / 6, then the mean of the tasks.
    Task 0: X 1, 2, 3 against Y 2, 0 -> wins (1, 0), (2, 0), (3, 2), (3, 0), tie (2, 2): 4.5 / 6. Task 1: X 5, 5,
    0 against Y 1, 9 -> wins (5, 1) twice: 2 / 6. Task 2: X 7, 7, 7 against Y 7, 7: six ties, 3 / 6.
    Mean (4.5 + 2 + 3) / 18."""
    x = np.array([[1.0, 5.0, 7.0], [2.0, 5.0, 7.0], [3.0, 0.0, 7.0]])
    y = np.array([[2.0, 1.0, 7.0], [0.0, 9.0, 7.0]])
    assert probability_of_improvement(x, y) == pytest.approx(9.5 / 18)
    assert probability_of_improvement(y, x) == pytest.approx(1 - 9.5 / 18)


@pytest.mark.parametrize("scores", [np.ones((2, 2, 2)), np.ones((0, 1)), np.ones((3, 0))])
def test_scores_that_are_not_a_runs_by_tasks_matrix_are_refused(scores):
    with pytest.raises(ValueError, match=r"\[runs, tasks\] matrix"):
        bootstrap_interval(scores, mean_score, seeded_generator("bad"))


def test_a_profile_counts_scores_strictly_above_a_threshold():
    fraction, _, _ = performance_profile(column(1, 2, 3, 4), [2.0, 4.0], seeded_generator("strict"))
    np.testing.assert_allclose(fraction, [0.5, 0.0])


def test_the_reports_intervals_are_pinned_across_versions():
    """A committed report's intervals must redraw the same under a later rap: the seed (BOOTSTRAP_SEED), the number
    of resamples and the way they are drawn are part of every committed table (these numbers were computed at the
    commit that introduced them; a deliberate change updates them and every committed report)."""
    scores = column(1492.0, 1100.0, 1800.0, 1250.0, 1700.0)
    point, low, high = bootstrap_interval(scores, interquartile_mean, seeded_generator("hopper", "grid", "ppo", "iqm"))
    assert (point, round(low, 6), round(high, 6)) == PINNED_IQM
    # ten continuous scores: every resample counts (one more or fewer moves the interpolated bounds)
    spread = np.random.default_rng(3).normal(1500.0, 300.0, size=(10, 1))
    _, low, high = bootstrap_interval(spread, mean_score, seeded_generator("pinned", "mean"))
    assert (round(low, 6), round(high, 6)) == PINNED_MEAN

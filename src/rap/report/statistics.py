"""The field's statistics for few seeds (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice",
NeurIPS; docs/STATISTICS.md): interquartile means, stratified-bootstrap confidence intervals, the probability of
improvement and performance profiles.

The protocol is rliable's (google-research/rliable, the paper's library), written here with numpy alone:
rliable 1.2.0, its latest release, requires `arch < 8`, and arch 7 does not import under pandas 3, which rap
depends on (docs/STATISTICS.md, "Why not rliable itself", gives the error). The definitions, each checked by
hand-worked cases in tests/test_statistics.py:

- Scores form a matrix `[runs, tasks]` in which each column's runs were trained apart from every other
  column's: rliable's tasks are games, each with its own runs. Here a column is a robot (a per-robot table has
  one), a row a training seed, an entry the seed's value on a measure (its nominal mean, grid mean, holdout
  mean, an uncertainty set's mean or worst point). The settings that one seed's agent is evaluated on (grid
  cells, holdout tests) are not tasks of this kind: they share the agent, so they are averaged into its entry
  first, or, in a performance profile, resampled together with their run (docs/STATISTICS.md, "Why the grid's
  cells are not tasks").
- The mean is the mean of all entries; the interquartile mean (IQM) the mean of the entries left after the
  lowest and the highest `floor(n / 4)` of the `n` entries are cut (scipy's `trim_mean(x, 0.25)`, rliable's
  `aggregate_iqm`).
- A stratified bootstrap resamples the runs with replacement in each task independently (rliable's
  `StratifiedBootstrap`); the 95% interval is the 2.5th and 97.5th percentiles of the statistic over the
  resamples (rliable's default, `method="percentile"`).
- The probability of improvement of X over Y is, per task, the Mann-Whitney statistic `P(x > y) + P(x = y) / 2`
  over the pairs of X's and Y's runs, averaged over the tasks; its interval resamples X's and Y's runs
  independently, each stratified by task (rliable's `StratifiedIndependentBootstrap`).
- A performance profile is the fraction of a run x setting matrix's entries above each threshold `tau`, with a
  band from resampling whole runs (each with all its settings).

Counts of seeds (how many of a method's seeds run upright: the report's posture section) take the two
standard small-sample tools instead, as a bootstrap of ten 0/1 values takes few distinct values:

- the Wilson score interval of a proportion (Wilson 1927; Brown, Cai and DasGupta 2001 recommend it over the
  normal approximation for small n), `wilson_interval`;
- Fisher's exact test of two proportions, two-sided: the probability, with both margins of the 2 x 2 table fixed,
  of a table no more likely than the one observed (the definition scipy's `fisher_exact` uses), `fisher_exact`.

Every bootstrap draws from a generator seeded by `BOOTSTRAP_SEED` and the name of what it measures (never the
order of the methods), so that `rap report` redraws every interval byte for byte, and adding a method leaves the
others' intervals as they were.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from statistics import NormalDist

import numpy as np

__all__ = ["BOOTSTRAP_REPS", "BOOTSTRAP_SEED", "CONFIDENCE", "bootstrap_interval", "fisher_exact",
           "improvement_interval", "interquartile_mean", "mean_score", "performance_profile",
           "probability_of_improvement", "run_resamples", "seeded_generator", "stratified_resamples",
           "wilson_interval"]

BOOTSTRAP_SEED = 0
# rliable's examples use 2,000-50,000. At 10,000, PPO's Hopper grid mean over 5 seeds (hopper-5m) drawn with 20
# other generator seeds: its lower bound's std 5.9, 1.3% of the interval's width of 448; the upper bound and
# both IQM bounds did not move (five seeds' resamples take few distinct values)
BOOTSTRAP_REPS = 10_000
CONFIDENCE = 0.95
_CHUNK = 1_000  # resamples drawn at a time, so that a profile's [chunk, thresholds, entries] stays small


def seeded_generator(*names: str) -> np.random.Generator:
    """A generator seeded by BOOTSTRAP_SEED and the names of what it measures (e.g. environment, measure,
    method): the same names always draw the same resamples."""
    return np.random.default_rng([BOOTSTRAP_SEED, *(zlib.crc32(name.encode()) for name in names)])


def _matrix(scores) -> np.ndarray:
    matrix = np.asarray(scores, dtype=float)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.shape[0] < 1 or matrix.shape[1] < 1:
        raise ValueError(f"scores must be a [runs, tasks] matrix with at least one of each, got shape {matrix.shape}")
    return matrix


def mean_score(scores: np.ndarray) -> np.ndarray:
    """Mean over runs and tasks. scores: [..., runs, tasks] -> [...]."""
    return scores.mean(axis=(-2, -1))


def interquartile_mean(scores: np.ndarray) -> np.ndarray:
    """Mean of the middle entries after cutting floor(n / 4) of the n = runs * tasks entries at each end.
    scores: [..., runs, tasks] -> [...]."""
    flat = np.sort(scores.reshape(*scores.shape[:-2], -1), axis=-1)
    cut = flat.shape[-1] // 4
    return flat[..., cut:flat.shape[-1] - cut].mean(axis=-1)


def stratified_resamples(scores, reps: int, rng: np.random.Generator):
    """Yield [chunk, runs, tasks] resamples of `scores` ([runs, tasks]), `reps` in all: each task's column
    drawn from that column's own runs, with replacement, independently of the other tasks."""
    matrix = _matrix(scores)
    runs, tasks = matrix.shape
    columns = np.arange(tasks)
    for start in range(0, reps, _CHUNK):
        chunk = min(_CHUNK, reps - start)
        rows = rng.integers(0, runs, size=(chunk, runs, tasks))
        yield matrix[rows, columns]


def run_resamples(scores, reps: int, rng: np.random.Generator):
    """Yield [chunk, runs, settings] resamples of `scores` ([runs, settings]), `reps` in all: whole runs drawn
    with replacement, each with all its settings (the settings share the run's agent)."""
    matrix = _matrix(scores)
    runs = matrix.shape[0]
    for start in range(0, reps, _CHUNK):
        yield matrix[rng.integers(0, runs, size=(min(_CHUNK, reps - start), runs))]


def _percentiles(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 95% percentile interval's bounds over the resamples (axis 0 of `values`)."""
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(values, [tail, 100 - tail], axis=0)
    return low, high


def bootstrap_interval(scores, statistic: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator,
                       reps: int = BOOTSTRAP_REPS) -> tuple[float, float, float]:
    """(point estimate, lower, upper): the statistic of `scores` ([runs, tasks]) and its 95% percentile interval
    over `reps` stratified resamples. `statistic` maps [..., runs, tasks] to [...] (mean_score,
    interquartile_mean)."""
    matrix = _matrix(scores)
    values = np.concatenate([statistic(sample) for sample in stratified_resamples(matrix, reps, rng)])
    low, high = _percentiles(values)
    return float(statistic(matrix)), float(low), float(high)


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> np.ndarray:
    """P(X > Y) + P(X = Y) / 2 over the pairs of runs, per task, averaged over tasks.
    scores_x: [..., runs_x, tasks], scores_y: [..., runs_y, tasks] -> [...]."""
    x = scores_x[..., :, None, :]  # [..., runs_x, 1, tasks]
    y = scores_y[..., None, :, :]  # [..., 1, runs_y, tasks]
    wins = (x > y).mean(axis=(-3, -2)) + 0.5 * (x == y).mean(axis=(-3, -2))  # [..., tasks]
    return wins.mean(axis=-1)


def improvement_interval(scores_x, scores_y, rng: np.random.Generator,
                         reps: int = BOOTSTRAP_REPS) -> tuple[float, float, float]:
    """(P(X > Y), lower, upper): the probability of improvement of X over Y ([runs_x, tasks], [runs_y, tasks],
    the same tasks) and its 95% interval, X's and Y's runs resampled independently, each stratified by task."""
    x, y = _matrix(scores_x), _matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"X and Y must have the same tasks, got {x.shape[1]} and {y.shape[1]}")
    pairs = zip(stratified_resamples(x, reps, rng), stratified_resamples(y, reps, rng))
    values = np.concatenate([probability_of_improvement(sample_x, sample_y) for sample_x, sample_y in pairs])
    low, high = _percentiles(values)
    return float(probability_of_improvement(x, y)), float(low), float(high)


def performance_profile(scores, thresholds, rng: np.random.Generator,
                        reps: int = BOOTSTRAP_REPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(fraction, lower, upper), each [thresholds]: the fraction of the entries of `scores` ([runs, settings],
    every setting measured on each run's agent) above each threshold, and its 95% band from resampling whole
    runs with replacement, so that the settings of one agent stay together."""
    matrix = _matrix(scores)
    taus = np.asarray(thresholds, dtype=float)

    def above(sample: np.ndarray) -> np.ndarray:  # [..., runs, settings] -> [..., thresholds]
        flat = sample.reshape(*sample.shape[:-2], -1)
        return (flat[..., None, :] > taus[:, None]).mean(axis=-1)

    low, high = _percentiles(np.concatenate([above(sample) for sample in run_resamples(matrix, reps, rng)]))
    return above(matrix), low, high


# ------------------------------------------------------------------------------------------ counts of seeds
def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of the proportion `successes / trials` (the module docstring); (nan, nan)
    without trials."""
    if trials < 1:
        return float("nan"), float("nan")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    share = successes / trials
    centre = (share + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(share * (1 - share) / trials + z * z / (4 * trials * trials))
    return max(0.0, centre - half), min(1.0, centre + half)


def fisher_exact(successes_x: int, trials_x: int, successes_y: int, trials_y: int) -> float:
    """Fisher's exact two-sided p-value for `successes_x / trials_x` against `successes_y / trials_y`: the sum
    of the hypergeometric probabilities of every table with the observed margins that is no more likely than
    the observed one (the module docstring)."""
    successes, total = successes_x + successes_y, trials_x + trials_y
    low, high = max(0, successes - trials_y), min(successes, trials_x)

    def probability(k: int) -> float:  # x's successes being k, given the margins
        return math.comb(trials_x, k) * math.comb(trials_y, successes - k) / math.comb(total, successes)

    observed = probability(successes_x)
    # scipy's relative tolerance, so that tables exactly as likely as the observed one are not lost to rounding
    return min(1.0, sum(p for p in map(probability, range(low, high + 1)) if p <= observed * (1 + 1e-7)))

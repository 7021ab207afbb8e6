"""The report's numbers, computed from per-episode result tables (rap.report.data), each beside the paper's.

Conventions (stated again in report.md):

- a run's value on a suite is its mean return over all the suite's episodes (every setting has the same number
  of episodes, so this is also the mean of its per-setting means);
- across seeds: the mean of the runs' values and their sample standard deviation (ddof=1; none for one seed);
- % change from PPO: 100 * (method - ppo) / |ppo| on the seed means, as the paper's Table 1;
- worst grid cell: the lowest cell after averaging each cell over seeds (REFERENCE 5); grid p10: the 10th
  percentile (linear interpolation) of those seed-averaged cell means;
- a finding: a difference between two methods that the paper's own numbers show (`findings_table`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from rap.report.statistics import (bootstrap_interval, fisher_exact, improvement_interval, interquartile_mean,
                                   mean_score, seeded_generator, wilson_interval)
from rap.util.names import (ADVERSARY, ENV_STEPS, EPISODE_RETURN_MEAN, NOMINAL_RETURN, PPO, RAP, RARL,
                            UPRIGHT_MAJORITY, UPRIGHT_SHARE, method_name, split_adversary_kind, split_nominal,
                            split_schedule)

__all__ = [
    "across_seeds",
    "adversaries_in_training",
    "attack_findings",
    "attack_table",
    "cell_means",
    "findings_table",
    "friction_profile",
    "holdout_tests_table",
    "improvement_table",
    "learning_curves",
    "main_table",
    "noise_table",
    "percent_change",
    "population_improvements",
    "ONE_SEED_VERDICT",
    "POOLED_PREFIX",
    "posture_baselines",
    "posture_seeds",
    "posture_table",
    "score_matrix",
    "seed_values",
    "setting_matrix",
    "single_adversary_of",
    "statistics_table",
    "swap_summary",
    "sweep_table",
    "too_few_seeds_for_a_verdict",
    "uncertainty_table",
]

GRID_QUANTILE = 0.10
# the paper's differences smaller than this share of the baseline's magnitude are not read as findings
FINDING_MIN_RELATIVE_GAP = 0.10
# our difference counts as clear beyond this many standard errors (from the seeds' spread)
FINDING_CLEAR_SE = 2.0
FINDING_METRICS = {"nominal": "nominal return", "grid": "validation-grid mean", "holdout": "holdout mean",
                   "worst_cell": "worst grid cell"}


def seed_values(episodes: pd.DataFrame, by: tuple[str, ...] = ()) -> pd.DataFrame:
    """Mean return per (environment, method, seed, *by) over episodes: columns ..., value."""
    keys = ["environment", "method", "seed", *by]
    return episodes.groupby(keys, sort=False)["return"].mean().rename("value").reset_index()


def across_seeds(values: pd.DataFrame, by: tuple[str, ...] = ()) -> pd.DataFrame:
    """Mean, sample std (NaN for one seed) and number of seeds of `value` per (environment, method, *by)."""
    keys = ["environment", "method", *by]
    grouped = values.groupby(keys, sort=False)["value"]
    return pd.DataFrame({"mean": grouped.mean(), "std": grouped.std(ddof=1), "seeds": grouped.size()}).reset_index()


def cell_means(episodes: pd.DataFrame) -> pd.DataFrame:
    """Seed-averaged mean return per grid cell: environment, method, setting, mass_scale, friction_scale, mean,
    std (across seeds), seeds."""
    per_seed = seed_values(episodes, by=("setting", "mass_scale", "friction_scale"))
    return across_seeds(per_seed, by=("setting", "mass_scale", "friction_scale"))



def friction_profile(episodes: pd.DataFrame) -> pd.DataFrame:
    """Each seed's grid return and episode length at each friction scale, averaged over the masses and their
    episodes: environment, method, seed, friction_scale, return, length. The seed-averaged grid hides a seed
    whose gait needs friction (its episodes end within a hundred steps below some friction: results/hopper-5m,
    README); here it is a line that falls at the low end."""
    keys = ["environment", "method", "seed", "friction_scale"]
    return episodes.groupby(keys, sort=True)[["return", "length"]].mean().reset_index()


TRAINING_TAIL = 0.1  # the adversaries at the end of training: the iterations of the last tenth of a run's env steps


def adversaries_in_training(metrics: pd.DataFrame, tail: float = TRAINING_TAIL) -> pd.DataFrame:
    """How hard each run's adversaries held its agent down at the end of training (rap.report.data's
    load_adversary_metrics), over the iterations in the last `tail` of the run's env steps, each iteration
    weighted alike: the agent's mean return without an adversary (nominal_return) and against each member,
    with training's sampled actions. One row per run: environment, method, seed, members, nominal_return,
    under_adversary (the members' returns, averaged over members), gap (nominal_return - under_adversary),
    weakest_gap and strongest_gap (the gap of the member the agent did best and worst against), adversary_std
    (the members' action std, averaged). The gaps are NaN in a run without episodes alone (nominal_share 0)."""
    columns = ["environment", "method", "seed", "members", "nominal_return", "under_adversary", "gap",
               "weakest_gap", "strongest_gap", "adversary_std"]
    rows = []
    for (environment, method, seed), run in metrics.groupby(["environment", "method", "seed"], sort=False):
        last = run[run[ENV_STEPS] >= (1.0 - tail) * run[ENV_STEPS].max()]
        nominal = last.drop_duplicates(ENV_STEPS)[NOMINAL_RETURN].astype(float).mean()  # NaN-skipping
        members = last.groupby("member", sort=True)[["return", "std"]].mean()
        rows.append({"environment": environment, "method": method, "seed": seed, "members": len(members),
                     "nominal_return": nominal, "under_adversary": members["return"].mean(),
                     "gap": nominal - members["return"].mean(), "weakest_gap": nominal - members["return"].max(),
                     "strongest_gap": nominal - members["return"].min(), "adversary_std": members["std"].mean()})
    return pd.DataFrame(rows, columns=columns)


def percent_change(value: float, baseline: float) -> float:
    """100 * (value - baseline) / |baseline|; NaN without a usable baseline."""
    if baseline is None or not np.isfinite(baseline) or baseline == 0 or value is None or not np.isfinite(value):
        return float("nan")
    return 100.0 * (value - baseline) / abs(baseline)


def _lookup(table: pd.DataFrame, method: str, column: str) -> float:
    row = table[table["method"] == method]
    return float(row[column].iloc[0]) if len(row) else float("nan")


def _published(entry: dict, method: str, key: str) -> float:
    value = entry.get("methods", {}).get(method, {}).get(key)
    return float("nan") if value is None else float(value)


def paper_counterpart(entry: dict, method: str) -> str:
    """The method whose published numbers a finding about `method` reads: `method` itself where the paper ran it;
    for a `-nominal-P` variant the paper did not run (a share of episodes without an adversary, REFERENCE 13),
    the method it varies where the paper ran that (`rap-3-nominal-20` -> `rap-3`); else `method`."""
    methods = entry.get("methods", {})
    base, nominal_percent = split_nominal(method)
    return base if method not in methods and nominal_percent is not None and base in methods else method


def main_table(environment: str, methods: list[str], suites: dict[str, pd.DataFrame], published: dict) -> pd.DataFrame:
    """The paper's main table for one environment, one row per method (NaN where not run / not published).

    `suites` maps suite name to its per-episode table (already restricted to this environment).
    """
    summaries = {name: across_seeds(seed_values(table)) if len(table) else pd.DataFrame(columns=["method"])
                 for name, table in suites.items()}
    grid = suites.get("grid", pd.DataFrame())
    cells = cell_means(grid) if len(grid) else pd.DataFrame(columns=["method"])
    rows = []
    for method in methods:
        row = {"environment": environment, "method": method}
        for suite in ("nominal", "grid", "holdout"):
            summary = summaries.get(suite, pd.DataFrame(columns=["method"]))
            row[f"{suite}_seeds"] = _lookup(summary, method, "seeds") if len(summary) else float("nan")
            row[f"{suite}_mean"] = _lookup(summary, method, "mean") if len(summary) else float("nan")
            row[f"{suite}_std"] = _lookup(summary, method, "std") if len(summary) else float("nan")
            row[f"{suite}_published"] = _published(published, method, suite)
        method_cells = cells[cells["method"] == method] if len(cells) else cells
        if len(method_cells):
            worst = method_cells.loc[method_cells["mean"].idxmin()]
            row["worst_cell"] = worst["setting"]
            row["worst_cell_mean"] = float(worst["mean"])
            row["grid_p10"] = float(np.quantile(method_cells["mean"], GRID_QUANTILE))
        else:
            row.update(worst_cell="", worst_cell_mean=float("nan"), grid_p10=float("nan"))
        row["worst_cell_published"] = _published(published, method, "worst_cell")
        rows.append(row)
    table = pd.DataFrame(rows)
    for suite in ("grid", "holdout"):
        baseline = _lookup(table, PPO, f"{suite}_mean")
        table[f"{suite}_change_pct"] = [percent_change(v, baseline) for v in table[f"{suite}_mean"]]
        table[f"{suite}_change_pct_published"] = [_published(published, m, f"{suite}_change_pct")
                                                  for m in table["method"]]
    return table


def holdout_tests_table(environment: str, methods: list[str], holdout: pd.DataFrame,
                        published: dict) -> pd.DataFrame:
    """Per holdout test and method: mean and std across seeds of each seed's test mean, and the paper's mean
    and +- (its appendix tables): environment, test, method, mean, std, seeds, published_mean, published_pm."""
    summary = across_seeds(seed_values(holdout, by=("setting",)), by=("setting",)) if len(holdout) else None
    tests = sorted(holdout["setting"].unique()) if len(holdout) else []
    rows = []
    for test in tests:
        for method in methods:
            ours = summary[(summary["setting"] == test) & (summary["method"] == method)]
            paper = published.get("holdout_tests", {}).get(method, {}).get(test, {})
            rows.append({"environment": environment, "test": test, "method": method,
                         "mean": float(ours["mean"].iloc[0]) if len(ours) else float("nan"),
                         "std": float(ours["std"].iloc[0]) if len(ours) else float("nan"),
                         "seeds": int(ours["seeds"].iloc[0]) if len(ours) else 0,
                         "published_mean": float(paper.get("mean", float("nan"))),
                         "published_pm": float(paper.get("plus_minus", float("nan")))})
    return pd.DataFrame(rows, columns=["environment", "test", "method", "mean", "std", "seeds", "published_mean",
                                       "published_pm"])


def swap_summary(matrix: pd.DataFrame) -> tuple[float, float]:
    """(diagonal mean, off-diagonal mean) of a square swap matrix; off-diagonal NaN for one run."""
    values = matrix.to_numpy(dtype=float)
    runs = len(values)
    diagonal = float(np.trace(values) / runs)
    off_diagonal = float((values.sum() - np.trace(values)) / (values.size - runs)) if runs > 1 else float("nan")
    return diagonal, off_diagonal


def sweep_table(main: pd.DataFrame, method_adversaries: dict[str, int]) -> pd.DataFrame:
    """Grid and holdout mean/std per number of adversaries (PPO = 0), from the main table's rows."""
    rows = main[main["method"].isin(list(method_adversaries))].copy()
    rows.insert(1, "num_adversaries", [method_adversaries[m] for m in rows["method"]])
    columns = ["environment", "num_adversaries", "method", "grid_mean", "grid_std", "grid_seeds", "grid_published",
               "holdout_mean", "holdout_std", "holdout_seeds", "holdout_published"]
    return rows[columns].sort_values("num_adversaries").reset_index(drop=True)


def learning_curves(metrics: pd.DataFrame, column: str = EPISODE_RETURN_MEAN) -> pd.DataFrame:
    """Mean and std over seeds of a metrics.csv column (episode_return_mean, or agent_std) at each env_steps:
    environment, method, env_steps, mean, std, seeds (iterations where it is NaN, such as those without a
    finished episode, are left out)."""
    finite = metrics[np.isfinite(metrics[column].astype(float))]
    grouped = finite.groupby(["environment", "method", ENV_STEPS], sort=True)[column]
    return pd.DataFrame({"mean": grouped.mean(), "std": grouped.std(ddof=1),
                         "seeds": grouped.size()}).reset_index()


def _verdict(paper_gap: float, our_gap: float, standard_error: float) -> str:
    """How our difference `a - b` stands to the paper's: supported, not supported, or within the seeds' noise."""
    if not np.isfinite(our_gap):
        return "not run"
    same_direction = np.sign(our_gap) == np.sign(paper_gap)
    if not np.isfinite(standard_error):
        return "same direction (no noise estimate)" if same_direction else "opposite direction (no noise estimate)"
    if abs(our_gap) <= FINDING_CLEAR_SE * standard_error:
        return "same direction, within noise" if same_direction else "opposite direction, within noise"
    return "supported" if same_direction else "not supported"


def _finding(environment, claim, metric, a, b, paper_a, paper_b, ours_a, ours_b, standard_error) -> dict:
    return {"environment": environment, "claim": claim, "metric": metric, "a": a, "b": b,
            "paper_a": paper_a, "paper_b": paper_b, "paper_gap": paper_a - paper_b,
            "ours_a": ours_a, "ours_b": ours_b, "ours_gap": ours_a - ours_b, "ours_gap_se": standard_error,
            "verdict": _verdict(paper_a - paper_b, ours_a - ours_b, standard_error)}


def _stand_ins(a: str, b: str, paper_name_a: str, paper_name_b: str) -> list[str]:
    """What a finding's claim says of a method checked against another's published numbers (`paper_counterpart`)."""
    return [f"{ours} against the paper's {theirs}" for ours, theirs in ((a, paper_name_a), (b, paper_name_b))
            if ours != theirs]


def findings_table(environment: str, main: pd.DataFrame, swaps: dict[str, pd.DataFrame],
                   published: dict) -> pd.DataFrame:
    """The paper's findings for one environment, each checked against ours: one row per comparison.

    The findings are read off the published numbers, not written down by hand: for every pair of methods that
    both the paper and this study ran, and every metric of the main table (nominal, validation-grid mean,
    holdout mean, worst grid cell), the paper's difference `a - b` is a finding when it is at least
    FINDING_MIN_RELATIVE_GAP of |b|; pairs are each method against PPO, and each population against its one
    adversary (`single_adversary_of`: `rap-3-nominal-20` against `adversary-nominal-20`). A `-nominal-P` variant
    of a method the paper ran is checked against that method's numbers (`paper_counterpart`; the default `fast`
    preset's RAP-3 is `rap-3-nominal-20`, docs/DESIGN.md decision 11),
    and its claim says whose numbers they are: the paper's direction applied to the variant, never a published
    value of the variant's own (the main table keeps "not published" for it). `swaps` maps a method to its swap
    matrix; its off-diagonal / diagonal mean (`swap_summary`; 1 = its agents do as well against other seeds'
    adversaries as against their own) beside the paper's (its counterpart's, as above) gives one more finding per
    pair of swapped methods.

    Our difference's standard error comes from the seeds' spread, sqrt(std_a^2 / n_a + std_b^2 / n_b); the worst
    cell and the swap ratio have none. Verdicts: "supported" (same sign, beyond FINDING_CLEAR_SE standard
    errors), "not supported" (opposite sign, beyond), "... within noise", "... (no noise estimate)", "not run".
    Columns: environment, claim, metric, a, b, paper_a, paper_b, paper_gap, ours_a, ours_b, ours_gap,
    ours_gap_se, verdict.
    """
    rows = []
    ran = list(main["method"])
    pairs = [(m, PPO) for m in ran if m != PPO and PPO in ran]
    pairs += [(m, single) for m in ran if (single := single_adversary_of(m, ran)) is not None]
    counterpart = {m: paper_counterpart(published, m) for m in ran}
    for a, b in pairs:
        paper_name_a, paper_name_b = counterpart[a], counterpart[b]
        stand_ins = _stand_ins(a, b, paper_name_a, paper_name_b)
        for metric, label in FINDING_METRICS.items():
            paper_a, paper_b = _published(published, paper_name_a, metric), _published(published, paper_name_b, metric)
            if not (np.isfinite(paper_a) and np.isfinite(paper_b)) or paper_a == paper_b or \
                    abs(paper_a - paper_b) < FINDING_MIN_RELATIVE_GAP * abs(paper_b):
                continue  # no direction to check (two published zeros pass the relative test)
            column = "worst_cell_mean" if metric == "worst_cell" else f"{metric}_mean"
            ours_a, ours_b = _lookup(main, a, column), _lookup(main, b, column)
            standard_error = float("nan")
            if metric != "worst_cell":
                terms = [_lookup(main, m, f"{metric}_std") ** 2 / _lookup(main, m, f"{metric}_seeds") for m in (a, b)]
                standard_error = float(np.sqrt(sum(terms)))
            higher = "higher" if paper_a > paper_b else "lower"
            claim = f"{a} has a {higher} {label} than {b}" + (f" ({'; '.join(stand_ins)})" if stand_ins else "")
            rows.append(_finding(environment, claim, metric, a, b, paper_a, paper_b, ours_a, ours_b,
                                 standard_error))
    swap_ratios = {}
    for method, matrix in swaps.items():
        diagonal, off_diagonal = swap_summary(matrix)
        swap_ratios[method] = off_diagonal / diagonal if diagonal else float("nan")
    paper_swaps = published.get("swap", {})
    paper_ratios = {m: v["off_diagonal"] / v["diagonal"] for m, v in paper_swaps.items() if v.get("diagonal")}
    paper_ratio_of = {m: paper_ratios[counterpart[m]] for m in ran
                      if m in swap_ratios and counterpart[m] in paper_ratios}
    swapped = list(paper_ratio_of)
    for i, a in enumerate(swapped):
        for b in swapped[i + 1:]:
            paper_a, paper_b = paper_ratio_of[a], paper_ratio_of[b]
            if paper_a == paper_b or abs(paper_a - paper_b) < FINDING_MIN_RELATIVE_GAP * abs(paper_b):
                continue  # no direction to check (two published zeros pass the relative test)
            first, second = (a, b) if paper_a > paper_b else (b, a)
            stand_ins = _stand_ins(first, second, counterpart[first], counterpart[second])
            rows.append(_finding(environment, f"{first}'s agents hold up better than {second}'s against other "
                                 "seeds' adversaries (swap off-diagonal / diagonal)"
                                 + (f" ({'; '.join(stand_ins)})" if stand_ins else ""), "swap_ratio", first, second,
                                 paper_ratio_of[first], paper_ratio_of[second], swap_ratios[first],
                                 swap_ratios[second], float("nan")))
    columns = ["environment", "claim", "metric", "a", "b", "paper_a", "paper_b", "paper_gap", "ours_a", "ours_b",
               "ours_gap", "ours_gap_se", "verdict"]
    return pd.DataFrame(rows, columns=columns)


# the attack suite's nominal case carries no adversary label; its attacked cases carry "attack_seed<k>"
ATTACK_NOMINAL_LABEL = ""


def attack_table(environment: str, methods: list[str], attack: pd.DataFrame) -> pd.DataFrame:
    """Per method, what a fresh adversary trained against the frozen agent does to it (paper hypothesis H1).

    `attack` holds the attack suite's episodes (`eval/attack.csv` of each run). Per seed: the agent's own
    nominal mean (the suite's case without an adversary), its mean over all attacked episodes, and the mean
    under its most damaging attacker; then mean and sample std across seeds of each. Columns: environment,
    method, seeds, attackers (per seed), nominal_mean, nominal_std, attacked_mean, attacked_std, worst_mean,
    worst_std, drop_pct (100 * (attacked - nominal) / |nominal| on the seed means).
    """
    rows = []
    for method in methods:
        episodes = attack[attack["method"] == method]
        if not len(episodes):
            continue
        nominal = episodes[episodes["adversary"] == ATTACK_NOMINAL_LABEL]
        attacked = episodes[episodes["adversary"] != ATTACK_NOMINAL_LABEL]
        per_seed_nominal = nominal.groupby("seed")["return"].mean()
        per_seed_attacked = attacked.groupby("seed")["return"].mean()
        per_seed_worst = attacked.groupby(["seed", "adversary"])["return"].mean().groupby("seed").min()
        attackers = attacked.groupby("seed")["adversary"].nunique()
        row = {"environment": environment, "method": method, "seeds": int(per_seed_attacked.size),
               "attackers": int(attackers.max()) if len(attackers) else 0}
        for name, values in (("nominal", per_seed_nominal), ("attacked", per_seed_attacked),
                             ("worst", per_seed_worst)):
            row[f"{name}_mean"] = float(values.mean()) if len(values) else float("nan")
            row[f"{name}_std"] = float(values.std(ddof=1)) if len(values) > 1 else float("nan")
        row["drop_pct"] = percent_change(row["attacked_mean"], row["nominal_mean"])
        rows.append(row)
    columns = ["environment", "method", "seeds", "attackers", "nominal_mean", "nominal_std", "attacked_mean",
               "attacked_std", "worst_mean", "worst_std", "drop_pct"]
    return pd.DataFrame(rows, columns=columns)


def attack_findings(environment: str, attacks: pd.DataFrame) -> pd.DataFrame:
    """Hypothesis H1 checked on the attack table: each RAP-n's agents keep a higher return under a fresh
    adversary than the single adversary's and than PPO's. The paper gives the direction, not a number
    (paper_a / paper_b are NaN, paper_gap +1 marks the direction). Columns as `findings_table`'s."""
    rows = []
    ran = list(attacks["method"])
    # every population (rap-N, rap-force-N, worst-k schedules, -nominal-P variants) against each single-adversary
    # baseline, its own one adversary among them (`single_adversary_of`), and PPO
    pairs = [(m, b) for m in ran if m.startswith(f"{RAP}-")
             for b in dict.fromkeys((ADVERSARY, RARL, single_adversary_of(m, ran), PPO)) if b in ran]
    for a, b in pairs:
        first, second = (attacks[attacks["method"] == m].iloc[0] for m in (a, b))
        standard_error = float(np.sqrt(sum(row["attacked_std"] ** 2 / row["seeds"] for row in (first, second))))
        row = _finding(environment, f"H1: {a}'s agents keep a higher return under a fresh adversary than {b}'s",
                       "attacked", a, b, float("nan"), float("nan"), float(first["attacked_mean"]),
                       float(second["attacked_mean"]), standard_error)
        row.update(paper_gap=1.0, verdict=_verdict(1.0, row["ours_gap"], standard_error))
        rows.append(row)
    columns = ["environment", "claim", "metric", "a", "b", "paper_a", "paper_b", "paper_gap", "ours_a", "ours_b",
               "ours_gap", "ours_gap_se", "verdict"]
    return pd.DataFrame(rows, columns=columns)


def uncertainty_table(environment: str, methods: list[str], episodes: pd.DataFrame) -> pd.DataFrame:
    """Per method, an uncertainty set's two judgements (issue 13): the mean over points and the worst point.

    Per seed: the mean return of each point over its episodes, then their mean and their minimum (the worst
    point, the other benchmarks' criterion, REFERENCE 10); then mean and sample std across seeds. The seed-
    averaged surface's worst point is named too. Columns: environment, method, seeds, points, mean_over_points,
    mean_over_points_std, worst_point_mean, worst_point_std, worst_of_averaged, worst_of_averaged_point.
    """
    rows = []
    for method in methods:
        chosen = episodes[episodes["method"] == method]
        if not len(chosen):
            continue
        per_point = chosen.groupby(["seed", "setting"], sort=False)["return"].mean()
        over_points = per_point.groupby("seed").mean()
        worst = per_point.groupby("seed").min()
        averaged = per_point.groupby("setting", sort=False).mean()
        rows.append({"environment": environment, "method": method, "seeds": int(over_points.size),
                     "points": int(averaged.size), "mean_over_points": float(over_points.mean()),
                     "mean_over_points_std": float(over_points.std(ddof=1)) if len(over_points) > 1 else float("nan"),
                     "worst_point_mean": float(worst.mean()),
                     "worst_point_std": float(worst.std(ddof=1)) if len(worst) > 1 else float("nan"),
                     "worst_of_averaged": float(averaged.min()), "worst_of_averaged_point": str(averaged.idxmin())})
    columns = ["environment", "method", "seeds", "points", "mean_over_points", "mean_over_points_std",
               "worst_point_mean", "worst_point_std", "worst_of_averaged", "worst_of_averaged_point"]
    return pd.DataFrame(rows, columns=columns)


def noise_table(environment: str, methods: list[str], episodes: pd.DataFrame) -> pd.DataFrame:
    """Per method and noise case (in the suite's case order): mean and sample std across seeds of each seed's
    mean return. Columns: environment, method, setting, mean, std, seeds."""
    per_seed = seed_values(episodes, by=("setting",))
    table = across_seeds(per_seed, by=("setting",))
    order = {setting: i for i, setting in enumerate(dict.fromkeys(episodes["setting"]))}
    method_order = {m: i for i, m in enumerate(methods)}
    table = table[table["method"].isin(methods)].copy()
    table["_order"] = table["method"].map(method_order) * len(order) + table["setting"].map(order)
    return table.sort_values("_order").drop(columns="_order").reset_index(drop=True)


# ------------------------------------------------------------------------------- the field's statistics
WORST_POINT = "worst point"  # a measure's task: each seed's lowest point mean of an uncertainty set
IMPROVEMENT_VERDICTS = ("{x} better", "{y} better", "within the interval")
ONE_SEED_VERDICT = "one seed: no interval, no verdict"  # one seed resamples to itself (a study in flight)


def too_few_seeds_for_a_verdict(*seed_counts: int) -> bool:
    """Whether a comparison of methods with these numbers of seeds gets ONE_SEED_VERDICT rather than a verdict:
    where either side has one seed, its bootstrap resamples that seed alone, so its interval is a point and says
    nothing of the spread (a study in flight). The one rule of the report's improvement table and the summary."""
    return min(seed_counts) < 2


def score_matrix(episodes: pd.DataFrame, method: str, worst_point: bool = False) -> np.ndarray:
    """One method's [seeds, 1] scores on a measure (rap.report.statistics): each seed's mean return over the
    measure's settings, each setting weighted alike (the main table's per-seed value); seeds that lack a setting
    are left out. With `worst_point`, each seed's lowest setting mean (an uncertainty set's worst point,
    REFERENCE 10)."""
    settings = setting_matrix(episodes, method)
    if not len(settings):
        return np.empty((0, 1))
    return (settings.min(axis=1) if worst_point else settings.mean(axis=1))[:, None]


def setting_matrix(episodes: pd.DataFrame, method: str) -> np.ndarray:
    """One method's [seeds, settings] mean returns, the settings in their first order (a performance profile's
    scores); seeds that lack a setting are left out."""
    chosen = episodes[episodes["method"] == method]
    if not len(chosen):
        return np.empty((0, 0))
    per_setting = chosen.groupby(["seed", "setting"], sort=False)["return"].mean().unstack("setting")
    return per_setting[list(dict.fromkeys(chosen["setting"]))].dropna().to_numpy()


def statistics_table(environment: str, methods: list[str], measures: dict[str, tuple[pd.DataFrame, bool]]) -> \
        pd.DataFrame:
    """Mean and IQM with 95% stratified-bootstrap intervals per (measure, method): `measures` maps a measure's
    name to (its per-episode table, whether it is a worst point). Columns: environment, measure, method, seeds,
    tasks, mean, mean_low, mean_high, iqm, iqm_low, iqm_high."""
    rows = []
    for measure, (episodes, worst_point) in measures.items():
        for method in methods:
            scores = score_matrix(episodes, method, worst_point)
            if not len(scores):
                continue
            row = {"environment": environment, "measure": measure, "method": method, "seeds": scores.shape[0],
                   "tasks": scores.shape[1]}
            for name, statistic in (("mean", mean_score), ("iqm", interquartile_mean)):
                point, low, high = bootstrap_interval(scores, statistic,
                                                      seeded_generator(environment, measure, method, name))
                row.update({name: point, f"{name}_low": low, f"{name}_high": high})
            rows.append(row)
    columns = ["environment", "measure", "method", "seeds", "tasks", "mean", "mean_low", "mean_high", "iqm",
               "iqm_low", "iqm_high"]
    return pd.DataFrame(rows, columns=columns)


def improvement_table(environment: str, methods: list[str], measures: dict[str, tuple[pd.DataFrame, bool]],
                      baseline: str = PPO) -> pd.DataFrame:
    """The probability of improvement of every other method over `baseline` per measure, with its 95% interval
    and a verdict: "X better" where the interval lies above 1/2, "PPO better" where below, else "within the
    interval"; none where either side has one seed (ONE_SEED_VERDICT). Columns: environment, measure, method,
    baseline, probability, low, high, verdict."""
    rows = []
    for measure, (episodes, worst_point) in measures.items():
        reference = score_matrix(episodes, baseline, worst_point)
        if not len(reference):
            continue
        for method in methods:
            scores = score_matrix(episodes, method, worst_point)
            if method == baseline or not len(scores) or scores.shape[1] != reference.shape[1]:
                continue
            probability, low, high = improvement_interval(
                scores, reference, seeded_generator(environment, measure, method, baseline, "improvement"))
            better, worse, neither = IMPROVEMENT_VERDICTS
            verdict = (better if low > 0.5 else worse if high < 0.5 else neither).format(x=method, y=baseline)
            if too_few_seeds_for_a_verdict(len(scores), len(reference)):
                verdict = ONE_SEED_VERDICT
            rows.append({"environment": environment, "measure": measure, "method": method, "baseline": baseline,
                         "probability": probability, "low": low, "high": high, "verdict": verdict})
    columns = ["environment", "measure", "method", "baseline", "probability", "low", "high", "verdict"]
    return pd.DataFrame(rows, columns=columns)


def single_adversary_of(method: str, methods: list[str]) -> str | None:
    """The one-adversary method among `methods` that a population `method` is set against (the paper's H2:
    does a population beat one adversary?): of the same kind and the same share of episodes without an
    adversary, so that only the population differs (`rap-3-nominal-20` -> `adversary-nominal-20`,
    `rap-force-3` -> `rarl`, `rap-5-worst-2` -> `adversary`); None for a method without a population or
    where that method is not in the study."""
    plain, nominal_percent = split_nominal(method)
    base, kind = split_adversary_kind(split_schedule(plain)[0])
    if not base.startswith(f"{RAP}-"):
        return None
    single = method_name(1, adversary_kind=kind, nominal_percent=nominal_percent)
    return single if single in methods else None


def population_improvements(environment: str, methods: list[str],
                            measures: dict[str, tuple[pd.DataFrame, bool]]) -> pd.DataFrame:
    """`improvement_table` of every population method over its one adversary (`single_adversary_of`), in
    `methods`' order; the same columns, empty where no population has its one adversary in the study."""
    tables = [improvement_table(environment, [method], measures, baseline=single)
              for method in methods if (single := single_adversary_of(method, methods)) is not None]
    tables = [table for table in tables if len(table)]
    return pd.concat(tables, ignore_index=True) if tables else improvement_table(environment, [], {})


# ------------------------------------------------------------------------------------------------ posture
def posture_seeds(episodes: pd.DataFrame) -> pd.DataFrame:
    """Each seed's posture on the nominal robot, from the posture suite's episodes: environment, method, seed,
    upright_share (the mean over its episodes of each one's share of steps with the torso up), return (mean),
    upright (upright_share > UPRIGHT_MAJORITY: the torso up for most of the seed's time)."""
    keys = ["environment", "method", "seed"]
    seeds = episodes.groupby(keys, sort=False)[[UPRIGHT_SHARE, "return"]].mean().reset_index()
    seeds["upright"] = seeds[UPRIGHT_SHARE] > UPRIGHT_MAJORITY
    return seeds


def posture_baselines(methods: list[str]) -> list[str]:
    """The methods every other method's upright count is tested against: PPO, and the first one-adversary
    method (whose count a population's is set beside: does the population change the odds?)."""
    single = [m for m in methods if split_nominal(m)[0] == ADVERSARY]
    return [m for m in (PPO, *single[:1]) if m in methods]


POOLED_PREFIX = "populations pooled: "  # posture_table's row of every population method's seeds together


def posture_table(environment: str, methods: list[str], seeds: pd.DataFrame,
                  populations: list[str] = ()) -> pd.DataFrame:
    """Per method, how many seeds run upright (`posture_seeds`): seeds, upright (count), share with its 95%
    Wilson interval (share_low, share_high), the mean nominal return of its upright seeds and of its others
    (upright_return, other_return; NaN for none), and Fisher's exact two-sided p-value of its count against each
    baseline's (`p_vs_<baseline>`, `posture_baselines`; NaN against itself). With two or more `populations`
    (the methods with two or more adversaries) a last row pools their seeds, method `populations pooled: A + B`:
    does a population, whatever its size, change the odds against one adversary?"""
    counts = {}
    for method in methods:
        chosen = seeds[seeds["method"] == method]
        if len(chosen):
            counts[method] = (int(chosen["upright"].sum()), len(chosen), chosen)
    baselines = [b for b in posture_baselines(list(counts)) if b in counts]
    pooled = [m for m in populations if m in counts]
    if len(pooled) >= 2:
        chosen = seeds[seeds["method"].isin(pooled)]
        counts[POOLED_PREFIX + " + ".join(pooled)] = (int(chosen["upright"].sum()), len(chosen), chosen)
    rows = []
    for method, (upright, total, chosen) in counts.items():
        low, high = wilson_interval(upright, total)
        row = {"environment": environment, "method": method, "seeds": total, "upright": upright,
               "share": upright / total, "share_low": low, "share_high": high,
               "upright_return": chosen.loc[chosen["upright"], "return"].mean(),
               "other_return": chosen.loc[~chosen["upright"], "return"].mean()}
        for baseline in baselines:
            row[f"p_vs_{baseline}"] = (float("nan") if baseline == method
                                       else fisher_exact(upright, total, *counts[baseline][:2]))
        rows.append(row)
    columns = ["environment", "method", "seeds", "upright", "share", "share_low", "share_high", "upright_return",
               "other_return", *(f"p_vs_{b}" for b in baselines)]
    return pd.DataFrame(rows, columns=columns)

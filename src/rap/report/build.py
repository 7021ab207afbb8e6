"""`build_report(DIR)`: DIR/report.md with figures (DIR/figures/*.png) and tables (DIR/tables/*.csv).

Every number in the report comes from the study's files (rap.report.data) or from published.json; the report
can be redrawn at any time (`rap report DIR`), also while a study is still running (it shows what is there).
Files are written atomically; figures and tables that a redraw no longer produces are removed.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from rap.report.data import (PAPER_HOLDOUT_ROWS_EXCHANGED, discover_runs, load_adversary_metrics,
                             load_hparam_selection, load_metrics, load_published, load_published_m2td3, load_suite,
                             load_suite_records, load_swaps, method_sort_key, published_for, published_for_methods,
                             published_m2td3_for, read_study)
from rap.report.figures import (attack_figure, friction_profile_figure, learning_curve_figure, noise_figure,
                                performance_profile_figure, posture_figure, sweep_figure)
from rap.report.statistics import BOOTSTRAP_REPS, BOOTSTRAP_SEED, performance_profile, seeded_generator
from rap.report.tables import (ATTACK_NOMINAL_LABEL, FINDING_CLEAR_SE, FINDING_MIN_RELATIVE_GAP, GRID_QUANTILE,
                               POOLED_PREFIX, TRAINING_TAIL, WORST_POINT, adversaries_in_training, attack_findings,
                               attack_table, cell_means, findings_table, friction_profile, holdout_tests_table,
                               improvement_table, learning_curves, main_table, noise_table, population_improvements,
                               posture_seeds, posture_table, setting_matrix, statistics_table, swap_summary,
                               sweep_table, uncertainty_table)
from rap.util.files import atomic_write
from rap.util.heatmap import annotated_heatmap, grid_cells_heatmap, swap_matrix_heatmap
from rap.util.names import ADVERSARY_STD, AGENT_STD, DR, PPO, VALIDATION_RETURN, split_dr_range
from rap.util.text import action_mode, counted

__all__ = ["REPORT_FILE", "build_report"]

REPORT_FILE = "report.md"
MAIN_SUITES = ("nominal", "grid", "holdout")
NOT_PUBLISHED = "not published"
NOT_RUN = "not run"


# ------------------------------------------------------------------------------------------------ files
class _Writer:
    """Writes the report's files and remembers them, so that stale ones can be removed afterwards."""

    def __init__(self, study_dir: Path) -> None:
        self.study_dir = study_dir
        self.written: set[Path] = set()

    def table(self, frame: pd.DataFrame, name: str) -> str:
        path = self.study_dir / "tables" / name
        atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))
        self.written.add(path)
        return f"tables/{name}"

    def figure(self, fig: Figure, name: str) -> str:
        path = self.study_dir / "figures" / name
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
        self.written.add(path)
        return f"figures/{name}"

    def text(self, text: str, name: str) -> Path:
        path = self.study_dir / name

        def write(tmp: str) -> None:
            with open(tmp, "w") as handle:
                handle.write(text)

        atomic_write(path, write)
        return path

    def remove_stale(self) -> None:
        for folder, suffix in (("figures", ".png"), ("tables", ".csv")):
            for path in (self.study_dir / folder).glob(f"*{suffix}"):
                if path not in self.written:
                    path.unlink()


# ----------------------------------------------------------------------------------------------- format
def _finite(value) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def _ours(mean: float, std: float = float("nan")) -> str:
    if not _finite(mean):
        return NOT_RUN
    return f"{mean:.0f} ± {std:.0f}" if _finite(std) else f"{mean:.0f}"


def _paper(value: float, plus_minus: float = float("nan")) -> str:
    if not _finite(value):
        return NOT_PUBLISHED
    return f"{value:.0f} ± {plus_minus:.0f}" if _finite(plus_minus) else f"{value:.0f}"


def _pct(value: float, missing: str) -> str:
    return f"{value:+.1f}%" if _finite(value) else missing


def _markdown_table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def _dir_name(method: str) -> str:
    return method.replace("-", "")


def _variants(records: pd.DataFrame, column: str, say) -> str:
    """`say(value)` of the one value of `column` across the runs' records, or each value with its count of runs
    where they differ."""
    pairs = records[["run_dir", column]].dropna().drop_duplicates()
    counts = pairs[column].value_counts(sort=False)
    if len(counts) == 1:
        return say(counts.index[0])
    return " and ".join(f"{say(value)} ({counted(count, 'run')})" for value, count in counts.items())


def _measured(records: pd.DataFrame, per: str = "setting") -> str:
    """How a table's numbers were measured, read from its runs' eval/*.json: `sampled actions, 20 episodes per
    setting` (every variant with its count of runs where runs differ)."""
    if not len(records):
        return "actions and episodes not recorded (no eval/*.json)"
    return _mode(records) + ", " + _episodes(records, per)


def _episodes(records: pd.DataFrame, per: str = "setting") -> str:
    """`20 episodes per setting`, each variant with its count of runs where runs differ (`_variants`)."""
    return _variants(records, "episodes_per_setting", lambda n: f"{counted(n, 'episode')} per {per}")


def _measured_by_suite(records: dict[str, pd.DataFrame]) -> str:
    """`_measured` of several suites' runs, their episodes suite by suite where the suites differ: `sampled
    actions, 20 episodes per setting (nominal, holdout) and 10 episodes per setting (grid)`, as where a study's
    `suite_options` cut one suite's episodes (docs/STUDY_DIR.md, "Choosing a suite's coverage"). Counting runs
    there, as `_measured` of them all together would, reads as runs that differ, where each run differs from
    itself between suites."""
    present = {suite: table for suite, table in records.items() if len(table)}
    if not present:
        return _measured(pd.DataFrame())
    said: dict[str, list[str]] = {}
    for suite, table in present.items():
        said.setdefault(_episodes(table), []).append(suite)
    episodes = next(iter(said)) if len(said) == 1 else \
        " and ".join(f"{text} ({', '.join(suites)})" for text, suites in said.items())
    return f"{_mode(pd.concat(present.values()))}, {episodes}"


def _mode(records: pd.DataFrame) -> str:
    """The action mode alone, for a figure's title: `sampled actions`."""
    return _variants(records, "stochastic", lambda v: action_mode(bool(v))) if len(records) else "actions not recorded"


def _seed_counts(seeds) -> list[int]:
    return sorted({int(s) for s in seeds if _finite(s) and s > 0})


def _spread(seeds) -> str:
    """What a table's `±` and a figure's error bars are, given the seeds behind each of its numbers: `mean ± std
    over 3 seeds`, or for one seed `1 seed, no spread` (no ± and no bars then)."""
    counts = _seed_counts(seeds)
    if not counts or counts[-1] == 1:
        return "1 seed, no spread"
    if len(counts) == 1:
        return f"mean ± std over {counts[0]} seeds"
    return f"mean ± std over {counts[0]}-{counts[-1]} seeds" + (" (no ± for 1)" if counts[0] == 1 else "")


def _over_seeds(seeds) -> str:
    """A seed-averaged figure's `averaged over 3 seeds`, or `1 seed`."""
    counts = _seed_counts(seeds)
    if not counts or counts[-1] == 1:
        return "1 seed"
    return f"averaged over {counts[-1]} seeds" if len(counts) == 1 else f"averaged over {counts[0]}-{counts[-1]} seeds"


# --------------------------------------------------------------------------------------------- sections
def _header(study_dir: Path, study: dict | None, runs: pd.DataFrame, suites: dict[str, pd.DataFrame],
            published: dict) -> list[str]:
    name = study["name"] if study else study_dir.name
    lines = [f"# Study report: {name}", "",
             # the directory is not named: a report redrawn from another working directory, or after the study
             # moved, is the same file byte for byte
             "Drawn by `rap report DIR` (DIR: this study's directory) from the study's saved files only (run "
             "configs, metrics.csv, eval/*.csv, swap/*); redraw it at any time with the same command.", ""]
    if study:
        mode = "stochastic (sampled) actions" if study["stochastic"] else "deterministic (mean) actions"
        overrides = ", ".join(f"{k}={v}" for k, v in sorted(study.get("train_overrides", {}).items())) or "none"
        lines += [
            "Study settings (study.json): "
            f"environments {', '.join(study['environments'])}; methods {', '.join(study['methods'])}; "
            f"seeds {', '.join(map(str, study['seeds']))}; {study['total_steps']:,} env steps per run, preset "
            f"`{study['preset']}`; train overrides: {overrides}; hyper-parameter selection: "
            f"{'yes' if study['select_hparams'] else 'no'}; evaluation: {counted(study['episodes'], 'episode')} per "
            f"setting, {mode}, evaluation seed {study['eval_seed']}.", ""]
    else:
        lines += ["This directory has no study.json: runs were found by their config.json alone.", ""]
    counts = ", ".join(f"{suite} {table[['environment', 'method', 'seed']].drop_duplicates().shape[0]}"
                       for suite, table in suites.items())
    lines += [f"Runs found: {len(runs)} ({int(runs['finished'].sum())} finished training); runs with results per "
              f"suite: {counts or 'none'}.", ""]
    lines += [f"Paper numbers (\"paper\" columns) come from src/rap/report/published.json: {published['title']}. "
              "Sources:", ""]
    lines += [f"- {what}: {source}" for what, source in published["sources"].items()]
    lines += ["", "Conventions: a run's value on a suite is its mean return over all the suite's episodes; "
              "\"mean ± std\" is across seeds (sample std; no ± for one seed); % change is 100 * (method - PPO) / "
              "|PPO| on the seed means, as in the paper's Table 1; the worst grid cell is the lowest cell after "
              f"averaging each cell over seeds; grid p{GRID_QUANTILE * 100:.0f} is the "
              f"{GRID_QUANTILE * 100:.0f}th percentile of those seed-averaged cell means. \"{NOT_RUN}\": the study "
              f"has no result for it (yet); \"{NOT_PUBLISHED}\": the paper gives no number for it. Each table and "
              "figure names how its numbers were measured (sampled or deterministic actions, episodes per setting: "
              "read from the runs' eval/*.json). Every suite of a run plays the same episodes: episode e of every "
              "setting starts from the same initial state and, with sampled actions, meets the same action noise, "
              "so one setting measured by two suites (the nominal robot in the nominal suite and in the attack "
              "suite's case without an adversary) is one measurement; the attack section says where its files "
              "show otherwise.", ""]
    return lines


def _main_section(main: pd.DataFrame, writer: _Writer, environment: str, measured: str) -> list[str]:
    headers = ["method", "seeds", "nominal", "paper", "grid mean", "paper", "grid vs PPO", "paper",
               "worst grid cell", "paper", f"grid p{GRID_QUANTILE * 100:.0f}", "paper", "holdout mean", "paper",
               "holdout vs PPO", "paper"]
    rows = []
    for row in main.itertuples(index=False):
        seeds = max((int(s) for s in (row.nominal_seeds, row.grid_seeds, row.holdout_seeds) if _finite(s)),
                    default=0)
        baseline = row.method == PPO
        worst = f"{row.worst_cell_mean:.0f} ({row.worst_cell})" if _finite(row.worst_cell_mean) else NOT_RUN
        rows.append([
            row.method, seeds, _ours(row.nominal_mean, row.nominal_std), _paper(row.nominal_published),
            _ours(row.grid_mean, row.grid_std), _paper(row.grid_published),
            "baseline" if baseline else _pct(row.grid_change_pct, NOT_RUN),
            "baseline" if baseline else _pct(row.grid_change_pct_published, NOT_PUBLISHED),
            worst, _paper(row.worst_cell_published), _ours(row.grid_p10), NOT_PUBLISHED,
            _ours(row.holdout_mean, row.holdout_std), _paper(row.holdout_published),
            "baseline" if baseline else _pct(row.holdout_change_pct, NOT_RUN),
            "baseline" if baseline else _pct(row.holdout_change_pct_published, NOT_PUBLISHED),
        ])
    csv = writer.table(main, f"{environment}_main.csv")
    seeds = [s for column in ("nominal_seeds", "grid_seeds", "holdout_seeds") for s in main[column]]
    return ["### Main table", "", "Validation grid and holdout means per method (the paper's Table 1, with its "
            "nominal and worst-cell numbers from docs/REFERENCE.md section 5); ours: "
            f"{_spread(seeds)}, {measured}.", "", _markdown_table(headers, rows), "",
            f"Table: [{csv}]({csv})", ""]


def _findings_section(findings: pd.DataFrame, writer: _Writer, environment: str) -> list[str]:
    if not len(findings):
        return []

    def number(value: float) -> str:
        return f"{value:.2f}" if abs(value) < 10 else f"{value:.0f}"

    rows = []
    for row in findings.itertuples(index=False):
        ours = f"{number(row.ours_a)} vs {number(row.ours_b)}" if _finite(row.ours_gap) else NOT_RUN
        gap = number(row.ours_gap) if _finite(row.ours_gap) else NOT_RUN
        if _finite(row.ours_gap_se):
            gap += f" ± {number(FINDING_CLEAR_SE * row.ours_gap_se)}"
        rows.append([row.claim, f"{number(row.paper_a)} vs {number(row.paper_b)}", ours, gap, row.verdict])
    csv = writer.table(findings, f"{environment}_findings.csv")
    counts = findings["verdict"].value_counts()
    summary = "; ".join(f"{verdict}: {count}" for verdict, count in counts.items())
    return ["### The paper's findings, checked", "",
            "Each row is a difference the paper's own numbers show (at least "
            f"{FINDING_MIN_RELATIVE_GAP:.0%} of the second method's value), with ours for the same comparison. Our "
            f"gap is shown ± {FINDING_CLEAR_SE:g} standard errors from the seeds' spread; \"supported\" means the "
            "same sign beyond that band, \"not supported\" the opposite sign beyond it. A small study's budget and "
            "seeds are far below the paper's (its sources above), so this tests each difference's direction, not "
            "its size.", "",
            _markdown_table(["finding (paper)", "paper", "ours", "our gap", "verdict"], rows), "",
            f"Verdicts: {summary}.", "", f"Table: [{csv}]({csv})", ""]


def _uncertainty_episodes(study_dir: Path, env_runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Every uncertainty set any run was evaluated on: {result stem (`uncertainty_m2td3-2d`): its per-episode
    table}, read once for the set's own section and for the field's statistics."""
    stems = sorted({path.stem for run in env_runs.itertuples(index=False)
                    for path in (study_dir / run.run_dir / "eval").glob("uncertainty_*.json")})
    tables = {stem: load_suite(study_dir, env_runs, stem) for stem in stems}
    return {stem: table for stem, table in tables.items() if len(table)}


def _statistic_measures(env_suites: dict[str, pd.DataFrame], uncertainty: dict[str, pd.DataFrame]) -> \
        dict[str, tuple[pd.DataFrame, bool]]:
    """The measures the field's statistics cover: nominal, grid and holdouts, then each uncertainty set's mean
    over points and worst point ({name: (per-episode table, is a worst point)})."""
    measures = {suite: (env_suites[suite], False) for suite in MAIN_SUITES if len(env_suites.get(suite, ()))}
    for stem, episodes in uncertainty.items():
        name = stem.removeprefix("uncertainty_")
        measures[f"{name} mean"] = (episodes, False)
        measures[f"{name} {WORST_POINT}"] = (episodes, True)
    return measures


def _interval(point: float, low: float, high: float) -> str:
    return f"{point:.0f} [{low:.0f}, {high:.0f}]"


def _statistics_section(measures: dict[str, tuple[pd.DataFrame, bool]], methods: list[str], writer: _Writer,
                        environment: str) -> list[str]:
    if not measures:
        return []
    stats = statistics_table(environment, methods, measures)
    improvements = improvement_table(environment, methods, measures)
    against_single = population_improvements(environment, methods, measures)
    if len(against_single):  # the paper's H2 (section 6.1): a population against one adversary, not only PPO
        improvements = pd.concat([improvements, against_single], ignore_index=True)
    stats_csv = writer.table(stats, f"{environment}_statistics.csv")
    rows = [[r.measure, r.method, r.seeds, _interval(r.mean, r.mean_low, r.mean_high),
             _interval(r.iqm, r.iqm_low, r.iqm_high)] for r in stats.itertuples(index=False)]
    lines = ["### The field's statistics (interquartile means, bootstrap intervals)", "",
             "The protocol of Agarwal et al. 2021 (rliable's, docs/STATISTICS.md). A method's score on a measure "
             "is one value per seed, as in the main table (its mean over the grid's cells, the holdout tests or "
             "a set's points, or its worst point). The mean and the interquartile mean (IQM: the mean of the "
             "middle half of the seeds' scores) each with its 95% bootstrap interval "
             f"({BOOTSTRAP_REPS:,} resamples of the seeds, seeded: {BOOTSTRAP_SEED} and the measure's names; "
             "one robot is one stratum, so within a robot the stratified bootstrap resamples its seeds).", "",
             _markdown_table(["measure", "method", "seeds", "mean [95% CI]", "IQM [95% CI]"], rows), "",
             f"Table: [{stats_csv}]({stats_csv})", ""]
    if len(improvements):
        improvements_csv = writer.table(improvements, f"{environment}_improvement.csv")
        rows = [[r.measure, f"{r.method} over {r.baseline}", f"{r.probability:.2f} [{r.low:.2f}, {r.high:.2f}]",
                 r.verdict] for r in improvements.itertuples(index=False)]
        baselines = [text for text, present in (
            ("PPO for every method", (improvements["baseline"] == PPO).any()),
            ("for each population its one adversary (the same kind of adversary and the same share of episodes "
             "without one, so that only the population differs: the paper's H2)", len(against_single) > 0))
            if present]
        lines += ["The probability of improvement of a method over a baseline: the chance that a seed of the "
                  "method scores above a seed of the baseline on the measure (ties count half), with its 95% "
                  "interval (both methods' seeds resampled apart). A verdict needs the interval to exclude 1/2. "
                  f"The baselines: {', and '.join(baselines)}.", "",
                  _markdown_table(["measure", "comparison", "P(better) [95% CI]", "verdict"], rows), "",
                  f"Table: [{improvements_csv}]({improvements_csv})", ""]
    if "holdout" in measures:
        episodes = measures["holdout"][0]
        scores = {method: setting_matrix(episodes, method) for method in methods}
        scores = {method: matrix for method, matrix in scores.items() if len(matrix)}
        everything = np.concatenate([matrix.ravel() for matrix in scores.values()])
        thresholds = np.linspace(everything.min(), everything.max(), 101)
        profiles = {method: performance_profile(matrix, thresholds,
                                                seeded_generator(environment, "holdout", method, "profile"))
                    for method, matrix in scores.items()}
        path = writer.figure(performance_profile_figure(
            profiles, thresholds, f"{environment}: holdout tests A-H, performance profile (95% bands, seeds "
            "resampled)", "holdout"),
            f"{environment}_holdout_profile.png")
        lines += [f"![{environment} holdout performance profile]({path})", ""]
    return lines


def _p_value(value: float) -> str:
    return "" if not _finite(value) else "< 0.001" if value < 0.001 else f"{value:.3f}"


def _posture_section(posture: pd.DataFrame, methods: list[str], populations: list[str], writer: _Writer,
                     environment: str, measured: str) -> list[str]:
    if not len(posture):
        return []
    seeds = posture_seeds(posture)
    table = posture_table(environment, methods, seeds, populations)
    baselines = [column.removeprefix("p_vs_") for column in table.columns if column.startswith("p_vs_")]
    seeds_csv = writer.table(seeds, f"{environment}_posture_seeds.csv")
    table_csv = writer.table(table, f"{environment}_posture.csv")
    rows = [[r["method"], f"{r['upright']} of {r['seeds']} ({r['share_low']:.0%}-{r['share_high']:.0%})",
             *(_ours(r[column]) if _finite(r[column]) else "no such seed"
               for column in ("upright_return", "other_return")),
             *(_p_value(r[f"p_vs_{b}"]) for b in baselines)] for _, r in table.iterrows()]
    against = " and ".join(f"{b}'s" for b in baselines)
    lines = ["### Posture on the nominal robot: which seeds run upright", "",
             "The posture suite (`rap eval --suite posture`, docs/USAGE.md \"Posture\") replays the nominal "
             f"episodes ({measured}) and records the share of each episode's steps after which the torso points "
             "up. A seed runs upright when that share, averaged over its episodes, is above one half. Beside each "
             "count, the 95% Wilson interval of the share of seeds"
             + (f", and Fisher's exact two-sided p-value of the count against {against}" if baselines else "")
             + " (rap.report.statistics)"
             + ("; the last row pools the seeds of every method with a population of adversaries"
                if table["method"].str.startswith(POOLED_PREFIX).any() else "") + ".", "",
             _markdown_table(["method", "seeds upright (95% CI)", "nominal return, upright seeds",
                              "nominal return, the others", *(f"p vs {b}" for b in baselines)], rows), ""]
    upright, down = seeds.loc[seeds["upright"], "return"], seeds.loc[~seeds["upright"], "return"]
    if len(upright) and len(down):
        if down.max() < upright.min():
            lines += [f"Every seed whose torso is down most of the time scores at most {down.max():.0f}, every "
                      f"upright seed at least {upright.min():.0f}: a threshold on the nominal return anywhere "
                      f"between (their midpoint is {(down.max() + upright.min()) / 2:.0f}) sorts the seeds as "
                      "their posture does.", ""]
        else:
            lines += [f"The two postures' returns overlap (a seed with its torso down scores up to "
                      f"{down.max():.0f}, an upright one as little as {upright.min():.0f}): no threshold on the "
                      "nominal return sorts the seeds as their posture does.", ""]
    else:
        lines += [f"All {counted(len(seeds), 'seed')} " + ("run upright." if len(upright) else
                                                           "keep the torso down most of the time."), ""]
    path = writer.figure(posture_figure(seeds, [m for m in methods if m in set(seeds["method"])],
                                        f"{environment}: nominal return and posture of each seed"),
                         f"{environment}_posture.png")
    lines += [f"![{environment} posture]({path})", "", f"Tables: [{table_csv}]({table_csv}), "
              f"[{seeds_csv}]({seeds_csv}) (each seed's upright share and return)", ""]
    return lines


def _holdout_section(tests: pd.DataFrame, methods: list[str], writer: _Writer, environment: str,
                     measured: str) -> list[str]:
    if not len(tests):
        return []
    exchanged = PAPER_HOLDOUT_ROWS_EXCHANGED.get(environment)
    note = []
    if exchanged and tests["published_mean"].notna().any():
        first, second = exchanged
        note = [f"On {environment} the paper's rows printed {first} and {second} carry each other's labels, by "
                "the physics of its own test list (docs/REFERENCE.md section 3): its printed labels stand here "
                f"as published, so read our {first} against its {second} and our {second} against its {first}.",
                ""]
    headers = ["test"] + [h for m in methods for h in (m, "paper")]
    rows = []
    for test in sorted(tests["test"].unique()):
        row = [test]
        for method in methods:
            cell = tests[(tests["test"] == test) & (tests["method"] == method)].iloc[0]
            row += [_ours(cell["mean"], cell["std"]), _paper(cell["published_mean"], cell["published_pm"])]
        rows.append(row)
    csv = writer.table(tests, f"{environment}_holdout_tests.csv")
    return ["### Holdout tests A-H", "", f"Each seed's mean on the test, {_spread(tests['seeds'])} ({measured}); "
            "the paper's appendix gives mean ± its own spread (not a std across seeds).", "",
            _markdown_table(headers, rows), "", *note, f"Table: [{csv}]({csv})", ""]


def _grid_section(cells: pd.DataFrame, methods: list[str], writer: _Writer, environment: str,
                  records: pd.DataFrame) -> list[str]:
    if not len(cells):
        return []
    lines = ["### Validation grid per method (seed-averaged)", "", f"Measured with {_measured(records)}.", ""]
    for method in methods:
        method_cells = cells[cells["method"] == method]
        if not len(method_cells):
            continue
        title = (f"{environment} {method}\nmean return per cell, {_over_seeds(method_cells['seeds'])}, "
                 f"{_mode(records[records['method'] == method])}")
        fig = grid_cells_heatmap(method_cells, title)
        path = writer.figure(fig, f"{environment}_grid_{_dir_name(method)}.png")
        lines += [f"![{environment} {method} grid]({path})", ""]
    csv = writer.table(cells, f"{environment}_grid_cells.csv")
    return lines + [f"Table (every cell): [{csv}]({csv})", ""]



def _friction_section(grid: pd.DataFrame, methods: list[str], writer: _Writer, environment: str,
                      records: pd.DataFrame) -> list[str]:
    profile = friction_profile(grid) if len(grid) else pd.DataFrame()
    if not len(profile) or profile["friction_scale"].nunique() < 2:
        return []
    path = writer.figure(friction_profile_figure(profile, methods, f"{environment}: grid return by friction scale, "
                                                                   f"each seed ({_mode(records)})"),
                         f"{environment}_friction_profile.png")
    csv = writer.table(profile, f"{environment}_friction_profile.csv")
    return ["### Return by friction scale, each seed", "",
            f"Measured with {_measured(records)}. Each seed's validation-grid return at each friction scale, "
            "averaged over the masses (the table has the mean episode length too). The seed-averaged grid above "
            "can hide a seed whose gait needs friction: its line falls at the low end, its episodes ending early.",
            "", f"![{environment} friction profile]({path})", "", f"Table: [{csv}]({csv})", ""]


def _swap_section(swaps: list[dict], published: dict, writer: _Writer, environment: str) -> list[str]:
    mine = sorted((s for s in swaps if s["environment"] == environment), key=lambda s: method_sort_key(s["method"]))
    if not mine:
        return []
    rows, figures, records = [], [], []
    for swap in mine:
        diagonal, off_diagonal = swap_summary(swap["matrix"])
        paper = published.get("swap", {}).get(swap["method"], {})
        paper_diagonal = float(paper.get("diagonal", float("nan")))
        paper_off = float(paper.get("off_diagonal", float("nan")))
        runs = len(swap["matrix"])
        rows.append([swap["method"], runs, _ours(diagonal), _paper(paper_diagonal), _ours(off_diagonal),
                     _paper(paper_off)])
        records.append({"environment": environment, "method": swap["method"], "runs": runs,
                        "diagonal_mean": diagonal, "off_diagonal_mean": off_diagonal,
                        "diagonal_published": paper_diagonal, "off_diagonal_published": paper_off})
        mode = action_mode(bool(swap["stochastic"])) if swap.get("stochastic") is not None else "actions not recorded"
        title = f"{environment} {swap['method']}\nagent of run (rows) vs adversaries of run (columns), {mode}"
        fig = swap_matrix_heatmap(swap["matrix"], title)
        path = writer.figure(fig, f"{environment}_swap_{_dir_name(swap['method'])}.png")
        figures += [f"![{environment} {swap['method']} swap matrix]({path})", ""]
    csv = writer.table(pd.DataFrame(records), f"{environment}_swap.csv")
    headers = ["method", "seeds", "diagonal mean", "paper", "off-diagonal mean", "paper"]
    records = pd.DataFrame([{"run_dir": swap["method"], "stochastic": swap.get("stochastic"),
                             "episodes_per_setting": swap.get("episodes")} for swap in mine])
    measured = _measured(records, per="adversary") if records["stochastic"].notna().any() else \
        "actions and episodes not recorded"
    return (["### Swap matrices", "", "Agent of seed i against the adversaries of seed j on the nominal robot "
             "(each cell averages all of seed j's adversaries): diagonal = its own adversaries; "
             f"{measured}.", "",
             _markdown_table(headers, rows), "", f"Table: [{csv}]({csv})", ""] + figures)


def _nominal_note(attack: pd.DataFrame, nominal: pd.DataFrame, attack_records: pd.DataFrame,
                  nominal_records: pd.DataFrame) -> str:
    """Whether the attack table's nominal column is the main table's nominal measurement, and if not, why: the
    attack suite's episodes without an adversary against the nominal suite's, run by run."""
    own = attack[attack["adversary"] == ATTACK_NOMINAL_LABEL].groupby(["method", "seed"])["return"].mean()
    if not len(nominal):
        return ("Its nominal column is the attack suite's own episodes without an adversary (these runs have no "
                "nominal suite to compare it with).")
    both = pd.concat({"attack": own, "nominal": nominal.groupby(["method", "seed"])["return"].mean()},
                     axis=1).dropna()
    if not len(both):
        return "Its nominal column is the attack suite's own episodes without an adversary."
    same = np.isclose(both["attack"], both["nominal"], rtol=1e-9, atol=1e-9)
    if same.all():
        return ("Its nominal column is the attack suite's episodes without an adversary, which are the nominal "
                "suite's own episodes (the same initial states and action noise): for the same runs it is the main "
                "table's nominal, number for number.")
    differing = both[~same]
    keys = ["method", "seed"]
    options = ["stochastic", "episodes_per_setting", "eval_seed"]
    merged = differing.reset_index().merge(attack_records[keys + options + ["action_noise"]], on=keys, how="left") \
        .merge(nominal_records[keys + options + ["action_noise"]], on=keys, how="left", suffixes=("", "_nominal"))
    example = ", ".join(f"{method} {group['attack'].mean():.0f} here against {group['nominal'].mean():.0f} in the "
                        f"nominal suite" for method, group in merged.groupby("method", sort=False))
    head = (f"Its nominal column is the attack suite's episodes without an adversary; on "
            f"{len(differing)} of {counted(len(both), 'run')} it is not the main table's nominal measurement "
            f"({example}): ")
    known = merged[options].notna().all(axis=1) & merged[[f"{o}_nominal" for o in options]].notna().all(axis=1)
    if not known.any():
        return head + "their eval/*.json, which would say how each was measured, are missing."
    other = [option for option in options if (merged[option] != merged[f"{option}_nominal"])[known].any()]
    if other:
        return head + (f"the two suites were evaluated with other {', '.join(other)} (eval/attack.json against "
                       "eval/nominal.json).")
    if merged["stochastic"].eq(True).all() and (merged["action_noise"].isna()
                                                    | merged["action_noise_nominal"].isna()).any():
        return head + ("those evaluations drew the sampled actions' noise per batch, before rap drew it per episode "
                       "(their eval/*.json have no action_noise), so an episode's noise depended on the other "
                       "episodes of its batch and the attack suite's no-adversary episodes are a second sample of "
                       "the nominal return, not the nominal suite's episodes. Re-evaluating both suites with this "
                       "rap makes them one measurement.")
    return head + "the files do not say why."


def _attack_section(attacks: pd.DataFrame, findings: pd.DataFrame, records: pd.DataFrame, note: str,
                    writer: _Writer, environment: str, kind: str = "action") -> list[str]:
    """The attack table, figure and H1 check of one attacker kind: `action` (eval/attack.*, the paper's
    adversary) or `force` (eval/attack_force.*, RARL's force adversaries); `records` their runs' eval json
    (budget, actions), `note` what the nominal column is (`_nominal_note`)."""
    if not len(attacks):
        return []
    stem = "attack" if kind == "action" else f"attack_{kind}"
    rows = [[r.method, r.seeds, r.attackers, _ours(r.nominal_mean, r.nominal_std),
             _ours(r.attacked_mean, r.attacked_std), _ours(r.worst_mean, r.worst_std), _pct(r.drop_pct, NOT_RUN)]
            for r in attacks.itertuples(index=False)]
    headers = ["method", "seeds", "attackers per seed", "nominal", "under attack (mean)", "most damaging attacker",
               "change"]
    force = kind == "force"
    what = "force adversaries" if force else "adversaries"
    spread = _spread(attacks["seeds"])
    path = writer.figure(attack_figure(attacks, f"{environment}: fresh {what} against the frozen agents\n"
                                                f"({spread}, {_mode(records)})"), f"{environment}_{stem}.png")
    csv = writer.table(attacks, f"{environment}_{stem}.csv")
    budget = (_variants(records, "attack_steps", lambda n: f"{int(n):,} env steps each")
              if len(records) and records["attack_steps"].notna().any() else
              f"the budget in each run's eval/{stem}.json")
    measured = f"{spread}, {_measured(records)}; change is attacked against nominal. {note}"
    if force:
        intro = ["### Fresh force-adversary attacks", "",
                 "Each agent is frozen and new force adversaries (RARL's kind: bounded pushes on the robot's "
                 "default bodies, or on the run's own when it trained against forces; rap/envs/adversaries.py) "
                 f"are trained against it ({budget}, `fast` preset; `rap eval RUN --suite attack "
                 f"--attack-adversary force`); the paper has no such test. Ours: {measured}", ""]
    else:
        intro = ["### Fresh-adversary attacks (hypothesis H1)", "",
                 f"Each agent is frozen and new adversaries of the same strength are trained against it ({budget}, "
                 "`fast` preset; `rap eval RUN --suite attack`); the paper publishes no numbers for this test "
                 f"({NOT_PUBLISHED}). Ours: {measured}", ""]
    alt = f"{environment} force attacks" if force else f"{environment} attacks"
    lines = intro + [_markdown_table(headers, rows), "", f"![{alt}]({path})", "", f"Table: [{csv}]({csv})", ""]
    if len(findings):
        check_rows = []
        for row in findings.itertuples(index=False):
            gap = f"{row.ours_gap:.0f}" + (f" ± {FINDING_CLEAR_SE * row.ours_gap_se:.0f}"
                                           if _finite(row.ours_gap_se) else "")
            check_rows.append([row.claim, f"{row.ours_a:.0f} vs {row.ours_b:.0f}", gap, row.verdict])
        findings_csv = writer.table(findings, f"{environment}_{stem}_findings.csv")
        lines += [f"H1 checked on these numbers (our gap ± {FINDING_CLEAR_SE:g} standard errors; the paper states "
                  "the direction only):", "",
                  _markdown_table(["hypothesis", "ours", "our gap", "verdict"], check_rows), "",
                  f"Table: [{findings_csv}]({findings_csv})", ""]
    return lines


def _uncertainty_sections(study_dir: Path, env_runs: pd.DataFrame, uncertainty: dict[str, pd.DataFrame],
                          methods: list[str], writer: _Writer, environment: str) -> list[str]:
    """One section per uncertainty set any run was evaluated on (`uncertainty`: _uncertainty_episodes)."""
    lines = []
    for stem, episodes in uncertainty.items():
        described = next(json.loads(path.read_text()) for run in env_runs.itertuples(index=False)
                         if (path := study_dir / run.run_dir / "eval" / f"{stem}.json").is_file())
        chosen = described["uncertainty_set"]
        records = load_suite_records(study_dir, env_runs, stem)
        table = uncertainty_table(environment, methods, episodes)
        csv = writer.table(table, f"{environment}_{stem}.csv")
        rows = [[r.method, r.seeds, r.points, _ours(r.mean_over_points, r.mean_over_points_std),
                 _ours(r.worst_point_mean, r.worst_point_std),
                 f"{r.worst_of_averaged:.0f} ({r.worst_of_averaged_point})"]
                for r in table.itertuples(index=False)]
        def elements(targets) -> str:  # names as they are, indices as #i
            return ", ".join(f"#{t}" if isinstance(t, int) else str(t) for t in targets) if targets else "every element"

        axes = "; ".join(f"{a['label']}: {a['parameter']} of {elements(a['targets'])}, "
                         f"{'absolute' if a['absolute'] else 'scale'} [{a['range'][0]:g}, {a['range'][1]:g}]"
                         for a in chosen["axes"])
        coverage = (f"{chosen['points_per_axis']} points per axis, both bounds included" if chosen["sample"] is None
                    else f"{chosen['sample']} random points (seed {chosen['sample_seed']})")
        lines += [f"### Uncertainty set {chosen['name']}", "",
                  f"{axes}; {coverage}; source: {chosen['source']}. Each run judged by the mean over the set's "
                  "points and by its worst point (the criterion of M2TD3 and RRLS, docs/REFERENCE.md section 10); "
                  f"{_spread(table['seeds'])}, {_measured(records, per='point')}; the paper publishes none of these "
                  f"({NOT_PUBLISHED}).", "",
                  _markdown_table(["method", "seeds", "points", "mean over points", "worst point",
                                   "worst point of the seed-averaged set"], rows), "", f"Table: [{csv}]({csv})", ""]
        lines += _m2td3_published_lines(chosen)
        if len(chosen["axes"]) == 2 and chosen["sample"] is None:
            points = chosen["points_per_axis"]
            values = [np.linspace(a["range"][0], a["range"][1], points) for a in chosen["axes"]]
            for method in methods:
                per_point = episodes[episodes["method"] == method].groupby(["seed", "setting"], sort=False)["return"]
                averaged = per_point.mean().groupby("setting", sort=False).mean()
                if len(averaged) != points * points:
                    continue
                first = chosen["axes"][0]
                second = chosen["axes"][1]
                fig = annotated_heatmap(averaged.to_numpy().reshape(points, points),
                                        x_labels=[f"{v:.3g}" for v in values[1]],
                                        y_labels=[f"{v:.3g}" for v in values[0]],
                                        x_title=second["label"], y_title=first["label"],
                                        title=f"{environment} {method}: set {chosen['name']}\nmean return per point, "
                                              f"{_over_seeds(table.loc[table['method'] == method, 'seeds'])}, "
                                              f"{_mode(records[records['method'] == method])}", lower_origin=True)
                path = writer.figure(fig, f"{environment}_{stem}_{_dir_name(method)}.png")
                lines += [f"![{environment} {method} {chosen['name']}]({path})", ""]
    return lines


def _m2td3_published_lines(chosen: dict) -> list[str]:
    """M2TD3's published numbers on this built-in set (docs/REFERENCE.md section 16), where there are any."""
    published = load_published_m2td3()
    entry = published_m2td3_for(published, chosen["robot"], chosen["name"])
    # the report reads only saved files (docs/ARCHITECTURE.md): the built-in set's recorded source names M2TD3,
    # a user's TOML set of the same name does not
    if not entry or not str(chosen.get("source", "")).startswith("M2TD3"):
        return []

    def value(pair, method: str) -> str:
        mean, error = pair
        if error is not None:
            return f"{mean:.0f} ± {error:.0f}"
        # TD3's worst points are back-solved from a normalised table (its note); the means come without errors
        return f"about {mean:.0f}" if method in published.get("notes", {}) else f"{mean:.0f}"

    rows = [[method] + [value(entry[kind][method], method) if method in entry.get(kind, {}) else NOT_PUBLISHED
                        for kind in ("worst", "mean")]
            for method in published["methods"]]
    return ["Published on this set (M2TD3's tables, docs/REFERENCE.md section 16): the worst point and the mean "
            "over the set, mean ± standard error over seeds. Their setting differs: gym v2 on MuJoCo 1.5, other "
            "nominal masses, 4-5M steps of TD3-family learners, 10 points per axis and 30 episodes a point.", "",
            _markdown_table(["method (published)", "worst point", "mean over the set"], rows), ""]


def _noise_section(study_dir: Path, env_runs: pd.DataFrame, methods: list[str], writer: _Writer,
                   environment: str) -> list[str]:
    episodes = load_suite(study_dir, env_runs, "noise")
    if not len(episodes):
        return []
    table = noise_table(environment, methods, episodes)
    records = load_suite_records(study_dir, env_runs, "noise")
    spread = _spread(table["seeds"])
    csv = writer.table(table, f"{environment}_noise.csv")
    settings = list(dict.fromkeys(episodes["setting"]))
    shown = [m for m in methods if m in set(table["method"])]
    rows = []
    for setting in settings:
        row = [setting]
        for method in shown:
            cell = table[(table["method"] == method) & (table["setting"] == setting)]
            row.append(_ours(cell["mean"].iloc[0], cell["std"].iloc[0]) if len(cell) else NOT_RUN)
        rows.append(row)
    path = writer.figure(noise_figure(table, shown, f"{environment}: observation and action noise "
                                                    f"(Gaussian; {spread}, {_mode(records)})"),
                         f"{environment}_noise.png")
    return ["### Observation and action noise", "",
            "The nominal robot with noise on what the agent observes or on what it commands (per dimension; "
            f"Gaussian std or uniform half-width; `rap eval RUN --suite noise`); {spread}, {_measured(records)} "
            f"({NOT_PUBLISHED} in the paper).", "", _markdown_table(["noise", *shown], rows), "",
            f"![{environment} noise]({path})", "", f"Table: [{csv}]({csv})", ""]


def _sweep_section(main: pd.DataFrame, writer: _Writer, environment: str, records: pd.DataFrame,
                   measured: str) -> list[str]:
    counts = {}
    for method in main["method"]:
        if split_dr_range(method)[0] != DR:
            counts[method] = method_sort_key(method)[1]
    ran = main[main["method"].isin(list(counts)) & (main["grid_mean"].notna() | main["holdout_mean"].notna())]
    if ran["method"].map(counts).nunique() < 2:
        return []
    sweep = sweep_table(ran, counts)
    spread = _spread([*sweep["grid_seeds"], *sweep["holdout_seeds"]])
    path = writer.figure(sweep_figure(sweep, f"{environment}: robustness against the number of adversaries\n"
                                             f"({spread}, {_mode(records)})"), f"{environment}_sweep.png")
    csv = writer.table(sweep, f"{environment}_sweep.csv")
    rows = [[int(r.num_adversaries), r.method, _ours(r.grid_mean, r.grid_std), _paper(r.grid_published),
             _ours(r.holdout_mean, r.holdout_std), _paper(r.holdout_published)] for r in sweep.itertuples()]
    headers = ["adversaries", "method", "grid mean", "paper", "holdout mean", "paper"]
    return ["### Number of adversaries", "", f"Grid and holdout means by population size: {spread}, "
            f"{measured}.", "", _markdown_table(headers, rows), "", f"![{environment} sweep]({path})",
            "", f"Table: [{csv}]({csv})", ""]


def _curves_section(metrics: pd.DataFrame, methods: list[str], writer: _Writer, environment: str) -> list[str]:
    curves = learning_curves(metrics) if len(metrics) else pd.DataFrame()
    if not len(curves):
        return []
    std_curves = learning_curves(metrics, AGENT_STD)
    adversary_std_curves = learning_curves(metrics, ADVERSARY_STD)
    validation_curves = learning_curves(metrics, VALIDATION_RETURN)
    spread = _spread(curves["seeds"])
    path = writer.figure(learning_curve_figure(curves, methods, f"{environment}: learning curves ({spread})",
                                               std_curves, validation_curves, adversary_std_curves),
                         f"{environment}_learning_curves.png")
    csv = writer.table(curves, f"{environment}_learning_curves.csv")
    lines = ["### Learning curves", "", "episode_return_mean of metrics.csv against env steps: the return during "
             "training, under each method's own perturbations (adversaries, or randomized dynamics), with the "
             f"sampled actions training explores with; {spread}; the paper publishes no numbers for these curves "
             f"({NOT_PUBLISHED})."]
    if len(std_curves):
        std_csv = writer.table(std_curves, f"{environment}_agent_std.csv")
        lines += ["", "Below it, agent_std: the agent policy's standard deviation, mean over action dimensions "
                  "(log scale), the training-health measure of docs/REFERENCE.md section 11: a std that "
                  f"collapses stops exploration. Table: [{std_csv}]({std_csv})."]
    if len(adversary_std_curves):
        adversary_csv = writer.table(adversary_std_curves, f"{environment}_adversary_std.csv")
        lines += ["", "Below that, adversary_std: the adversaries' action std, mean over the samples they acted on "
                  "(log scale; \"The adversaries at the end of training\" above gives each one's at the end). "
                  f"Table: [{adversary_csv}]({adversary_csv})."]
    if len(validation_curves):
        validation_csv = writer.table(validation_curves, f"{environment}_validation_curves.csv")
        lines += ["", "At the bottom, validation_return: each validated agent's mean return on the run's validation "
                  "sub-grid (sampled actions, the same episodes at every validation), by which a run chooses the "
                  "agent it delivers (docs/DESIGN.md decision 12); the study evaluates the chosen agent. Table: "
                  f"[{validation_csv}]({validation_csv})."]
    return lines + ["", f"![{environment} learning curves]({path})", "", f"Table: [{csv}]({csv})", ""]


def _adversaries_section(per_run: pd.DataFrame, methods: list[str], writer: _Writer,
                         environment: str) -> list[str]:
    if not len(per_run):
        return []
    measures = ("nominal_return", "under_adversary", "gap", "weakest_gap", "strongest_gap")
    rows = []
    for method in [m for m in methods if m in set(per_run["method"])]:
        runs = per_run[per_run["method"] == method]
        std = runs["adversary_std"]
        rows.append([method, len(runs), int(runs["members"].max())]
                    + [_ours(runs[column].mean(), runs[column].std(ddof=1)) for column in measures]
                    + [f"{std.mean():.3f}" if std.notna().any() else NOT_RUN])
    headers = ["method", "seeds", "adversaries", "return alone", "against an adversary", "gap",
               "gap of the weakest", "gap of the strongest", "adversary std"]
    csv = writer.table(per_run, f"{environment}_adversaries_in_training.csv")
    tail = f"{TRAINING_TAIL:.0%}"
    return ["### The adversaries at the end of training", "",
            f"From metrics.csv, over the iterations of the last {tail} of each run's env steps, with training's "
            "sampled actions: the agent's mean return in the episodes without an adversary (`nominal_return`; "
            f"\"{NOT_RUN}\" for a method without them) and against each adversary (`adversary_<k>_return`, "
            "averaged over the adversaries), the gap between the two (how far the adversaries still held their "
            "agent down), the gaps of the adversary the agent did best and worst against, and the adversaries' "
            "action std (`adversary_<k>_std`, in the action's units, before the push is clipped to the "
            "adversary's bound: it starts at 1, far above the bound; the lower it is, the more an adversary "
            "commits to one push rather than to noise saturating at the bound; each of N adversaries trains on "
            f"1/N of the adversarial episodes). Each cell: {_spread(per_run.groupby('method').size())}. A "
            f"training measure: the evaluation suites above judge the agents ({NOT_PUBLISHED} in the paper).", "",
            _markdown_table(headers, rows), "", f"Table (one row per run): [{csv}]({csv})", ""]


def _hparams_section(selection: pd.DataFrame | None, runs: pd.DataFrame, published: dict,
                     writer: _Writer) -> list[str]:
    if selection is None or not len(selection):
        return []
    csv = writer.table(selection, "hparam_trials.csv")
    facts = runs.drop_duplicates("environment").set_index("environment")
    rows = []
    for row in selection[selection["selected"]].itertuples(index=False):
        paper = {}
        if row.environment in facts.index:
            fact = facts.loc[row.environment]
            friction_range = fact["friction_range"] if isinstance(fact["friction_range"], str) else None
            entry = published_for(published, fact["robot"], friction_range)
            paper = entry.get("selected_hparams", {}).get(row.method, {})
        paper_text = (f"{paper['gae_lambda']:g}, {paper['learning_rate']:g}" if paper else NOT_PUBLISHED)
        trials = selection[(selection["environment"] == row.environment) & (selection["method"] == row.method)]
        rows.append([row.environment, row.method, f"{row.gae_lambda:g}, {row.learning_rate:g}",
                     f"{row.grid_mean:.0f}", len(trials), paper_text])
    headers = ["environment", "method", "selected (lambda, lr)", "its grid mean (seed 0)", "trials",
               "paper's selection"]
    return ["## Hyper-parameter selection", "", "Each (GAE lambda, learning rate) of the search grid trained on "
            "seed 0; the highest mean validation-grid return was selected (docs/REFERENCE.md section 2).", "",
            _markdown_table(headers, rows), "", f"Table (every trial): [{csv}]({csv})", ""]


# ------------------------------------------------------------------------------------------------ build
def build_report(study_dir: str | os.PathLike) -> Path:
    """Write DIR/report.md, DIR/figures/*.png and DIR/tables/*.csv from the study's files; returns the report
    path. Raises FileNotFoundError for a missing directory, ValueError for one without runs."""
    study_dir = Path(study_dir)
    if not study_dir.is_dir():
        raise FileNotFoundError(f"no study directory at {study_dir}; give the --out of a `rap experiment`")
    study = read_study(study_dir)
    runs = discover_runs(study_dir)
    published = load_published()
    suites = {suite: load_suite(study_dir, runs, suite) for suite in MAIN_SUITES}
    suites = {suite: table for suite, table in suites.items() if len(table)}
    metrics = load_metrics(study_dir, runs)
    swaps = load_swaps(study_dir)
    writer = _Writer(study_dir)

    listed = study["environments"] if study else []
    environments = [e for e in listed if e in set(runs["environment"])]
    environments += sorted(set(runs["environment"]) - set(environments))
    lines = _header(study_dir, study, runs, suites, published)
    for environment in environments:
        env_runs = runs[runs["environment"] == environment]
        fact = env_runs.iloc[0]
        friction_range = fact["friction_range"] if isinstance(fact["friction_range"], str) else None
        methods = sorted(env_runs["method"].unique(), key=method_sort_key)
        paper = published_for_methods(published_for(published, fact["robot"], friction_range), methods)
        env_suites = {s: t[t["environment"] == environment] for s, t in suites.items()}
        main = main_table(environment, methods, env_suites, paper)
        lines += [f"## {environment}", "",
                  f"{counted(len(env_runs), 'run')}: " + ", ".join(
                      f"{m} ({counted((env_runs['method'] == m).sum(), 'seed')})" for m in methods) + ".", ""]
        if not paper.get("methods"):
            lines += [f"The paper publishes no results for {environment}: every paper column reads "
                      f"\"{NOT_PUBLISHED}\".", ""]
        env_swaps = {swap["method"]: swap["matrix"] for swap in swaps if swap["environment"] == environment}
        records = {stem: load_suite_records(study_dir, env_runs, stem)
                   for stem in (*MAIN_SUITES, "attack", "attack_force")}
        main_records = pd.concat([records[s] for s in MAIN_SUITES if len(records[s])] or [records["grid"]])
        main_measured = _measured_by_suite({suite: records[suite] for suite in MAIN_SUITES})
        if any(len(table) for table in env_suites.values()):  # a study of other suites only has no main table
            lines += _main_section(main, writer, environment, main_measured)
            lines += _findings_section(findings_table(environment, main, env_swaps, paper), writer, environment)
        uncertainty = _uncertainty_episodes(study_dir, env_runs)
        lines += _statistics_section(_statistic_measures(env_suites, uncertainty), methods, writer, environment)
        populations = sorted(set(env_runs.loc[env_runs["num_adversaries"] >= 2, "method"]), key=method_sort_key)
        lines += _posture_section(load_suite(study_dir, env_runs, "posture"), methods, populations, writer,
                                  environment, _measured(load_suite_records(study_dir, env_runs, "posture")))
        holdout = env_suites.get("holdout", pd.DataFrame())
        lines += _holdout_section(holdout_tests_table(environment, methods, holdout, paper), methods, writer,
                                  environment, _measured(records["holdout"]))
        grid = env_suites.get("grid", pd.DataFrame())
        lines += _grid_section(cell_means(grid) if len(grid) else pd.DataFrame(), methods, writer, environment,
                               records["grid"])
        lines += _friction_section(grid, methods, writer, environment, records["grid"])
        lines += _swap_section(swaps, paper, writer, environment)
        lines += _uncertainty_sections(study_dir, env_runs, uncertainty, methods, writer, environment)
        lines += _noise_section(study_dir, env_runs, methods, writer, environment)
        nominal = env_suites.get("nominal", pd.DataFrame(columns=["method", "seed", "return"]))
        for kind, stem in (("action", "attack"), ("force", "attack_force")):
            attack = load_suite(study_dir, env_runs, stem)
            attacks = attack_table(environment, methods, attack) if len(attack) else pd.DataFrame()
            note = _nominal_note(attack, nominal, records[stem], records["nominal"]) if len(attack) else ""
            lines += _attack_section(attacks,
                                     attack_findings(environment, attacks) if len(attacks) else pd.DataFrame(),
                                     records[stem], note, writer, environment, kind)
        lines += _sweep_section(main, writer, environment, main_records, main_measured)
        finished = env_runs[env_runs["finished"]]  # the end of training: of runs that have ended
        lines += _adversaries_section(adversaries_in_training(load_adversary_metrics(study_dir, finished)), methods,
                                      writer, environment)
        env_metrics = metrics[metrics["environment"] == environment]
        lines += _curves_section(env_metrics, methods,
                                 writer, environment)
    lines += _hparams_section(load_hparam_selection(study_dir), runs, published, writer)
    path = writer.text("\n".join(lines).rstrip() + "\n", REPORT_FILE)
    writer.remove_stale()
    return path

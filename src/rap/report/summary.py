"""`write_summary(STUDY_DIRS, OUT)`: the paper's Table 1 and the M2TD3 table across studies (`rap summary`).

It reads what `rap report` wrote into each study's `tables/` (docs/STUDY_DIR.md), never the episodes again, so
every number in the summary is the number in that study's report.md:

- `<env>_main.csv`: each method's measures and the paper's, the paper's read for the method it varies where a
  `-nominal-P` variant has none of its own (rap.report.tables.paper_counterpart);
- `<env>_statistics.csv`: the mean and IQM of each (measure, method) with their 95% bootstrap intervals;
- `<env>_improvement.csv`: the probability of improvement over PPO with its interval, and of each population
  over its one adversary (rap.report.tables.population_improvements).

A Table 1 row's verdict comes from that interval (docs/STATISTICS.md): **supported** where the interval lies on
the paper's side of 1/2 (above it where the paper has the method above PPO, below it where below), **not
supported** where it lies on the other side, and otherwise "within the interval", with the direction of our
means beside the paper's. A population's row against its one adversary (the paper's H2) reads the same way,
the paper's change being its population's number against its one adversary's. A method with one seed so far
(a study in flight) gets no verdict: one seed resamples to itself, so its interval is a point.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd

from rap.report.data import (discover_runs, load_published, load_published_m2td3, published_for,
                             published_for_methods)
from rap.report.tables import (ONE_SEED_VERDICT, WORST_POINT, paper_counterpart, percent_change,
                              too_few_seeds_for_a_verdict)
from rap.util.errors import UserError
from rap.util.files import atomic_write
from rap.util.names import PPO, method_sort_key

__all__ = ["SUMMARY_FILE", "TABLE1_MEASURES", "against_adversary", "claim_lines", "claims", "m2td3_table",
           "posture_counts", "table1", "write_summary"]

SUMMARY_FILE = "summary.md"
AGAINST_ADVERSARY_FILE = "against_adversary.csv"  # the populations against one adversary (the paper's H2)
TABLE1_MEASURES = ("nominal", "grid", "holdout")  # the paper's Table 1 columns that every study evaluates
M2TD3_SETS = ("m2td3-2d", "m2td3-3d")


def _read(path: Path, optional: bool = False) -> pd.DataFrame:
    """A report table; an optional one (the improvement table, which a report without PPO seeds lacks) is
    empty where missing."""
    if optional and not path.is_file():
        return pd.DataFrame(columns=["measure", "method", "baseline", "probability", "low", "high"])
    if not path.is_file():
        raise UserError(f"{path} is missing: draw the study's report first (`rap report {path.parent.parent}`)")
    return pd.read_csv(path)


def _environments(study_dir: Path) -> list[str]:
    found = sorted(p.name.removesuffix("_statistics.csv") for p in (study_dir / "tables").glob("*_statistics.csv"))
    if not found:
        raise UserError(f"{study_dir} has no tables/*_statistics.csv: give a study directory whose report `rap "
                        "report` has drawn")
    return found


def _verdict(paper_change: float, probability_low: float, probability_high: float, our_change: float) -> str:
    """The verdict of a Table 1 row (the module docstring)."""
    above, below = probability_low > 0.5, probability_high < 0.5
    if not math.isfinite(paper_change) or paper_change == 0:
        return "above PPO" if above else "below PPO" if below else "within the interval"
    if (above and paper_change > 0) or (below and paper_change < 0):
        return "supported"
    if above or below:
        return "not supported (beyond the interval)"
    same = (our_change > 0) == (paper_change > 0)
    return f"within the interval ({'same' if same else 'opposite'} direction)"


def _paper_entry(study_dir: Path, environment: str, methods: list[str]) -> dict:
    """The paper's published entry for an environment of a study (its robot and friction range read from the
    runs' config.json), with `dr-RANGE` aliases as the report has them."""
    runs = discover_runs(study_dir)
    fact = runs[runs["environment"] == environment].iloc[0]
    friction_range = fact["friction_range"] if isinstance(fact["friction_range"], str) else None
    return published_for_methods(published_for(load_published(), fact["robot"], friction_range), methods)


def _published(entry: dict, method: str, measure: str) -> float:
    value = entry.get("methods", {}).get(method, {}).get(measure)
    return math.nan if value is None else float(value)


def table1(study_dirs: list[Path]) -> pd.DataFrame:
    """One row per (study, environment, measure, method) of TABLE1_MEASURES: study, environment, measure,
    method, seeds, mean, mean_low, mean_high, iqm, iqm_low, iqm_high, paper and paper_method (the method whose
    published number it is: the one a `-nominal-P` variant varies, rap.report.tables.paper_counterpart),
    change_pct, paper_change_pct (from PPO, ours on the seed means and the paper's on its means), probability,
    probability_low, probability_high (of improvement over PPO; NaN for PPO), verdict."""
    rows = []
    for study_dir in study_dirs:
        for environment in _environments(study_dir):
            tables = study_dir / "tables"
            main = _read(tables / f"{environment}_main.csv").set_index("method")
            paper_entry = _paper_entry(study_dir, environment, list(main.index))
            stats = _read(tables / f"{environment}_statistics.csv")
            improvement = _read(tables / f"{environment}_improvement.csv", optional=True)
            improvement = improvement[improvement["baseline"] == PPO]
            for stat in stats[stats["measure"].isin(TABLE1_MEASURES)].itertuples(index=False):
                measure, method = stat.measure, stat.method
                counterpart = paper_counterpart(paper_entry, method)
                paper = _published(paper_entry, counterpart, measure)
                paper_ppo = _published(paper_entry, PPO, measure)
                ours_ppo = main.at[PPO, f"{measure}_mean"] if PPO in main.index else math.nan
                row = {"study": study_dir.name, "environment": environment, "measure": measure, "method": method,
                       **{key: getattr(stat, key) for key in ("seeds", "mean", "mean_low", "mean_high", "iqm",
                                                              "iqm_low", "iqm_high")},
                       "paper": paper, "paper_method": counterpart if math.isfinite(paper) else "",
                       "change_pct": math.nan if method == PPO else percent_change(stat.mean, ours_ppo),
                       "paper_change_pct": math.nan if method == PPO else percent_change(paper, paper_ppo)}
                chosen = improvement[(improvement["measure"] == measure) & (improvement["method"] == method)]
                ppo_seeds = stats.loc[(stats["measure"] == measure) & (stats["method"] == PPO), "seeds"]
                if len(chosen) and too_few_seeds_for_a_verdict(stat.seeds, *ppo_seeds):
                    pick = chosen.iloc[0]
                    row.update(probability=pick["probability"], probability_low=pick["low"],
                               probability_high=pick["high"], verdict=ONE_SEED_VERDICT)
                elif len(chosen):
                    pick = chosen.iloc[0]
                    row.update(probability=pick["probability"], probability_low=pick["low"],
                               probability_high=pick["high"],
                               verdict=_verdict(row["paper_change_pct"], pick["low"], pick["high"],
                                                row["change_pct"]))
                else:
                    row.update(probability=math.nan, probability_low=math.nan, probability_high=math.nan,
                               verdict="the baseline" if method == PPO else "no PPO seeds to compare with")
                rows.append(row)
    return pd.DataFrame(rows)


def against_adversary(study_dirs: list[Path]) -> pd.DataFrame:
    """Each population against its one adversary on TABLE1_MEASURES (the paper's H2), from the improvement
    tables' rows whose baseline is not PPO: study, environment, measure, method, baseline, seeds,
    baseline_seeds, mean, mean_low, mean_high, baseline_mean, baseline_low, baseline_high (the means' 95%
    bootstrap intervals), paper, paper_baseline (the published numbers of the methods they vary,
    rap.report.tables.paper_counterpart), change_pct, paper_change_pct (from the one adversary), probability,
    probability_low, probability_high (of improvement over it), verdict."""
    rows = []
    for study_dir in study_dirs:
        for environment in _environments(study_dir):
            tables = study_dir / "tables"
            improvement = _read(tables / f"{environment}_improvement.csv", optional=True)
            improvement = improvement[(improvement["baseline"] != PPO)
                                      & improvement["measure"].isin(TABLE1_MEASURES)]
            if not len(improvement):
                continue
            main = _read(tables / f"{environment}_main.csv").set_index("method")
            paper_entry = _paper_entry(study_dir, environment, list(main.index))
            stats = _read(tables / f"{environment}_statistics.csv").set_index(["measure", "method"])
            for pick in improvement.itertuples(index=False):
                measure, method, baseline = pick.measure, pick.method, pick.baseline
                paper = _published(paper_entry, paper_counterpart(paper_entry, method), measure)
                paper_baseline = _published(paper_entry, paper_counterpart(paper_entry, baseline), measure)
                mean, baseline_mean = (stats.at[(measure, m), "mean"] for m in (method, baseline))
                baseline_low, baseline_high = (stats.at[(measure, baseline), key] for key in ("mean_low", "mean_high"))
                low, high = (stats.at[(measure, method), key] for key in ("mean_low", "mean_high"))
                seeds, baseline_seeds = (int(stats.at[(measure, m), "seeds"]) for m in (method, baseline))
                row = {"study": study_dir.name, "environment": environment, "measure": measure, "method": method,
                       "baseline": baseline, "seeds": seeds, "baseline_seeds": baseline_seeds, "mean": mean,
                       "mean_low": low, "mean_high": high, "baseline_mean": baseline_mean,
                       "baseline_low": baseline_low, "baseline_high": baseline_high, "paper": paper,
                       "paper_baseline": paper_baseline,
                       "change_pct": percent_change(mean, baseline_mean),
                       "paper_change_pct": percent_change(paper, paper_baseline),
                       "probability": pick.probability, "probability_low": pick.low, "probability_high": pick.high}
                row["verdict"] = (ONE_SEED_VERDICT if too_few_seeds_for_a_verdict(seeds, baseline_seeds) else
                                  _verdict(row["paper_change_pct"], pick.low, pick.high, row["change_pct"]))
                rows.append(row)
    columns = ["study", "environment", "measure", "method", "baseline", "seeds", "baseline_seeds", "mean",
               "mean_low", "mean_high", "baseline_mean", "baseline_low", "baseline_high", "paper", "paper_baseline",
               "change_pct", "paper_change_pct", "probability", "probability_low", "probability_high", "verdict"]
    return pd.DataFrame(rows, columns=columns)


CLAIM_MEASURES = {"nominal": "the nominal robot", "grid": "the validation grid", "holdout": "the holdouts"}


def claims(first: pd.DataFrame, populations: pd.DataFrame) -> pd.DataFrame:
    """The paper's Table 1 read as claims, one row each: every method against PPO (`first`, `table1`) and every
    population against its one adversary (`populations`, `against_adversary`) on each measure where the paper
    publishes both numbers and they differ, in the direction they give ("above" or "below"). Columns: study,
    environment, measure, claim, paper (text: the two published numbers and the change), ours (text: the two
    means with their 95% intervals and the change), probability (text: P(above) with its interval), verdict."""
    ppo = first[first["method"] == PPO].set_index(["study", "environment", "measure"])
    rows = []
    against_ppo = first[first["method"] != PPO].assign(baseline=PPO)
    both = pd.concat([against_ppo, populations], ignore_index=True)
    # each robot's rows together, in the paper's method order, against PPO first, then Table 1's measure order
    studies = {name: i for i, name in enumerate(dict.fromkeys(both["study"]))}
    both = both.assign(_order=[(studies[r.study], r.environment, r.baseline != PPO, method_sort_key(r.method),
                                TABLE1_MEASURES.index(r.measure)) for r in both.itertuples(index=False)])
    for r in both.sort_values("_order", kind="stable").itertuples(index=False):
        if r.baseline == PPO:
            if (r.study, r.environment, r.measure) not in ppo.index:
                continue  # no PPO seeds on that robot to set it against
            reference = ppo.loc[(r.study, r.environment, r.measure)]
            base, base_low, base_high, paper_baseline = (reference["mean"], reference["mean_low"],
                                                         reference["mean_high"], reference["paper"])
        else:
            base, base_low, base_high, paper_baseline = (r.baseline_mean, r.baseline_low, r.baseline_high,
                                                         r.paper_baseline)
        if not (math.isfinite(r.paper) and math.isfinite(paper_baseline) and math.isfinite(r.paper_change_pct)):
            continue  # the paper publishes no number to read a claim from
        if r.paper_change_pct == 0:
            continue  # the paper's two numbers are equal: no direction to claim
        direction = "above" if r.paper_change_pct > 0 else "below"
        rows.append({
            "study": r.study, "environment": r.environment, "measure": r.measure,
            "claim": f"{r.method} {direction} {r.baseline} on {CLAIM_MEASURES[r.measure]}",
            "paper": f"{r.paper:.0f} vs {paper_baseline:.0f} ({_pct(r.paper_change_pct)})",
            "ours": f"{_interval(r.mean, r.mean_low, r.mean_high)} vs {_interval(base, base_low, base_high)} "
                    f"({_pct(r.change_pct)})",
            "probability": "" if not math.isfinite(r.probability) else
                           f"{r.probability:.2f} [{r.probability_low:.2f}, {r.probability_high:.2f}]",
            "verdict": r.verdict})
    columns = ["study", "environment", "measure", "claim", "paper", "ours", "probability", "verdict"]
    return pd.DataFrame(rows, columns=columns)


def claim_lines(table: pd.DataFrame, links: dict[str, str] | None = None) -> list[str]:
    """The claims as a markdown table, each study linked to `links[study]` (default `<study>/README.md`, as from
    results/: results/README.md carries these rows verbatim, tests/test_results.py)."""
    links = links or {}
    rows = [[r.claim, r.environment, r.paper, r.ours, r.probability, f"**{r.verdict}**" if r.verdict ==
             "supported" else r.verdict, f"[{r.study}]({links.get(r.study, f'{r.study}/README.md')})"]
            for r in table.itertuples(index=False)]
    return _markdown(["claim (paper, Table 1)", "robot", "paper (70M steps)", "ours (5M steps, mean [95% CI])",
                      "P(above) [95% CI]", "verdict", "study"], rows)


def m2td3_table(study_dirs: list[Path]) -> pd.DataFrame:
    """Our agents on the M2TD3 sets beside the published M2TD3, DR and TD3 numbers (docs/REFERENCE.md section
    16): one row per (environment, set, method): source ("ours" or "published"), study, seeds, worst, worst_low,
    worst_high (ours: the mean over seeds of each seed's worst point, with its bootstrap interval; published: the
    mean and its standard error as low/high = mean -/+ se), mean_over_set (with mean_low, mean_high)."""
    published = load_published_m2td3()
    rows = []
    for study_dir in study_dirs:
        for environment in _environments(study_dir):
            stats = _read(study_dir / "tables" / f"{environment}_statistics.csv")
            robot = environment.split("-")[0]
            for set_name in M2TD3_SETS:
                worst = stats[stats["measure"] == f"{set_name} {WORST_POINT}"].set_index("method")
                mean = stats[stats["measure"] == f"{set_name} mean"].set_index("method")
                for method in worst.index:
                    rows.append({"environment": environment, "set": set_name, "method": method, "source": "ours",
                                 "study": study_dir.name, "seeds": worst.at[method, "seeds"],
                                 "worst": worst.at[method, "mean"], "worst_low": worst.at[method, "mean_low"],
                                 "worst_high": worst.at[method, "mean_high"],
                                 "mean_over_set": mean.at[method, "mean"] if method in mean.index else math.nan,
                                 "mean_low": mean.at[method, "mean_low"] if method in mean.index else math.nan,
                                 "mean_high": mean.at[method, "mean_high"] if method in mean.index else math.nan})
                entry = published["sets"].get(robot, {}).get(set_name, {}) if len(worst) else {}
                for method in published["methods"] if entry else ():
                    value, error = entry.get("worst", {}).get(method, (math.nan, None))
                    mean_value, _ = entry.get("mean", {}).get(method, (math.nan, None))
                    spread = math.nan if error is None else error
                    rows.append({"environment": environment, "set": set_name, "method": method,
                                 "source": "published", "study": "", "seeds": math.nan, "worst": value,
                                 "worst_low": value - spread, "worst_high": value + spread,
                                 "mean_over_set": mean_value, "mean_low": math.nan, "mean_high": math.nan})
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------------------------- markdown
def _interval(value: float, low: float, high: float) -> str:
    if not math.isfinite(value):
        return "not published"
    return f"{value:.0f} [{low:.0f}, {high:.0f}]" if math.isfinite(low) else f"{value:.0f}"


def _pct(value: float) -> str:
    return f"{value:+.1f}%" if math.isfinite(value) else ""


def _markdown(headers: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
            + ["| " + " | ".join(row) + " |" for row in rows])


def _table1_lines(table: pd.DataFrame) -> list[str]:
    rows = [[r.environment, r.measure, r.method, str(int(r.seeds)), _interval(r.mean, r.mean_low, r.mean_high),
             _interval(r.iqm, r.iqm_low, r.iqm_high),
             _interval(r.paper, math.nan, math.nan) + ("" if r.paper_method in ("", r.method) else
                                                      f" ({r.paper_method})"),
             " / ".join(filter(None, (_pct(r.change_pct), _pct(r.paper_change_pct)))) or "",
             "" if not math.isfinite(r.probability) else
             f"{r.probability:.2f} [{r.probability_low:.2f}, {r.probability_high:.2f}]", r.verdict]
            for r in table.itertuples(index=False)]
    return _markdown(["robot", "measure", "method", "seeds", "mean [95% CI]", "IQM [95% CI]", "paper",
                      "vs PPO: ours / paper", "P(above PPO) [95% CI]", "verdict"], rows)


def _against_adversary_lines(table: pd.DataFrame) -> list[str]:
    rows = [[r.environment, r.measure, f"{r.method} over {r.baseline}", f"{r.seeds} / {r.baseline_seeds}",
             f"{r.mean:.0f} / {r.baseline_mean:.0f}",
             ("not published" if not math.isfinite(r.paper) or not math.isfinite(r.paper_baseline) else
              f"{r.paper:.0f} / {r.paper_baseline:.0f}"),
             " / ".join(filter(None, (_pct(r.change_pct), _pct(r.paper_change_pct)))),
             f"{r.probability:.2f} [{r.probability_low:.2f}, {r.probability_high:.2f}]", r.verdict]
            for r in table.itertuples(index=False)]
    return _markdown(["robot", "measure", "comparison", "seeds", "ours: means", "paper: means",
                      "change: ours / paper", "P(above) [95% CI]", "verdict"], rows)


def _names(methods: list[str]) -> str:
    """`a's`, `a's and b's`, `a's, b's and c's`."""
    owned = [f"{m}'s" for m in methods]
    return owned[0] if len(owned) == 1 else ", ".join(owned[:-1]) + " and " + owned[-1]


def _m2td3_lines(table: pd.DataFrame) -> list[str]:
    notes = load_published_m2td3().get("notes", {})  # TD3's worst points: back-solved, no standard error
    lines = []
    for (environment, set_name), group in table.groupby(["environment", "set"], sort=False):
        ours = group[group["source"] == "ours"]
        rows = [[r.method + ("" if r.source == "ours" else " (published)"),
                 "" if not math.isfinite(r.seeds) else str(int(r.seeds)),
                 _interval(r.worst, r.worst_low, r.worst_high) if r.source == "ours" else
                 (f"{r.worst:.0f} ± {r.worst_high - r.worst:.0f}" if math.isfinite(r.worst_high)
                  else f"about {r.worst:.0f}" if r.method in notes else _interval(r.worst, math.nan, math.nan)),
                 _interval(r.mean_over_set, r.mean_low, r.mean_high)] for r in group.itertuples(index=False)]
        best = ours.loc[ours["worst"].idxmax()]
        others = ours.drop(index=best.name)
        clear = [m for m, high in zip(others["method"], others["worst_high"]) if high < best["worst_low"]]
        overlapping = [m for m in others["method"] if m not in clear]
        verdict = (f"Most robust by the worst point: **{best['method']}** ({best['worst']:.0f})"
                   + ("." if not len(others) else
                      "; its interval lies above every other method's." if not overlapping else
                      f"; its interval overlaps {_names(overlapping)}"
                      + (f" and lies above {_names(clear)}." if clear else "."))
                   + (" The published M2TD3 worst point lies above every one of ours."
                      if _published_best(group) > ours["worst_high"].max() else ""))
        lines += [f"### {environment}, {set_name}", "",
                  *_markdown(["method", "seeds", "worst point [95% CI]", "mean over the set [95% CI]"], rows), "",
                  verdict, ""]
    return lines


def _published_best(group: pd.DataFrame) -> float:
    published = group[(group["source"] == "published") & (group["method"] == "M2TD3")]["worst"]
    return float(published.iloc[0]) if len(published) else math.nan


def posture_counts(study_dirs: list[Path]) -> pd.DataFrame:
    """Each study's posture table (`<env>_posture.csv`, rap.report.tables.posture_table) where its report has
    one, with a study column: how many of each method's seeds run upright."""
    tables = [_read(path).assign(study=study_dir.name) for study_dir in study_dirs
              for path in sorted((study_dir / "tables").glob("*_posture.csv"))]
    return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()


def _posture_lines(table: pd.DataFrame) -> list[str]:
    p_columns = [c for c in table.columns if c.startswith("p_vs_")]
    rows = [[r["environment"], r["method"], f"{r['upright']:.0f} of {r['seeds']:.0f} "
             f"({r['share_low']:.0%}-{r['share_high']:.0%})",
             "; ".join(f"{c.removeprefix('p_vs_')} {r[c]:.3f}" for c in p_columns if pd.notna(r[c]))]
            for _, r in table.iterrows()]
    return _markdown(["robot", "method", "seeds upright (95% Wilson interval)", "Fisher's exact p against"], rows)


def write_summary(study_dirs, out_dir) -> Path:
    """Write OUT/summary.md, OUT/table1.csv, OUT/m2td3.csv, OUT/claims.csv (where the paper publishes a number
    to read a claim from), OUT/against_adversary.csv (where a study has a population and its one adversary) and
    OUT/posture.csv (where a report counted postures), from the studies' report tables; returns the summary's
    path. Every file is made before any is written; UserError for a study without drawn tables."""
    study_dirs = [Path(d) for d in study_dirs]
    for study_dir in study_dirs:
        if not study_dir.is_dir():
            raise UserError(f"no study directory at {study_dir}; give the --out of a `rap experiment`")
    first = table1(study_dirs)
    populations = against_adversary(study_dirs)
    benchmark = m2td3_table(study_dirs)
    out_dir = Path(out_dir)

    def page(study_dir: Path, name: str) -> str:  # a study's page, linked from the summary's own folder
        return f"{Path(os.path.relpath(study_dir, out_dir)).as_posix()}/{name}"

    names = ", ".join(f"[{d.name}]({page(d, 'report.md')})" for d in study_dirs)
    lines = ["# Table 1 and the M2TD3 benchmark across studies", "",
             f"Drawn by `rap summary` from the report tables of {names} (rap.report.summary): every number is its "
             "study report's. Means and interquartile means over seeds with 95% stratified-bootstrap intervals; "
             "P(above PPO) is the probability of improvement over PPO with its interval, and the verdict reads "
             "it: supported where the interval lies on the paper's side of 1/2, not supported where on the "
             "other, else within the interval (docs/STATISTICS.md).", "",
             "## Table 1", "", *_table1_lines(first), "", "Table: [table1.csv](table1.csv)", ""]
    stated = claims(first, populations)
    if len(stated):
        lines += ["## The paper's claims, one row each", "",
                  "Table 1 read as claims: each method against PPO, and each population against its one adversary, "
                  "in the direction of the paper's numbers, where the paper publishes both. P(above) is the "
                  "probability that a seed of the first method scores above a seed of the second; the verdict "
                  "reads its interval against the paper's direction. results/README.md carries these rows.", "",
                  *claim_lines(stated, {d.name: page(d, "README.md") for d in study_dirs}), "",
                  "Table: [claims.csv](claims.csv)", ""]
    if len(populations):
        lines += ["## Populations against one adversary (the paper's H2)", "",
                  "Each population against the one adversary of its kind with the same share of episodes without "
                  "one, so that only the population differs; the paper's numbers are those of the methods they "
                  "vary. P(above) is the probability of improvement over the one adversary, read as above.", "",
                  *_against_adversary_lines(populations), "", f"Table: [{AGAINST_ADVERSARY_FILE}]"
                  f"({AGAINST_ADVERSARY_FILE})", ""]
    if len(benchmark):
        lines += ["## The M2TD3 benchmark: the worst point and the mean over the set", "",
                  "Ours: the mean over seeds of each seed's worst point (and its mean over the set), with 95% "
                  "bootstrap intervals. Published: M2TD3's tables (docs/REFERENCE.md section 16), mean ± standard "
                  "error over their seeds, in another setting: gym v2 on MuJoCo 1.5 against Gymnasium v5 on MuJoCo "
                  "4, other nominal masses, 4-5M steps of TD3-family learners against our 5M of PPO, 10 points "
                  "per axis and 30 episodes a point against our coverage (each study's README).", "",
                  *_m2td3_lines(benchmark), "Table: [m2td3.csv](m2td3.csv)", ""]
    postures = posture_counts(study_dirs)
    if len(postures):
        lines += ["## Posture: how many seeds run upright", "",
                  "Each method's seeds whose torso is up for more than half of their nominal steps (the posture "
                  "suite, docs/USAGE.md \"Posture\": HalfCheetah's lower mode runs on its back), from each "
                  "report's posture table.", "", *_posture_lines(postures), "", "Table: [posture.csv](posture.csv)",
                  ""]
    files = {"table1.csv": first.to_csv(index=False), "m2td3.csv": benchmark.to_csv(index=False),
             **({AGAINST_ADVERSARY_FILE: populations.to_csv(index=False)} if len(populations) else {}),
             **({"claims.csv": stated.to_csv(index=False)} if len(stated) else {}),
             **({"posture.csv": postures.to_csv(index=False)} if len(postures) else {}),
             SUMMARY_FILE: "\n".join(lines).rstrip() + "\n"}
    for name, text in files.items():
        def write(tmp: str, text=text) -> None:
            with open(tmp, "w") as handle:
                handle.write(text)
        atomic_write(out_dir / name, write)
    return out_dir / SUMMARY_FILE

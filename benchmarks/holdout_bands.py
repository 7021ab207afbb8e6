"""Each seed's mean on each holdout test beside the paper's mean +- its spread (App. C), and whether it is inside.

For a study directory (docs/STUDY_DIR.md), reads every run's `eval/holdout.csv` and prints, per method, test
and seed, the seed's mean return over its episodes, the paper's mean and "+-" for that test
(`src/rap/report/published.json`; the paper's "+-" is its own spread, not a std across seeds: REFERENCE 5), and
whether the seed's mean lies inside mean +- spread. On Hopper it also reads the paper's rows G and H as
exchanged (REFERENCE 3, "What the Hopper holdouts measure": by the physics, the paper's printed "H" row is
test G), and says how many of a seed's eight tests are inside under each reading. Writes the table as CSV.

    python benchmarks/holdout_bands.py results/hopper-paper [--out results/hopper-paper/presets/holdout_bands.csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from rap.report.data import load_published, published_for
from rap.util.names import method_dir_name

EXCHANGED = {"G": "H", "H": "G"}  # Hopper: the paper's printed label of the row that holds each test


def bands(study_dir: Path) -> pd.DataFrame:
    """One row per (robot, method, seed, test): ours, the paper's mean and spread, inside under each reading."""
    rows, published = [], load_published()
    for robot_dir in sorted(p for p in (study_dir / "runs").iterdir() if p.is_dir()):
        # the robot's default friction range: a run directory is named by its robot alone
        paper = published_for(published, robot_dir.name, None).get("holdout_tests", {})
        by_dir = {method_dir_name(method): method for method in paper}
        for method_dir in sorted(p for p in robot_dir.iterdir() if p.is_dir() and p.name in by_dir):
            tests = paper[by_dir[method_dir.name]]
            for seed_dir in sorted(method_dir.glob("seed*")):
                table = seed_dir / "eval" / "holdout.csv"
                if not table.is_file():
                    continue
                ours = pd.read_csv(table).groupby("setting")["return"].mean()
                for test, value in ours.items():
                    printed = tests[test]
                    row = dict(robot=robot_dir.name, method=by_dir[method_dir.name], seed=int(seed_dir.name[4:]),
                               test=test, ours=round(float(value), 1), paper_mean=printed["mean"],
                               paper_pm=printed["plus_minus"],
                               inside=abs(value - printed["mean"]) <= printed["plus_minus"])
                    if robot_dir.name == "hopper":
                        row_label = EXCHANGED.get(test, test)
                        other = tests[row_label]
                        row.update(exchanged_row=row_label, exchanged_mean=other["mean"],
                                   exchanged_pm=other["plus_minus"],
                                   inside_exchanged=abs(value - other["mean"]) <= other["plus_minus"])
                    rows.append(row)
    return pd.DataFrame(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", type=Path)
    parser.add_argument("--out", type=Path, help="CSV path (default: <study>/holdout_bands.csv)")
    args = parser.parse_args()
    table = bands(args.study)
    if not len(table):
        raise SystemExit(f"holdout_bands: no run of {args.study} has eval/holdout.csv with a published method")
    out = args.out or args.study / "holdout_bands.csv"
    table.to_csv(out, index=False)
    for (robot, method, seed), group in table.groupby(["robot", "method", "seed"]):
        cells = ", ".join(f"{r.test} {r.ours:.0f} ({r.paper_mean} +- {r.paper_pm})" for r in group.itertuples())
        line = f"{robot} {method} seed {seed}: {cells}; inside {int(group['inside'].sum())} of {len(group)}"
        if "inside_exchanged" in group:
            line += f", with the paper's G and H exchanged {int(group['inside_exchanged'].sum())} of {len(group)}"
        print(line)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

"""The report layer on a study directory built by hand: its tables against numbers computed here, the paper's
numbers beside ours, figures as PNG, and it reads files only (no JAX, no MuJoCo)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.report import build_report, load_published

COLUMNS = ["suite", "setting", "mass_scale", "friction_scale", "adversary", "episode", "return", "length"]
SCALES = (0.7, 1.0, 1.3)
EPISODES = 3
STEPS = (64, 128, 192)
# (environment dir, robot, friction range, method dir, adversaries, domain randomization, seeds, return level)
RUNS = [("hopper", "hopper", None, "ppo", 0, False, (0, 1), 500.0),
        ("hopper", "hopper", None, "rap3", 3, False, (0, 1), 800.0),
        ("halfcheetah-good", "halfcheetah", "good", "dr", 0, True, (0,), 3000.0)]


def _episodes(rng, suite, settings, level):
    rows = []
    for setting, mass, friction in settings:
        for episode in range(EPISODES):
            rows.append([suite, setting, mass, friction, "", episode, level + rng.normal(0, 100), 1000])
    return pd.DataFrame(rows, columns=COLUMNS)


def make_study(root: Path) -> Path:
    """A study directory as `rap experiment` leaves it, written by hand with random returns."""
    rng = np.random.default_rng(0)
    grid = [(f"m{m:.2f}_f{f:.2f}", m, f) for m in SCALES for f in SCALES]
    holdout = [(test, 1.0, float("nan")) for test in "ABCDEFGH"]
    for environment, robot, friction_range, method_dir, adversaries, dr, seeds, level in RUNS:
        for seed in seeds:
            run = root / "runs" / environment / method_dir / f"seed{seed}"
            (run / "eval").mkdir(parents=True)
            (run / "config.json").write_text(json.dumps({
                "robot": robot, "num_adversaries": adversaries, "domain_randomization": dr,
                "friction_range": friction_range, "seed": seed}))
            (run / "done.json").write_text(json.dumps({"iterations": 3, "env_steps": STEPS[-1]}))
            metrics = {"iteration": [1, 2, 3], "env_steps": STEPS, "wall_seconds": [1.0, 2.0, 3.0],
                       "episode_return_mean": [np.nan, level / 2 + seed, level + seed]}
            if environment == "hopper":  # HalfCheetah's runs stand for runs from before agent_std was logged
                metrics["agent_std"] = [1.0, 0.5, 0.1 * (seed + 1)]
                # validated at iterations 2 and 3 only (validation_every 2, and the last), as rap.train.run logs it
                metrics["validation_return"] = [np.nan, 300.0 + seed, 700.0 + 10 * seed]
            pd.DataFrame(metrics).to_csv(run / "metrics.csv", index=False)
            _episodes(rng, "nominal", [("nominal", 1.0, 1.0)], level + 200).to_csv(run / "eval/nominal.csv",
                                                                                  index=False)
            _episodes(rng, "grid", grid, level).to_csv(run / "eval/grid.csv", index=False)
            _episodes(rng, "holdout", holdout, level - 300).to_csv(run / "eval/holdout.csv", index=False)
    swap = root / "swap" / "hopper" / "rap3"
    swap.mkdir(parents=True)
    matrix = pd.DataFrame([[900.0, 400.0], [500.0, 1000.0]], index=["seed0", "seed1"], columns=["seed0", "seed1"])
    matrix.index.name = "agent_run \\ adversary_run"
    matrix.to_csv(swap / "swap.csv")
    (swap / "runs.json").write_text(json.dumps({"environment": "hopper", "method": "rap-3", "runs": [],
                                                "episodes": EPISODES, "stochastic": True, "seed": 0}))
    (root / "hparams").mkdir()
    pd.DataFrame({"environment": ["hopper", "hopper"], "method": ["ppo", "ppo"], "gae_lambda": [0.5, 1.0],
                  "learning_rate": [5e-4, 5e-5], "grid_mean": [100.0, 200.0], "run": ["a", "b"],
                  "selected": [False, True]}).to_csv(root / "hparams" / "selection.csv", index=False)
    return root


def table_rows(report: str, section: str, heading: str) -> dict[str, list[str]]:
    """The markdown table under `### heading` inside `## section`, as first cell -> the other cells."""
    part = report.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    table = part.split(f"### {heading}\n", 1)[1].split("\n### ", 1)[0]
    lines = [line for line in table.splitlines() if line.startswith("|")][2:]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines]
    return {row[0]: row[1:] for row in rows}


def seed_stats(root: Path, environment: str, method_dir: str, suite: str, seeds) -> tuple[float, float]:
    values = [pd.read_csv(root / "runs" / environment / method_dir / f"seed{s}" / "eval" / f"{suite}.csv")["return"]
              .mean() for s in seeds]
    return float(np.mean(values)), float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def seed_averaged_cells(root: Path, method_dir: str, suite: str) -> pd.Series:
    tables = [pd.read_csv(root / "runs" / "hopper" / method_dir / f"seed{s}" / "eval" / f"{suite}.csv")
              for s in (0, 1)]
    per_seed = [t.groupby("setting")["return"].mean() for t in tables]
    return (per_seed[0] + per_seed[1]) / 2


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = make_study(tmp_path_factory.mktemp("study"))
    (root / "figures").mkdir()
    (root / "figures" / "stale.png").write_bytes(b"old")
    path = build_report(root)
    return root, path.read_text()


def test_main_table_matches_numbers_computed_from_the_episode_files(study):
    root, report = study
    rows = table_rows(report, "hopper", "Main table")
    published = load_published()["environments"][0]["methods"]
    ppo_grid, ppo_grid_std = seed_stats(root, "hopper", "ppo", "grid", (0, 1))
    rap_grid, rap_grid_std = seed_stats(root, "hopper", "rap3", "grid", (0, 1))
    rap_holdout, rap_holdout_std = seed_stats(root, "hopper", "rap3", "holdout", (0, 1))
    ppo_holdout, _ = seed_stats(root, "hopper", "ppo", "holdout", (0, 1))
    nominal, nominal_std = seed_stats(root, "hopper", "rap3", "nominal", (0, 1))
    cells = seed_averaged_cells(root, "rap3", "grid")
    # columns: seeds, nominal, paper, grid, paper, grid vs PPO, paper, worst, paper, p10, paper, holdout, paper,
    # holdout vs PPO, paper
    rap = rows["rap-3"]
    assert rap[0] == "2"
    assert rap[1] == f"{nominal:.0f} ± {nominal_std:.0f}" and rap[2] == f"{published['rap-3']['nominal']:.0f}"
    assert rap[3] == f"{rap_grid:.0f} ± {rap_grid_std:.0f}" and rap[4] == "2039"
    assert rap[5] == f"{100 * (rap_grid - ppo_grid) / abs(ppo_grid):+.1f}%" and rap[6] == "+72.6%"
    assert rap[7] == f"{cells.min():.0f} ({cells.idxmin()})" and rap[8] == "583"
    assert rap[9] == f"{np.quantile(cells.to_numpy(), 0.1):.0f}" and rap[10] == "not published"
    assert rap[11] == f"{rap_holdout:.0f} ± {rap_holdout_std:.0f}" and rap[12] == "1598"
    assert rap[13] == f"{100 * (rap_holdout - ppo_holdout) / abs(ppo_holdout):+.1f}%" and rap[14] == "+238.0%"
    ppo = rows["ppo"]
    assert ppo[3] == f"{ppo_grid:.0f} ± {ppo_grid_std:.0f}" and ppo[5] == "baseline" and ppo[4] == "1182"
    csv = pd.read_csv(root / "tables" / "hopper_main.csv").set_index("method")
    assert csv.loc["rap-3", "grid_mean"] == pytest.approx(rap_grid)
    assert csv.loc["rap-3", "grid_std"] == pytest.approx(rap_grid_std)
    assert csv.loc["rap-3", "worst_cell_mean"] == pytest.approx(cells.min())
    assert csv.loc["rap-3", "grid_published"] == 2039


def test_environment_without_published_numbers_says_so(study):
    root, report = study
    rows = table_rows(report, "halfcheetah-good", "Main table")
    dr = rows["dr"]
    grid, _ = seed_stats(root, "halfcheetah-good", "dr", "grid", (0,))
    assert dr[0] == "1" and dr[3] == f"{grid:.0f}"  # one seed: no ± std
    assert dr[2] == dr[4] == dr[8] == dr[12] == "not published"
    assert "The paper publishes no results for halfcheetah-good" in report


def test_holdout_tests_swap_and_sweep_tables(study):
    root, report = study
    tests = table_rows(report, "hopper", "Holdout tests A-H")
    assert list(tests) == list("ABCDEFGH")
    per_seed = [pd.read_csv(root / f"runs/hopper/ppo/seed{s}/eval/holdout.csv").query("setting == 'A'")["return"]
                .mean() for s in (0, 1)]
    assert tests["A"][:2] == [f"{np.mean(per_seed):.0f} ± {np.std(per_seed, ddof=1):.0f}", "410 ± 140"]
    assert tests["H"][3] == "600 ± 230"  # rap-3's paper column
    holdout = pd.read_csv(root / "tables" / "hopper_holdout_tests.csv")
    assert holdout["seeds"].eq(2).all() and len(holdout) == 16  # 8 tests x 2 methods, each over both seeds
    rap_h = [pd.read_csv(root / f"runs/hopper/rap3/seed{s}/eval/holdout.csv").query("setting == 'H'")["return"]
             .mean() for s in (0, 1)]
    assert tests["H"][2] == f"{np.mean(rap_h):.0f} ± {np.std(rap_h, ddof=1):.0f}"  # rap-3 on H: its own row
    assert "Each seed's mean on the test, mean ± std over 2 seeds" in report
    swap = table_rows(report, "hopper", "Swap matrices")
    assert swap["rap-3"] == ["2", "950", "2831", "450", "2659"]
    sweep = table_rows(report, "hopper", "Number of adversaries")
    assert list(sweep) == ["0", "3"] and sweep["3"][0] == "rap-3" and sweep["3"][4] == "1598"


def test_learning_curves_average_seeds_and_skip_iterations_without_episodes(study):
    root, _ = study
    curves = pd.read_csv(root / "tables" / "hopper_learning_curves.csv")
    rap = curves[curves["method"] == "rap-3"].set_index("env_steps")
    assert list(rap.index) == [128, 192]  # the first iteration had no finished episode (NaN)
    assert rap.loc[192, "mean"] == pytest.approx(800.5) and rap.loc[192, "std"] == pytest.approx(np.std([800, 801],
                                                                                                         ddof=1))


def test_learning_curves_draw_the_agents_std_where_metrics_log_it(study):
    root, report = study
    std = pd.read_csv(root / "tables" / "hopper_agent_std.csv")
    rap = std[std["method"] == "rap-3"].set_index("env_steps")
    assert list(rap.index) == [64, 128, 192] and rap.loc[192, "mean"] == pytest.approx(np.mean([0.1, 0.2]))
    assert rap.loc[192, "std"] == pytest.approx(np.std([0.1, 0.2], ddof=1)) and rap.loc[64, "seeds"] == 2
    assert "hopper_agent_std.csv" in report
    assert not (root / "tables" / "halfcheetah-good_agent_std.csv").exists()  # no agent_std in its metrics


def test_learning_curves_draw_the_validation_return_where_runs_validated(study):
    root, report = study
    validation = pd.read_csv(root / "tables" / "hopper_validation_curves.csv")
    rap = validation[validation["method"] == "rap-3"].set_index("env_steps")
    assert list(rap.index) == [128, 192]  # the iterations between validations are left out
    assert rap.loc[192, "mean"] == pytest.approx(705.0) and rap.loc[128, "std"] == pytest.approx(np.std([300, 301],
                                                                                                        ddof=1))
    assert "hopper_validation_curves.csv" in report and "decision 12" in report
    assert not (root / "tables" / "halfcheetah-good_validation_curves.csv").exists()  # its runs did not validate



def test_a_method_keeps_its_colour_in_a_panel_that_shows_only_some_methods():
    from rap.report.figures import learning_curve_figure

    def curves(methods):
        return pd.DataFrame([{"method": m, "env_steps": step, "mean": 1.0, "std": 0.1, "seeds": 2}
                             for m in methods for step in (1, 2)])

    fig = learning_curve_figure(curves(["ppo", "rap-3"]), ["ppo", "rap-3"], "t", curves(["ppo", "rap-3"]),
                                adversary_std_curves=curves(["rap-3"]))
    colours = [{line.get_label(): line.get_color() for line in ax.get_lines()} for ax in fig.axes]
    assert list(colours[2]) == ["rap-3"] and colours[2]["rap-3"] == colours[0]["rap-3"] == colours[1]["rap-3"]
    assert colours[0]["ppo"] != colours[0]["rap-3"]


def test_the_friction_profile_runs_from_low_friction_to_high_whatever_order_the_episodes_came_in():
    from rap.report.tables import friction_profile

    # a seed's line is drawn through its rows in order: unsorted, it would zigzag across the friction axis
    episodes = pd.DataFrame({"environment": "hopper", "method": ["rap-3", "rap-3", "ppo", "ppo"], "seed": 0,
                             "friction_scale": [1.3, 0.7, 1.3, 0.7], "return": [4.0, 3.0, 2.0, 1.0],
                             "length": 10.0})
    profile = friction_profile(episodes)
    assert profile[["method", "friction_scale", "return"]].values.tolist() == [
        ["ppo", 0.7, 1.0], ["ppo", 1.3, 2.0], ["rap-3", 0.7, 3.0], ["rap-3", 1.3, 4.0]]


def test_the_friction_profile_keeps_each_seed_apart(study):
    # each seed's grid return at each friction scale, averaged over the masses: computed here from the episodes
    root, report = study
    profile = pd.read_csv(root / "tables" / "hopper_friction_profile.csv")
    for seed in (0, 1):
        grid = pd.read_csv(root / "runs" / "hopper" / "rap3" / f"seed{seed}" / "eval" / "grid.csv")
        for friction in SCALES:
            row = profile[(profile["method"] == "rap-3") & (profile["seed"] == seed)
                          & np.isclose(profile["friction_scale"], friction)]
            assert len(row) == 1
            assert row["return"].iloc[0] == pytest.approx(grid[np.isclose(grid["friction_scale"], friction)]
                                                          ["return"].mean())
            assert row["length"].iloc[0] == 1000
    assert len(profile[profile["method"] == "ppo"]) == 2 * len(SCALES)  # two seeds, never averaged together
    assert "### Return by friction scale, each seed" in report
    assert "figures/hopper_friction_profile.png" in report
    assert (root / "figures" / "hopper_friction_profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures_are_png_and_stale_ones_are_removed(study):
    root, report = study
    names = sorted(p.name for p in (root / "figures").iterdir())
    assert names == ["halfcheetah-good_friction_profile.png", "halfcheetah-good_grid_dr.png",
                     "halfcheetah-good_holdout_profile.png", "halfcheetah-good_learning_curves.png",
                     "hopper_friction_profile.png", "hopper_grid_ppo.png", "hopper_grid_rap3.png",
                     "hopper_holdout_profile.png", "hopper_learning_curves.png", "hopper_swap_rap3.png",
                     "hopper_sweep.png"]
    for name in names:
        assert (root / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"(figures/{name})" in report
    assert "| hopper | ppo | 1, 5e-05 | 200 | 2 | 1, 5e-05 |" in report  # the paper chose the same for Hopper PPO


def test_rap_report_redraws_the_same_report_reading_files_only(study, tmp_path):
    root, report = study
    code = ("import sys; from rap.report import build_report; build_report(sys.argv[1]); "
            "print('jax' in sys.modules, 'mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code, str(root)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    assert (root / "report.md").read_text() == report
    result = CliRunner().invoke(cli, ["report", str(root)])
    assert result.exit_code == 0 and result.stdout.strip() == f"report: {root / 'report.md'}"
    for folder, message in ((tmp_path / "missing", "no study directory"), (tmp_path, "no runs under")):
        result = CliRunner().invoke(cli, ["report", str(folder)])
        assert result.exit_code == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rap: error: ") and message in lines[0]


def _main_rows(rows):
    """A main table as main_table() returns it, from (method, {metric: (mean, std, seeds)}, worst cell)."""
    records = []
    for method, stats, worst in rows:
        record = {"environment": "hopper", "method": method, "worst_cell_mean": worst}
        for metric in ("nominal", "grid", "holdout"):
            mean, std, seeds = stats.get(metric, (float("nan"), float("nan"), 0))
            record.update({f"{metric}_mean": mean, f"{metric}_std": std, f"{metric}_seeds": seeds})
        records.append(record)
    return pd.DataFrame(records)


def test_findings_are_read_off_the_paper_and_judged_by_the_seeds_spread():
    from rap.report.tables import findings_table

    published = {"methods": {"ppo": {"nominal": 1000, "grid": 1000, "holdout": 500, "worst_cell": 300},
                             "adversary": {"nominal": 500, "grid": 1050, "holdout": 900},
                             "rap-3": {"nominal": 1050, "grid": 2000, "holdout": 1500, "worst_cell": 600}},
                 "swap": {"adversary": {"diagonal": 2000, "off_diagonal": 1000},
                          "rap-3": {"diagonal": 2000, "off_diagonal": 1900}}}
    main = _main_rows([
        ("ppo", {"nominal": (1000, 100, 4), "grid": (1000, 100, 4), "holdout": (500, 50, 4)}, 300),
        ("adversary", {"nominal": (950, 100, 4), "grid": (1100, 100, 4), "holdout": (520, 50, 4)}, 350),
        ("rap-3", {"nominal": (1200, 100, 4), "grid": (800, 100, 4), "holdout": (600, float("nan"), 1)}, 400),
    ])
    # swap matrices whose off-diagonal / diagonal means are 0.5 and 0.9
    swaps = {method: pd.DataFrame([[1000.0, ratio * 1000.0], [ratio * 1000.0, 1000.0]])
             for method, ratio in (("adversary", 0.5), ("rap-3", 0.9))}
    findings = findings_table("hopper", main, swaps, published)
    verdicts = {(row.a, row.b, row.metric): row.verdict for row in findings.itertuples()}
    # paper gaps under 10% are no findings: adversary vs ppo grid (+5%), rap-3 vs ppo nominal (+5%)
    assert ("adversary", "ppo", "grid") not in verdicts and ("rap-3", "ppo", "nominal") not in verdicts
    # ours -50 against a 2-SE band of 2 * sqrt(100^2/4 * 2) = 141: right sign, but within noise
    assert verdicts[("adversary", "ppo", "nominal")] == "same direction, within noise"
    assert verdicts[("rap-3", "ppo", "grid")] == "not supported"       # -200 beyond 141, paper +1000
    assert verdicts[("rap-3", "adversary", "grid")] == "not supported"  # -300
    assert verdicts[("rap-3", "ppo", "worst_cell")] == "same direction (no noise estimate)"
    assert verdicts[("rap-3", "adversary", "nominal")] == "supported"   # +250 beyond 141, paper +550
    assert verdicts[("rap-3", "ppo", "holdout")] == "same direction (no noise estimate)"  # one seed: std NaN
    assert verdicts[("adversary", "ppo", "holdout")] == "same direction, within noise"  # +20 within 71
    swap = findings[findings["metric"] == "swap_ratio"].iloc[0]
    assert (swap.a, swap.b, swap.paper_a, swap.paper_b) == ("rap-3", "adversary", 0.95, 0.5)
    assert (swap.ours_a, swap.ours_b) == pytest.approx((0.9, 0.5))  # off-diagonal / diagonal, ours
    assert swap.verdict == "same direction (no noise estimate)"
    row = findings.set_index(["a", "b", "metric"]).loc[("rap-3", "ppo", "grid")]
    assert row.claim == "rap-3 has a higher validation-grid mean than ppo"
    assert row.paper_gap == 1000 and row.ours_gap == -200


def test_a_pair_too_close_in_the_paper_is_skipped_and_the_next_pair_still_checked():
    from rap.report.tables import findings_table

    # adversary and rap-3 swap alike in the paper (0.50 and 0.52): no finding; rap-5 (0.95) is one against each.
    # Nominal: two published zeros have no direction, and are no finding either
    published = {"methods": {"ppo": {"nominal": 0}, "adversary": {"nominal": 0}},
                 "swap": {"adversary": {"diagonal": 1000, "off_diagonal": 500},
                          "rap-3": {"diagonal": 1000, "off_diagonal": 520},
                          "rap-5": {"diagonal": 1000, "off_diagonal": 950}}}
    main = _main_rows([(m, {"nominal": (10.0, 1.0, 4)}, 0.0) for m in ("ppo", "adversary", "rap-3", "rap-5")])
    swaps = {m: pd.DataFrame([[1000.0, 800.0], [800.0, 1000.0]]) for m in ("adversary", "rap-3", "rap-5")}
    findings = findings_table("hopper", main, swaps, published)
    assert findings[["a", "b", "metric"]].values.tolist() == [["rap-5", "adversary", "swap_ratio"],
                                                               ["rap-5", "rap-3", "swap_ratio"]]


def _swap_findings(paper_off_diagonals: dict[str, float]):
    """findings_table on swap matrices alone: the paper's off-diagonal means (diagonal 1000) of each method, in
    this order, and ours all alike."""
    from rap.report.tables import findings_table

    published = {"methods": {}, "swap": {m: {"diagonal": 1000, "off_diagonal": v}
                                         for m, v in paper_off_diagonals.items()}}
    main = _main_rows([(m, {}, 0.0) for m in paper_off_diagonals])
    swaps = {m: pd.DataFrame([[1000.0, 800.0], [800.0, 1000.0]]) for m in paper_off_diagonals}
    return findings_table("hopper", main, swaps, published)


def test_swap_ratios_a_tenth_apart_are_a_finding():
    # 0.50 against 0.62: 0.12 apart, above a tenth of 0.62 (0.062), so the paper's difference is a finding
    findings = _swap_findings({"adversary": 500, "rap-3": 620})
    assert findings[["a", "b", "paper_a", "paper_b"]].values.tolist() == [["rap-3", "adversary", 0.62, 0.5]]


def test_swap_ratios_exactly_a_tenth_apart_are_a_finding():
    # 0.6875 against 0.625: 0.0625 apart, exactly a tenth of 0.625 (both exact in binary): "at least" a tenth
    findings = _swap_findings({"adversary": 687.5, "rap-3": 625})
    assert findings[["a", "b"]].values.tolist() == [["adversary", "rap-3"]]


def test_a_difference_of_exactly_two_standard_errors_is_within_noise():
    from rap.report.tables import findings_table

    # std 100 over 2 seeds on each side: SE sqrt(100^2 / 2 + 100^2 / 2) = 100; ours +200 = 2 SE exactly
    published = {"methods": {"ppo": {"grid": 1000}, "rap-3": {"grid": 2000}}}
    main = _main_rows([("ppo", {"grid": (1000.0, 100.0, 2)}, 0.0), ("rap-3", {"grid": (1200.0, 100.0, 2)}, 0.0)])
    finding = findings_table("hopper", main, {}, published).iloc[0]
    assert finding.ours_gap_se == 100.0 and finding.verdict == "same direction, within noise"
    main.loc[main["method"] == "rap-3", "grid_mean"] = 1201.0
    assert findings_table("hopper", main, {}, published).iloc[0].verdict == "supported"


def test_a_study_without_ppo_sets_nothing_against_ppo():
    from rap.report.tables import findings_table

    published = {"methods": {"ppo": {"grid": 1000}, "rap-3": {"grid": 2000}, "adversary": {"grid": 1100}}}
    main = _main_rows([(m, {"grid": (1500.0, 100.0, 4)}, 0.0) for m in ("adversary", "rap-3")])
    findings = findings_table("hopper", main, {}, published)
    assert findings[["a", "b", "metric"]].values.tolist() == [["rap-3", "adversary", "grid"]]


def test_only_the_populations_stand_against_the_one_adversary():
    from rap.report.tables import findings_table

    # every method published apart from every other on the grid: the pairs are each against PPO, and RAP-3
    # against the one adversary, never PPO or DR against the adversary
    published = {"methods": {m: {"grid": g} for m, g in (("ppo", 1000), ("adversary", 1500), ("rap-3", 2000),
                                                         ("dr", 2500))}}
    main = _main_rows([(m, {"grid": (1500.0, 100.0, 4)}, 0.0) for m in ("ppo", "adversary", "rap-3", "dr")])
    findings = findings_table("hopper", main, {}, published)
    assert findings[["a", "b"]].values.tolist() == [["adversary", "ppo"], ["rap-3", "ppo"], ["dr", "ppo"],
                                                    ["rap-3", "adversary"]]


def test_nominal_variants_stand_against_their_one_adversary_and_swap_against_the_papers_counterparts():
    from rap.report.tables import findings_table

    # today's fast preset's methods, checked against the numbers of the methods they vary (paper_counterpart)
    published = {"methods": {"ppo": {"grid": 1000}, "adversary": {"grid": 1500}, "rap-3": {"grid": 2000}},
                 "swap": {"adversary": {"diagonal": 1000, "off_diagonal": 500},
                          "rap-3": {"diagonal": 1000, "off_diagonal": 900}}}
    ran = ("ppo", "adversary-nominal-20", "rap-3-nominal-20")
    main = _main_rows([(m, {"grid": (1500.0, 100.0, 4)}, 0.0) for m in ran])
    swaps = {"adversary-nominal-20": pd.DataFrame([[1000.0, 400.0], [400.0, 1000.0]]),
             "rap-3-nominal-20": pd.DataFrame([[1000.0, 950.0], [950.0, 1000.0]])}
    findings = findings_table("hopper", main, swaps, published)
    assert findings[["a", "b", "metric"]].values.tolist() == [
        ["adversary-nominal-20", "ppo", "grid"], ["rap-3-nominal-20", "ppo", "grid"],
        ["rap-3-nominal-20", "adversary-nominal-20", "grid"],
        ["rap-3-nominal-20", "adversary-nominal-20", "swap_ratio"]]
    swap = findings.iloc[-1]
    assert (swap.paper_a, swap.paper_b) == (0.9, 0.5) and (swap.ours_a, swap.ours_b) == pytest.approx((0.95, 0.4))
    assert swap.claim.endswith("(rap-3-nominal-20 against the paper's rap-3; adversary-nominal-20 against the "
                               "paper's adversary)")
    # a method the study ran but did not swap has no swap finding, whatever the paper swapped
    findings = findings_table("hopper", main, {"rap-3-nominal-20": swaps["rap-3-nominal-20"]}, published)
    assert "swap_ratio" not in set(findings["metric"])


def test_two_equal_published_swap_ratios_make_no_finding():
    from rap.report.tables import findings_table

    # both zero: no direction, though a zero difference is not below a tenth of a zero
    published = {"methods": {}, "swap": {m: {"diagonal": 1000, "off_diagonal": 0} for m in ("adversary", "rap-3")}}
    main = _main_rows([(m, {}, 0.0) for m in ("adversary", "rap-3")])
    swaps = {m: pd.DataFrame([[1000.0, 800.0], [800.0, 1000.0]]) for m in ("adversary", "rap-3")}
    assert findings_table("hopper", main, swaps, published).empty


def test_learning_curves_are_sorted_by_method_and_env_steps():
    from rap.report.tables import learning_curves

    metrics = pd.DataFrame({"environment": "hopper", "method": ["ppo", "ppo", "dr", "dr"], "seed": 0,
                            "env_steps": [200, 100, 100, 200], "episode_return_mean": [2.0, 1.0, 3.0, 4.0]})
    curves = learning_curves(metrics)
    assert curves[["method", "env_steps", "mean"]].values.tolist() == [["dr", 100, 3.0], ["dr", 200, 4.0],
                                                                       ["ppo", 100, 1.0], ["ppo", 200, 2.0]]


def test_the_uncertainty_table_gives_each_seeds_mean_and_worst_point_and_their_spread():
    from rap.report.tables import uncertainty_table

    # seed 0: points p1, p2 at 100 and 300 (mean 200, worst 100); seed 1: 300 and 700 (500, 300)
    episodes = pd.DataFrame({"method": "ppo", "seed": [0, 0, 0, 1, 1], "setting": ["p1", "p2", "p2", "p1", "p2"],
                             "return": [100.0, 200.0, 400.0, 300.0, 700.0]})
    row = uncertainty_table("hopper", ["ppo", "dr"], episodes).iloc[0]
    assert (row.seeds, row.points, row.mean_over_points, row.worst_point_mean) == (2, 2, 350.0, 200.0)
    assert row.mean_over_points_std == pytest.approx(np.std([200.0, 500.0], ddof=1))
    assert row.worst_point_std == pytest.approx(np.std([100.0, 300.0], ddof=1))
    assert (row.worst_of_averaged, row.worst_of_averaged_point) == (200.0, "p1")  # p1: 200, p2: 400
    one = uncertainty_table("hopper", ["ppo"], episodes[episodes["seed"] == 0]).iloc[0]
    assert np.isnan(one.mean_over_points_std) and np.isnan(one.worst_point_std)  # one seed: no spread


def test_a_method_without_points_in_the_middle_leaves_the_uncertainty_rows_after_it():
    from rap.report.tables import uncertainty_table

    episodes = pd.DataFrame({"method": ["ppo", "rap-3"], "seed": 0, "setting": "p1", "return": [100.0, 300.0]})
    table = uncertainty_table("hopper", ["ppo", "dr", "rap-3"], episodes)  # dr: no episodes
    assert table[["method", "mean_over_points"]].values.tolist() == [["ppo", 100.0], ["rap-3", 300.0]]


def test_report_has_the_findings_section(study):
    root, report = study
    assert "### The paper's findings, checked" in report
    findings = pd.read_csv(root / "tables" / "hopper_findings.csv")
    assert {"rap-3", "ppo"} <= set(findings["a"]) | set(findings["b"])
    assert findings["verdict"].notna().all()


def test_a_nominal_share_variant_is_checked_against_the_paper_method_it_varies():
    """`rap-3-nominal-20` (the default's RAP-3; the paper never ran it) is held to the paper's RAP-3 findings, and
    its claim says so; a variant of a method the paper did not run, or one the paper did run, reads its own."""
    from rap.report.tables import findings_table, paper_counterpart

    published = {"methods": {"ppo": {"nominal": 1000, "grid": 1000, "holdout": 500},
                             "rap-3": {"nominal": 1050, "grid": 2000, "holdout": 1500}}}
    assert paper_counterpart(published, "rap-3-nominal-20") == "rap-3"
    assert paper_counterpart(published, "rap-5-nominal-20") == "rap-5-nominal-20"  # the paper ran no rap-5 here
    assert paper_counterpart(published, "rap-3") == "rap-3"
    own = {"methods": {**published["methods"], "rap-3-nominal-20": {"grid": 900}}}
    assert paper_counterpart(own, "rap-3-nominal-20") == "rap-3-nominal-20"
    main = _main_rows([
        ("ppo", {"nominal": (1000, 100, 4), "grid": (1000, 100, 4), "holdout": (500, 50, 4)}, 300),
        ("rap-3-nominal-20", {"nominal": (1100, 100, 4), "grid": (1500, 100, 4), "holdout": (400, 50, 4)}, 400),
        ("rap-5-nominal-20", {"nominal": (1100, 100, 4), "grid": (1500, 100, 4), "holdout": (900, 50, 4)}, 400),
    ])
    findings = findings_table("hopper", main, {}, published).set_index(["a", "b", "metric"])
    grid = findings.loc[("rap-3-nominal-20", "ppo", "grid")]
    assert (grid.paper_a, grid.paper_b, grid.ours_a, grid.verdict) == (2000, 1000, 1500, "supported")
    assert grid.claim == ("rap-3-nominal-20 has a higher validation-grid mean than ppo "
                          "(rap-3-nominal-20 against the paper's rap-3)")
    assert findings.loc[("rap-3-nominal-20", "ppo", "holdout")].verdict == "not supported"  # -100, paper +1000
    assert ("rap-3-nominal-20", "ppo", "nominal") not in findings.index  # the paper's gap is 5%: no finding
    assert not any(a == "rap-5-nominal-20" for a, _, _ in findings.index)  # no paper numbers to read
    mine = findings_table("hopper", main, {}, own).set_index(["a", "b", "metric"])
    assert mine.loc[("rap-3-nominal-20", "ppo", "grid")].paper_a == 900  # its own published number
    assert ("rap-3-nominal-20", "ppo", "holdout") not in mine.index


def test_dr_over_the_evaluated_range_is_compared_with_the_papers_dr():
    """`dr-bad` on HalfCheetah's bad range is the paper's DR (its Table 1 setting); `dr-good` there is not."""
    from rap.report.data import load_published, published_for, published_for_methods

    entry = published_for(load_published(), "halfcheetah", "bad")
    aliased = published_for_methods(entry, ["ppo", "dr-bad", "dr-good"])
    assert aliased["methods"]["dr-bad"] == entry["methods"]["dr"]
    assert "dr-good" not in aliased["methods"]
    good = published_for(load_published(), "halfcheetah", "good")
    assert "dr-good" not in published_for_methods(good, ["dr-good"]).get("methods", {})


# ------------------------------------------------------------------------- issue 25: conventions, one seed
def _summary(suite, *, stochastic=True, noise="per-episode", **extra):
    """An eval/<suite>.json as rap eval writes it, with the keys the report reads."""
    return {"suite": suite, "stochastic": stochastic, "seed": 0, "episodes_per_setting": EPISODES,
            "action_noise": noise if stochastic else None, **extra}


def make_one_seed_study(root: Path, *, attack_offset: float = 0.0, action_noise="per-episode") -> Path:
    """Hopper PPO and RAP-3, one seed each, with every suite's CSV and JSON; the attack suite's no-adversary
    episodes are the nominal suite's returns plus `attack_offset`."""
    rng = np.random.default_rng(1)
    grid = [(f"m{m:.2f}_f{f:.2f}", m, f) for m in SCALES for f in SCALES]
    noise = [("nominal", 1.0, 1.0)] + [(f"{target} gaussian {scale:g}", 1.0, 1.0)
                                       for target in ("observation", "action") for scale in (0.1, 0.2)]
    for method_dir, adversaries, level in (("ppo", 0, 500.0), ("rap3", 3, 800.0)):
        run = root / "runs" / "hopper" / method_dir / "seed0"
        (run / "eval").mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"robot": "hopper", "num_adversaries": adversaries,
                                                     "domain_randomization": False, "friction_range": None,
                                                     "seed": 0}))
        (run / "done.json").write_text(json.dumps({"iterations": 3, "env_steps": STEPS[-1]}))
        pd.DataFrame({"iteration": [1, 2, 3], "env_steps": STEPS, "episode_return_mean": [1.0, level / 2, level],
                      "agent_std": [1.0, 0.5, 0.2]}).to_csv(run / "metrics.csv", index=False)
        nominal = _episodes(rng, "nominal", [("nominal", 1.0, 1.0)], level)
        tables = {"nominal": nominal, "grid": _episodes(rng, "grid", grid, level),
                  "holdout": _episodes(rng, "holdout", [(t, 1.0, float("nan")) for t in "ABCD"], level - 300),
                  "noise": _episodes(rng, "noise", noise, level - 100)}
        attacked = _episodes(rng, "attack", [("nominal", 1.0, 1.0)], level / 4).assign(adversary="attack_seed0")
        tables["attack"] = pd.concat([nominal.assign(suite="attack", **{"return": nominal["return"] + attack_offset}),
                                      attacked], ignore_index=True)
        for suite, table in tables.items():
            table.to_csv(run / "eval" / f"{suite}.csv", index=False)
            extra = {"attack_steps": 20_000, "attack_seeds": 1} if suite == "attack" else {}
            (run / "eval" / f"{suite}.json").write_text(json.dumps(_summary(suite, noise=action_noise, **extra)))
    (root / "study.json").write_text(json.dumps({"format": "rap-study/1", "runs": [], "study": {
        "name": "one-seed", "environments": ["hopper"], "methods": ["ppo", "rap-3"], "seeds": [0],
        "total_steps": STEPS[-1], "preset": "fast", "train_overrides": {}, "select_hparams": False,
        "episodes": EPISODES, "stochastic": True, "eval_seed": 0, "attack_steps": 300_000}}))
    return root


def test_a_suite_with_its_own_episodes_is_named_in_the_main_tables_measure(tmp_path):
    root = make_one_seed_study(tmp_path / "study")
    main_line = next(line for line in build_report(root).read_text().splitlines() if "; ours: " in line)
    assert main_line.endswith(f"sampled actions, {EPISODES} episodes per setting.")
    for run in ("ppo", "rap3"):  # a study's suite_options: the grid at fewer episodes a cell, as ant-5m
        path = root / "runs" / "hopper" / run / "seed0" / "eval" / "grid.json"
        path.write_text(json.dumps({**json.loads(path.read_text()), "episodes_per_setting": 10}))
    main_line = next(line for line in build_report(root).read_text().splitlines() if "; ours: " in line)
    assert main_line.endswith(f"sampled actions, {EPISODES} episodes per setting (nominal, holdout) and 10 episodes "
                              "per setting (grid).")


@pytest.mark.parametrize("environment,noted", [("hopper", True), ("ant", True), ("halfcheetah", False)])
def test_the_holdout_table_says_where_the_papers_rows_g_and_h_carry_each_others_labels(tmp_path, environment,
                                                                                       noted):
    from rap.report.build import _holdout_section, _Writer

    tests = pd.DataFrame({"test": ["G", "H"], "method": "ppo", "mean": [100.0, 900.0], "std": 10.0, "seeds": 2,
                          "published_mean": [5290.0, 130.0], "published_pm": [280.0, 290.0]})
    text = "\n".join(_holdout_section(tests, ["ppo"], _Writer(tmp_path), environment, "sampled actions"))
    assert ("read our G against its H and our H against its G" in text) == noted
    # without published numbers there is nothing to read against
    unpublished = tests.assign(published_mean=float("nan"), published_pm=float("nan"))
    assert "carry each other's labels" not in "\n".join(_holdout_section(unpublished, ["ppo"], _Writer(tmp_path),
                                                                          environment, "sampled actions"))


def test_a_one_seed_study_draws_no_spread_and_counts_agree_with_their_nouns(tmp_path, monkeypatch):
    import rap.report.build as build
    from rap.report.figures import attack_figure, noise_figure, sweep_figure

    titles = {}

    def recording(name, draw):
        def wrapped(*args, **kwargs):
            fig = draw(*args, **kwargs)
            titles.setdefault(name, []).append(
                " / ".join(t for t in [fig._suptitle.get_text() if fig._suptitle else ""]
                           + [ax.get_title() for ax in fig.axes] if t))
            errorbars = [c for ax in fig.axes for c in ax.containers
                         if getattr(c, "has_yerr", False) or getattr(c, "errorbar", None) is not None]
            assert not errorbars, f"{name}: error bars for one seed"
            return fig
        return wrapped

    for name in ("attack_figure", "noise_figure", "sweep_figure", "grid_cells_heatmap", "learning_curve_figure"):
        monkeypatch.setattr(build, name, recording(name, getattr(build, name)))
    root = make_one_seed_study(tmp_path)
    report = build_report(root).read_text()
    assert set(titles) == {"attack_figure", "noise_figure", "sweep_figure", "grid_cells_heatmap",
                           "learning_curve_figure"}
    for name, drawn in titles.items():
        for title in drawn:
            assert "±" not in title and "over seeds" not in title and "1 seeds" not in title, (name, title)
    assert all("1 seed" in title for title in titles["grid_cells_heatmap"] + titles["attack_figure"])
    assert all("sampled actions" in title for name in ("attack_figure", "noise_figure", "sweep_figure",
                                                       "grid_cells_heatmap") for title in titles[name])
    # the text: numbers agree with their nouns, and no "mean ± std across seeds" for one seed
    assert "2 runs: ppo (1 seed), rap-3 (1 seed)." in report and "1 seeds" not in report
    assert "3 episodes per setting" in report
    for section in ("Main table", "Holdout tests A-H", "Fresh-adversary attacks (hypothesis H1)",
                    "Observation and action noise", "Number of adversaries", "Learning curves"):
        text = report.split(f"### {section}\n", 1)[1].split("\n### ", 1)[0].split("\n|", 1)[0]
        assert "1 seed, no spread" in text and "± std" not in text, (section, text)
    assert "20,000 env steps each" in report  # the budget the runs' attack.json record, not study.json's
    # the figure functions themselves: no zero-length bars where a std is missing
    one = pd.DataFrame({"method": ["ppo"], "num_adversaries": [0], "grid_mean": [1.0], "grid_std": [np.nan],
                        "grid_published": [np.nan], "holdout_mean": [1.0], "holdout_std": [np.nan],
                        "holdout_published": [np.nan]})
    assert not [c for c in sweep_figure(one, "t").axes[0].containers if c.has_yerr]
    bars = pd.DataFrame({"method": ["ppo"], **{f"{k}_{s}": [1.0 if s == "mean" else np.nan]
                                               for k in ("nominal", "attacked", "worst") for s in ("mean", "std")}})
    assert all(c.errorbar is None for c in attack_figure(bars, "t").axes[0].containers)
    noisy = pd.DataFrame({"method": ["ppo"] * 2, "setting": ["nominal", "observation gaussian 0.1"],
                          "mean": [1.0, 0.5], "std": [np.nan, np.nan], "seeds": [1, 1]})
    assert not [c for ax in noise_figure(noisy, ["ppo"], "t").axes for c in ax.containers if c.has_yerr]


def test_every_table_names_how_its_numbers_were_measured(tmp_path):
    report = build_report(make_one_seed_study(tmp_path)).read_text()
    for section in ("Main table", "Holdout tests A-H", "Validation grid per method (seed-averaged)",
                    "Fresh-adversary attacks (hypothesis H1)", "Observation and action noise",
                    "Number of adversaries"):
        text = report.split(f"### {section}\n", 1)[1].split("\n### ", 1)[0]
        assert "sampled actions, 3 episodes per setting" in text, section


def test_the_attack_tables_nominal_column_is_the_nominal_suites_measurement_or_says_why(tmp_path):
    same = build_report(make_one_seed_study(tmp_path / "same")).read_text()
    assert "for the same runs it is the main table's nominal, number for number" in same
    rows = table_rows(same, "hopper", "Fresh-adversary attacks (hypothesis H1)")
    main = table_rows(same, "hopper", "Main table")
    assert rows["ppo"][2] == main["ppo"][1] and rows["rap-3"][2] == main["rap-3"][1]
    # files from before the per-episode action noise: a second sample of the nominal return, and the report says so
    older = build_report(make_one_seed_study(tmp_path / "older", attack_offset=37.0, action_noise=None)).read_text()
    rows = table_rows(older, "hopper", "Fresh-adversary attacks (hypothesis H1)")
    main = table_rows(older, "hopper", "Main table")
    assert int(rows["ppo"][2]) == int(main["ppo"][1]) + 37
    assert ("on 2 of 2 runs it is not the main table's nominal measurement" in older
            and "drew the sampled actions' noise per batch" in older)


def test_the_statistics_section_gives_each_seeds_measure_its_bootstrap_interval_and_redraws_byte_for_byte(study):
    """The field's statistics (docs/STATISTICS.md) read the same per-seed values as the main table: the
    interval is recomputed here from the episode files, and a second build writes the same bytes."""
    from rap.report.statistics import bootstrap_interval, interquartile_mean, mean_score, seeded_generator
    root, report = study
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    row = stats[(stats["measure"] == "holdout") & (stats["method"] == "rap-3")].iloc[0]
    per_seed = np.array([[pd.read_csv(root / f"runs/hopper/rap3/seed{s}/eval/holdout.csv")["return"].mean()]
                         for s in (0, 1)])
    for name, statistic in (("mean", mean_score), ("iqm", interquartile_mean)):
        expected = bootstrap_interval(per_seed, statistic, seeded_generator("hopper", "holdout", "rap-3", name))
        assert (row[name], row[f"{name}_low"], row[f"{name}_high"]) == pytest.approx(expected)
    assert row["seeds"] == 2 and row["tasks"] == 1
    rows = table_rows(report, "hopper", "The field's statistics (interquartile means, bootstrap intervals)")
    assert rows["holdout"][0] == "ppo" or "holdout" in rows  # the table is there, keyed by measure
    improvement = pd.read_csv(root / "tables" / "hopper_improvement.csv")
    assert improvement[["measure", "method", "baseline"]].values.tolist() == [
        ["nominal", "rap-3", "ppo"], ["grid", "rap-3", "ppo"], ["holdout", "rap-3", "ppo"]]
    # both rap-3 seeds (level 800) lie above both ppo seeds (level 500): P = 1 on every resample
    assert improvement["probability"].tolist() == [1.0, 1.0, 1.0] and (improvement["low"] == 1.0).all()
    assert set(improvement["verdict"]) == {"rap-3 better"}
    before = {path.name: path.read_bytes() for folder in ("tables", "figures") for path in (root / folder).iterdir()}
    build_report(root)
    after = {path.name: path.read_bytes() for folder in ("tables", "figures") for path in (root / folder).iterdir()}
    assert after == before


def test_a_population_is_also_set_against_its_one_adversary_in_the_report(tmp_path):
    root = make_study(tmp_path / "study")
    for seed in (0, 1):  # one adversary's seeds: rap-3's runs with every return 400 lower, below both rap-3 seeds
        source, run = root / f"runs/hopper/rap3/seed{seed}", root / f"runs/hopper/adversary/seed{seed}"
        shutil.copytree(source, run)
        config = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**config, "num_adversaries": 1}))
        for suite in ("nominal", "grid", "holdout"):
            episodes = pd.read_csv(run / f"eval/{suite}.csv")
            episodes["return"] -= 400.0
            episodes.to_csv(run / f"eval/{suite}.csv", index=False)
    report = build_report(root).read_text()
    improvement = pd.read_csv(root / "tables" / "hopper_improvement.csv")
    against = improvement[improvement["baseline"] == "adversary"]
    assert against[["measure", "method"]].values.tolist() == [["nominal", "rap-3"], ["grid", "rap-3"],
                                                              ["holdout", "rap-3"]]
    assert (against["probability"] == 1.0).all() and set(against["verdict"]) == {"rap-3 better"}
    assert set(improvement.loc[improvement["baseline"] == "ppo", "method"]) == {"adversary", "rap-3"}
    assert "| grid | rap-3 over adversary | 1.00 [1.00, 1.00] | rap-3 better |" in report
    assert "for each population its one adversary" in report


# ------------------------------------------------------------------------- the adversaries at the end of training
def _with_adversary_metrics(root: Path, nominal=(900.0, 1100.0), member_std: bool = True) -> Path:
    """make_study's rap-3 runs with the columns a run with adversaries logs: the last iteration's returns alone
    and against each member (seed s: nominal[s], and 500, 600, 700 plus 200 s), and earlier iterations far off,
    which the last tenth of training leaves out."""
    for seed in (0, 1):
        path = root / f"runs/hopper/rap3/seed{seed}/metrics.csv"
        metrics = pd.read_csv(path)
        metrics["nominal_return"] = [0.0, 0.0, nominal[seed]]
        for member, last in enumerate((500.0, 600.0, 700.0)):
            metrics[f"adversary_{member}_return"] = [5000.0, 5000.0, last + 200 * seed]
            if member_std:
                metrics[f"adversary_{member}_std"] = [1.0, 1.0, 0.1 * (member + 1)]
        metrics["adversary_std"] = [1.0, 1.0, 0.5]
        metrics.to_csv(path, index=False)
    return root


def test_the_adversaries_table_reads_the_last_tenth_of_training_by_hand():
    from rap.report.tables import adversaries_in_training

    steps = np.arange(100, 1201, 100)  # tail 0.25: from 900 env steps on, 900 itself included
    far = np.full(8, -1e6)  # the first eight iterations, left out
    rows = []
    for member, (returns, std) in enumerate((([650.0, 650.0, 700.0, 800.0], 0.2),
                                             ([950.0, 900.0, np.nan, 1000.0], 0.4))):
        rows.append(pd.DataFrame({"environment": "hopper", "method": "rap-2", "seed": 0, "env_steps": steps,
                                  "member": member, "return": np.r_[far, returns], "std": np.r_[far, [std] * 4],
                                  "nominal_return": np.r_[far, [1100.0, 1000.0, np.nan, 1200.0]]}))
    alone = rows[0].assign(method="rap-2-alone-never", nominal_return=np.nan)
    table = adversaries_in_training(pd.concat([*rows, alone]), tail=0.25).set_index("method")
    # alone 1100 (the iteration where none ended is skipped); members 700 and 950 (the same for member 1);
    # without the iteration at 900 they would be 1100, 750 and 950
    assert table.loc["rap-2"].to_dict() == pytest.approx(
        {"environment": "hopper", "seed": 0, "members": 2, "nominal_return": 1100.0, "under_adversary": 825.0,
         "gap": 275.0, "weakest_gap": 150.0, "strongest_gap": 400.0, "adversary_std": 0.3})
    never = table.loc["rap-2-alone-never"]
    assert never["members"] == 1 and never["under_adversary"] == 700.0 and np.isnan(never["gap"])


def test_the_adversaries_table_keeps_the_runs_in_the_order_they_come_in():
    from rap.report.tables import adversaries_in_training

    # the study's order, which sorting would undo: by name rap-11 comes before rap-3, and seed 10 before seed 9
    runs = [("rap-3", 9), ("rap-3", 10), ("rap-11", 0)]
    metrics = pd.concat([pd.DataFrame({"environment": "hopper", "method": method, "seed": seed, "env_steps": [100],
                                       "member": 0, "return": [1.0], "std": [0.1], "nominal_return": [2.0]})
                         for method, seed in runs])
    assert adversaries_in_training(metrics)[["method", "seed"]].values.tolist() == [list(run) for run in runs]


def test_the_attack_findings_set_each_population_against_one_adversary_and_ppo_under_attack():
    from rap.report.tables import attack_findings

    attacks = pd.DataFrame({"method": ["ppo", "adversary", "rap-3", "dr"], "seeds": [4, 4, 4, 4],
                            "attacked_mean": [300.0, 500.0, 900.0, 2000.0],
                            "attacked_std": [100.0, 200.0, 200.0, 10.0]})
    findings = attack_findings("hopper", attacks)
    assert findings[["a", "b"]].values.tolist() == [["rap-3", "adversary"], ["rap-3", "ppo"]]  # DR is no population
    assert findings["ours_a"].tolist() == [900.0, 900.0] and findings["ours_b"].tolist() == [500.0, 300.0]
    assert findings["ours_gap_se"].tolist() == pytest.approx([np.sqrt(2 * 200.0 ** 2 / 4),
                                                              np.sqrt((200.0 ** 2 + 100.0 ** 2) / 4)])
    # the paper gives the direction only: +1 marks it, and its numbers are NaN
    assert findings["paper_gap"].tolist() == [1.0, 1.0] and findings["paper_a"].isna().all()
    assert findings["verdict"].tolist() == ["supported", "supported"]  # 400 > 2 x 141 and 600 > 2 x 112
    assert attack_findings("hopper", attacks.iloc[[0, 3]]).empty  # without a population nothing is claimed


def test_a_nominal_variant_population_is_attacked_against_its_own_one_adversary():
    from rap.report.tables import attack_findings

    # today's fast preset: rap-3-nominal-20 against adversary-nominal-20 (its one adversary) and PPO
    attacks = pd.DataFrame({"method": ["ppo", "adversary-nominal-20", "rap-3-nominal-20"], "seeds": 4,
                            "attacked_mean": [300.0, 500.0, 900.0], "attacked_std": 100.0})
    findings = attack_findings("hopper", attacks)
    assert findings[["a", "b"]].values.tolist() == [["rap-3-nominal-20", "adversary-nominal-20"],
                                                    ["rap-3-nominal-20", "ppo"]]


def test_the_attack_table_gives_each_measure_its_spread_over_seeds():
    from rap.report.tables import attack_table

    # two seeds: alone 1000 and 1200; attackers a and b at 400 and 600, then 200 and 800
    rows = [("", 0, 1000.0), ("a", 0, 400.0), ("b", 0, 600.0), ("", 1, 1200.0), ("a", 1, 200.0), ("b", 1, 800.0)]
    attack = pd.DataFrame([{"method": "ppo", "adversary": adversary, "seed": seed, "return": value}
                           for adversary, seed, value in rows])
    row = attack_table("hopper", ["ppo"], attack).iloc[0]
    assert (row.seeds, row.attackers, row.nominal_mean, row.attacked_mean, row.worst_mean) == (2, 2, 1100.0, 500.0,
                                                                                                300.0)
    assert row.nominal_std == pytest.approx(np.std([1000, 1200], ddof=1))
    assert row.attacked_std == 0.0 and row.worst_std == pytest.approx(np.std([400, 200], ddof=1))
    assert row.drop_pct == pytest.approx(100 * (500 - 1100) / 1100)
    one = attack_table("hopper", ["ppo"], attack[attack["seed"] == 0]).iloc[0]
    assert np.isnan(one.nominal_std) and np.isnan(one.attacked_std)  # one seed: no spread
    both = pd.concat([attack, attack.assign(method="rap-3")])
    assert attack_table("hopper", ["ppo", "dr", "rap-3"], both)["method"].tolist() == ["ppo", "rap-3"]  # dr: none
    alone = attack_table("hopper", ["ppo"], attack[attack["adversary"] == ""]).iloc[0]  # no attacker finished yet
    assert (alone.seeds, alone.attackers, alone.nominal_mean) == (0, 0, 1100.0) and np.isnan(alone.attacked_mean)


def test_a_percent_change_needs_a_baseline_other_than_zero():
    from rap.report.tables import percent_change

    assert percent_change(3.0, 1.0) == 200.0 and percent_change(-1.0, -2.0) == 50.0  # against |baseline|
    assert np.isnan(percent_change(5.0, 0.0)) and np.isnan(percent_change(5.0, float("nan")))
    assert np.isnan(percent_change(float("nan"), 1.0)) and np.isnan(percent_change(None, 1.0))
    assert np.isnan(percent_change(5.0, None)) and np.isnan(percent_change(5.0, float("inf")))


def test_the_worst_point_of_the_averaged_set_names_the_first_of_a_tie_in_the_sets_order():
    from rap.report.tables import uncertainty_table

    episodes = pd.DataFrame({"method": "ppo", "seed": 0, "setting": ["p9", "p1", "p5"],
                             "return": [100.0, 100.0, 300.0]})
    assert uncertainty_table("hopper", ["ppo"], episodes).iloc[0].worst_of_averaged_point == "p9"


def test_the_noise_table_is_each_case_over_seeds_in_the_suites_order():
    from rap.report.tables import noise_table

    cases = ["nominal", "observation gaussian 0.1", "action gaussian 0.1"]
    episodes = pd.DataFrame([{"environment": "hopper", "method": m, "seed": seed, "setting": case,
                              "return": 100.0 * (i + 1) + 10 * seed + (1000 if m == "dr" else 0)}
                             for m in ("dr", "ppo") for seed in (0, 1) for i, case in enumerate(cases)])
    table = noise_table("hopper", ["ppo", "dr"], episodes)
    assert list(table.columns) == ["environment", "method", "setting", "mean", "std", "seeds"]
    assert table[["method", "setting"]].values.tolist() == [[m, c] for m in ("ppo", "dr") for c in cases]
    assert table["mean"].tolist() == [105.0, 205.0, 305.0, 1105.0, 1205.0, 1305.0]
    assert table.index.tolist() == list(range(6))


def test_a_method_without_holdout_episodes_has_no_seeds_on_any_test():
    from rap.report.tables import holdout_tests_table

    holdout = pd.DataFrame({"environment": "hopper", "method": "ppo", "seed": [0, 1], "setting": "A",
                            "return": [100.0, 300.0]})
    table = holdout_tests_table("hopper", ["ppo", "dr"], holdout, {}).set_index("method")
    assert table.loc["ppo", "seeds"] == 2 and table.loc["ppo", "mean"] == 200.0
    assert table.loc["dr", "seeds"] == 0 and np.isnan(table.loc["dr", "mean"]) and np.isnan(table.loc["dr", "std"])


def test_a_swap_matrix_of_one_run_has_a_diagonal_and_no_off_diagonal_without_a_warning():
    import warnings

    from rap.report.tables import swap_summary

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0 / 0 behind the NaN
        diagonal, off_diagonal = swap_summary(pd.DataFrame([[700.0]]))
    assert diagonal == 700.0 and np.isnan(off_diagonal)
    assert swap_summary(pd.DataFrame([[900.0, 400.0], [500.0, 1000.0]])) == (950.0, 450.0)


def test_the_sweep_table_orders_by_the_number_of_adversaries():
    from rap.report.tables import sweep_table

    main = _main_rows([(m, {"grid": (g, 10.0, 2), "holdout": (h, 5.0, 2)}, 0.0)
                       for m, g, h in (("rap-3", 300.0, 30.0), ("ppo", 100.0, 10.0), ("adversary", 200.0, 20.0))])
    main["grid_published"], main["holdout_published"] = float("nan"), float("nan")
    table = sweep_table(main, {"ppo": 0, "adversary": 1, "rap-3": 3})
    assert list(table.columns) == ["environment", "num_adversaries", "method", "grid_mean", "grid_std",
                                   "grid_seeds", "grid_published", "holdout_mean", "holdout_std", "holdout_seeds",
                                   "holdout_published"]
    assert table[["num_adversaries", "method", "grid_mean"]].values.tolist() == [[0, "ppo", 100.0],
                                                                                [1, "adversary", 200.0],
                                                                                [3, "rap-3", 300.0]]


def test_cell_means_keep_the_methods_in_the_order_the_study_gave_them():
    from rap.report.tables import cell_means

    episodes = pd.DataFrame({"environment": "hopper", "method": ["ppo", "ppo", "dr", "dr"], "seed": [0, 1, 0, 1],
                             "setting": "m1.00_f1.00", "mass_scale": 1.0, "friction_scale": 1.0,
                             "return": [100.0, 300.0, 500.0, 700.0]})
    cells = cell_means(episodes)
    assert cells["method"].tolist() == ["ppo", "dr"] and cells["mean"].tolist() == [200.0, 600.0]


@pytest.mark.parametrize("member_std,std_text", [(True, "0.200"), (False, "0.500")])
def test_the_report_sets_each_populations_adversaries_at_the_end_of_training(tmp_path, member_std, std_text):
    root = _with_adversary_metrics(make_study(tmp_path / "study"), member_std=member_std)
    report = build_report(root).read_text()
    rows = table_rows(report, "hopper", "The adversaries at the end of training")
    # seeds' last iterations: alone 900 and 1100, against the members 600 and 800 on average, gaps 300 each;
    # the member the agent did best against (700 + 200 s) leaves 200, the one it did worst against 400
    assert rows == {"rap-3": ["2", "3", "1000 ± 141", "700 ± 141", "300 ± 0", "200 ± 0", "400 ± 0", std_text]}
    table = pd.read_csv(root / "tables" / "hopper_adversaries_in_training.csv")
    assert table["seed"].tolist() == [0, 1] and table["gap"].tolist() == [300.0, 300.0]
    # and the adversaries' std over training, a panel of the learning curves
    curve = pd.read_csv(root / "tables" / "hopper_adversary_std.csv").set_index("env_steps")
    assert curve["method"].eq("rap-3").all() and curve["mean"].tolist() == [1.0, 1.0, 0.5]
    assert curve.loc[192, "seeds"] == 2 and "hopper_adversary_std.csv" in report
    # runs without adversaries, and the runs of a report whose metrics do not log them, draw no such section
    assert "adversaries at the end of training" not in report.split("## halfcheetah-good\n", 1)[1].split("\n## ")[0]
    plain = make_study(tmp_path / "plain")
    assert "adversaries at the end of training" not in build_report(plain).read_text()
    assert not (plain / "tables" / "hopper_adversary_std.csv").exists()


def test_a_run_in_flight_is_left_out_of_the_end_of_training(tmp_path):
    root = _with_adversary_metrics(make_study(tmp_path / "study"))
    (root / "runs/hopper/rap3/seed1/done.json").unlink()
    rows = table_rows(build_report(root).read_text(), "hopper", "The adversaries at the end of training")
    assert rows["rap-3"][:3] == ["1", "3", "900"]

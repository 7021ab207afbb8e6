"""`rap summary`: Table 1 and the M2TD3 table across studies, read from the studies' report tables, each row's
verdict from its probability-of-improvement interval (rap.report.summary)."""

import json
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.report import build_report
import rap.report.summary as summary_module
from rap.report.summary import _verdict, against_adversary, claim_lines, claims, table1, write_summary
from rap.util.errors import UserError
from test_report import make_study


def _stats_row(measure, method, mean, low, high, seeds=10, environment="hopper"):
    return {"environment": environment, "measure": measure, "method": method, "seeds": seeds, "tasks": 1,
            "mean": mean, "mean_low": low, "mean_high": high, "iqm": mean + 1, "iqm_low": low + 1,
            "iqm_high": high + 1}


def make_tables(root: Path, robot: str = "hopper") -> Path:
    """A study directory holding only what `rap summary` reads: one run's config.json (for the robot) and the
    report's three tables for the robot, written by hand."""
    run = root / "runs" / robot / "ppo" / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"robot": robot, "num_adversaries": 0,
                                                 "domain_randomization": False, "friction_range": None, "seed": 0}))
    tables = root / "tables"
    tables.mkdir()
    methods = ["ppo", "dr", "rap-3-nominal-20"]
    main = {"method": methods}
    for measure, values in (("nominal", (2500.0, 2400.0, 2600.0)), ("grid", (1500.0, 1600.0, 1900.0)),
                            ("holdout", (700.0, 1000.0, 600.0))):
        main[f"{measure}_mean"] = values
    pd.DataFrame(main).to_csv(tables / f"{robot}_main.csv", index=False)
    rows = []
    for measure in ("nominal", "grid", "holdout"):
        for method, mean in zip(methods, main[f"{measure}_mean"]):
            rows.append(_stats_row(measure, method, mean, mean - 200, mean + 200, environment=robot))
    rows += [_stats_row("m2td3-2d worst point", "ppo", 320.0, 220.0, 440.0, environment=robot),
             _stats_row("m2td3-2d worst point", "dr", 290.0, 180.0, 380.0, environment=robot),
             _stats_row("m2td3-2d worst point", "rap-3-nominal-20", 150.0, 120.0, 180.0, environment=robot),
             _stats_row("m2td3-2d mean", "ppo", 1900.0, 1800.0, 2000.0, environment=robot)]
    pd.DataFrame(rows).to_csv(tables / f"{robot}_statistics.csv", index=False)
    improvement = [("nominal", "dr", 0.4, 0.1, 0.7), ("nominal", "rap-3-nominal-20", 0.6, 0.3, 0.9),
                   ("grid", "dr", 0.6, 0.3, 0.9), ("grid", "rap-3-nominal-20", 0.8, 0.55, 1.0),
                   ("holdout", "dr", 0.9, 0.7, 1.0), ("holdout", "rap-3-nominal-20", 0.2, 0.0, 0.45)]
    pd.DataFrame([{"environment": robot, "measure": m, "method": x, "baseline": "ppo", "probability": p,
                   "low": lo, "high": hi, "verdict": ""} for m, x, p, lo, hi in improvement]).to_csv(
        tables / f"{robot}_improvement.csv", index=False)
    return root


def test_a_verdict_reads_the_interval_against_the_papers_direction():
    assert _verdict(+72.6, 0.55, 1.0, +20.0) == "supported"
    assert _verdict(-32.0, 0.0, 0.4, -10.0) == "supported"  # the paper has the method below PPO, and so do we
    assert _verdict(+72.6, 0.0, 0.45, -20.0) == "not supported (beyond the interval)"
    assert _verdict(+72.6, 0.3, 0.9, +10.0) == "within the interval (same direction)"
    assert _verdict(+72.6, 0.1, 0.7, -10.0) == "within the interval (opposite direction)"
    assert _verdict(float("nan"), 0.6, 0.9, +5.0) == "above PPO"  # no published number to agree with
    assert _verdict(float("nan"), 0.0, 0.3, -5.0) == "below PPO"
    assert _verdict(float("nan"), 0.1, 0.7, 0.0) == "within the interval"
    assert _verdict(0.0, 0.6, 0.9, +5.0) == "above PPO"  # the paper's methods level: no direction to agree with
    # an interval that reaches 1/2 is no verdict either way
    assert _verdict(+72.6, 0.5, 0.9, +10.0) == "within the interval (same direction)"
    assert _verdict(+72.6, 0.1, 0.5, -10.0) == "within the interval (opposite direction)"
    # small published changes count with their sign, as do small changes of ours
    assert _verdict(+0.5, 0.6, 0.9, +5.0) == "supported" and _verdict(-0.5, 0.1, 0.4, -5.0) == "supported"
    assert _verdict(+72.6, 0.2, 0.8, +0.5) == "within the interval (same direction)"
    assert _verdict(-0.5, 0.2, 0.8, +0.5) == "within the interval (opposite direction)"
    assert _verdict(+72.6, 0.2, 0.8, 0.0) == "within the interval (opposite direction)"  # level is not above
    assert _verdict(+0.5, 0.1, 0.4, -5.0) == "not supported (beyond the interval)"
    assert _verdict(+0.5, 0.2, 0.8, +0.5) == "within the interval (same direction)"


def test_table1_rows_take_the_papers_numbers_for_the_method_a_variant_varies(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    summary = write_summary([root], tmp_path / "out").read_text()
    table = pd.read_csv(tmp_path / "out" / "table1.csv")
    rap3 = table[(table["method"] == "rap-3-nominal-20")].set_index("measure")
    # Hopper's published RAP-3 (docs/REFERENCE.md section 5): grid 2039, holdouts 1598; PPO 1182, 472
    assert rap3.at["grid", "paper"] == 2039 and rap3.at["grid", "paper_method"] == "rap-3"
    assert rap3.at["grid", "change_pct"] == pytest.approx(100 * 400 / 1500)
    assert rap3.at["grid", "paper_change_pct"] == pytest.approx(100 * (2039 - 1182) / 1182)
    assert rap3.at["grid", "verdict"] == "supported"
    assert rap3.at["holdout", "verdict"] == "not supported (beyond the interval)"
    dr = table[table["method"] == "dr"].set_index("measure")
    assert dr.at["grid", "verdict"] == "within the interval (same direction)"
    assert dr.at["nominal", "verdict"] == "within the interval (opposite direction)"  # 2400 < 2500; paper 3400
    assert table[table["method"] == "ppo"]["verdict"].eq("the baseline").all()
    assert "| hopper | grid | rap-3-nominal-20 | 10 | 1900 [1700, 2100] | 1901 [1701, 2101] | 2039 (rap-3) | " \
           "+26.7% / +72.5% | 0.80 [0.55, 1.00] | supported |" in summary
    assert "(../hopper-5m/report.md)" in summary  # linked from the summary's own folder


def test_the_m2td3_table_sets_ours_beside_the_published_and_names_the_most_robust(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    summary = write_summary([root], tmp_path / "out").read_text()
    benchmark = pd.read_csv(tmp_path / "out" / "m2td3.csv")
    published = benchmark[benchmark["source"] == "published"].set_index("method")
    assert published.at["M2TD3", "worst"] == 533 and published.at["M2TD3", "worst_high"] == 533 + 28
    assert published.at["M2TD3", "worst_low"] == 533 - 28
    assert "| TD3 (published) |  | about 22 |" in summary  # back-solved, no standard error
    assert "| M2TD3 (published) |  | 533 ± 28 | 2510 |" in summary
    # PPO's interval [220, 440] overlaps DR's [180, 380] and lies above RAP-3's [120, 180]; M2TD3's 533 lies
    # above every one of ours (the highest upper bound is 440)
    assert ("Most robust by the worst point: **ppo** (320); its interval overlaps dr's and lies above "
            "rap-3-nominal-20's. The published M2TD3 worst point lies above every one of ours.") in summary
    assert "m2td3-3d" not in summary  # a set no run was evaluated on has no table


def test_a_study_report_and_its_summary_agree_number_for_number(tmp_path):
    root = make_study(tmp_path / "study")
    build_report(root)
    write_summary([root], tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "table1.csv")
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    merged = table.merge(stats, on=["environment", "measure", "method"], suffixes=("", "_report"))
    assert len(merged) == len(stats[stats["measure"].isin(["nominal", "grid", "holdout"])]) > 0
    for column in ("mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high"):
        assert (merged[column] == merged[f"{column}_report"]).all()


def test_a_study_without_drawn_tables_is_refused_in_one_line(tmp_path):
    (tmp_path / "bare" / "runs").mkdir(parents=True)
    result = CliRunner().invoke(cli, ["summary", str(tmp_path / "bare"), "--out", str(tmp_path / "out")])
    assert result.exit_code != 0
    assert "has no tables/*_statistics.csv" in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_the_posture_counts_of_each_report_are_set_side_by_side(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    pd.DataFrame([{"environment": "hopper", "method": "ppo", "seeds": 10, "upright": 5, "share": 0.5,
                   "share_low": 0.2366, "share_high": 0.7634, "upright_return": 4500.0, "other_return": 1900.0,
                   "p_vs_ppo": float("nan")},
                  {"environment": "hopper", "method": "dr", "seeds": 10, "upright": 9, "share": 0.9,
                   "share_low": 0.596, "share_high": 0.982, "upright_return": 4000.0, "other_return": 1800.0,
                   "p_vs_ppo": 0.141}]).to_csv(root / "tables" / "hopper_posture.csv", index=False)
    summary = write_summary([root], tmp_path / "out").read_text()
    assert "| hopper | ppo | 5 of 10 (24%-76%) |  |" in summary
    assert "| hopper | dr | 9 of 10 (60%-98%) | ppo 0.141 |" in summary
    posture = pd.read_csv(tmp_path / "out" / "posture.csv")
    assert posture["study"].eq("hopper-5m").all() and posture.columns[0] == "environment"  # no index column


def test_a_summary_without_posture_tables_writes_no_posture_file(tmp_path):
    write_summary([make_tables(tmp_path / "hopper-5m")], tmp_path / "out")
    assert not (tmp_path / "out" / "posture.csv").exists()


def test_studies_keep_their_order_and_the_csvs_carry_no_index(tmp_path):
    studies = [make_tables(tmp_path / "hopper-5m"), make_tables(tmp_path / "ant-5m", robot="ant")]
    summary = write_summary(studies, tmp_path / "out").read_text()
    assert summary.index("### hopper, m2td3-2d") < summary.index("### ant, m2td3-2d")
    table = pd.read_csv(tmp_path / "out" / "table1.csv")
    assert list(table["study"].drop_duplicates()) == ["hopper-5m", "ant-5m"] and table.columns[0] == "study"
    assert pd.read_csv(tmp_path / "out" / "m2td3.csv").columns[0] == "environment"
    # Ant's published RAP-3 grid (docs/REFERENCE.md section 5): 6432
    ant = table[(table["environment"] == "ant") & (table["measure"] == "grid")].set_index("method")
    assert ant.at["rap-3-nominal-20", "paper"] == 6432


def test_a_friction_range_the_paper_did_not_evaluate_has_no_published_numbers(tmp_path):
    root = make_tables(tmp_path / "cheetah", robot="halfcheetah")
    for path in (root / "tables").glob("halfcheetah_*.csv"):
        table = pd.read_csv(path)
        table["environment"] = "halfcheetah-good"
        table.to_csv(root / "tables" / path.name.replace("halfcheetah_", "halfcheetah-good_"), index=False)
        path.unlink()
    config = root / "runs" / "halfcheetah" / "ppo" / "seed0" / "config.json"
    config.write_text(json.dumps({**json.loads(config.read_text()), "friction_range": "good"}))
    write_summary([root], tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "table1.csv")
    assert set(table["environment"]) == {"halfcheetah-good"} and table["paper"].isna().all()


def test_the_worst_points_tie_is_an_overlap_and_only_m2td3_itself_is_the_published_bar(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    worst = stats["measure"] == "m2td3-2d worst point"
    # RAP-3's upper bound touches PPO's lower bound (220); PPO's upper bound 500 is above DR (TD3)'s published
    # 468 but below M2TD3's 533
    stats.loc[worst & (stats["method"] == "rap-3-nominal-20"), "mean_high"] = 220.0
    stats.loc[worst & (stats["method"] == "ppo"), "mean_high"] = 500.0
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    summary = write_summary([root], tmp_path / "out").read_text()
    assert ("its interval overlaps dr's and rap-3-nominal-20's. The published M2TD3 worst point lies above every "
            "one of ours.") in summary


def test_three_names_are_listed_with_commas_and_an_and():
    from rap.report.summary import _names

    assert _names(["a"]) == "a's" and _names(["a", "b", "c"]) == "a's, b's and c's"


def test_missing_tables_and_folders_are_refused(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    (root / "tables" / "hopper_main.csv").unlink()
    with pytest.raises(UserError, match="hopper_main.csv is missing: draw the study's report first"):
        write_summary([root], tmp_path / "out")
    with pytest.raises(UserError, match="no study directory at"):
        write_summary([tmp_path / "nowhere"], tmp_path / "out")


def test_ours_level_with_m2td3_is_not_below_it(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    stats.loc[(stats["measure"] == "m2td3-2d worst point") & (stats["method"] == "ppo"), "mean_high"] = 533.0
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    summary = write_summary([root], tmp_path / "out").read_text()
    assert "Most robust by the worst point: **ppo**" in summary and "lies above every one of ours" not in summary


def test_one_seed_gets_no_verdict(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    stats.loc[stats["method"] == "dr", "seeds"] = 1  # a study in flight: one seed of DR finished
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    write_summary([root], tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "table1.csv")
    assert table.loc[table["method"] == "dr", "verdict"].eq("one seed: no interval, no verdict").all()
    assert table.loc[table["method"] == "rap-3-nominal-20", "verdict"].ne("one seed: no interval, no verdict").all()


def test_ppo_with_one_seed_leaves_every_row_against_it_without_a_verdict(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    stats.loc[(stats["method"] == "ppo") & (stats["measure"] == "grid"), "seeds"] = 1  # PPO's one seed on the grid
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    table = table1([root]).set_index(["measure", "method"])
    assert table.at[("grid", "rap-3-nominal-20"), "verdict"] == "one seed: no interval, no verdict"
    assert table.at[("grid", "dr"), "verdict"] == "one seed: no interval, no verdict"
    assert table.at[("holdout", "rap-3-nominal-20"), "verdict"] != "one seed: no interval, no verdict"


def _with_adversary(root: Path) -> Path:
    """make_tables' study with a one adversary beside its RAP-3, and RAP-3's improvement over it."""
    tables = root / "tables"
    main = pd.read_csv(tables / "hopper_main.csv")
    main.loc[len(main)] = {"method": "adversary-nominal-20", "nominal_mean": 2300.0, "grid_mean": 1000.0,
                           "holdout_mean": 800.0}
    main.to_csv(tables / "hopper_main.csv", index=False)
    stats = pd.read_csv(tables / "hopper_statistics.csv")
    extra = [_stats_row(m, "adversary-nominal-20", v, v - 100, v + 100, seeds=5)
             for m, v in (("nominal", 2300.0), ("grid", 1000.0), ("holdout", 800.0))]
    pd.concat([stats, pd.DataFrame(extra)]).to_csv(tables / "hopper_statistics.csv", index=False)
    improvement = pd.read_csv(tables / "hopper_improvement.csv")
    extra = [{"environment": "hopper", "measure": m, "method": "rap-3-nominal-20", "baseline": "adversary-nominal-20",
              "probability": p, "low": lo, "high": hi, "verdict": ""}
             for m, p, lo, hi in (("nominal", 0.7, 0.4, 0.95), ("grid", 0.9, 0.7, 1.0), ("holdout", 0.3, 0.05, 0.6),
                                  ("m2td3-2d mean", 0.1, 0.0, 0.2))]
    pd.concat([improvement, pd.DataFrame(extra)]).to_csv(tables / "hopper_improvement.csv", index=False)
    return root


def test_a_population_against_its_one_adversary_reads_the_papers_numbers_for_both(tmp_path):
    root = _with_adversary(make_tables(tmp_path / "hopper-5m"))
    table = against_adversary([root]).set_index("measure")
    assert list(table.index) == ["nominal", "grid", "holdout"]  # Table 1's measures only
    # Hopper's published RAP-3 and one adversary (docs/REFERENCE.md section 5): grid 2039 and 1094, holdouts 1598
    # and 913
    assert (table.at["grid", "paper"], table.at["grid", "paper_baseline"]) == (2039, 1094)
    assert table.at["grid", "change_pct"] == pytest.approx(100 * (1900 - 1000) / 1000)
    assert table.at["grid", "paper_change_pct"] == pytest.approx(100 * (2039 - 1094) / 1094)
    assert table.at["grid", "verdict"] == "supported"
    assert table.at["holdout", "verdict"] == "within the interval (opposite direction)"  # 600 < 800; paper above
    assert (table.at["grid", "seeds"], table.at["grid", "baseline_seeds"]) == (10, 5)
    summary = write_summary([root], tmp_path / "out").read_text()
    assert ("| hopper | grid | rap-3-nominal-20 over adversary-nominal-20 | 10 / 5 | 1900 / 1000 | 2039 / 1094 | "
            "+90.0% / +86.4% | 0.90 [0.70, 1.00] | supported |") in summary
    assert pd.read_csv(tmp_path / "out" / "against_adversary.csv").equals(against_adversary([root]))
    # Table 1 reads only the rows against PPO: RAP-3's grid row keeps its P(above PPO) of 0.8
    first = pd.read_csv(tmp_path / "out" / "table1.csv")
    rap3 = first[first["method"] == "rap-3-nominal-20"].set_index("measure")
    assert rap3.at["grid", "probability"] == 0.8 and len(rap3) == 3


def test_a_study_without_a_population_and_its_one_adversary_writes_no_such_table(tmp_path):
    summary = write_summary([make_tables(tmp_path / "hopper-5m")], tmp_path / "out").read_text()
    assert "H2" not in summary and not (tmp_path / "out" / "against_adversary.csv").exists()


def test_the_papers_claims_are_read_in_the_direction_of_its_numbers_one_row_each(tmp_path):
    root = _with_adversary(make_tables(tmp_path / "hopper-5m"))
    stated = claims(table1([root]), against_adversary([root]))
    # against PPO in the paper's method order (dr, the one adversary, rap-3), then rap-3 against the one
    # adversary; each in Table 1's measure order
    assert stated["claim"].tolist()[:3] == ["dr above ppo on the nominal robot", "dr above ppo on the validation grid",
                                            "dr above ppo on the holdouts"]
    # Hopper's published nominal: RAP-3 2674 below PPO's 2777, so the claim reads "below"
    assert "rap-3-nominal-20 below ppo on the nominal robot" in stated["claim"].tolist()
    assert stated["claim"].tolist()[-3:] == [f"rap-3-nominal-20 above adversary-nominal-20 on {m}" for m in
                                             ("the nominal robot", "the validation grid", "the holdouts")]
    grid = stated.set_index("claim").loc["rap-3-nominal-20 above ppo on the validation grid"]
    assert grid["paper"] == "2039 vs 1182 (+72.5%)"
    assert grid["ours"] == "1900 [1700, 2100] vs 1500 [1300, 1700] (+26.7%)"
    assert grid["probability"] == "0.80 [0.55, 1.00]" and grid["verdict"] == "supported"
    lines = claim_lines(stated)
    assert ("| rap-3-nominal-20 above ppo on the validation grid | hopper | 2039 vs 1182 (+72.5%) | 1900 [1700, 2100] "
            "vs 1500 [1300, 1700] (+26.7%) | 0.80 [0.55, 1.00] | **supported** | [hopper-5m](hopper-5m/README.md) |"
            ) in lines
    summary = write_summary([root], tmp_path / "out").read_text()
    assert "[hopper-5m](../hopper-5m/README.md) |" in summary  # linked from the summary's own folder
    # the CSV holds the same rows, and reads back into the same table (results/README.md is checked with it)
    again = pd.read_csv(tmp_path / "out" / "claims.csv", keep_default_na=False)
    assert claim_lines(again) == lines and again.columns.tolist() == stated.columns.tolist()  # no index column


def test_a_method_the_paper_did_not_run_makes_no_claim(tmp_path):
    root = make_tables(tmp_path / "hopper-5m")
    main = pd.read_csv(root / "tables" / "hopper_main.csv")
    main.loc[main["method"] == "dr", "method"] = "rap-4"  # no published Hopper RAP-4
    main.to_csv(root / "tables" / "hopper_main.csv", index=False)
    for name in ("hopper_statistics.csv", "hopper_improvement.csv"):
        table = pd.read_csv(root / "tables" / name)
        table.loc[table["method"] == "dr", "method"] = "rap-4"
        table.to_csv(root / "tables" / name, index=False)
    stated = claims(table1([root]), against_adversary([root]))
    assert len(stated) == 3 and not stated["claim"].str.startswith("rap-4").any()


def _first_row(study, environment, measure, method, mean, paper, paper_change_pct, probability=0.7, seeds=10):
    """A `table1` row written by hand (rap.report.summary.table1's columns)."""
    return {"study": study, "environment": environment, "measure": measure, "method": method, "seeds": seeds,
            "mean": mean, "mean_low": mean - 100, "mean_high": mean + 100, "iqm": mean, "iqm_low": mean - 100,
            "iqm_high": mean + 100, "paper": paper, "paper_method": method, "change_pct": 10.0,
            "paper_change_pct": paper_change_pct, "probability": probability, "probability_low": probability - 0.2,
            "probability_high": probability + 0.2, "verdict": "v"}


def test_a_claim_needs_two_published_numbers_that_differ_and_ppo_on_its_robot():
    nan = float("nan")
    rows = [  # "ant" sorts first and has no PPO row; in "hopper" the first method's rows make no claim
        _first_row("s", "ant", "grid", "dr", 900.0, 2000.0, 5.0),
        _first_row("s", "hopper", "grid", "ppo", 1000.0, 1000.0, nan, probability=nan),
        _first_row("s", "hopper", "grid", "dr", 1100.0, nan, nan),  # the paper did not run it
        _first_row("s", "hopper", "grid", "adversary", 1100.0, 1000.0, 0.0),  # the paper's two numbers are equal
        _first_row("s", "hopper", "grid", "rap-3", 1100.0, 1005.0, 0.5),  # half a percent above: a claim
        _first_row("s", "hopper", "grid", "rap-5", 900.0, 990.0, -1.0)]
    # a population against an adversary the paper did not publish: its own number alone makes no claim
    populations = pd.DataFrame([{"study": "s", "environment": "hopper", "measure": "grid", "method": "rap-3",
                                 "baseline": "adversary", "seeds": 10, "baseline_seeds": 5, "mean": 1100.0,
                                 "mean_low": 1000.0, "mean_high": 1200.0, "baseline_mean": 1000.0,
                                 "baseline_low": 900.0, "baseline_high": 1100.0, "paper": 2039.0,
                                 "paper_baseline": nan, "change_pct": 10.0, "paper_change_pct": nan,
                                 "probability": 0.7, "probability_low": 0.5, "probability_high": 0.9,
                                 "verdict": "v"}])
    stated = claims(pd.DataFrame(rows), populations)
    assert stated["claim"].tolist() == ["rap-3 above ppo on the validation grid",
                                        "rap-5 below ppo on the validation grid"]
    assert stated.columns.tolist() == ["study", "environment", "measure", "claim", "paper", "ours", "probability",
                                       "verdict"]


def test_the_published_pair_of_a_population_and_its_adversary_prints_only_when_both_exist():
    nan = float("nan")
    row = {"environment": "hopper", "measure": "grid", "method": "rap-3", "baseline": "adversary", "seeds": 10,
           "baseline_seeds": 5, "mean": 1900.0, "baseline_mean": 1500.0, "paper": 2039.0, "paper_baseline": nan,
           "change_pct": 26.7, "paper_change_pct": nan, "probability": 0.8, "probability_low": 0.6,
           "probability_high": 1.0, "verdict": "v"}
    lines = summary_module._against_adversary_lines(pd.DataFrame([row]))
    assert "| not published |" in lines[2]
    lines = summary_module._against_adversary_lines(pd.DataFrame([{**row, "paper_baseline": 1094.0}]))
    assert "| 2039 / 1094 |" in lines[2]


def test_two_seeds_get_a_verdict_against_ppo_and_against_the_one_adversary(tmp_path):
    root = _with_adversary(make_tables(tmp_path / "hopper-5m"))
    stats = pd.read_csv(root / "tables" / "hopper_statistics.csv")
    stats.loc[stats["method"].isin(["rap-3-nominal-20", "adversary-nominal-20"]), "seeds"] = 2
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    first = table1([root])
    assert first.loc[first["method"] == "rap-3-nominal-20", "verdict"].ne("one seed: no interval, no verdict").all()
    against = against_adversary([root])
    assert against["verdict"].ne("one seed: no interval, no verdict").all()
    stats.loc[stats["method"] == "adversary-nominal-20", "seeds"] = 1  # the baseline's one seed counts too
    stats.to_csv(root / "tables" / "hopper_statistics.csv", index=False)
    assert against_adversary([root])["verdict"].eq("one seed: no interval, no verdict").all()


def test_each_robot_of_a_study_has_its_populations_compared_even_after_one_without(tmp_path):
    root = _with_adversary(make_tables(tmp_path / "study"))
    # a second robot, sorting first ("ant" < "hopper"), with PPO and DR only: no population rows of its own
    run = root / "runs" / "ant" / "ppo" / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"robot": "ant", "num_adversaries": 0,
                                                 "domain_randomization": False, "friction_range": None, "seed": 0}))
    tables = root / "tables"
    pd.read_csv(tables / "hopper_main.csv").query("method != 'adversary-nominal-20'").to_csv(
        tables / "ant_main.csv", index=False)
    stats = pd.read_csv(tables / "hopper_statistics.csv")
    stats[stats["method"] != "adversary-nominal-20"].assign(environment="ant").to_csv(
        tables / "ant_statistics.csv", index=False)
    improvement = pd.read_csv(tables / "hopper_improvement.csv")
    improvement[improvement["baseline"] == "ppo"].assign(environment="ant").to_csv(
        tables / "ant_improvement.csv", index=False)
    against = against_adversary([root])
    assert set(against["environment"]) == {"hopper"} and len(against) == 3
    stated = claims(table1([root]), against)
    assert {"ant", "hopper"} <= set(stated["environment"])
    assert stated["claim"].str.contains("over|adversary-nominal-20 on").any()

"""Uncertainty sets and the `uncertainty` suite (issue 13, part 2): the built-in sets carry the published
ranges, grids include both bounds, samples follow their seed, the paper's set is the validation grid, user
sets come from TOML, and bad sets fail in one line with nothing written."""

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from eval_helpers import export_policy, make_run_dir
from rap.cli.main import cli
from rap.envs.robots import nominal_model
from rap.envs.uncertainty import SetAxis, UncertaintySet, builtin_sets, load_set, load_set_file
from rap.eval import SuiteOptions, load_run, run_suite

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples" / "uncertainty").glob("*.toml"))

# M2TD3's configs/environment/*.yaml (akimotolab/M2TD3), read by hand: parameter names, min, max per robot,
# in their order; a d-dimensional set is the first d (docs/REFERENCE.md section 10)
PUBLISHED = {
    "hopper": [("worldfriction", 0.1, 3.0), ("torsomass", 0.1, 3.0), ("thighmass", 0.1, 4.0)],
    "halfcheetah": [("worldfriction", 0.1, 4.0), ("torsomass", 0.1, 7.0), ("backthighmass", 0.1, 3.0)],
    "walker2d": [("worldfriction", 0.1, 4.0), ("torsomass", 0.1, 5.0), ("thighmass", 0.1, 6.0)],
    "ant": [("torsomass", 0.1, 3.0), ("frontleftlegmass", 0.01, 3.0), ("frontrightlegmass", 0.01, 3.0)],
}
# where their make_env.py writes each: body_mass[index], or the default geom friction's first entry
BODY_INDEX = {("hopper", "torsomass"): 1, ("hopper", "thighmass"): 2, ("halfcheetah", "torsomass"): 1,
              ("halfcheetah", "backthighmass"): 2, ("walker2d", "torsomass"): 1, ("walker2d", "thighmass"): 2,
              ("ant", "torsomass"): 1, ("ant", "frontleftlegmass"): 2, ("ant", "frontrightlegmass"): 4}


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


# RRLS's rrls/envs/*.py (SuReLI/RRLS), read by hand: the same but for HalfCheetah's 1-D range and one Ant body
RRLS_ONE_DIM = {"halfcheetah": [("worldfriction", 0.1, 3.0)]}
RRLS_BODY_INDEX = {**BODY_INDEX, ("ant", "frontrightlegmass"): 5}


@pytest.mark.parametrize("family", ["m2td3", "rrls"])
@pytest.mark.parametrize("robot", list(PUBLISHED))
def test_builtin_sets_carry_the_published_ranges_and_elements(robot, family):
    sets = builtin_sets(robot)
    bodies = BODY_INDEX if family == "m2td3" else RRLS_BODY_INDEX
    for dims in (1, 2, 3):
        chosen = sets[f"{family}-{dims}d"]
        published = PUBLISHED[robot][:dims]
        if family == "rrls" and dims == 1 and robot in RRLS_ONE_DIM:
            published = RRLS_ONE_DIM[robot]
        assert [(a.label, a.low, a.high) for a in chosen.axes] == published
        assert all(a.absolute for a in chosen.axes)
        low_point = chosen.settings()[0].model_fields(robot)
        model = nominal_model(robot)
        for axis in chosen.axes:
            if axis.label == "worldfriction":
                # the geoms that take the model file's default friction: the floor (Hopper, Walker2d), all geoms
                # (HalfCheetah); the sliding entry only
                geoms = list(range(model.ngeom)) if robot == "halfcheetah" else [0]
                np.testing.assert_array_equal(low_point["geom_friction"][geoms, 0], axis.low)
                np.testing.assert_array_equal(low_point["geom_friction"][:, 1:], model.geom_friction[:, 1:])
            else:
                assert low_point["body_mass"][bodies[robot, axis.label]] == axis.low
                np.testing.assert_array_equal(low_point["body_inertia"], model.body_inertia)


def test_a_grid_includes_both_bounds_and_a_sample_follows_its_seed():
    chosen = builtin_sets("hopper")["m2td3-2d"]
    points = chosen.coordinates()
    assert points.shape == (100, 2) and points.min(axis=0).tolist() == [0.1, 0.1]
    assert points.max(axis=0).tolist() == [3.0, 3.0]
    assert points[1].tolist() == pytest.approx([0.1, 0.1 + 2.9 / 9])  # axis 0 slowest
    sampled = chosen.with_coverage(sample=25, sample_seed=4)
    again = chosen.with_coverage(sample=25, sample_seed=4)
    other = chosen.with_coverage(sample=25, sample_seed=5)
    np.testing.assert_array_equal(sampled.coordinates(), again.coordinates())
    assert not np.array_equal(sampled.coordinates(), other.coordinates())
    assert ((sampled.coordinates() >= 0.1) & (sampled.coordinates() <= 3.0)).all()
    assert len(chosen.with_coverage(points=3).settings()) == 9


def test_the_paper_set_is_the_validation_grid(tmp_path):
    run = load_run(make_run_dir(tmp_path, agent_seed=3))
    options = SuiteOptions(episodes=1, seed=2)
    grid = run_suite(run, "grid", options, num_threads=1, progress=False).per_case()
    as_set = run_suite(run, "uncertainty", options, num_threads=1, progress=False).per_case()
    assert len(as_set) == 121
    np.testing.assert_array_equal(grid["mean"].to_numpy(), as_set["mean"].to_numpy())


def test_example_sets_load_and_user_sets_are_checked():
    assert EXAMPLES, "examples/uncertainty/ holds at least one set"
    for path in EXAMPLES:
        chosen = load_set_file(path, "hopper")
        assert chosen.size >= 1 and chosen.settings()
    with pytest.raises(ValueError, match="unknown parameter 'stiffness'"):
        SetAxis("x", "stiffness", 0.5, 1.5)
    with pytest.raises(ValueError, match=r"range \[2.0, 1.0\] is impossible"):
        SetAxis("x", "gravity", 2.0, 1.0)
    with pytest.raises(ValueError, match="points must be a positive integer"):
        UncertaintySet("s", "hopper", (SetAxis("g", "gravity", 0.5, 1.5),), points=0)
    with pytest.raises(ValueError, match="unknown body 'tail' for hopper"):
        UncertaintySet("s", "hopper", (SetAxis("m", "mass", 0.5, 1.5, ("tail",)),))
    with pytest.raises(ValueError, match="unknown uncertainty set 'm2td3-4d' for hopper; choose one of paper"):
        load_set("m2td3-4d", "hopper")
    assert set(builtin_sets("swimmer")) == {"paper"}


BAD_SETS = {
    "unknown-parameter": ('robot = "hopper"\n[[axis]]\nparameter = "stiffness"\nrange = [0.5, 1.5]\n',
                          "unknown parameter 'stiffness'"),
    "unknown-body": ('robot = "hopper"\n[[axis]]\nparameter = "mass"\ntargets = ["tail"]\nrange = [0.5, 1.5]\n',
                     "unknown body 'tail' for hopper"),
    "inverted": ('robot = "hopper"\n[[axis]]\nparameter = "gravity"\nrange = [1.5, 0.5]\n', "is impossible"),
    "zero-points": ('robot = "hopper"\npoints = 0\n[[axis]]\nparameter = "gravity"\nrange = [0.5, 1.5]\n',
                    "points must be a positive integer"),
    "robot-lacks": ('robot = "hopper"\n[[axis]]\nparameter = "damping"\ntargets = ["hip_1"]\nrange = [0, 2]\n',
                    "unknown joint 'hip_1' for hopper"),
    "other-robot": ('robot = "ant"\n[[axis]]\nparameter = "gravity"\nrange = [0.5, 1.5]\n', "is for ant, not hopper"),
    "not-toml": ("robot = \n", "is not valid TOML"),
    "no-axis": ('robot = "hopper"\n', "has no axis"),
}


@pytest.mark.parametrize("case", list(BAD_SETS))
def test_a_bad_set_is_one_line_and_nothing_is_written(tmp_path, case):
    text, message = BAD_SETS[case]
    run_dir = make_run_dir(tmp_path)
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    result = invoke("eval", run_dir, "--suite", "uncertainty", "--set", path, "--episodes", 1, "--quiet")
    assert result.exit_code != 0 and message in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not os.path.exists(os.path.join(run_dir, "eval"))


def test_cli_writes_each_sets_tables_for_runs_and_onnx_policies(tmp_path):
    run_dir = make_run_dir(tmp_path)
    default = invoke("eval", run_dir, "--suite", "uncertainty", "--episodes", 1, "--points", 3, "--quiet")
    assert default.exit_code == 0, default.output
    assert "set paper: 9 points" in default.output
    builtin = invoke("eval", run_dir, "--suite", "uncertainty", "--set", "m2td3-2d", "--points", 2,
                     "--threshold", 50, "--episodes", 2, "--quiet")
    assert builtin.exit_code == 0, builtin.output
    summary = json.loads(Path(run_dir, "eval", "uncertainty_m2td3-2d.json").read_text())
    means = [s["mean"] for s in summary["settings"]]
    assert summary["set_summary"]["points"] == 4 and summary["uncertainty_set"]["name"] == "m2td3-2d"
    assert summary["set_summary"]["worst_point_mean"] == min(means)
    assert summary["set_summary"]["fraction_at_or_above_threshold"] == np.mean(np.array(means) >= 50)
    assert summary["point_coordinates"][-1] == {"worldfriction": 3.0, "torsomass": 3.0}
    table = pd.read_csv(Path(run_dir, "eval", "uncertainty_m2td3-2d.csv"))
    assert len(table) == 4 * 2 and table["mass_scale"].isna().all()
    assert Path(run_dir, "eval", "uncertainty_m2td3-2d.png").read_bytes()[:4] == b"\x89PNG"
    assert Path(run_dir, "eval", "uncertainty_paper.json").is_file()  # each set beside the others
    example = invoke("eval", run_dir, "--suite", "uncertainty", "--set", EXAMPLES[0], "--points", 2,
                     "--episodes", 1, "--quiet")
    assert example.exit_code == 0, example.output
    policy = export_policy(tmp_path / "lone.onnx")
    lone = invoke("eval", "--policy", policy, "--env", "hopper", "--out", tmp_path / "lone", "--suite",
                  "uncertainty", "--set", "m2td3-1d", "--points", 3, "--episodes", 1, "--quiet")
    assert lone.exit_code == 0, lone.output
    assert Path(tmp_path, "lone", "uncertainty_m2td3-1d.csv").is_file()
    misplaced = invoke("eval", run_dir, "--suite", "grid", "--set", "m2td3-1d")
    assert misplaced.exit_code != 0 and "go with --suite uncertainty" in misplaced.output
    both = invoke("eval", run_dir, "--suite", "uncertainty", "--points", 3, "--sample", 5)
    assert both.exit_code != 0 and "not both" in both.output

"""`rap eval` and `rap swap` through the command line: files written, one-line errors, nothing written on error."""

import json
import re

import pandas as pd
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from eval_helpers import export_policy, make_run_dir


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def files_under(path):
    return sorted(p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file())


def test_eval_run_dir_writes_into_its_eval_folder(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=0.0)
    result = invoke("eval", run, "--suite", "adversaries", "--episodes", 3, "--seed", 1)
    assert result.exit_code == 0, result.output
    assert "adversaries (sampled actions): 6 episodes over 2 settings" in result.stdout
    table = pd.read_csv(tmp_path / "run" / "eval" / "adversaries.csv", dtype={"adversary": str})
    assert table["adversary"].tolist() == ["0"] * 3 + ["1"] * 3
    summary = json.loads((tmp_path / "run" / "eval" / "adversaries.json").read_text())
    assert summary["seed"] == 1 and [s["adversary"] for s in summary["settings"]] == ["0", "1"]


def test_eval_all_runs_every_suite(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=1.0)  # falls at once: the grid is cheap
    result = invoke("eval", run, "--suite", "all", "--episodes", 1)
    assert result.exit_code == 0, result.output
    assert files_under(tmp_path / "run" / "eval") == [
        "adversaries.csv", "adversaries.json", "grid.csv", "grid.json", "grid.png", "holdout.csv", "holdout.json",
        "nominal.csv", "nominal.json"]


def test_eval_onnx_policy_with_out_folder(tmp_path):
    policy = export_policy(tmp_path / "cheetah.onnx", obs_dim=17 + 6, action_dim=6, seed=2, gain=0.5)
    out = tmp_path / "out"
    result = invoke("eval", "--policy", policy, "--env", "halfcheetah", "--suite", "holdout", "--episodes", 1,
                    "--friction-range", "good", "--stochastic", "--out", out)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "holdout.json").read_text())
    assert summary["friction_range"] == [0.5, 1.5] and summary["stochastic"] is True
    assert summary["observe_previous_action"] is True
    assert {s["mean_length"] for s in summary["settings"]} == {1000.0}  # HalfCheetah never terminates


def test_swap_writes_matrix_long_table_and_heatmap(tmp_path):
    runs = [make_run_dir(tmp_path, name, agent_constant=0.0, adversary_constants=(c,))
            for name, c in (("r2", 0.25), ("r1", -0.25))]
    result = invoke("swap", *runs, "--out", tmp_path / "swap", "--episodes", 2)
    assert result.exit_code == 0, result.output
    assert files_under(tmp_path / "swap") == ["README.md", "swap.csv", "swap.png", "swap_long.csv"]
    matrix = pd.read_csv(tmp_path / "swap" / "swap.csv", index_col=0)
    assert matrix.index.tolist() == ["r1", "r2"] == matrix.columns.tolist()
    # identical agents: each column is one adversary's effect, whatever the row
    assert matrix["r1"].nunique() == 1 and matrix.loc["r1", "r1"] != matrix.loc["r1", "r2"]


def test_dir_and_policy_are_exclusive(tmp_path):
    run = make_run_dir(tmp_path)
    result = invoke("eval", run, "--policy", tmp_path / "run" / "agent.onnx", "--env", "hopper", "--suite",
                    "nominal", "--out", tmp_path / "out")
    assert result.exit_code == 2 and "not both" in result.stderr


BAD_EVAL = {
    "missing run dir": (lambda tmp: [tmp / "no_such_run", "--suite", "nominal"], "run directory .* does not exist"),
    "unknown suite": (lambda tmp: [make_run_dir(tmp), "--suite", "gird"],
                      "Invalid value for '--suite': 'gird' is not one of 'nominal', 'grid'"),
    "zero episodes": (lambda tmp: [make_run_dir(tmp), "--suite", "nominal", "--episodes", 0], "positive integer"),
    "negative episodes": (lambda tmp: [make_run_dir(tmp), "--suite", "grid", "--episodes", -3], "positive integer"),
    "policy of the wrong size": (
        lambda tmp: ["--policy", export_policy(tmp / "p.onnx", obs_dim=17), "--env", "hopper", "--suite",
                     "nominal", "--out", tmp / "run" / "eval"], "size 17, but hopper gives 11 .* or 14"),
    "policy without --env": (
        lambda tmp: ["--policy", export_policy(tmp / "p.onnx"), "--suite", "nominal", "--out", tmp / "run"],
        "--policy needs --env"),
    "unknown robot": (
        lambda tmp: ["--policy", export_policy(tmp / "p.onnx"), "--env", "walker", "--suite", "nominal",
                     "--out", tmp / "run"],
        "Invalid value for '--env': 'walker' is neither a robot \\(hopper, halfcheetah, ant"),
    "hopper has no good range": (
        lambda tmp: [make_run_dir(tmp), "--suite", "grid", "--friction-range", "good"],
        "--friction-range good: hopper has a single friction range, 0.7-1.3, with no name"),
    "lone policy has no adversaries": (
        lambda tmp: ["--policy", export_policy(tmp / "p.onnx"), "--env", "hopper", "--suite", "adversaries",
                     "--out", tmp / "run"], "has no adversaries"),
    "all with a bad suite option fails before the first suite": (
        lambda tmp: [make_run_dir(tmp), "--suite", "all", "--friction-range", "bad"],
        "--friction-range bad: hopper has a single friction range"),
    "--out is an existing file": (
        lambda tmp: [make_run_dir(tmp), "--suite", "nominal", "--out", a_file(tmp / "taken.csv")],
        r"^rap: error: --out .*taken.csv is a file, not a folder; choose another --out$"),
    "--out lies under a file": (
        lambda tmp: ["--policy", export_policy(tmp / "p.onnx"), "--env", "hopper", "--suite", "nominal",
                     "--out", tmp / "p.onnx" / "results"], r"--out .*results cannot be created: .*p.onnx is a file"),
}


def a_file(path):
    path.write_text("taken")
    return path


@pytest.mark.parametrize("case", list(BAD_EVAL))
def test_bad_eval_input_gives_one_line_error_and_writes_nothing(tmp_path, case):
    make_args, message = BAD_EVAL[case]
    args = make_args(tmp_path)
    before = files_under(tmp_path)
    result = invoke("eval", *args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rap: error: "), result.stderr
    assert re.search(message, lines[0]), lines[0]
    assert files_under(tmp_path) == before
    assert not (tmp_path / "run" / "eval").exists()


def test_swap_into_an_existing_file_gives_one_line_error(tmp_path):
    runs = [make_run_dir(tmp_path, "a"), make_run_dir(tmp_path, "b")]
    taken = a_file(tmp_path / "swap")
    result = invoke("swap", *runs, "--out", taken, "--episodes", 1)
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == f"rap: error: --out {taken} is a file, not a folder; choose another --out"
    assert taken.read_text() == "taken"


def test_bad_swap_input_gives_one_line_error_and_writes_nothing(tmp_path):
    runs = [make_run_dir(tmp_path, "a"), make_run_dir(tmp_path, "b", adversary_constants=())]
    for args, message in ((runs, "run b has no adversaries"), ([runs[0], tmp_path / "gone"], "does not exist"),
                          ([runs[0], "--episodes", 0], "positive integer")):
        result = invoke("swap", *args, "--out", tmp_path / "swap")
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], result.stderr
        assert not (tmp_path / "swap").exists()


def test_summary_lines_say_how_actions_were_chosen(tmp_path):
    run = make_run_dir(tmp_path, agent_constant=0.0)
    sampled = invoke("eval", run, "--suite", "nominal", "--episodes", 2, "--stochastic", "--quiet")
    assert sampled.exit_code == 0, sampled.output
    assert sampled.stdout.startswith("nominal (sampled actions): ")
    swapped = invoke("swap", run, "--out", tmp_path / "swap", "--episodes", 1, "--deterministic", "--quiet")
    assert swapped.exit_code == 0, swapped.output
    assert swapped.stdout.startswith("swap (deterministic actions): ")


@pytest.mark.parametrize("command", [["eval", "RUN", "--suite", "nominal"], ["swap", "RUN", "--out", "OUT"],
                                     ["render", "RUN", "--out", "OUT.gif"]])
def test_shared_options_have_one_name_and_one_choice_list(tmp_path, command):
    """--physics-threads, --friction-range, --env, --seed and --quiet mean the same in every command."""
    run = make_run_dir(tmp_path, agent_constant=0.0)
    args = [str(run) if a == "RUN" else str(tmp_path / a) if a.startswith("OUT") else a for a in command]
    help_text = invoke(command[0], "--help").stdout
    shared = ["--seed", "--quiet", "--stochastic"] + ([] if command[0] == "render" else ["--physics-threads"])
    for option in shared:  # render steps one env: no thread option
        assert option in help_text, (command[0], option)
    assert "--threads " not in help_text
    if command[0] == "swap":  # a swap's runs carry their robot and range
        return
    bad_range = invoke(*args, "--friction-range", "medium")
    assert bad_range.exit_code == 2 and "'medium' is not one of 'good', 'bad'" in bad_range.output
    bad_robot = invoke(args[0], "--policy", f"{run}/agent.onnx", "--env", "walker", *args[2:])
    assert bad_robot.exit_code == 2 and "'walker' is neither a robot (hopper, halfcheetah, ant" in bad_robot.output

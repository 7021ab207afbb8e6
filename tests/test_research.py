"""The research tool (`python -m rap_research`, src/rap_research/): its commands, its refusals, a ladder that
stops between rungs and climbs on in a fresh clone from what git carried, and the delivered agent's std."""

import ast
import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from process_helpers import wait_until_stopped
from rap.train.run import PAUSE_AFTER_ITERATION, load_checkpoint, read_metrics
from rap.util.names import TIMING_COLUMNS
from rap_research.cli import cli

ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = {"ladder", "summary", "compare", "draws", "choose", "curve", "nudge", "gain", "study-curves", "bands"}
# a ladder of two rungs at 64 env steps an iteration: 2 iterations, then 4, validated at every iteration. PPO
# seed 4 validates best at iteration 2 of 4 (returns 16, 16, 9, 9 on this machine), so its second rung delivers
# an agent that is not its last iterate, and its first rung's last iterate
SEED = 4
TINY = ["--num-adversaries", "0", "--seeds", str(SEED), "--budgets", "128,256", "--episodes", "1",
        "--set", "num_envs=4", "--set", "rollout_len=16", "--set", "validation_every=1"]
CARRIED = ("checkpoint.npz", "checkpoint.json", ".gitignore")
# git without the machine's own configuration, so that a user's settings cannot change what is ignored
GIT_ENV = {**os.environ, "GIT_CONFIG_NOSYSTEM": "1", "GIT_CONFIG_GLOBAL": os.devnull,
           "GIT_AUTHOR_NAME": "rap test", "GIT_AUTHOR_EMAIL": "rap-test@example.invalid",
           "GIT_COMMITTER_NAME": "rap test", "GIT_COMMITTER_EMAIL": "rap-test@example.invalid"}
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs the git command")


def research(*args: str):
    """The command's result (click.testing.Result), run in this process."""
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=repo, env=GIT_ENV, capture_output=True, text=True, check=True).stdout


def new_repository(path: Path) -> Path:
    """A git repository with this project's .gitignore, as a user's checkout of rap has."""
    path.mkdir()
    git(path, "init", "-q")
    shutil.copy(ROOT / ".gitignore", path / ".gitignore")
    return path


# ------------------------------------------------------------------------------------------------ commands
def test_every_subcommand_has_help():
    listing = research("--help")
    assert listing.exit_code == 0
    assert SUBCOMMANDS == set(cli.commands), "a subcommand was added or removed: update SUBCOMMANDS and the docs"
    for name in sorted(SUBCOMMANDS):
        result = research(name, "--help")
        assert result.exit_code == 0 and result.output.startswith(f"Usage: cli {name} "), (name, result.output)
        assert name in listing.output


def test_the_module_runs_as_a_command():
    result = subprocess.run([sys.executable, "-m", "rap_research", "ladder", "--help"], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0 and "--budgets" in result.stdout, result.stderr


@pytest.mark.parametrize("args, message", [
    (["--budgets", "-5"], "not a whole positive number"),
    (["--budgets", "0,1M"], "not a whole positive number"),
    (["--budgets", "1M,1000000"], "names a budget twice"),
    (["--measures", "nominal,speed"], "unknown measure 'speed'"),
    (["--seeds", "3-1"], "runs backwards"),
    (["--set", "no_such_field=1"], "no_such_field"),
])
def test_a_bad_ladder_is_one_line_and_writes_nothing(tmp_path, args, message):
    result = CliRunner().invoke(cli, ["ladder", "--name", "x", "--out", str(tmp_path / "out"), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert not (tmp_path / "out").exists()


def test_an_analysis_of_a_folder_that_is_no_ladder_is_one_line(tmp_path):
    for args in (["summary", str(tmp_path)], ["draws", str(tmp_path)], ["curve", str(tmp_path)],
                 ["choose", str(tmp_path)], ["compare", str(tmp_path), str(tmp_path), "--budget", "1M"],
                 ["summary", str(tmp_path / "missing")]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, (args, result.output)
    assert list(tmp_path.iterdir()) == []


def _ladder_folder(folder: Path, rungs: dict[int, dict[str, dict]]) -> Path:
    for seed, ladder in rungs.items():
        (folder / f"seed{seed}").mkdir(parents=True)
        (folder / f"seed{seed}" / "ladder.json").write_text(json.dumps(ladder))
    return folder


def test_summary_and_compare_read_old_and_new_rungs(tmp_path):
    old = {"nominal": 1000.0, "grid": 800.0, "holdout": 500.0, "agent_std": 0.3}  # before 25 Dec: no delivered std
    new = {"nominal": 1500.0, "grid": 900.0, "holdout": 400.0, "delivered_std": 0.2, "last_iterate_std": 0.25}
    folder = _ladder_folder(tmp_path / "a", {0: {"1000000": old, "5000000": new},
                                             1: {"1000000": {**old, "grid": 600.0}, "5000000": {**new, "grid": 1000.0}}})
    lines = research("summary", str(folder)).output.splitlines()
    assert "delivered agent's std not recorded, last iterate's 0.300" in lines[0]
    assert "grid 700 +- 100" in lines[0] and "nominal < 1000 on 0 of 2 seeds" in lines[0]
    assert "delivered agent's std 0.200, last iterate's 0.250" in lines[1]
    assert "grid paired from 1,000,000: +250 (se 150, 2 seeds)" in "\n".join(lines)
    baseline = _ladder_folder(tmp_path / "b", {0: {"1000000": old}, 1: {"1000000": old}})
    output = research("compare", str(folder), str(baseline), "--budget", "1M").output
    assert "grid: 700 (800, 600) against 800 (800, 800): paired -100 (se 100)" in output
    assert "last iterate's std: 0.300 against 0.300" in output


def test_curve_reads_the_validation_returns_per_million(tmp_path):
    for seed, (first, last) in enumerate([(100.0, 300.0), (200.0, 200.0)]):
        run = tmp_path / f"seed{seed}" / "run"
        run.mkdir(parents=True)
        pd.DataFrame({"iteration": [1, 2], "env_steps": [1_000_000, 2_000_000], "episode_return_mean": [1.0, 2.0],
                      "validation_return": [first, last]}).to_csv(run / "metrics.csv", index=False)
    output = research("curve", str(tmp_path)).output
    assert "million 1: validation return 150" in output and "million 2: validation return 250" in output
    assert "validation return, million 2 - million 1: +100 (se 100), rose on 1 of 2 seeds" in output


# ------------------------------------------------------------------------------------------------ layers
def test_rap_never_imports_the_research_tool_and_the_tool_stands_on_rap():
    def imports(path: Path) -> set[str]:
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
        return names

    upward = [path for path in (ROOT / "src" / "rap").rglob("*.py") if "rap_research" in imports(path)]
    assert not upward, f"rap must not import rap_research: {upward}"
    tool = set().union(*(imports(path) for path in (ROOT / "src" / "rap_research").rglob("*.py")))
    assert "rap" in tool and "torch" not in tool and "rap_research" in tool


# ------------------------------------------------------------------------------- committed ladders carry only
@needs_git
def test_a_committed_ladder_checkpoint_is_an_unfinished_runs():
    tracked = git(ROOT, "ls-files", "results/budget-ladder").split()
    for path in (p for p in tracked if p.endswith("/checkpoint.npz")):
        mark = ROOT / Path(path).parent / ".gitignore"
        assert mark.is_file() and "!/checkpoint.npz" in mark.read_text().splitlines(), f"{path} has no carry mark"


# --------------------------------------------------------------------------------------------- a real ladder
def ladder(repo: Path, env: dict | None = None, **popen) -> subprocess.Popen:
    """The tiny ladder's command in `repo`, as a user runs it there."""
    environment = {key: value for key, value in GIT_ENV.items() if key != PAUSE_AFTER_ITERATION}
    return subprocess.Popen([sys.executable, "-m", "rap_research", "ladder", "--name", "tiny", "--out",
                             "results/ladders", *TINY], cwd=repo, env={**environment, **(env or {})}, **popen)


def climb(repo: Path) -> str:
    process = ladder(repo, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = process.communicate(timeout=600)
    assert process.returncode == 0, stderr
    return stdout


@pytest.mark.slow
@needs_git
def test_a_ladder_stopped_between_rungs_climbs_on_in_a_fresh_clone_and_reports_the_delivered_std(tmp_path):
    straight = new_repository(tmp_path / "straight")
    output = climb(straight)
    assert "delivered agent's std" in output

    home = new_repository(tmp_path / "home")
    # rung 128 measured, then the run stops after iteration 3 of rung 256 (its checkpoint: rung 128's end)
    process = ladder(home, {PAUSE_AFTER_ITERATION: "3"}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_until_stopped(process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    seed_dir = home / "results" / "ladders" / "tiny" / f"seed{SEED}"
    assert list(json.loads((seed_dir / "ladder.json").read_text())) == ["128"]
    assert load_checkpoint(seed_dir / "run")["meta"]["iteration"] == 2
    git(home, "add", "results")
    git(home, "commit", "-q", "-m", "the ladder so far")
    tracked = set(git(home, "ls-files", "results").split())
    run = f"results/ladders/tiny/seed{SEED}/run"
    assert {f"{run}/{name}" for name in CARRIED} <= tracked, "the unfinished ladder's checkpoint must be committed"
    git(tmp_path, "clone", "-q", str(home), "away")
    away = tmp_path / "away"
    assert "delivered agent's std" in climb(away)

    there, here = away / run, straight / run
    assert (there / "agent_last.onnx").read_bytes() == (here / "agent_last.onnx").read_bytes()
    metrics_there, metrics_here = pd.read_csv(there / "metrics.csv"), pd.read_csv(here / "metrics.csv")
    columns = [c for c in metrics_here.columns if c not in TIMING_COLUMNS and not c.endswith("_seconds")]
    pd.testing.assert_frame_equal(metrics_there[columns], metrics_here[columns])
    rungs = {}
    for repo in (away, straight):
        ladder_json = json.loads((repo / run).parent.joinpath("ladder.json").read_text())
        rungs[repo.name] = {budget: {k: v for k, v in rung.items() if k != "seconds"}
                            for budget, rung in ladder_json.items()}
    assert rungs["away"] == rungs["straight"]
    # finished: every rung asked for is measured, so the checkpoint and its mark are gone, and a commit drops them
    for name in CARRIED:
        assert not (there / name).exists() and not (here / name).exists(), name
    assert {f" D {run}/{name}" for name in CARRIED} <= set(git(away, "status", "--porcelain", "results").splitlines())
    assert (away / run).parent.joinpath("agent_128.onnx").is_file()
    assert json.loads((away / "results/ladders/tiny/summary.json").read_text())["budgets"].keys() == {"128", "256"}

    # the delivered agent: rung 256 delivers iteration 2's agent (policy.json), not its last iterate, and its std
    # is that agent's, which ran iteration 3's rollout (metrics.csv's agent_std of iteration 3)
    rung = rungs["straight"]
    selection = json.loads((here / "policy.json").read_text())["selection"]
    assert selection["best_iteration"] == rung["256"]["delivered_iteration"] == 2, (
        "this machine validates another iteration best; choose a seed whose best agent is not its last")
    assert rung["128"]["delivered_iteration"] == 2
    stds = {int(row["iteration"]): row["agent_std"] for row in read_metrics(here)}
    for budget in ("128", "256"):
        assert math.isclose(rung[budget]["delivered_std"], stds[3], rel_tol=1e-5), (budget, rung[budget], stds)
    assert rung["128"]["last_iterate_std"] == stds[2] and rung["256"]["last_iterate_std"] == stds[4]
    assert not math.isclose(stds[3], stds[4], rel_tol=1e-4)  # the test tells the delivered agent from the last
    agents = here.parent
    assert (agents / "agent_128.onnx").read_bytes() == (agents / "agent_256.onnx").read_bytes()

    # a finished ladder cannot climb higher: its checkpoint is gone, and it says so before touching anything
    before = (away / run / "metrics.csv").read_bytes()
    result = subprocess.run([sys.executable, "-m", "rap_research", "ladder", "--name", "tiny", "--out",
                             "results/ladders", *TINY[:5], "128,256,512", *TINY[6:]], cwd=away, env=GIT_ENV,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "no checkpoint to climb to 512" in result.stderr, result.stderr
    assert (away / run / "metrics.csv").read_bytes() == before


def _holdout_study(root: Path, robot: str, means: dict[str, float]) -> Path:
    """A study directory with one PPO seed of `robot` whose holdout episodes average `means` per test."""
    run = root / "runs" / robot / "ppo" / "seed0" / "eval"
    run.mkdir(parents=True)
    pd.DataFrame({"setting": list(means), "return": list(means.values())}).to_csv(run / "holdout.csv", index=False)
    return root


@pytest.mark.parametrize("robot", ["hopper", "ant"])
def test_the_bands_read_the_papers_g_and_h_exchanged_where_they_carry_each_others_labels(tmp_path, robot):
    from rap.report.data import load_published, published_for
    from rap_research.studies import holdout_bands

    paper = published_for(load_published(), robot, None)["holdout_tests"]["ppo"]
    # our G at the paper's printed H, our H at its printed G, our A at its A
    means = {"A": paper["A"]["mean"], "G": paper["H"]["mean"], "H": paper["G"]["mean"]}
    bands = holdout_bands(_holdout_study(tmp_path, robot, means)).set_index("test")
    assert bands.loc["G", "exchanged_row"] == "H" and bands.loc["H", "exchanged_row"] == "G"
    assert bands.loc["A", "exchanged_row"] == "A"
    assert bands["inside_exchanged"].all()
    if robot == "ant":  # Ant's printed G and H are 5,000 apart (Hopper's, 150: inside each other's bands)
        assert not bands.loc["G", "inside"] and not bands.loc["H", "inside"]


def test_the_bands_read_halfcheetahs_rows_as_printed(tmp_path):
    from rap_research.studies import holdout_bands

    bands = holdout_bands(_holdout_study(tmp_path, "halfcheetah", {"G": 1000.0, "H": 2000.0}))
    assert "exchanged_row" not in bands.columns and bands["test"].tolist() == ["G", "H"]

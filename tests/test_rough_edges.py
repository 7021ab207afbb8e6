"""The rough edges a new user hit on a fresh clone (issue 39, item 8), each pinned at a tiny size through the
command line where it has one: the learning-curve figure with one validation point, `rap train --out` into a
folder that is not a run, `rap render` outside the suites' dynamics, `rap eval --friction-range` (and `rap
train`'s) on a robot without named ranges, a damaged `checkpoint.json`, a second `make demo`, `rap settings`'
help, and the Ray hint.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
from pathlib import Path

import pandas as pd
import pytest

from rap.cli.main import cli
from rap.report.figures import learning_curve_figure
from rap.train.config import describe_settings, make_config
from rap.train.run import start_run
from rap.util import gl
from rap.util.names import ENV_STEPS
from cli_helpers import invoke, one_line_error

ROOT = Path(__file__).resolve().parents[1]
RAP3 = ROOT / "results" / "hopper-small" / "runs" / "hopper" / "rap3" / "seed0"  # committed: a trained run

can_render = gl.has_display() or os.environ.get("MUJOCO_GL") or gl.choose_gl_backend({}) is not None
needs_gl = pytest.mark.skipif(not can_render, reason="no display and neither EGL nor OSMesa installed")




def tree_digest(path: Path) -> dict:
    return {str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(path.rglob("*")) if p.is_file()}


def tiny_run(out: Path, iterations: int = 3):
    """A finished Hopper run with one adversary, `iterations` iterations of 4 envs x 16 steps."""
    config = make_config("hopper", num_adversaries=1, total_steps=4 * 16 * iterations, seed=0, num_envs=4,
                         rollout_len=16, physics_threads=1, checkpoint_every=2)
    return start_run(config, out, progress=False)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    return tiny_run(tmp_path_factory.mktemp("finished") / "run")


# ----------------------------------------------------------------------------- a. one validation point per run
def curve(method: str, points: list[tuple[int, float]], seeds: int, std: float = 50.0) -> pd.DataFrame:
    return pd.DataFrame({"method": method, ENV_STEPS: [steps for steps, _ in points],
                         "mean": [mean for _, mean in points], "std": std if seeds > 1 else float("nan"),
                         "seeds": seeds})


@pytest.mark.parametrize("seeds", [1, 3])
def test_a_single_validation_point_is_drawn_with_a_marker(seeds):
    training = curve("rap-3", [(step * 2048, 100.0 + step) for step in range(1, 200)], seeds)
    validation = curve("rap-3", [(200 * 2048, 640.0)], seeds)
    fig = learning_curve_figure(training, ["rap-3"], "hopper", validation_curves=validation)
    panel = fig.axes[-1]
    assert panel.get_ylabel().startswith("validation return")
    (line,) = [line for line in panel.get_lines() if list(line.get_xdata()) == [200 * 2048]][:1]
    assert line.get_marker() not in (None, "None", "", " "), "a line through one point draws nothing"
    # the training curve's 199 points stay a plain line
    assert fig.axes[0].get_lines()[0].get_marker() in (None, "None", "", " ")
    if seeds > 1:  # the seeds' spread is seen as an error bar, since a band over one x has no width
        assert panel.containers, "no error bar for the spread of several seeds"


# ------------------------------------------------------------------------- b. --out into a folder that is not a run
def test_train_into_a_folder_that_is_not_a_run_does_not_suggest_resume(tmp_path):
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "todo.txt").write_text("mine\n")
    line = one_line_error(invoke("train", "--env", "hopper", "--total-steps", 64, "--out", folder, "--quiet"))
    assert "no rap run" in line and "another --out" in line and "--resume" not in line, line
    assert tree_digest(folder) == {"todo.txt": hashlib.sha256(b"mine\n").hexdigest()}
    # and where the folder is a run, --resume is the advice, and it is one that works
    line = one_line_error(invoke("train", "--env", "hopper", "--total-steps", 64, "--out", RAP3, "--quiet"))
    assert f"rap train --resume {RAP3}" in line, line


# -------------------------------------------------------------------- c. render outside the suites' dynamics
@pytest.mark.parametrize("setting, warned", [
    ("friction=1e9", ["friction scale 1e+09"]),
    ("m9.00_f0.10", ["friction scale 0.1", "torso mass scale 9"]),
    ("m1.30_f0.70", []),  # a grid corner
    ("friction=1", []),  # nominal
    ("B", []),  # a holdout test
])
def test_render_says_when_a_setting_is_outside_what_the_suites_evaluate(setting, warned):
    from rap.envs.dynamics import parse_setting
    from rap.envs.robots import get_robot
    from rap.eval.render import outside_the_suites

    hopper = get_robot("hopper")
    notes = outside_the_suites(setting, parse_setting(setting, hopper), hopper)
    assert len(notes) == len(warned), notes
    for note, what in zip(notes, warned):
        assert what in note and "0.7-1.3" in note and "validation grid and holdouts" in note, note


def test_halfcheetah_nominal_friction_is_no_warning_though_the_bad_range_ends_at_0_9():
    from rap.envs.dynamics import parse_setting
    from rap.envs.robots import get_robot
    from rap.eval.render import outside_the_suites

    cheetah = get_robot("halfcheetah")
    assert outside_the_suites("friction=1", parse_setting("friction=1", cheetah), cheetah) == []
    assert outside_the_suites("friction=1.2", parse_setting("friction=1.2", cheetah), cheetah)
    assert outside_the_suites("friction=1.2", parse_setting("friction=1.2", cheetah), cheetah, "good") == []


@needs_gl
def test_render_warns_on_stderr_and_still_writes_the_video(tmp_path):
    out = tmp_path / "far.gif"
    result = invoke("render", RAP3, "--setting", "m9.00_f0.10", "--steps", 2, "--width", 32, "--height", 24,
                    "--out", out, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    warnings = result.stderr.strip().splitlines()
    assert len(warnings) == 2 and all(line.startswith("rap: warning: --setting m9.00_f0.10") for line in warnings)
    assert out.exists()
    inside = invoke("render", RAP3, "--setting", "m1.20_f0.80", "--steps", 2, "--width", 32, "--height", 24,
                    "--out", tmp_path / "near.gif", "--quiet")
    assert inside.exit_code == 0 and inside.stderr == ""


# ---------------------------------------------------------------- d. a friction range the robot does not have
@pytest.mark.parametrize("suite", ["nominal", "grid", "holdout", "all"])
def test_eval_refuses_a_friction_range_hopper_lacks_before_any_episode(tmp_path, monkeypatch, suite):
    import rap.eval.commands

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode ran before the friction range was refused")

    monkeypatch.setattr(rap.eval.commands, "run_plan", no_episodes)
    out = tmp_path / "eval"
    line = one_line_error(invoke("eval", RAP3, "--suite", suite, "--friction-range", "good", "--episodes", 1,
                                 "--out", out, "--quiet"))
    assert "hopper has a single friction range, 0.7-1.3" in line and "leave out --friction-range" in line, line
    assert "one of none" not in line
    assert not out.exists()


def test_render_refuses_a_friction_range_hopper_lacks(tmp_path):
    line = one_line_error(invoke("render", RAP3, "--friction-range", "good", "--out", tmp_path / "x.gif"))
    assert "hopper has a single friction range" in line, line
    assert not (tmp_path / "x.gif").exists()


@pytest.mark.parametrize("options, option", [(["--friction-range", "good"], "--friction-range"),
                                             (["--domain-randomization", "--dr-friction-range", "good"],
                                              "--dr-friction-range")])
def test_train_refuses_a_friction_range_hopper_lacks_as_eval_does(tmp_path, options, option):
    out = tmp_path / "run"
    line = one_line_error(invoke("train", "--env", "hopper", *options, "--total-steps", 64, "--out", out, "--quiet"))
    assert f"{option} good: hopper has a single friction range, 0.7-1.3, with no name" in line, line
    assert line.endswith(f"leave out {option}") and "one of none" not in line, line
    assert not out.exists()
    # the same range given by name (--set) names the robot's one range too, without an option to leave out
    line = one_line_error(invoke("train", "--env", "hopper", "--set", "friction_range=good", "--out", out))
    assert "unknown friction range 'good' for hopper: hopper has a single friction range, 0.7-1.3" in line, line
    assert "one of none" not in line and not out.exists()


# ------------------------------------------------------------------------------ e. a damaged checkpoint.json
def test_a_damaged_checkpoint_json_does_not_stop_a_resume_and_is_rewritten(tmp_path):
    run = tiny_run(tmp_path / "run", iterations=2)
    (run / "checkpoint.json").write_text("{ not json")
    result = invoke("train", "--resume", run, "--total-steps", 4 * 16 * 4, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    assert json.loads((run / "checkpoint.json").read_text())["iteration"] == 4
    text = (ROOT / "docs" / "RUN_DIR.md").read_text()
    assert "a resume reads only\n`checkpoint.npz`" in text  # the docs say why it is not checked


# ------------------------------------------------------------------------------------ f. a second `make demo`
def test_a_second_resume_of_a_finished_run_rewrites_nothing_but_a_missing_policy(finished_run, tmp_path):
    """What a second `make demo` does (the Makefile's demo recipe resumes the run it finds)."""
    makefile = (ROOT / "Makefile").read_text()
    assert "then $(VENV)/bin/rap train --resume $(DEMO_DIR)" in makefile
    assert "only re-exports it" not in makefile  # the comment said so, and it did not
    before = tree_digest(finished_run)
    result = invoke("train", "--resume", finished_run, "--quiet")
    assert result.exit_code == 0 and "already finished" in result.stdout, result.output
    assert tree_digest(finished_run) == before
    (finished_run / "agent.onnx").unlink()
    result = invoke("train", "--resume", finished_run, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    assert (finished_run / "agent.onnx").exists()


# ----------------------------------------------------------------------------------- g. `rap settings`' help
@pytest.mark.parametrize("option, values", [("--num-adversaries", [0, 1, 3]),
                                            ("--env", ["hopper", "halfcheetah", "ant"])])
def test_settings_help_names_every_default_its_option_changes(option, values):
    keyword = "num_adversaries" if option == "--num-adversaries" else "robot"
    tables = [{name: (fast, paper) for name, fast, paper, _ in describe_settings(**{keyword: value})}
              for value in values]
    changed = {column: sorted({name.rpartition(".")[2] for name in tables[0]
                               if name not in ("num_adversaries", "robot")
                               and len({table[name][index] for table in tables}) > 1})
               for index, column in enumerate(("fast", "paper"))}
    assert changed["fast"] and changed["paper"], changed  # both columns move, so the help must say both
    command = cli.commands["settings"]
    help_text = " ".join(next(param.help for param in command.params if option in param.opts).split())
    for column, names in changed.items():
        assert f"{column} column" in help_text, (column, help_text)
        if option == "--env" and column == "paper":  # a robot's whole paper configuration (REFERENCE 2)
            assert "the paper column is the paper's configuration of that robot" in help_text, help_text
            continue
        for name in names:
            assert name in help_text, (name, help_text)


# --------------------------------------------------------------------------------------------- h. the Ray hint
def test_no_ray_cluster_gives_the_start_command_that_works(tmp_path):
    with socket.socket() as probe:  # a port nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    study = tmp_path / "tiny.json"
    study.write_text(json.dumps({"name": "tiny", "environments": ["hopper"], "methods": ["ppo"], "seeds": [0],
                                 "total_steps": 64, "suites": ["nominal"], "episodes": 1}))
    line = one_line_error(invoke("experiment", study, "--out", tmp_path / "study", "--backend", "ray",
                                 "--address", f"127.0.0.1:{port}", "--quiet"))
    # Ray 2.61's `ray start --head` refuses to start without a token (docs/REFERENCE.md section 8)
    assert f"RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))') && ray start --head " \
           f"--port {port}" in line, line
    assert "same RAY_AUTH_TOKEN" in line and 'docs/STUDY_DIR.md, "A Ray cluster"' in line
    assert not (tmp_path / "study").exists()
    guide = (ROOT / "docs" / "STUDY_DIR.md").read_text()
    section = guide.split("## A Ray cluster\n", 1)[1].split("\n## ", 1)[0]
    for step in ("export RAY_AUTH_TOKEN=", "ray start --head --port 6379", "ray start --address HEAD_IP:6379",
                 "--backend ray --address HEAD_IP:6379", "ray stop"):
        assert step in section, step

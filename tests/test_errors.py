"""User errors: the library raises `rap.util.errors.UserError` for what a user can cause, and the CLI turns those
(and its own file checks) into one line with exit code 2, while a plain ValueError from deep inside (a bug)
keeps its traceback."""

import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.envs.dynamics import DomainRandomization
from rap.envs.robots import get_robot
from rap.eval.runner import check_episodes
from rap.eval.suites import get_suite
from rap.experiments import load_study, make_backend, parse_seeds
from rap.report.data import discover_runs
from rap.train.config import PPOConfig, make_config
from rap.train.run import load_checkpoint
from rap.util.errors import UserError


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_user_error_is_a_value_error():
    assert issubclass(UserError, ValueError)


def _corrupt_checkpoint(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(make_config("hopper").to_json())
    (run / "checkpoint.npz").write_bytes(b"not an archive")
    return load_checkpoint(run)


def _study_file_with_bad_json(tmp_path):
    path = tmp_path / "s.json"
    path.write_text("{ nope")
    return load_study(str(path))


USER_ERRORS = {
    "unknown robot": lambda tmp: get_robot("walker"),
    "unknown friction range": lambda tmp: get_robot("hopper").named_friction_range("good"),
    "unknown holdout": lambda tmp: get_robot("hopper").holdout_geoms("Z"),
    "empty randomization": lambda tmp: DomainRandomization(friction_values=(), mass_values=(1.0,)),
    "negative seed": lambda tmp: make_config("hopper", seed=-1),
    "bad preset": lambda tmp: make_config("hopper", preset="huge"),
    "paper preset of a robot the paper did not run": lambda tmp: make_config("walker2d", preset="paper"),
    "bad ppo config": lambda tmp: PPOConfig(epochs=0),
    "corrupt checkpoint": _corrupt_checkpoint,
    "bad seeds": lambda tmp: parse_seeds("x"),
    "bad study json": _study_file_with_bad_json,
    "unknown backend": lambda tmp: make_backend("slurm", address=None, workers=None, study_dir=str(tmp)),
    "zero episodes": lambda tmp: check_episodes(0),
    "unknown suite": lambda tmp: get_suite("gird"),
    "report without runs": lambda tmp: discover_runs(tmp),
}


@pytest.mark.parametrize("case", list(USER_ERRORS))
def test_the_library_raises_user_error_for_what_a_user_can_cause(tmp_path, case):
    with pytest.raises(UserError):
        USER_ERRORS[case](tmp_path)


def test_the_cli_gives_one_line_for_a_user_error(tmp_path, monkeypatch):
    import rap.train.config

    def refuse(*args, **kwargs):
        raise UserError("a user-caused problem")

    monkeypatch.setattr(rap.train.config, "make_config", refuse)
    result = invoke("train", "--env", "hopper", "--out", tmp_path / "run")
    assert result.exit_code == 2
    assert result.stderr.strip() == "rap: error: a user-caused problem"


def test_the_cli_keeps_the_traceback_of_a_plain_value_error(tmp_path, monkeypatch):
    import rap.train.config

    def bug(*args, **kwargs):
        raise ValueError("operands could not be broadcast together")  # as numpy or jax would

    monkeypatch.setattr(rap.train.config, "make_config", bug)
    result = invoke("train", "--env", "hopper", "--out", tmp_path / "run")
    assert result.exit_code == 1
    assert type(result.exception) is ValueError and "rap: error" not in result.stderr


def test_a_raw_os_error_is_not_dressed_as_a_user_error(tmp_path, monkeypatch):
    """Our own file checks name the problem; an errno-bearing OSError from deep inside means a check is missing."""
    import rap.train.config

    def deep(*args, **kwargs):
        open(tmp_path / "no" / "such" / "file")

    monkeypatch.setattr(rap.train.config, "make_config", deep)
    result = invoke("train", "--env", "hopper", "--out", tmp_path / "run")
    assert result.exit_code == 1 and isinstance(result.exception, FileNotFoundError)


def test_the_cli_gives_one_line_for_its_own_file_checks(tmp_path):
    result = invoke("report", tmp_path / "missing")
    assert result.exit_code == 2
    assert result.stderr.strip().startswith("rap: error: no study directory at")

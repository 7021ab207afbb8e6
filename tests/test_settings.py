"""Every setting, one way, everywhere: `rap train --set` / `--config`, study files and `make_config(settings=)`
use the same dotted names (rap.train.settings), check them the same way and record what was set."""

import dataclasses
import json
from pathlib import Path

import pytest

from rap.experiments.spec import StudySpec, load_study, plan_runs
from rap.train.config import (FIELD_HELP, PPOConfig, TrainConfig, config_from_dict, describe_settings, make_config,
                              setting_names)
from rap.train.settings import FieldType, convert_value, read_settings_file
from rap.util.errors import UserError
from test_train import invoke, one_line_error

ROOT = Path(__file__).resolve().parents[1]
TINY_SETTINGS = ["--set", "num_envs=4", "--set", "rollout_len=16", "--set", "physics_threads=1"]




# ------------------------------------------------------------------------------------------------- names
def test_every_config_field_is_a_described_setting():
    ppo_fields = {f.name for f in dataclasses.fields(PPOConfig)}
    top_fields = {f.name for f in dataclasses.fields(TrainConfig)} - {"agent", "adversary", "settings"}
    assert set(FIELD_HELP) == ppo_fields | top_fields  # no field without a meaning, no meaning without a field
    names = setting_names()
    assert set(names) == top_fields | {f"{who}.{name}" for who in ("agent", "adversary") for name in ppo_fields}
    rows = describe_settings("hopper", 3)
    assert [row[0] for row in rows] == names and all(row[3] for row in rows)


def test_settings_lists_the_defaults_of_both_presets():
    result = invoke("settings", "--env", "hopper", "--num-adversaries", "3")
    assert result.exit_code == 0, result.output
    lines = {line.split()[0]: line.split()[1:3] for line in result.output.splitlines()[1:]}
    # REFERENCE 2: the paper preset's Hopper RAP-3 selection is lambda 0.5, lr 5e-4; fast is CleanRL's
    assert lines["agent.gae_lambda"] == ["0.95", "0.5"] and lines["agent.learning_rate"] == ["0.0003", "0.0005"]
    assert lines["num_envs"] == ["32", "100"] and lines["agent.kl_coef"] == ["none", "0.2"]
    assert "rap settings" in invoke("train", "--help").output


@pytest.mark.parametrize("kind, text, value", [
    (FieldType(float), "1e-4", 1e-4), (FieldType(int), "5000000", 5_000_000), (FieldType(int), "1e6", 1_000_000),
    (FieldType(bool), "false", False), (FieldType(bool), "True", True), (FieldType(float, optional=True), "none", None),
    (FieldType(tuple, element=int), "32,32", (32, 32)), (FieldType(str), "xavier", "xavier"),
])
def test_command_line_values_convert_to_the_fields_type(kind, text, value):
    assert convert_value("x", text, kind, from_text=True) == value


@pytest.mark.parametrize("kind, value, message", [
    (FieldType(float), "0.01", "x must be a number, got '0.01'"),  # a typed source gives a number, not text
    (FieldType(int), 1.5, "x must be an integer, got 1.5"),
    (FieldType(int), True, "x must be an integer, got True"),
    (FieldType(bool), 1, "x must be a boolean"),
    (FieldType(float), float("nan"), "x must be a finite number"),
    (FieldType(tuple, element=int), [], "x must be a non-empty list of int"),
])
def test_typed_values_of_the_wrong_type_are_refused(kind, value, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(")):
        convert_value("x", value, kind)


# ------------------------------------------------------------------------------------------------- python
def test_make_config_takes_settings_by_name_and_records_them():
    config = make_config("hopper", num_adversaries=3, settings={"agent.ent_coef": 0.01, "num_envs": 16,
                                                                "adversary.hidden_sizes": [32, 32]})
    assert config.agent.ent_coef == 0.01 and config.agent.hyperparams.ent_coef == 0.01  # reaches the update
    assert config.adversary.ent_coef == 0.0 and config.adversary.hidden_sizes == (32, 32) and config.num_envs == 16
    data = json.loads(config.to_json())
    assert data["settings"] == {"adversary.hidden_sizes": [32, 32], "agent.ent_coef": 0.01, "num_envs": 16}
    assert config_from_dict(data).settings == config.settings
    # a dotted keyword is the same setting; the identity fields set the preset's inputs
    assert make_config("hopper", **{"agent.ent_coef": 0.01}).agent.ent_coef == 0.01
    paper = make_config("hopper", preset="paper", settings={"num_adversaries": 3})
    assert (paper.num_adversaries, paper.agent.gae_lambda) == (3, 0.5)  # REFERENCE 2's RAP-3 row, not PPO's
    assert "settings" not in json.loads(make_config("hopper").to_json())  # nothing set: config.json as before


@pytest.mark.parametrize("kwargs, message", [
    (dict(ent_coef=0.01), "unknown config field 'ent_coef'; did you mean agent.ent_coef or adversary.ent_coef?"),
    (dict(settings={"agent.ent_cof": 0.01}), "unknown setting 'agent.ent_cof'; did you mean agent.ent_coef?"),
    (dict(settings={"agent.ent_coef": "much"}), "agent.ent_coef must be a number, got 'much'"),
    (dict(settings={"agent.ent_coef": -0.1}), "agent.ent_coef must be >= 0"),
    (dict(settings={"adversary.learning_rate": 0.0}), "adversary.learning_rate must be > 0"),
    (dict(settings={"agent.hidden_sizes": [64, 0]}), "agent.hidden_sizes must be one or more layer widths >= 1"),
    (dict(settings={"agent.kl_target": 0.0}), "agent.kl_target must be > 0"),
    (dict(settings={"num_envs": 0}), "num_envs must be >= 1"),
    (dict(settings={"normalize_rewards": "yes"}), "normalize_rewards must be a boolean"),
])
def test_bad_settings_in_python_are_user_errors_naming_the_field(kwargs, message):
    with pytest.raises(UserError, match=message.replace("?", r"\?").replace("(", r"\(")):
        make_config("hopper", num_adversaries=2, **kwargs)


# ---------------------------------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def run_with_settings(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("settings")
    config_file = tmp / "ablation.toml"
    config_file.write_text('checkpoint_every = 2\nnormalize_rewards = false\n\n[agent]\nent_coef = 0.5\n'
                           'learning_rate = 1e-4\n\n[adversary]\ngae_lambda = 0.9\n')
    run = tmp / "run"
    result = invoke("train", "--env", "hopper", "--num-adversaries", 2, "--total-steps", 128, "--out", run,
                    "--config", config_file, *TINY_SETTINGS, "--set", "agent.ent_coef=0.01", "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    return run


def test_train_applies_a_settings_file_then_set_and_records_both(run_with_settings):
    data = json.loads((run_with_settings / "config.json").read_text())
    assert data["agent"]["ent_coef"] == 0.01  # --set goes on top of the file's 0.5
    assert data["agent"]["learning_rate"] == 1e-4 and data["adversary"]["gae_lambda"] == 0.9
    assert data["adversary"]["ent_coef"] == 0.0 and data["normalize_rewards"] is False
    assert (data["num_envs"], data["rollout_len"], data["checkpoint_every"]) == (4, 16, 2)
    assert data["settings"] == {"agent.ent_coef": 0.01, "agent.learning_rate": 1e-4, "adversary.gae_lambda": 0.9,
                                "checkpoint_every": 2, "normalize_rewards": False, "num_envs": 4,
                                "physics_threads": 1, "rollout_len": 16}
    assert (run_with_settings / "agent.onnx").is_file()


@pytest.mark.parametrize("option", [["--set", "agent.ent_coef=0.1"], ["--config", "ablation.toml"]],
                         ids=["set", "config"])
def test_resume_refuses_a_change_of_settings(run_with_settings, option):
    before = (run_with_settings / "config.json").read_bytes()
    line = one_line_error(invoke("train", "--resume", run_with_settings, *option, "--quiet"))
    assert option[0] in line
    assert (run_with_settings / "config.json").read_bytes() == before


@pytest.mark.parametrize("args, message", [
    (["--set", "agent.ent_coef"], "--set 'agent.ent_coef' does not parse; give NAME=VALUE"),
    (["--set", "agent.ent_cof=0.1"], "unknown setting 'agent.ent_cof'; did you mean agent.ent_coef?"),
    (["--set", "ent_coef=0.1"], "did you mean agent.ent_coef or adversary.ent_coef?"),
    (["--set", "agent.ent_coef=lots"], "agent.ent_coef must be a number, got 'lots'"),
    (["--set", "agent.epochs=2.5"], "agent.epochs must be an integer, got '2.5'"),
    (["--set", "agent.clip_coef=-1"], "agent.clip_coef must be > 0, got -1.0"),
    (["--set", "agent.init=uniform"], "agent.init must be orthogonal or xavier, got 'uniform'"),
    (["--set", "agent.gamma=1", "--set", "agent.gamma=0.9"], "--set gives agent.gamma more than once"),
    (["--num-envs", "8", "--set", "num_envs=4"], "num_envs is given twice, by --num-envs and by --set/--config"),
    (["--no-previous-action", "--set", "observe_previous_action=true"], "observe_previous_action is given twice"),
    (["--config", "{dir}/missing.toml"], "no settings file at"),
    (["--config", "{dir}/bad.toml"], "is not valid TOML"),
    (["--config", "{dir}/typo.toml"], "unknown setting 'agent.learnig_rate'; did you mean agent.learning_rate?"),
])
def test_bad_settings_on_the_command_line_are_one_line_and_write_nothing(tmp_path, args, message):
    (tmp_path / "bad.toml").write_text("agent = [unclosed")
    (tmp_path / "typo.toml").write_text("[agent]\nlearnig_rate = 1e-4\n")
    out = tmp_path / "run"
    line = one_line_error(invoke("train", "--env", "hopper", "--out", out, "--quiet",
                                 *[a.format(dir=tmp_path) for a in args]))
    assert message in line, line
    assert not out.exists()


def test_the_example_settings_file_reads():
    settings = read_settings_file(ROOT / "examples" / "settings" / "entropy-bonus.toml")
    config = make_config("hopper", num_adversaries=3, settings=settings)
    assert config.agent.ent_coef > 0 and config.adversary.ent_coef > 0


@pytest.mark.parametrize("committed", ["halfcheetah-rap3-default/seed0/run2000000",
                                       "ant-ppo-default/seed0/run1000000"])
def test_the_settings_file_of_the_fast_v1_preset_rebuilds_the_runs_made_with_it(committed):
    # runs trained by the old default (budget ladders of 23 Dec, before the switch): the file gives their config
    # read as rap reads a run (fields added since take their defaults, which keep the old behaviour)
    stored = json.loads(config_from_dict(json.loads(
        (ROOT / "results" / "budget-ladder" / committed / "config.json").read_text())).to_json())
    settings = read_settings_file(ROOT / "examples" / "settings" / "fast-v1.toml")
    identity = dict(num_adversaries=stored["num_adversaries"], seed=stored["seed"],
                    total_steps=stored["total_steps"], physics_threads=stored["physics_threads"])
    rebuilt = json.loads(make_config(stored["robot"], **identity, settings=settings).to_json())
    today = json.loads(make_config(stored["robot"], **identity).to_json())
    # the record of what was set by name (none for the old runs, the file's names here) is not the config
    assert not stored.pop("settings", None) and rebuilt.pop("settings") and not today.pop("settings", None)
    assert rebuilt == stored
    assert today != stored  # today's default is another config


# -------------------------------------------------------------------------------------------------- studies
def study(**fields):
    base = dict(name="s", environments=["hopper"], methods=["ppo", "rap-2"], seeds=[0], total_steps=128,
                suites=["nominal"])
    return StudySpec(**{**base, **fields})


def test_a_study_sets_any_field_for_every_run_and_per_method(tmp_path):
    spec = study(train_overrides={"num_envs": 4, "agent.ent_coef": 0.01},
                 method_overrides={"rap-2": {"adversary": {"learning_rate": 1e-4}, "agent.gae_lambda": 0.9}})
    configs = {run.method: run.config for run in plan_runs(spec)}
    assert configs["ppo"].agent.ent_coef == configs["rap-2"].agent.ent_coef == 0.01
    assert configs["ppo"].num_envs == configs["rap-2"].num_envs == 4
    assert configs["rap-2"].adversary.learning_rate == 1e-4 and configs["rap-2"].agent.gae_lambda == 0.9
    assert configs["ppo"].agent.gae_lambda == 0.95  # the fast preset's: the override was rap-2's only
    # the same through a study file, reloaded from study.json's form
    path = tmp_path / "ablation.json"
    path.write_text(json.dumps(spec.to_dict()))
    assert plan_runs(load_study(str(path))) == plan_runs(spec)


@pytest.mark.parametrize("fields, message", [
    (dict(train_overrides={"seed": 3}), "train_overrides cannot set 'seed'"),
    (dict(train_overrides={"agent.ent_cof": 0.1}), "unknown setting 'agent.ent_cof'; did you mean agent.ent_coef?"),
    (dict(train_overrides={"agent": {"epochs": "ten"}}), "agent.epochs must be an integer, got 'ten'"),
    (dict(method_overrides={"rap-3": {"agent.ent_coef": 0.1}}), "method_overrides names 'rap-3', which is not"),
    (dict(method_overrides={"ppo": {"num_adversaries": 2}}), "method_overrides['ppo'] cannot set 'num_adversaries'"),
    (dict(method_overrides={"ppo": {"agent.ent_coef": -1.0}}), "agent.ent_coef must be >= 0"),
    (dict(method_overrides={"ppo": 0.1}), "method_overrides['ppo'] must be a JSON object"),
])
def test_bad_study_settings_are_refused_in_one_line(fields, message):
    with pytest.raises(UserError, match=message.replace("[", r"\[").replace("?", r"\?").replace("(", r"\(")):
        study(**fields)

"""One home for names (rap.util.names): method names, file-format versions and shared result columns are spelled
once, with the values committed results were written with, and the layers use them from there."""

import ast
import json
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

from rap.util import names

SRC = Path(__file__).resolve().parents[1] / "src" / "rap"
FORMATS = {"POLICY_FORMAT": "rap-policy/1", "CHECKPOINT_FORMAT": "rap-checkpoint/2", "STUDY_FORMAT": "rap-study/1",
           "PUBLISHED_FORMAT": "rap-published/1"}
# helper B's files define their constant themselves until they import it (the values are checked below)
NOT_YET_IMPORTING: dict[str, set[str]] = {}


def test_values_are_the_ones_committed_results_were_written_with():
    assert {key: getattr(names, key) for key in FORMATS} == FORMATS
    assert names.RESULT_COLUMNS == ["suite", "setting", "mass_scale", "friction_scale", "adversary", "episode",
                                    "return", "length"]
    assert (names.ENV_STEPS, names.EPISODE_RETURN_MEAN) == ("env_steps", "episode_return_mean")
    assert (names.PPO, names.ADVERSARY, names.RAP, names.DR) == ("ppo", "adversary", "rap", "dr")


def test_names_module_needs_neither_jax_nor_mujoco():
    code = "import sys, rap.util.names; print(sorted(m for m in ('jax', 'mujoco', 'optax') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("count,dr,family,name", [(0, False, "ppo", "ppo"), (1, False, "adversary", "adversary"),
                                                  (2, False, "rap", "rap-2"), (11, False, "rap", "rap-11"),
                                                  (0, True, "dr", "dr")])
def test_methods_round_trip(count, dr, family, name):
    assert names.method_family(count, dr) == family and names.method_name(count, dr) == name
    assert names.parse_method_name(name) == (count, dr)


@pytest.mark.parametrize("text", ["rap-1", "rap-0", "rap", "RAP-3", "ppo2", ""])
def test_unknown_methods_are_refused(text):
    with pytest.raises(ValueError, match="rap-N"):
        names.parse_method_name(text)


def test_every_layer_spells_methods_and_formats_from_names():
    from rap.eval import targets
    from rap.experiments import spec, study
    from rap.report import data
    from rap.train import run
    from rap.train.config import make_config

    assert targets.POLICY_FORMAT == run.POLICY_FORMAT == names.POLICY_FORMAT
    assert run.CHECKPOINT_FORMAT == names.CHECKPOINT_FORMAT and study.STUDY_FORMAT == names.STUDY_FORMAT
    for count, dr in [(0, False), (1, False), (3, False), (0, True)]:
        config = make_config("hopper", num_adversaries=count, domain_randomization=dr)
        assert config.method == names.method_family(count, dr)
        # the fast preset leaves a fifth of an adversarial run's episodes alone: the label says so
        nominal_percent = 20 if count else None
        assert data.method_label(config.to_dict()) == names.method_name(count, dr, nominal_percent=nominal_percent)
        method = spec.parse_method(names.method_name(count, dr))
        assert (method.num_adversaries, method.domain_randomization) == (count, dr)
        studied = make_config("hopper", num_adversaries=count, domain_randomization=dr, **method.schedule)
        assert data.method_label(studied.to_dict()) == method.name  # a study's method is what its runs are named
        assert method.dir_name == names.method_dir_name(method.name)
    published = json.loads(resources.files("rap.report").joinpath("published.json").read_text())
    assert published["format"] == names.PUBLISHED_FORMAT


def string_constants(path):
    return {node.value for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)}


def test_format_strings_are_spelled_only_in_names():
    spelled = {}
    for path in sorted(SRC.rglob("*.py")):
        relative = path.relative_to(SRC).as_posix()
        found = string_constants(path) & set(FORMATS.values())
        if relative != "util/names.py" and found - NOT_YET_IMPORTING.get(relative, set()):
            spelled[relative] = sorted(found)
    assert spelled == {}


def test_result_columns_are_one_list():
    from rap.eval import RESULT_COLUMNS, get_suite, runner

    assert RESULT_COLUMNS is names.RESULT_COLUMNS is runner.RESULT_COLUMNS
    # a suite's files take them, in their order, and only the posture suite's one more column
    assert runner.episode_columns(get_suite("grid")) == RESULT_COLUMNS
    assert runner.episode_columns(get_suite("posture")) == [*RESULT_COLUMNS, names.UPRIGHT_SHARE]

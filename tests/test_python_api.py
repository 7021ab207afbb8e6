"""The Python API a notebook user relies on: the runnable examples of README.md and docs/USAGE.md, every `>>>`
example in the package, paths given as `pathlib.Path`, result files written as a consistent pair, and Gymnasium's
env checker."""

import doctest
import importlib
import json
import os
import re
import warnings
from pathlib import Path

import gymnasium as gym
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import rap
from eval_helpers import make_run_dir
from rap.eval import SuiteOptions, load_run, run_suite, write_suite_result
from rap.util import files

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "rap"


# ------------------------------------------------------------------------------------------------- README
DOCS_WITH_EXAMPLES = ("README.md", "docs/USAGE.md")  # the README's reference moved to docs/USAGE.md (issue 39)


def readme_blocks():
    """The ```python blocks of README.md and docs/USAGE.md preceded by `<!-- test -->` (or `<!-- test: slow -->`)."""
    pattern = re.compile(r"<!-- test(: slow)? -->\s*\n```python\n(.*?)\n```", re.DOTALL)
    blocks = []
    for name in DOCS_WITH_EXAMPLES:
        text = (ROOT / name).read_text()
        for match in pattern.finditer(text):
            line = text[:match.start()].count("\n") + 1
            marks = [pytest.mark.slow] if match.group(1) else []
            blocks.append(pytest.param(match.group(2), id=f"{name}:{line}", marks=marks))
    return blocks


def test_readme_marks_its_runnable_blocks():
    ids = [block.id for block in readme_blocks()]
    assert len(ids) >= 2, "docs/USAGE.md's Python API and simulator examples are marked <!-- test -->"


@pytest.mark.parametrize("code", readme_blocks())
def test_readme_example_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the examples write relative paths (runs/...)
    exec(compile(code, "docs/USAGE.md", "exec"), {"__name__": "__readme__"})
    if "start_run" in code:
        out = capsys.readouterr().out
        assert re.search(r"nominal: mean return -?\d+\.\d over 2 episodes", out), out
        assert (tmp_path / "runs" / "hopper-api" / "eval" / "nominal.json").is_file()
        # run again: the example resumes the finished run instead of failing on an existing directory
        exec(compile(code, "docs/USAGE.md", "exec"), {"__name__": "__readme__"})


# ----------------------------------------------------------------------------------------------- doctests
def modules_with_examples():
    for path in sorted(SRC.rglob("*.py")):
        if ">>>" in path.read_text():
            parts = path.relative_to(SRC.parent).with_suffix("").parts
            yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_the_examples_are_found():
    assert {"rap.envs.dynamics", "rap.sim.gym_api", "rap.util.names"} <= set(modules_with_examples())


@pytest.mark.parametrize("module_name", list(modules_with_examples()))
def test_docstring_examples_run(module_name):
    module = importlib.import_module(module_name)
    tests = [t for t in doctest.DocTestFinder().find(module, module_name) if t.examples]
    assert tests, f"{module_name} has '>>>' but no doctest was collected from it"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in tests:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in {module_name} failed"


# ------------------------------------------------------------------------------------------- Path inputs
def test_load_run_and_write_suite_result_take_paths(tmp_path):
    run = Path(make_run_dir(tmp_path, agent_constant=1.0))
    target = load_run(run)
    assert target.source == str(run) and target.label == "run"
    result = run_suite(target, "nominal", SuiteOptions(episodes=2), progress=False)
    paths = write_suite_result(result, run / "eval")
    assert paths == [str(run / "eval" / "nominal.csv"), str(run / "eval" / "nominal.json")]
    summary = json.loads((run / "eval" / "nominal.json").read_text())
    assert summary["source"] == str(run) and summary["overall"]["episodes"] == 2
    assert len(pd.read_csv(run / "eval" / "nominal.csv")) == 2


def grid_result(tmp_path):
    run = Path(make_run_dir(tmp_path, agent_constant=1.0))  # falls at once: the grid is cheap
    return run, run_suite(load_run(run), "grid", SuiteOptions(episodes=1), progress=False)


def eval_files(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_failure_while_preparing_the_results_leaves_the_old_ones(tmp_path, monkeypatch):
    run, result = grid_result(tmp_path)
    write_suite_result(result, run / "eval")
    before = {name: (run / "eval" / name).read_bytes() for name in eval_files(run / "eval")}
    import rap.eval.tables as tables

    def broken(*args, **kwargs):
        raise TypeError("Object of type PosixPath is not JSON serializable")

    monkeypatch.setattr(tables, "json_bytes", broken)  # the summary fails after the table and figure are made
    with pytest.raises(TypeError):
        write_suite_result(result, run / "eval")
    assert {name: (run / "eval" / name).read_bytes() for name in eval_files(run / "eval")} == before


def test_a_kill_between_the_files_leaves_no_summary_beside_another_table(tmp_path, monkeypatch):
    run, result = grid_result(tmp_path)
    write_suite_result(result, run / "eval")
    real_replace, calls = os.replace, []

    def killed_before_the_summary(src, dst):
        calls.append(dst)
        if dst.endswith(".json"):
            raise KeyboardInterrupt  # as if killed just before the last move
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "replace", killed_before_the_summary)
    with pytest.raises(KeyboardInterrupt):
        write_suite_result(result, run / "eval")
    # the table and figure are whole (new), the summary, which marks a finished evaluation, is absent
    assert eval_files(run / "eval") == ["grid.csv", "grid.png"]
    assert [os.path.basename(c) for c in calls] == ["grid.csv", "grid.png", "grid.json"]
    assert len(pd.read_csv(run / "eval" / "grid.csv")) == 121


# ------------------------------------------------------------------------------------------- env checker
INFINITE_BOUNDS = ("minimum value is -infinity", "maximum value is infinity")  # as Gymnasium's own MuJoCo envs


@pytest.mark.parametrize("env_id", sorted(rap.GYMNASIUM_IDS))
def test_gymnasium_env_checker_passes(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    unexpected = [str(w.message) for w in caught if not any(text in str(w.message) for text in INFINITE_BOUNDS)]
    assert unexpected == []

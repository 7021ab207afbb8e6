"""The delivered agent, chosen on the validation grid (rap.train.validation; docs/DESIGN.md decision 12): the
validation's returns are `rap eval`'s of the exported agent, the run keeps the best validated agent as
agent.onnx through checkpoints and resumes, the paper preset keeps its last iterate, and bad values are refused
in one line with nothing written."""

import json

import numpy as np
import pytest

from rap.envs.dynamics import grid_values
from rap.envs.robots import get_robot
from rap.eval.runner import evaluate_cases
from rap.eval.suites import SuiteCase
from rap.eval.targets import load_run, target_from_onnx
from rap.train.config import make_config
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, read_metrics, restore, resume_run, start_run
from rap.train.validation import AgentSelection, Validator, validation_cells, validation_seed
from test_train import invoke, one_line_error

TINY = {"num_envs": 8, "rollout_len": 16, "agent.hidden_sizes": (8, 8), "adversary.hidden_sizes": (8, 8),
        "physics_threads": 1, "checkpoint_every": 2, "validation_every": 2, "validation_points": 2,
        "validation_episodes": 2}
ITERATION_STEPS = 8 * 16


def tiny_config(iterations: int, num_adversaries: int = 2, **settings):
    return make_config("hopper", num_adversaries=num_adversaries, total_steps=iterations * ITERATION_STEPS, seed=3,
                       settings={**TINY, **settings})


def validated(rows):
    return [row for row in rows if not np.isnan(row.get("validation_return", np.nan))]


# ------------------------------------------------------------------------------------------- the cells
def test_the_validation_cells_are_an_evenly_spaced_sub_grid_with_both_ends():
    masses = frictions = grid_values(get_robot("hopper").mass_range)  # 0.7 .. 1.3 in 11 values, both axes
    cells = validation_cells(make_config("hopper"))  # the fast preset's 4 x 4
    assert [(c.mass_scale, c.friction_scale) for c in cells] == [
        (masses[m], frictions[f]) for m in (0, 3, 7, 10) for f in (0, 3, 7, 10)]
    corners = validation_cells(make_config("hopper", settings={"validation_points": 2}))
    assert [(c.mass_scale, c.friction_scale) for c in corners] == [(0.7, 0.7), (0.7, 1.3), (1.3, 0.7), (1.3, 1.3)]
    assert len(validation_cells(make_config("hopper", settings={"validation_points": 11}))) == 121
    # HalfCheetah's named friction range is the one its grid uses
    good = validation_cells(make_config("halfcheetah", friction_range="good", settings={"validation_points": 2}))
    assert sorted({c.friction_scale for c in good}) == [0.5, 1.5]


# ------------------------------------------------------------------------- the returns, against rap eval
def test_the_validation_returns_are_rap_evals_of_the_exported_agent(tmp_path):
    # the validation's own loop (the compiled policy, member 0, on the validation batch) against onnxruntime on
    # the exported agent.onnx through rap.eval, on the same cells, episodes and seed: the same episodes. An
    # untrained agent falls within a few dozen steps, before the two runtimes' rounding can part its episodes; a
    # trained Hopper's 1000-step episodes are chaotic, and there they are two draws (docs/DESIGN.md decision 12)
    config = tiny_config(3, num_adversaries=2, clamp_perturbed_action=False, validation_every=0)
    run = start_run(config, tmp_path / "run", progress=False)
    trainer = Trainer(config)
    state = load_checkpoint(run)
    restore(trainer, state)
    validator = Validator(config)
    try:
        ours = validator.returns(trainer.agent)  # [C, E]
    finally:
        validator.close()
        trainer.close()
    target = load_run(run)
    assert target.clamp_perturbed_action is False  # the agent's unclamped range is part of what is compared
    cells = validation_cells(config)
    theirs = evaluate_cases(target, [SuiteCase(cell) for cell in cells], config.validation_episodes,
                            seed=validation_seed(config), num_threads=1, progress=False)
    assert ours.shape == (len(cells), config.validation_episodes)
    np.testing.assert_allclose(ours.ravel(), theirs["return"].to_numpy(), rtol=1e-4)
    assert len(np.unique(np.round(ours, 6))) > 1  # the cells and episodes differ: not one episode repeated


# ------------------------------------------------------------------------------------------ the choice
def test_offer_keeps_the_best_and_the_earlier_of_a_tie():
    selection = AgentSelection()
    assert selection.offer(10.0, 2, 200, b"two")
    assert not selection.offer(10.0, 4, 400, b"four")  # a tie keeps the earlier agent
    assert not selection.offer(float("nan"), 6, 600, b"six")  # a failed validation never wins
    assert selection.offer(12.5, 8, 800, b"eight")
    assert not selection.offer(3.0, 10, 1000, b"ten")
    assert (selection.best_return, selection.best_iteration, selection.best_env_steps, selection.best_policy) == \
        (12.5, 8, 800, b"eight")


def test_the_run_delivers_its_best_validated_agent_and_keeps_it_through_a_resume(tmp_path):
    run = start_run(tiny_config(5), tmp_path / "run", progress=False)
    every = read_metrics(run)
    assert all(np.isnan(row["validation_return"]) for row in every if row["iteration"] in (1, 3))  # a header that
    rows = validated(every)  # never changes: the columns are in every row, empty between validations
    assert [row["iteration"] for row in rows] == [2, 4, 5]  # every 2 iterations, and the last
    best = max(rows, key=lambda row: row["validation_return"])
    np.testing.assert_allclose([row["validation_best_return"] for row in rows],
                               np.maximum.accumulate([row["validation_return"] for row in rows]))
    policy = json.loads((run / "policy.json").read_text())
    selection = policy["selection"]
    assert selection["best_iteration"] == best["iteration"] == rows[-1]["validation_best_iteration"]
    assert selection["best_return"] == pytest.approx(best["validation_return"])
    assert selection["best_env_steps"] == best["iteration"] * ITERATION_STEPS
    assert policy["agent"] == "agent.onnx" and selection["last_agent"] == "agent_last.onnx"
    # the checkpoint carries the chosen agent's file, which is agent.onnx byte for byte
    state = load_checkpoint(run)
    assert state["selection/policy"].tobytes() == (run / "agent.onnx").read_bytes()
    assert state["meta"]["selection"]["best_iteration"] == best["iteration"]

    # agent.onnx is what rap eval scores as the run: re-evaluated on the validation cells it gives its return
    config = tiny_config(5)
    cells = validation_cells(config)
    again = evaluate_cases(load_run(run), [SuiteCase(cell) for cell in cells], config.validation_episodes,
                           seed=validation_seed(config), num_threads=1, progress=False)
    assert again["return"].mean() == pytest.approx(best["validation_return"], rel=1e-4)

    # extended, the run validates on from its checkpoint and keeps the earlier best unless a later one beats it
    resume_run(run, progress=False, total_steps=9 * ITERATION_STEPS)
    later = validated(read_metrics(run))
    assert [row["iteration"] for row in later] == [2, 4, 5, 6, 8, 9]
    assert later[:3] == rows
    winner = max(later, key=lambda row: row["validation_return"])
    assert json.loads((run / "policy.json").read_text())["selection"]["best_iteration"] == winner["iteration"]
    assert later[-1]["validation_best_return"] == pytest.approx(winner["validation_return"])


def test_a_resumed_run_takes_its_selection_from_the_checkpoint(tmp_path):
    # killed after its checkpoint at iteration 4 (simulated: everything later removed), a run resumes with the
    # best agent that checkpoint knew, not with one a lost iteration found
    run = start_run(tiny_config(4), tmp_path / "run", progress=False)
    saved = load_checkpoint(run)
    trainer = Trainer(tiny_config(4))
    restore(trainer, saved)
    trainer.close()
    assert trainer.selection.best_policy == saved["selection/policy"].tobytes()
    assert trainer.selection.best_iteration == saved["meta"]["selection"]["best_iteration"] in (2, 4)
    # a checkpoint from before validation existed restores an empty selection, and so does one whose record has
    # no policy to go with it
    assert AgentSelection.from_checkpoint(None, None) == AgentSelection()
    record = {"best_return": 5.0, "best_iteration": 2, "best_env_steps": 256}
    assert AgentSelection.from_checkpoint(record, None) == AgentSelection()
    assert AgentSelection.from_checkpoint(record, np.frombuffer(b"onnx", np.uint8)) == AgentSelection(5.0, 2, 256,
                                                                                                       b"onnx")


def test_kept_validated_agents_are_each_validations_agent(tmp_path):
    # with validation_keep_agents every validated agent is a file of its iteration, through an extension too;
    # the delivered agent.onnx is the kept file of the best iteration, and each file re-evaluated on the
    # validation's episodes gives its row's validation return
    run = start_run(tiny_config(3, validation_keep_agents=True), tmp_path / "run", progress=False)
    resume_run(run, progress=False, total_steps=5 * ITERATION_STEPS)
    rows = validated(read_metrics(run))
    kept = sorted((run / "validated").iterdir())
    assert [path.name for path in kept] == [f"agent_{int(row['iteration']):07d}.onnx" for row in rows] == [
        "agent_0000002.onnx", "agent_0000003.onnx", "agent_0000004.onnx", "agent_0000005.onnx"]
    best = json.loads((run / "policy.json").read_text())["selection"]["best_iteration"]
    assert (run / "validated" / f"agent_{best:07d}.onnx").read_bytes() == (run / "agent.onnx").read_bytes()
    assert (run / "validated" / "agent_0000005.onnx").read_bytes() == (run / "agent_last.onnx").read_bytes()
    config = tiny_config(5)
    cases = [SuiteCase(cell) for cell in validation_cells(config)]
    for path, row in zip(kept, rows):
        episodes = evaluate_cases(target_from_onnx(path, "hopper"), cases, config.validation_episodes,
                                  seed=validation_seed(config), num_threads=1, progress=False)
        assert episodes["return"].mean() == pytest.approx(row["validation_return"], rel=1e-4), path.name
    # without the setting there is no such folder
    plain = start_run(tiny_config(2), tmp_path / "plain", progress=False)
    assert not (plain / "validated").exists()


def test_without_validation_the_last_iterate_is_delivered(tmp_path):
    run = start_run(tiny_config(3, validation_every=0), tmp_path / "run", progress=False)
    assert "validation_return" not in read_metrics(run)[-1]  # the columns come with validation only
    assert json.loads((run / "policy.json").read_text())["selection"] is None
    assert not (run / "agent_last.onnx").exists()
    saved = load_checkpoint(run)
    assert "selection/policy" not in saved
    # before any validation the selection is empty: no return, iteration 0, env step 0
    assert saved["meta"]["selection"] == {"best_return": None, "best_iteration": 0, "best_env_steps": 0}


def test_the_fast_preset_validates_and_the_paper_preset_does_not():
    fast, paper = make_config("hopper", num_adversaries=3), make_config("hopper", num_adversaries=3, preset="paper")
    assert (fast.validation_every, fast.validation_points, fast.validation_episodes) == (100, 4, 3)
    assert paper.validation_every == 0  # the paper reports each run's last iterate (REFERENCE 5)
    dr = make_config("hopper", domain_randomization=True)
    assert make_config("hopper").validation_every == 100 == dr.validation_every


# ------------------------------------------------------------------------------------------ bad values
@pytest.mark.parametrize("setting, message", [
    ("validation_every=-1", "validation_every is iterations between validations of the agent, >= 0 (0: none), got -1"),
    ("validation_points=1", "validation_points is the validation sub-grid's values per axis, from 2 to 11"),
    ("validation_points=12", "validation_points is the validation sub-grid's values per axis, from 2 to 11"),
    ("validation_episodes=0", "validation_episodes is episodes per validation cell, >= 1, got 0"),
    ("validation_every=often", "validation_every must be an integer, got 'often'"),
    ("validation_keep_agents=perhaps", "validation_keep_agents must be a boolean (true or false), got 'perhaps'"),
])
def test_bad_validation_settings_are_refused_in_one_line_and_write_nothing(tmp_path, setting, message):
    out = tmp_path / "run"
    line = one_line_error(invoke("train", "--env", "hopper", "--out", out, "--quiet", "--set", setting))
    assert message in line, line
    assert not out.exists()


def test_keeping_validated_agents_without_validation_is_refused(tmp_path):
    out = tmp_path / "run"
    line = one_line_error(invoke("train", "--env", "hopper", "--out", out, "--quiet", "--set",
                                 "validation_keep_agents=true", "--set", "validation_every=0"))
    assert "validation_keep_agents keeps the agents that validation_every validates: set validation_every > 0" \
        in line, line
    assert not out.exists()


def test_rap_train_says_which_agent_it_delivers(tmp_path):
    settings = [f"--set={name}={','.join(map(str, v)) if isinstance(v, tuple) else v}" for name, v in TINY.items()]
    result = invoke("train", "--env", "hopper", "--total-steps", 3 * ITERATION_STEPS, "--out", tmp_path / "run",
                    "--quiet", *settings)
    assert result.exit_code == 0, result.output
    best = json.loads((tmp_path / "run" / "policy.json").read_text())["selection"]["best_iteration"]
    assert f"agent.onnx is the agent of iteration {best} " in result.output
    assert "the last iterate is agent_last.onnx" in result.output
    plain = invoke("train", "--env", "hopper", "--total-steps", ITERATION_STEPS, "--out", tmp_path / "plain",
                   "--quiet", *[s for s in settings if "validation_every" not in s], "--set=validation_every=0")
    assert plain.exit_code == 0 and "agent.onnx is the agent of" not in plain.output

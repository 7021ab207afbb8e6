"""Issue 25: one evaluation convention (sampled actions by default everywhere, one attack budget, an episode that is
the same measurement in any batch), counts that agree with their nouns, and anyone's ONNX policy as torch and
Stable-Baselines3 export it (graphs built here with onnx.helper, the tensors named as those exporters name them)."""

import dataclasses
import json

import numpy as np
import onnx
import pytest
from click.testing import CliRunner
from onnx import TensorProto, helper

from eval_helpers import export_policy, make_run_dir
from rap.cli.main import cli
from rap.envs import DynamicsSetting
from rap.eval import SuiteCase, SuiteOptions, evaluate_cases, load_run, run_suite, target_from_onnx
from rap.eval.figures import grid_heatmap
from rap.experiments import StudySpec


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_line_error(result, message):
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1 and lines[0].startswith("rap: error: "), result.output
    assert message in lines[0], lines[0]


def field_default(cls, name):
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


# ----------------------------------------------------------------------------------------- one convention
def test_rap_eval_and_studies_sample_actions_by_default(tmp_path):
    assert SuiteOptions().stochastic is True and field_default(StudySpec, "stochastic") is True
    run = make_run_dir(tmp_path)
    default = invoke("eval", run, "--suite", "nominal", "--episodes", 2, "--quiet")
    assert default.exit_code == 0, default.output
    assert default.stdout.startswith("nominal (sampled actions): ")
    assert json.loads((tmp_path / "run" / "eval" / "nominal.json").read_text())["stochastic"] is True
    named = invoke("eval", run, "--suite", "nominal", "--episodes", 2, "--stochastic", "--quiet")  # the default
    assert named.exit_code == 0 and named.stdout == default.stdout
    opted_out = invoke("eval", run, "--suite", "nominal", "--episodes", 2, "--deterministic", "--quiet")
    assert opted_out.exit_code == 0 and opted_out.stdout.startswith("nominal (deterministic actions): ")
    swapped = invoke("swap", run, "--out", tmp_path / "swap", "--episodes", 1, "--quiet")
    assert swapped.exit_code == 0 and swapped.stdout.startswith("swap (sampled actions): ")


def test_one_attack_budget_for_rap_eval_and_studies():
    from rap.util.names import DEFAULT_ATTACK_SEEDS, DEFAULT_ATTACK_STEPS

    eval_options = {param.name: param.default for param in cli.commands["eval"].params}
    assert DEFAULT_ATTACK_STEPS == 300_000
    assert (eval_options["attack_steps"] == SuiteOptions().attack_steps == field_default(StudySpec, "attack_steps")
            == DEFAULT_ATTACK_STEPS)
    assert (eval_options["attack_seeds"] == SuiteOptions().attack_seeds == field_default(StudySpec, "attack_seeds")
            == DEFAULT_ATTACK_SEEDS)


def test_an_episode_is_the_same_measurement_in_any_batch(tmp_path):
    """Sampled actions: episode e meets the same action noise whichever other cases share its batch, so the attack
    suite's case without an adversary repeats the nominal suite's episodes, and so does the grid's 1.0 x 1.0
    cell."""
    run = make_run_dir(tmp_path, agent_gain=0.3)
    target = load_run(run)
    nominal = evaluate_cases(target, [SuiteCase(DynamicsSetting())], 4, seed=5, progress=False)
    crowded = evaluate_cases(target, [SuiteCase(DynamicsSetting(), target.adversaries[0], "0"),
                                      SuiteCase(DynamicsSetting.scaled(friction=1.3, torso_mass=0.7)),
                                      SuiteCase(DynamicsSetting()),
                                      SuiteCase(DynamicsSetting.scaled(friction=1.0, torso_mass=1.0))],
                             4, seed=5, progress=False)
    assert len(set(nominal["return"])) == 4  # the episodes differ from each other
    np.testing.assert_array_equal(crowded[crowded["case"] == 2]["return"].to_numpy(), nominal["return"].to_numpy())
    np.testing.assert_array_equal(crowded[crowded["case"] == 3]["return"].to_numpy(), nominal["return"].to_numpy())
    deterministic = evaluate_cases(target, [SuiteCase(DynamicsSetting())], 4, seed=5, stochastic=False,
                                   progress=False)
    assert not np.array_equal(deterministic["return"].to_numpy(), nominal["return"].to_numpy())


def test_figures_and_summary_files_name_the_convention(tmp_path):
    target = target_from_onnx(export_policy(tmp_path / "p.onnx", constant=1.0), "hopper")  # falls at once
    result = run_suite(target, "grid", SuiteOptions(episodes=1), progress=False)
    title = grid_heatmap(result).axes[0].get_title()
    assert "1 episode per setting, sampled actions" in title, title
    deterministic = run_suite(target, "grid", SuiteOptions(episodes=2, stochastic=False), progress=False)
    assert "2 episodes per setting, deterministic actions" in grid_heatmap(deterministic).axes[0].get_title()


def test_counts_agree_with_their_nouns_in_the_summary_lines(tmp_path):
    run = make_run_dir(tmp_path, adversary_constants=(0.25,))
    result = invoke("eval", run, "--suite", "nominal", "--episodes", 1, "--quiet")
    assert result.exit_code == 0, result.output
    assert "nominal (sampled actions): 1 episode over 1 setting, mean return" in result.stdout
    swapped = invoke("swap", run, "--out", tmp_path / "swap", "--episodes", 1, "--quiet")
    assert swapped.exit_code == 0 and "swap (sampled actions): 1 run, diagonal mean" in swapped.stdout
    assert "1 episode each" in (tmp_path / "swap" / "README.md").read_text()


# ----------------------------------------------------------------------------------- anyone's ONNX policy
def _weights(name, rows, columns, seed):
    values = np.random.default_rng(seed).normal(0.0, 0.3, size=(rows, columns)).astype(np.float32)
    return helper.make_tensor(name, TensorProto.FLOAT, [rows, columns], values.ravel().tolist())


def torch_style_onnx(path, obs_dim=14, action_dim=3, batch="batch_size"):
    """A one-layer policy as torch.onnx.export names it by default (input `input`, output `output`): tanh(obs W + b)
    through Gemm; `batch=1` is torch's export without dynamic_axes."""
    bias = helper.make_tensor("fc.bias", TensorProto.FLOAT, [action_dim], [0.1] * action_dim)
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["input", "fc.weight", "fc.bias"], ["/fc/Gemm_output_0"]),
         helper.make_node("Tanh", ["/fc/Gemm_output_0"], ["output"])], "main_graph",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [batch, obs_dim])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, [batch, action_dim])],
        [_weights("fc.weight", obs_dim, action_dim, 0), bias])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return str(path)


def sb3_style_onnx(path, obs_dim=11, action_dim=3):
    """SB3's documented PPO export (OnnxableSB3Policy, input_names=["input"], no dynamic_axes): one input of batch
    1, and three outputs: the actions, the value and the log-probability."""
    nodes = [helper.make_node("Flatten", ["input"], ["flat"]),
             helper.make_node("MatMul", ["flat", "pi"], ["actions"]),
             helper.make_node("MatMul", ["flat", "vf"], ["values"]),
             helper.make_node("ReduceSum", ["actions"], ["log_prob"], keepdims=0, axes=[1])]
    graph = helper.make_graph(
        nodes, "sb3_ppo", [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, obs_dim])],
        [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, action_dim]),
         helper.make_tensor_value_info("values", TensorProto.FLOAT, [1, 1]),
         helper.make_tensor_value_info("log_prob", TensorProto.FLOAT, [1])],
        [_weights("pi", obs_dim, action_dim, 1), _weights("vf", obs_dim, 1, 2)])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)]), str(path))
    return str(path)


@pytest.mark.parametrize("build", [torch_style_onnx, lambda p: torch_style_onnx(p, batch=1), sb3_style_onnx],
                         ids=["torch names", "torch names, batch fixed at 1", "sb3 ppo, three outputs"])
def test_a_policy_exported_by_another_library_evaluates(tmp_path, build):
    policy = build(tmp_path / "agent.onnx")
    assert target_from_onnx(policy, "hopper").agent.action_dim == 3
    out = tmp_path / "out"
    result = invoke("eval", "--policy", policy, "--env", "hopper", "--suite", "holdout", "--episodes", 2,
                    "--deterministic", "--out", out, "--quiet")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("holdout (deterministic actions): 16 episodes over 8 settings")
    summary = json.loads((out / "holdout.json").read_text())
    assert summary["stochastic"] is False and len(summary["settings"]) == 8


def test_the_first_output_is_the_action_unless_policy_output_names_another(tmp_path):
    target = target_from_onnx(sb3_style_onnx(tmp_path / "sb3.onnx"), "hopper")
    assert target.agent.action_output == "actions" and target.observe_previous_action is False
    obs = np.random.default_rng(0).normal(size=(5, 11))
    session = onnx.load(str(tmp_path / "sb3.onnx"))
    pi = onnx.numpy_helper.to_array(session.graph.initializer[0])
    np.testing.assert_allclose(target.agent.act(obs), obs.astype(np.float32) @ pi, rtol=1e-5)  # a batch of 5
    named = target_from_onnx(tmp_path / "sb3.onnx", "hopper", action_output="actions")
    assert named.agent.action_output == "actions"
    with pytest.raises(ValueError, match=r"outputs 1 action, but hopper takes 3"):
        target_from_onnx(tmp_path / "sb3.onnx", "hopper", action_output="values")


@pytest.mark.parametrize("args,message", [
    (lambda tmp: ["--policy", torch_style_onnx(tmp / "p.onnx", obs_dim=13), "--deterministic"],
     "takes observations of size 13, but hopper gives 11 (Hopper-v5's observation) or 14"),
    (lambda tmp: ["--policy", torch_style_onnx(tmp / "p.onnx")],
     "has no 'mean' and 'log_std' outputs to sample actions from (rap samples them by default, as the paper's "
     "rollouts did); give --deterministic"),
    (lambda tmp: ["--policy", sb3_style_onnx(tmp / "p.onnx"), "--policy-output", "action", "--deterministic"],
     "has no output 'action' (--policy-output); its outputs are ['actions', 'values', 'log_prob']"),
    (lambda tmp: ["--policy", two_input_onnx(tmp / "p.onnx"), "--deterministic"],
     "is not a policy: it needs one input (the observation) and an output (the action), but has inputs "
     "['obs', 'previous_action']"),
    (lambda tmp: [make_run_dir(tmp), "--policy-output", "actions"], "--policy-output names the action of a --policy"),
], ids=["layout fits neither size", "sampling needs mean and log_std", "unknown output", "two inputs",
        "--policy-output without --policy"])
def test_bad_policies_are_one_line_and_write_nothing(tmp_path, args, message):
    arguments = args(tmp_path)
    where = ["--env", "hopper", "--out", tmp_path / "out"] if "--policy" in arguments else []
    result = invoke("eval", *arguments, *where, "--suite", "nominal", "--episodes", 1, "--quiet")
    one_line_error(result, message)
    assert not (tmp_path / "out").exists() and not (tmp_path / "run" / "eval").exists()


def two_input_onnx(path):
    graph = helper.make_graph(
        [helper.make_node("Concat", ["obs", "previous_action"], ["joined"], axis=1),
         helper.make_node("MatMul", ["joined", "w"], ["action"])], "two_inputs",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", 11]),
         helper.make_tensor_value_info("previous_action", TensorProto.FLOAT, ["batch", 3])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 3])], [_weights("w", 14, 3, 0)])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return str(path)

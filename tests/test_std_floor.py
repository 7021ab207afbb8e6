"""The optional floor on a policy's action std (`agent.min_std`, `adversary.min_std`): std + min_std wherever the
distribution is computed, off (bit for bit unchanged) at 0, exported as computed, set and refused like every
setting (docs/research/learning-over-budget.md, 'The ctrlrange clamp', for why)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import onnxruntime
import pytest

from rap.nets import PolicySpec, gaussian_entropy, init_population_policy, member_distribution
from rap.nets.export import member_policy_onnx
from rap.train.config import config_from_dict, make_config
from rap.train.learner import Learner
from rap.train.run import read_metrics
from rap.util.errors import UserError
from test_train import invoke, one_line_error

OBS, ACT = 5, 3
FLOAT32_ROUNDING = 1 - 1e-6  # the floor holds up to float32 rounding of log(min_std) (a few ulps)
TINY_SETTINGS = ["--set", "num_envs=4", "--set", "rollout_len=16", "--set", "physics_threads=1"]


def member(policy: dict, index: int = 0) -> dict:
    return jax.tree_util.tree_map(lambda leaf: leaf[index], policy)


def population(mode: str, min_std: float, seed: int = 0):
    spec = PolicySpec(OBS, ACT, (8, 8), "tanh", mode, initial_log_std=-0.5, min_std=min_std)
    rng = np.random.default_rng(seed)
    policy = init_population_policy(spec, 2, rng, out_gain=2.0)
    if mode == "state_independent":
        policy["log_std"] = rng.normal(size=(2, ACT)).astype(np.float32)
    obs = rng.normal(size=(7, OBS)).astype(np.float32)
    return spec, policy, obs


@pytest.mark.parametrize("mode", ["state_independent", "network"])
def test_the_floored_std_is_std_plus_min_std_and_zero_is_todays_distribution(mode):
    spec0, policy, obs = population(mode, 0.0)
    base = PolicySpec(OBS, ACT, (8, 8), "tanh", mode, initial_log_std=-0.5)  # no min_std given: today's spec
    assert spec0 == base and spec0.min_std == 0.0
    mean0, log_std0 = (np.asarray(x) for x in member_distribution(spec0, member(policy), obs))
    mean_base, log_std_base = (np.asarray(x) for x in member_distribution(base, member(policy), obs))
    assert mean0.tobytes() == mean_base.tobytes() and log_std0.tobytes() == log_std_base.tobytes()

    floored = PolicySpec(OBS, ACT, (8, 8), "tanh", mode, initial_log_std=-0.5, min_std=0.25)
    mean, log_std = (np.asarray(x) for x in member_distribution(floored, member(policy), obs))
    assert mean.tobytes() == mean0.tobytes()  # the floor leaves the mean alone
    np.testing.assert_allclose(np.exp(log_std.astype(np.float64)),
                               np.exp(log_std0.astype(np.float64)) + 0.25, rtol=2e-6)
    assert not np.allclose(log_std, log_std0)


@pytest.mark.parametrize("mode", ["state_independent", "network"])
def test_the_std_cannot_fall_below_the_floor(mode):
    min_std = 0.3
    for floor in (min_std, 0.0):
        spec, policy, obs = population(mode, floor)
        policy = jax.tree_util.tree_map(jnp.asarray, member(policy))
        if mode == "state_independent":  # the parameter driven very low directly
            low = dict(policy, log_std=jnp.full(ACT, -20.0))
            _, log_std = member_distribution(spec, low, obs)
            std = np.exp(np.asarray(log_std, np.float64))
            assert (std >= min_std * FLOAT32_ROUNDING).all() if floor else (std < min_std).all()

        def entropy(params):  # gradient steps that push the std down as far as they can
            return gaussian_entropy(member_distribution(spec, params, obs)[1]).mean()

        step = jax.jit(lambda p: jax.tree_util.tree_map(lambda w, g: w - 2.0 * g, p, jax.grad(entropy)(p)))
        for _ in range(40):
            policy = step(policy)
        std = np.exp(np.asarray(member_distribution(spec, policy, obs)[1], np.float64))
        if floor:
            assert (std >= min_std * FLOAT32_ROUNDING).all(), std.min()
        else:  # the same descent without a floor does go below it: this test can fail
            assert std.min() < min_std, std.min()


@pytest.mark.parametrize("mode", ["state_independent", "network"])
@pytest.mark.parametrize("low", [False, True])
def test_the_onnx_export_of_a_floored_member_equals_its_forward(mode, low):
    spec, policy, obs = population(mode, 0.2, seed=3)
    if low and mode == "state_independent":
        policy["log_std"][1] = -20.0
    if low and mode == "network":  # raw log-stds far from log(min_std) on both sides, the stable form's cases
        policy["net"]["biases"][-1][1, ACT:] = [-30.0, 0.0, 30.0]
    obs_mean = np.zeros(OBS, np.float32) + 0.1
    obs_inv_std = np.full(OBS, 1.5, np.float32)
    bound = 0.4
    normalized = (obs - obs_mean) * obs_inv_std
    mean, log_std = (np.asarray(x) for x in member_distribution(spec, member(policy, 1), normalized))
    model = member_policy_onnx(spec, policy, 1, obs_mean, obs_inv_std, bound)
    session = onnxruntime.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    action, onnx_mean, onnx_log_std = session.run(None, {"obs": obs})
    np.testing.assert_allclose(onnx_mean, mean, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(onnx_log_std, log_std, atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(action, np.clip(mean, -bound, bound), atol=1e-5, rtol=1e-5)
    assert (np.exp(onnx_log_std) >= 0.2 * FLOAT32_ROUNDING).all()
    # the sampled-action semantics: mean + exp(log_std) * noise, with the floored std
    noise = np.random.default_rng(0).normal(size=mean.shape)
    np.testing.assert_allclose(onnx_mean + np.exp(onnx_log_std) * noise, mean + np.exp(log_std) * noise,
                               atol=1e-4)
    # unfloored, the export is the graph it always was: no floor nodes
    plain = member_policy_onnx(PolicySpec(OBS, ACT, (8, 8), "tanh", mode, initial_log_std=-0.5), policy, 1,
                               obs_mean, obs_inv_std, bound)
    assert "Softplus" not in {node.op_type for node in plain.graph.node}
    assert "Softplus" in {node.op_type for node in model.graph.node}


def test_train_with_a_std_floor_logs_and_records_it(tmp_path):
    run = tmp_path / "run"
    # an initial std of exp(-5) = 0.007, which the floor lifts to 0.307
    result = invoke("train", "--env", "hopper", "--num-adversaries", 1, "--total-steps", 128, "--out", run,
                    *TINY_SETTINGS, "--set", "agent.min_std=0.3", "--set", "agent.initial_log_std=-5",
                    "--set", "adversary.initial_log_std=-5", "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    rows = read_metrics(run)
    assert len(rows) >= 2
    assert all(row["agent_std"] >= 0.3 * FLOAT32_ROUNDING for row in rows), [row["agent_std"] for row in rows]
    assert all(row["adversary_std"] < 0.3 for row in rows)  # the adversary has no floor
    data = json.loads((run / "config.json").read_text())
    assert data["agent"]["min_std"] == 0.3 and data["adversary"]["min_std"] == 0.0
    assert data["settings"]["agent.min_std"] == 0.3
    assert config_from_dict(data).agent.min_std == 0.3  # what a resumed run reads back
    session = onnxruntime.InferenceSession(str(run / "agent.onnx"), providers=["CPUExecutionProvider"])
    obs_dim = session.get_inputs()[0].shape[1]
    log_std = session.run(["log_std"], {"obs": np.zeros((2, obs_dim), np.float32)})[0]
    assert (np.exp(log_std) >= 0.3 * FLOAT32_ROUNDING).all()


def test_the_setting_reaches_both_learners_specs():
    config = make_config("hopper", num_adversaries=2, settings={"adversary.min_std": 0.05})
    assert config.adversary.min_std == 0.05 and config.agent.min_std == 0.1  # the fast preset floors the agent
    assert make_config("hopper", num_adversaries=2).adversary.min_std == 0.0
    assert make_config("hopper", preset="paper").agent.min_std == 0.0
    # the floor's size is the robot's (chosen on Ant's validation grid; docs/DESIGN.md decision 11)
    assert make_config("ant", num_adversaries=3).agent.min_std == 0.05 == make_config("ant").agent.min_std
    assert make_config("halfcheetah").agent.min_std == 0.1 and make_config("ant", preset="paper").agent.min_std == 0
    assert Learner(2, OBS, ACT, config.adversary, seed=0).spec.min_std == 0.05


@pytest.mark.parametrize("value, message", [
    ("-1", "agent.min_std must be a finite number >= 0 (0: no floor), got -1.0"),
    ("nan", "agent.min_std must be a finite number, got nan"),
    ("inf", "agent.min_std must be a finite number, got inf"),
    ("lots", "agent.min_std must be a number, got 'lots'"),
])
def test_bad_floors_are_refused_in_one_line_and_write_nothing(tmp_path, value, message):
    out = tmp_path / "run"
    line = one_line_error(invoke("train", "--env", "hopper", "--out", out, "--quiet",
                                 "--set", f"agent.min_std={value}"))
    assert message in line, line
    assert not out.exists()


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf"), "0.1", True])
def test_bad_floors_are_refused_from_python(value):
    with pytest.raises(UserError, match="adversary.min_std must be"):
        make_config("hopper", settings={"adversary.min_std": value})
    with pytest.raises(ValueError, match="min_std must be a finite number >= 0"):
        PolicySpec(OBS, ACT, min_std=value)

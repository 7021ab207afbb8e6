"""rap.nets (JAX): stacked members equal separate MLPs and stay independent, initialisation, Gaussian formulas,
policy specs, per-member observation filters, and the ONNX export of one member.

References are written in plain numpy (and scipy where it has the formula), never through rap's own functions.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import onnx
import onnxruntime
import pytest
from scipy import integrate, stats

from rap.nets import (
    PolicySpec,
    RunningMeanStd,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
    init_population_mlp,
    init_population_policy,
    init_population_value,
    member_distribution,
    member_value,
    mlp_forward,
    population_distribution,
    population_values,
)
from rap.nets.export import export_member_onnx, member_policy_onnx

NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES = 4, 5, 3, (8, 6)
NUMPY_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


def numpy_mlp(params: dict, member: int, x: np.ndarray, activation: str = "tanh") -> np.ndarray:
    """Member ``member``'s MLP in float64 numpy: x @ W + b per layer, the activation between layers."""
    weights, biases = params["weights"], params["biases"]
    for layer, (weight, bias) in enumerate(zip(weights, biases)):
        x = x @ np.asarray(weight[member], np.float64) + np.asarray(bias[member], np.float64)
        if layer != len(weights) - 1:
            x = NUMPY_ACTIVATIONS[activation](x)
    return x


def member_params(stacked: dict, member: int) -> dict:
    return jax.tree_util.tree_map(lambda leaf: leaf[member], stacked)


def with_random_biases(params: dict, rng: np.random.Generator) -> dict:
    """Biases start at zero; random ones make a forward that forgot them fail."""
    biases = tuple(rng.normal(size=b.shape).astype(np.float32) for b in params["biases"])
    return {"weights": params["weights"], "biases": biases}


# ---- stacked MLPs ----


@pytest.mark.parametrize("init, activation", [("orthogonal", "tanh"), ("xavier", "tanh"), ("orthogonal", "relu")])
def test_stacked_forward_equals_separate_numpy_mlps(init, activation):
    rng = np.random.default_rng(0)
    params = with_random_biases(
        init_population_mlp(rng, NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES, init=init, out_gain=1.0), rng)
    x = rng.normal(size=(NUM_MEMBERS, 7, IN_DIM)).astype(np.float32)
    stacked = jax.vmap(lambda p, xs: mlp_forward(p, xs, activation))(params, x)
    expected = np.stack([numpy_mlp(params, member, x[member], activation) for member in range(NUM_MEMBERS)])
    assert stacked.shape == (NUM_MEMBERS, 7, OUT_DIM)
    np.testing.assert_allclose(np.asarray(stacked), expected, atol=1e-5, rtol=0)
    # one member's forward on its own equals its row block of the stacked one
    np.testing.assert_allclose(np.asarray(mlp_forward(member_params(params, 2), x[2], activation)), expected[2],
                               atol=1e-5, rtol=0)


def test_population_policy_and_value_equal_separate_numpy_forwards():
    rng = np.random.default_rng(1)
    spec = PolicySpec(IN_DIM, 2, HIDDEN_SIZES, "tanh", "network", initial_log_std=-0.5)
    policy = {"net": with_random_biases(init_population_policy(spec, 3, rng, out_gain=1.0)["net"], rng)}
    value = {"net": with_random_biases(init_population_value(spec, 3, rng)["net"], rng)}
    obs = rng.normal(size=(3, 6, IN_DIM)).astype(np.float32)
    mean, log_std = population_distribution(spec, policy, obs)
    values = population_values(spec, value, obs)
    assert mean.shape == log_std.shape == (3, 6, 2) and values.shape == (3, 6)
    for member in range(3):
        out = numpy_mlp(policy["net"], member, obs[member])
        np.testing.assert_allclose(np.asarray(mean[member]), out[:, :2], atol=1e-5, rtol=0)
        np.testing.assert_allclose(np.asarray(log_std[member]), out[:, 2:] - 0.5, atol=1e-5, rtol=0)
        np.testing.assert_allclose(np.asarray(values[member]), numpy_mlp(value["net"], member, obs[member])[:, 0],
                                   atol=1e-5, rtol=0)


def test_init_is_float32_zero_bias_reproducible_and_members_independent():
    params = init_population_mlp(np.random.default_rng(2), 3, IN_DIM, OUT_DIM, HIDDEN_SIZES)
    again = init_population_mlp(np.random.default_rng(2), 3, IN_DIM, OUT_DIM, HIDDEN_SIZES)
    shapes = [(3, IN_DIM, 8), (3, 8, 6), (3, 6, OUT_DIM)]
    assert [w.shape for w in params["weights"]] == shapes
    assert [b.shape for b in params["biases"]] == [(3, 8), (3, 6), (3, OUT_DIM)]
    for weight, bias, weight_again in zip(params["weights"], params["biases"], again["weights"]):
        assert weight.dtype == bias.dtype == np.float32
        assert not np.any(bias)
        np.testing.assert_array_equal(weight, weight_again)
        for first in range(3):
            for second in range(first + 1, 3):
                assert not np.allclose(weight[first], weight[second])


def test_orthogonal_init_has_the_requested_gains():
    # layer shapes [5, 8] (wide: W W^T is square), [8, 6] and [6, 3] (tall: W^T W is square)
    params = init_population_mlp(np.random.default_rng(3), 3, IN_DIM, OUT_DIM, HIDDEN_SIZES, init="orthogonal",
                                 out_gain=0.01)
    gains = [math.sqrt(2.0), math.sqrt(2.0), 0.01]
    for weight, gain in zip(params["weights"], gains):
        for member in range(3):
            w = weight[member].astype(np.float64)
            gram = w.T @ w if w.shape[0] >= w.shape[1] else w @ w.T
            np.testing.assert_allclose(gram, gain**2 * np.eye(min(w.shape)), atol=1e-6 * max(gain**2, 1e-2), rtol=0)


def test_xavier_init_is_glorot_uniform():
    in_dim, hidden, out_dim, out_gain = 20, 32, 16, 0.5
    params = init_population_mlp(np.random.default_rng(4), 4, in_dim, out_dim, (hidden,), init="xavier",
                                 out_gain=out_gain)
    for weight, (fan_in, fan_out), gain in zip(params["weights"], [(in_dim, hidden), (hidden, out_dim)],
                                               [1.0, out_gain]):
        bound = gain * math.sqrt(6.0 / (fan_in + fan_out))
        assert np.abs(weight).max() <= bound * (1 + 1e-6)
        assert np.abs(weight).max() > 0.95 * bound  # the whole interval is used, not a narrower one
        assert weight.var() == pytest.approx(bound**2 / 3.0, rel=0.1)  # U(-a, a) has variance a^2 / 3
        assert abs(weight.mean()) < 0.1 * bound


def test_init_rejects_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="init"):
        init_population_mlp(rng, 2, 3, 1, init="he")
    with pytest.raises(ValueError, match="num_members"):
        init_population_mlp(rng, 0, 3, 1)
    with pytest.raises(ValueError, match="layer sizes"):
        init_population_mlp(rng, 2, 3, 1, (8, 0))


def test_gradient_of_one_members_output_is_zero_for_the_others():
    rng = np.random.default_rng(5)
    spec = PolicySpec(IN_DIM, 2, HIDDEN_SIZES)
    params = {"policy": init_population_policy(spec, NUM_MEMBERS, rng, out_gain=1.0),
              "value": init_population_value(spec, NUM_MEMBERS, rng)}
    obs = jnp.asarray(rng.normal(size=(NUM_MEMBERS, 9, IN_DIM)), jnp.float32)
    member = 2

    def loss(params):
        mean, log_std = population_distribution(spec, params["policy"], obs)
        values = population_values(spec, params["value"], obs)
        return (mean[member] ** 2).sum() + log_std[member].sum() + (values[member] ** 2).sum()

    grads = jax.grad(loss)(params)
    others = [m for m in range(NUM_MEMBERS) if m != member]
    for path, grad in jax.tree_util.tree_leaves_with_path(grads):
        grad = np.asarray(grad)
        assert not np.any(grad[others]), jax.tree_util.keystr(path)
        assert np.any(grad[member]), jax.tree_util.keystr(path)


# ---- policies ----


def test_policy_spec_rejects_bad_arguments():
    with pytest.raises(ValueError, match="log_std_mode"):
        PolicySpec(3, 1, log_std_mode="learned")
    with pytest.raises(ValueError, match="activation"):
        PolicySpec(3, 1, activation="gelu")
    with pytest.raises(ValueError, match="obs_dim"):
        PolicySpec(0, 1)
    assert PolicySpec(3, 1, [8, 8]).hidden_sizes == (8, 8)  # normalised to a tuple: hashable, a static argument
    assert hash(PolicySpec(3, 1, [8, 8])) == hash(PolicySpec(3, 1, (8, 8)))


def test_state_independent_log_std_is_the_parameter_broadcast():
    rng = np.random.default_rng(6)
    spec = PolicySpec(IN_DIM, 2, (8, 8), log_std_mode="state_independent", initial_log_std=-0.7)
    params = init_population_policy(spec, 3, rng)
    assert params["net"]["weights"][-1].shape == (3, 8, 2)
    np.testing.assert_array_equal(params["log_std"], np.full((3, 2), -0.7, np.float32))
    params["log_std"] = rng.normal(size=(3, 2)).astype(np.float32)
    obs = rng.normal(size=(3, 5, IN_DIM)).astype(np.float32)
    mean, log_std = population_distribution(spec, params, obs)
    np.testing.assert_array_equal(np.asarray(log_std), np.broadcast_to(params["log_std"][:, None], (3, 5, 2)))
    one_mean, one_log_std = member_distribution(spec, member_params(params, 1), obs[1])
    np.testing.assert_allclose(np.asarray(one_mean), numpy_mlp(params["net"], 1, obs[1]), atol=1e-6, rtol=0)
    np.testing.assert_array_equal(np.asarray(one_log_std), np.broadcast_to(params["log_std"][1], (5, 2)))


def test_network_log_std_is_the_second_half_plus_the_initial_log_std():
    rng = np.random.default_rng(7)
    spec = PolicySpec(IN_DIM, 2, (8, 8), log_std_mode="network", initial_log_std=-0.5)
    params = init_population_policy(spec, 3, rng, out_gain=1.0)
    assert set(params) == {"net"} and params["net"]["weights"][-1].shape == (3, 8, 4)
    obs = rng.normal(size=(4, IN_DIM)).astype(np.float32)
    mean, log_std = member_distribution(spec, member_params(params, 2), obs)
    out = numpy_mlp(params["net"], 2, obs)
    np.testing.assert_allclose(np.asarray(mean), out[:, :2], atol=1e-6, rtol=0)
    np.testing.assert_allclose(np.asarray(log_std), out[:, 2:] - 0.5, atol=1e-6, rtol=0)
    # with the small default output gain the initial log-std is close to initial_log_std
    small = init_population_policy(spec, 1, rng)
    _, initial = member_distribution(spec, member_params(small, 0), obs)
    np.testing.assert_allclose(np.asarray(initial), -0.5, atol=0.05)


def test_member_value_is_the_value_networks_single_output():
    rng = np.random.default_rng(8)
    spec = PolicySpec(IN_DIM, 2, (8, 8), activation="relu")
    value = {"net": with_random_biases(init_population_value(spec, 2, rng, init="xavier")["net"], rng)}
    obs = rng.normal(size=(6, IN_DIM)).astype(np.float32)
    values = member_value(spec, member_params(value, 1), obs)
    assert values.shape == (6,)
    np.testing.assert_allclose(np.asarray(values), numpy_mlp(value["net"], 1, obs, "relu")[:, 0], atol=1e-5, rtol=0)


# ---- Gaussian distributions ----


def random_gaussians(seed: int, shape=(4, 7, 3)):
    rng = np.random.default_rng(seed)
    mean_p, mean_q, log_std_p, log_std_q = rng.normal(size=(4, *shape))
    return mean_p, 0.5 * log_std_p, mean_q, 0.5 * log_std_q


def test_gaussian_log_prob_and_entropy_match_scipy():
    mean, log_std, actions, _ = random_gaussians(0)
    expected = stats.norm.logpdf(actions, loc=mean, scale=np.exp(log_std)).sum(-1)
    np.testing.assert_allclose(np.asarray(gaussian_log_prob(mean, log_std, actions)), expected, rtol=1e-5, atol=1e-5)
    expected_entropy = stats.norm.entropy(loc=mean, scale=np.exp(log_std)).sum(-1)
    np.testing.assert_allclose(np.asarray(gaussian_entropy(log_std)), expected_entropy, rtol=1e-5, atol=1e-5)
    assert gaussian_log_prob(mean, log_std, actions).shape == (4, 7)


def test_gaussian_kl_matches_the_closed_form_and_numerical_integration():
    mean_p, log_std_p, mean_q, log_std_q = random_gaussians(1)
    std_p, std_q = np.exp(log_std_p), np.exp(log_std_q)
    closed_form = (np.log(std_q / std_p) + (std_p**2 + (mean_p - mean_q) ** 2) / (2 * std_q**2) - 0.5).sum(-1)
    kl = np.asarray(gaussian_kl(mean_p, log_std_p, mean_q, log_std_q))
    np.testing.assert_allclose(kl, closed_form, rtol=1e-5, atol=1e-6)
    # the argument order: KL(p || q) = E_p[log p - log q], by quadrature on a few 1-D pairs
    for (mp, sp, mq, sq) in [(0.0, 1.0, 1.0, 2.0), (0.5, 0.3, -0.2, 1.1), (1.0, 2.0, 0.0, 0.5)]:
        p, q = stats.norm(mp, sp), stats.norm(mq, sq)
        numeric, _ = integrate.quad(lambda a: p.pdf(a) * (p.logpdf(a) - q.logpdf(a)), -30, 30)
        value = float(gaussian_kl(np.array([mp]), np.log([sp]), np.array([mq]), np.log([sq])))
        assert value == pytest.approx(numeric, rel=1e-5, abs=1e-7)


def test_gaussian_kl_is_zero_for_equal_distributions_and_positive_otherwise():
    mean_p, log_std_p, mean_q, log_std_q = random_gaussians(2)
    np.testing.assert_allclose(np.asarray(gaussian_kl(mean_p, log_std_p, mean_p, log_std_p)), 0.0, atol=1e-6)
    assert np.all(np.asarray(gaussian_kl(mean_p, log_std_p, mean_q, log_std_q)) > 0)
    assert np.all(np.asarray(gaussian_kl(mean_p, log_std_p, mean_p + 0.1, log_std_p)) > 0)  # mean differs only
    assert np.all(np.asarray(gaussian_kl(mean_p, log_std_p, mean_p, log_std_p + 0.1)) > 0)  # std differs only


# ---- running observation filters ----


def test_running_mean_std_matches_numpy_per_member():
    rng = np.random.default_rng(0)
    num_members, dim = 3, 4
    filters = RunningMeanStd(num_members, dim)
    seen = [[] for _ in range(num_members)]
    # Uneven updates: member 2 is absent from the first batch, member 0 has a single row in the second.
    for step, member_index in enumerate(([0, 1, 1, 0, 1], [1, 2, 2, 0, 2, 2, 1], [2] * 9 + [0, 1])):
        member_index = np.array(member_index)
        spread = member_index[:, None]
        x = rng.normal(loc=3.0 * spread, scale=1.0 + spread, size=(len(member_index), dim))
        filters.update(x, member_index)
        for row, member in zip(x, member_index):
            seen[member].append(row)
        if step == 0:  # member 2 had no rows: still the fresh filter
            np.testing.assert_array_equal(filters.mean[2], 0.0)
            np.testing.assert_array_equal(filters.var[2], 1.0)
            assert filters.count[2] == 0
    for member in range(num_members):
        rows = np.stack(seen[member])
        np.testing.assert_allclose(filters.mean[member], rows.mean(0), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(filters.var[member], rows.var(0), rtol=1e-10, atol=1e-12)
        assert filters.count[member] == len(rows)

    x = rng.normal(size=(5, dim))
    member_index = np.array([0, 1, 2, 2, 0])
    expected = (x - filters.mean[member_index]) / np.sqrt(filters.var[member_index] + 1e-8)
    np.testing.assert_allclose(filters.normalize(x, member_index), expected, rtol=1e-12)
    clipped = filters.normalize(100 * x, member_index, clip=5.0)
    assert np.abs(clipped).max() == 5.0
    np.testing.assert_array_equal(clipped, np.clip(filters.normalize(100 * x, member_index), -5.0, 5.0))

    mean, inv_std = filters.affine()
    assert mean.dtype == inv_std.dtype == np.float32 and mean.shape == (num_members, dim)
    np.testing.assert_allclose((x - mean[member_index]) * inv_std[member_index], expected, rtol=1e-5, atol=1e-5)


def test_running_mean_std_state_round_trip():
    rng = np.random.default_rng(1)
    filters = RunningMeanStd(2, 3)
    filters.update(rng.normal(size=(6, 3)), np.array([0, 1, 1, 0, 0, 1]))
    state = filters.state_dict()
    restored = RunningMeanStd(2, 3)
    restored.load_state_dict(state)
    for name in ("mean", "var", "count"):
        np.testing.assert_array_equal(getattr(restored, name), getattr(filters, name))
    # the state is a copy: later updates of either side do not reach the other
    filters.update(rng.normal(size=(2, 3)) + 10.0, np.array([0, 0]))
    np.testing.assert_array_equal(restored.mean, state["mean"])
    assert not np.allclose(filters.mean, restored.mean)


def test_fresh_filter_leaves_observations_unchanged():
    x = np.random.default_rng(2).normal(size=(4, 3))
    filters = RunningMeanStd(2, 3)
    np.testing.assert_allclose(filters.normalize(x, np.array([0, 1, 1, 0])), x, rtol=1e-7)
    mean, inv_std = filters.affine()
    np.testing.assert_array_equal(mean, 0.0)
    np.testing.assert_allclose(inv_std, 1.0, rtol=1e-7)


def test_running_mean_std_rejects_bad_shapes():
    filters = RunningMeanStd(2, 3)
    with pytest.raises(ValueError, match="shape"):
        filters.update(np.zeros(3), np.zeros(1, int))  # not [B, D]
    with pytest.raises(ValueError, match="shape"):
        filters.update(np.zeros((4, 2)), np.zeros(4, int))  # wrong D
    with pytest.raises(ValueError, match="member_index"):
        filters.update(np.zeros((4, 3)), np.zeros(3, int))
    with pytest.raises(ValueError, match="member_index"):
        filters.normalize(np.zeros((4, 3)), np.zeros(5, int))
    with pytest.raises(ValueError, match="shape"):
        filters.load_state_dict({"mean": np.zeros((3, 3)), "var": np.ones((2, 3)), "count": np.zeros(2)})
    with pytest.raises(ValueError, match="positive"):
        RunningMeanStd(0, 3)


# ---- ONNX export ----


@pytest.mark.parametrize("min_std", [0.0, 0.2], ids=["unfloored", "min_std"])
@pytest.mark.parametrize("log_std_mode", ["state_independent", "network"])
def test_onnx_export_equals_the_members_forward_on_raw_observations(log_std_mode, min_std, tmp_path):
    rng = np.random.default_rng(9)
    spec = PolicySpec(IN_DIM, 2, (8, 8), "tanh", log_std_mode, initial_log_std=-0.5, min_std=min_std)
    floor = (lambda x: np.logaddexp(x, np.log(min_std))) if min_std else (lambda x: x)  # std + min_std
    policy = init_population_policy(spec, 3, rng, out_gain=3.0)  # large means, so the action clip is exercised
    policy["net"] = with_random_biases(policy["net"], rng)
    if log_std_mode == "state_independent":
        policy["log_std"] = rng.normal(size=(3, 2)).astype(np.float32)
    member, bound = 2, 0.5
    obs_mean = rng.normal(size=IN_DIM).astype(np.float32)
    obs_inv_std = rng.uniform(0.5, 2.0, size=IN_DIM).astype(np.float32)
    raw_obs = (3.0 * rng.normal(size=(16, IN_DIM)) + obs_mean).astype(np.float32)

    expected_mean, expected_log_std = (np.asarray(a) for a in member_distribution(
        spec, member_params(policy, member), (raw_obs - obs_mean) * obs_inv_std))
    if log_std_mode == "network":  # the reference once more without JAX: second half + offset
        out = numpy_mlp(policy["net"], member, (raw_obs - obs_mean) * obs_inv_std)
        np.testing.assert_allclose(expected_log_std, floor(out[:, 2:] - 0.5), atol=1e-5)
    else:
        np.testing.assert_allclose(expected_log_std, floor(np.broadcast_to(policy["log_std"][member], (16, 2))),
                                   rtol=0 if not min_std else 1e-6, atol=0 if not min_std else 1e-6)
    assert np.abs(expected_mean).max() > bound and np.abs(expected_mean).min() < bound

    model = member_policy_onnx(spec, policy, member, obs_mean, obs_inv_std, bound)
    path = tmp_path / "policies" / "agent.onnx"
    export_member_onnx(spec, policy, member, obs_mean, obs_inv_std, str(path), action_bound=bound)
    assert sorted(p.name for p in path.parent.iterdir()) == ["agent.onnx"]  # no temporary file left behind
    assert path.read_bytes() == model.SerializeToString()
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs"]
    assert [o.name for o in session.get_outputs()] == ["action", "mean", "log_std"]
    for rows in (slice(None), slice(3, 4)):  # the batch axis is dynamic
        action, mean, log_std = session.run(None, {"obs": raw_obs[rows]})
        assert action.dtype == np.float32 and action.shape == expected_mean[rows].shape
        np.testing.assert_allclose(mean, expected_mean[rows], atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(log_std, expected_log_std[rows], atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(action, np.clip(expected_mean[rows], -bound, bound), atol=1e-5, rtol=1e-5)
    # another member's weights give another policy: the export really picked member 2
    other_mean, _ = member_distribution(spec, member_params(policy, 0), (raw_obs - obs_mean) * obs_inv_std)
    assert not np.allclose(np.asarray(other_mean), session.run(["mean"], {"obs": raw_obs})[0], atol=1e-3)
    # the file's promise to older readers (docs/RUN_DIR.md): IR version 8 and opset 17, read by onnxruntime >= 1.10
    saved = onnx.load(str(path))
    assert saved.ir_version == 8 and [(o.domain, o.version) for o in saved.opset_import] == [("", 17)]

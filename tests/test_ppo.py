"""rap.ppo (JAX): GAE by hand and under a time limit, the per-member loss by hand and against finite differences,
and the compiled population update: equal to plain per-member Adam steps written out in numpy, members
independent of each other, each member's minibatch split and shuffle, KL control, no recompilation.

(The update's agreement with the previous PyTorch implementation on saved fixtures is tests/ppo_reference_check.py's.)
"""

import dataclasses
import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from jax.flatten_util import ravel_pytree

from rap.nets import PolicySpec, init_population_policy, init_population_value
from rap.ppo import (
    DIAGNOSTICS,
    PPOBatch,
    PPOHyperParams,
    compute_gae,
    init_ppo_state,
    member_shuffles,
    ppo_member_loss,
    ppo_update,
    ppo_update_with_orders,
    rows_per_step,
    update_kl_coef,
)

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

# ---- GAE ----

# Two envs, four steps, gamma 0.5.
# env 0: truncated at t=1 (final observation's value 10, not the next episode's first value 6), terminated at t=3.
# env 1: terminated at t=0; the rollout ends mid-episode at t=3 and bootstraps from next_values[3] = 2.
GAMMA = 0.5
REWARDS = np.array([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [4.0, 1.0]], np.float32)
VALUES = np.array([[2.0, 1.0], [4.0, 1.0], [6.0, 1.0], [8.0, 1.0]], np.float32)
NEXT_VALUES = np.array([[4.0, 50.0], [10.0, 1.0], [8.0, 1.0], [100.0, 2.0]], np.float32)
TERMINATED = np.array([[False, True], [False, False], [False, False], [True, False]])
TRUNCATED = np.array([[False, False], [True, False], [False, False], [False, False]])
# deltas, r + 0.5 * (1 - term) * next_value - value:
#   env 0: 1 + 2 - 2 = 1,  2 + 5 - 4 = 3,  3 + 4 - 6 = 1,  4 + 0 - 8 = -4
#   env 1: 1 + 0 - 1 = 0,  1 + .5 - 1 = .5,  .5,  1 + 1 - 1 = 1
# A_t = delta_t + 0.5 * lambda * (1 - done_t) * A_{t+1}, cut after t=1 and t=3 (env 0) and t=0 (env 1).
EXPECTED_ADVANTAGES = {
    0.0: [[1.0, 0.0], [3.0, 0.5], [1.0, 0.5], [-4.0, 1.0]],
    # factor 0.25: env 0 A2 = 1 + .25 * -4 = 0, A0 = 1 + .25 * 3; env 1 A2 = .5 + .25, A1 = .5 + .25 * .75
    0.5: [[1.75, 0.0], [3.0, 0.6875], [0.0, 0.75], [-4.0, 1.0]],
    # factor 0.5: env 0 A2 = 1 - 2, A0 = 1 + 1.5; env 1 A2 = .5 + .5, A1 = .5 + .5
    1.0: [[2.5, 0.0], [3.0, 1.0], [-1.0, 1.0], [-4.0, 1.0]],
}


@pytest.mark.parametrize("gae_lambda", [0.0, 0.5, 1.0])
def test_gae_by_hand(gae_lambda):
    advantages, returns = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, gamma=GAMMA,
                                      gae_lambda=gae_lambda)
    expected = np.array(EXPECTED_ADVANTAGES[gae_lambda], np.float32)
    assert advantages.dtype == returns.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(advantages), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(returns), expected + VALUES, rtol=1e-6, atol=1e-6)


def test_gae_lambda_one_is_the_bootstrapped_discounted_return():
    _, returns = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, gamma=GAMMA, gae_lambda=1.0)
    assert float(returns[0, 0]) == pytest.approx(1.0 + 0.5 * 2.0 + 0.25 * 10.0)  # truncated at t=1: final value
    assert float(returns[1, 1]) == pytest.approx(1.0 + 0.5 * 1.0 + 0.25 * 1.0 + 0.125 * 2.0)  # rollout end
    assert float(returns[0, 1]) == pytest.approx(1.0)  # terminated at t=0: no bootstrap from next_values 50


def test_gae_truncation_as_termination_drops_the_bootstrap():
    # The released code's behaviour (REFERENCE 2): pass terminated | truncated as terminated.
    advantages, _ = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED | TRUNCATED, TRUNCATED, gamma=GAMMA,
                                gae_lambda=0.0)
    assert float(advantages[1, 0]) == pytest.approx(2.0 - 4.0)
    expected = np.array(EXPECTED_ADVANTAGES[0.0])
    expected[1, 0] = 2.0 - 4.0
    np.testing.assert_allclose(np.asarray(advantages), expected, rtol=1e-6)


def test_gae_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match=r"\[T, E\]"):
        compute_gae(REWARDS, VALUES[:3], NEXT_VALUES, TERMINATED, TRUNCATED, gamma=GAMMA, gae_lambda=0.5)
    with pytest.raises(ValueError, match=r"\[T, E\]"):
        compute_gae(REWARDS[:, 0], VALUES[:, 0], NEXT_VALUES[:, 0], TERMINATED[:, 0], TRUNCATED[:, 0], gamma=GAMMA,
                    gae_lambda=0.5)


def fitted_value_under_time_limit(truncation_bootstraps: bool) -> float:
    """Fit V of a single-state, reward-1 problem cut by a 50-step time limit, by iterating GAE returns."""
    gamma, gae_lambda, time_limit, rollout_len, num_envs = 0.9, 0.95, 50, 64, 4
    episode_step = np.array([0, 13, 26, 39])  # envs out of phase; episodes straddle rollouts
    value = 0.0
    for _ in range(200):
        truncated = np.zeros((rollout_len, num_envs), bool)
        for t in range(rollout_len):
            episode_step = episode_step + 1
            truncated[t] = episode_step == time_limit
            episode_step = np.where(truncated[t], 0, episode_step)
        # The single state never terminates; the final observation is that state again, with value V.
        values = np.full((rollout_len, num_envs), value, np.float32)
        terminated = truncated if not truncation_bootstraps else np.zeros_like(truncated)
        _, returns = compute_gae(np.ones((rollout_len, num_envs), np.float32), values, values, terminated, truncated,
                                 gamma=gamma, gae_lambda=gae_lambda)
        value = float(returns.mean())
    return value


def test_time_limit_bootstrap_reaches_the_infinite_horizon_value():
    assert fitted_value_under_time_limit(truncation_bootstraps=True) == pytest.approx(1.0 / (1.0 - 0.9), rel=0.02)


def test_time_limit_as_termination_stays_at_the_truncated_returns():
    # Average over the 50 steps of an episode of the discounted sum left to the limit: 10 * (1 - 0.9^k).
    truncated_average = sum(10.0 * (1.0 - 0.9**k) for k in range(1, 51)) / 50  # 8.21
    value = fitted_value_under_time_limit(truncation_bootstraps=False)
    assert value < 9.0
    assert value == pytest.approx(truncated_average, rel=0.03)


# ---- shared set-up: a tiny population and its samples ----

OBS_DIM, ACT_DIM = 3, 2
SPEC = PolicySpec(OBS_DIM, ACT_DIM, (8, 8))


def make_params(num_members: int, seed: int, spec: PolicySpec = SPEC) -> dict:
    rng = np.random.default_rng(seed)
    return {"policy": init_population_policy(spec, num_members, rng, out_gain=1.0),
            "value": init_population_value(spec, num_members, rng)}


def member_params(stacked, member: int):
    return jax.tree_util.tree_map(lambda leaf: leaf[member], stacked)


def numpy_mlp(net: dict, x: np.ndarray) -> np.ndarray:
    """One member's tanh MLP (unstacked leaves) in float64 numpy."""
    for layer, (weight, bias) in enumerate(zip(net["weights"], net["biases"])):
        x = x @ np.asarray(weight, np.float64) + np.asarray(bias, np.float64)
        if layer != len(net["weights"]) - 1:
            x = np.tanh(x)
    return x


def member_samples(params: dict, member: int, num_samples: int, seed: int, *, off_policy: float = 0.3,
                   zero_advantages: bool = False, return_scale: float = 1.0) -> dict:
    """One member's rollout samples (numpy), acted by a behaviour policy ``off_policy`` away from its own."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(num_samples, OBS_DIM)).astype(np.float32)
    policy = member_params(params["policy"], member)
    mean = numpy_mlp(policy["net"], obs) + off_policy * rng.normal(size=(num_samples, ACT_DIM))
    log_std = policy["log_std"] + off_policy * rng.normal(size=(num_samples, ACT_DIM))
    actions = mean + np.exp(log_std) * rng.normal(size=mean.shape)
    log_probs = (-0.5 * ((actions - mean) / np.exp(log_std)) ** 2 - log_std - LOG_SQRT_2PI).sum(-1)
    advantages = np.zeros(num_samples) if zero_advantages else rng.normal(size=num_samples)
    samples = {"obs": obs, "actions": actions, "log_probs": log_probs,
               "advantages": advantages, "returns": return_scale * rng.normal(size=num_samples),
               "values": 0.5 * rng.normal(size=num_samples), "mean": mean, "log_std": log_std}
    samples = {name: np.asarray(value, np.float32) for name, value in samples.items()}
    return {**samples, "member_index": np.full(num_samples, member, np.int32)}


def make_batch(parts: list[dict], interleave_seed: int | None = None) -> PPOBatch:
    """The members' samples in one batch; interleaved as a rollout stores them, each member's kept in order."""
    fields = {name: np.concatenate([part[name] for part in parts]) for name in PPOBatch._fields}
    if interleave_seed is not None:
        member_index = fields["member_index"]
        slot_members = np.random.default_rng(interleave_seed).permutation(member_index)
        order = np.empty_like(member_index)
        for member in np.unique(member_index):
            order[slot_members == member] = np.flatnonzero(member_index == member)
        fields = {name: value[order] for name, value in fields.items()}
    return PPOBatch(**fields)


def member_major_orders(member_index: np.ndarray, num_members: int, epochs: int, seed: int) -> np.ndarray:
    """Epoch orders ``[epochs, N]`` in `member_shuffles`' layout, member p's drawn from (seed, p, epoch) only."""
    rows = []
    for epoch in range(epochs):
        row = []
        for member in range(num_members):
            own = np.flatnonzero(member_index == member)
            row.append(own[np.random.default_rng([seed, member, epoch]).permutation(len(own))])
        rows.append(np.concatenate(row))
    return np.asarray(rows, np.int32)


def adam_count(state) -> np.ndarray:
    return np.asarray(optax.tree_utils.tree_get(state.opt_state, "count"))


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(tree)]


# ---- the member loss ----


def hand_case(num_padding: int = 0, garbage: bool = False):
    """Four samples of one member with chosen ratios and value offsets, then ``num_padding`` padded slots.

    ratios [1.5, 0.5, 1.1, 0.5], advantages [1, -1, 2, 1], clip 0.2: min(r A, clip(r) A) = [1.2, -0.8, 2.2, 0.5].
    With V the new values: V_old = V - [3, .5, 0, 0], R = V + [1, -.5, 1, 0]; vf_clip 1 clips sample 0's
    prediction to V_old + 1 = V - 2, so the errors are max(1, 9) = 9, .25, 1, 0.
    """
    rng = np.random.default_rng(0)
    params = member_params(make_params(1, seed=11), 0)
    params["policy"]["log_std"] = np.array([0.2, -0.4], np.float32)
    obs = rng.normal(size=(4, OBS_DIM)).astype(np.float32)
    mean = numpy_mlp(params["policy"]["net"], obs)
    log_std = np.broadcast_to(params["policy"]["log_std"].astype(np.float64), mean.shape)
    actions = mean + np.exp(log_std) * rng.normal(size=mean.shape)
    new_log_prob = (-0.5 * ((actions - mean) / np.exp(log_std)) ** 2 - log_std - LOG_SQRT_2PI).sum(-1)
    ratios = np.array([1.5, 0.5, 1.1, 0.5])
    values = numpy_mlp(params["value"]["net"], obs)[:, 0]
    old_mean, old_log_std = mean + 0.3 * rng.normal(size=mean.shape), log_std + 0.2 * rng.normal(size=mean.shape)
    columns = {"obs": obs, "actions": actions, "log_probs": new_log_prob - np.log(ratios),
               "advantages": np.array([1.0, -1.0, 2.0, 1.0]), "returns": values + np.array([1.0, -0.5, 1.0, 0.0]),
               "values": values - np.array([3.0, 0.5, 0.0, 0.0]), "mean": old_mean, "log_std": old_log_std,
               "member_index": np.zeros(4)}
    fill = 1.0 if garbage else 0.0  # garbage: huge values that would dominate any mean they reached
    pads = {"obs": 1e3, "actions": -1e3, "log_probs": -1e30, "advantages": 1e6, "returns": 1e4, "values": -1e4,
            "mean": 1e3, "log_std": 10.0, "member_index": 0.0}
    columns = {name: np.concatenate([value, np.full((num_padding, *value.shape[1:]), fill * pads[name])])
               for name, value in columns.items()}
    minibatch = PPOBatch(**{name: np.asarray(value, np.int32 if name == "member_index" else np.float32)
                            for name, value in columns.items()})
    weights = np.concatenate([np.full(4, 0.25), np.zeros(num_padding)]).astype(np.float32)
    # what the hand-worked loss needs besides the numbers in the docstring
    entropy = float((log_std[0] + 0.5 + LOG_SQRT_2PI).sum())
    kl = float((log_std - old_log_std + (np.exp(2 * old_log_std) + (old_mean - mean) ** 2)
                / (2 * np.exp(2 * log_std)) - 0.5).sum(-1).mean())
    return params, minibatch, weights, ratios, entropy, kl


@pytest.mark.parametrize("vf_clip, kl_penalty", [(1.0, True), (None, False)])
def test_member_loss_by_hand(vf_clip, kl_penalty):
    params, minibatch, weights, ratios, entropy, kl = hand_case()
    hp = PPOHyperParams(clip_coef=0.2, vf_clip=vf_clip, vf_coef=0.5, ent_coef=0.01, kl_penalty=kl_penalty)
    loss, diagnostics = ppo_member_loss(params, minibatch, weights, 2.0, spec=SPEC, terms=hp.loss_terms)
    policy_loss = -(1.2 - 0.8 + 2.2 + 0.5) / 4
    value_loss = (9.0 + 0.25 + 1.0 + 0.0) / 4 if vf_clip is not None else (1.0 + 0.25 + 1.0 + 0.0) / 4
    expected = {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy, "kl": kl,
                "clip_fraction": 0.75, "approx_kl": float(np.mean(ratios - 1 - np.log(ratios))),
                "loss": policy_loss + 0.5 * value_loss - 0.01 * entropy + (2.0 * kl if kl_penalty else 0.0)}
    assert set(diagnostics) == set(DIAGNOSTICS)
    for name, value in expected.items():
        assert float(diagnostics[name]) == pytest.approx(value, rel=1e-5, abs=1e-5), name
    assert float(loss) == pytest.approx(expected["loss"], rel=1e-5, abs=1e-5)


def test_member_loss_ignores_padded_slots():
    hp = PPOHyperParams(clip_coef=0.2, vf_clip=1.0, vf_coef=0.5, ent_coef=0.01, kl_penalty=True)

    @jax.jit
    def loss_and_grad(params, minibatch, weights):
        return jax.value_and_grad(ppo_member_loss, has_aux=True)(params, minibatch, weights, 2.0, spec=SPEC,
                                                                 terms=hp.loss_terms)

    params, plain, plain_weights, *_ = hand_case()
    (loss, diagnostics), grads = loss_and_grad(params, plain, plain_weights)
    for garbage in (False, True):
        _, padded, weights, *_ = hand_case(num_padding=3, garbage=garbage)
        (padded_loss, padded_diagnostics), padded_grads = loss_and_grad(params, padded, weights)
        np.testing.assert_allclose(float(padded_loss), float(loss), rtol=1e-6)
        for name in DIAGNOSTICS:
            np.testing.assert_allclose(float(padded_diagnostics[name]), float(diagnostics[name]), rtol=1e-6,
                                       atol=1e-7)
        for grad, padded_grad in zip(leaves(grads), leaves(padded_grads)):
            # float32 sums of 4 and of 7 terms round differently, by how much depends on the CPU's kernels (2e-7
            # on an AMD EPYC); a leak of the garbage would be of order 1
            np.testing.assert_allclose(padded_grad, grad, rtol=1e-5, atol=1e-6)
    # the garbage is large enough to show: given a tiny weight it would swamp the loss
    leaky = weights + np.array([0, 0, 0, 0, 1e-3, 1e-3, 1e-3], np.float32)
    (leaky_loss, _), _ = loss_and_grad(params, padded, leaky)
    assert not np.isfinite(float(leaky_loss)) or abs(float(leaky_loss) - float(loss)) > 1.0


# The gradient check runs in float64, in a subprocess: x64 is a process-wide switch this test process must not flip.
FINITE_DIFFERENCE_SCRIPT = r"""
import json
import jax
import jax.flatten_util
import numpy as np
jax.config.update("jax_enable_x64", True)
from rap.nets import PolicySpec, gaussian_log_prob, init_population_policy, init_population_value, member_distribution
from rap.nets import member_value
from rap.ppo import PPOBatch, PPOHyperParams, ppo_member_loss

results = []
CASES = [("state_independent", None, 0.0, False), ("network", 0.3, 0.01, True), ("state_independent", 0.3, 0.01, True)]
for case, (log_std_mode, vf_clip, ent_coef, kl_penalty) in enumerate(CASES):
    rng = np.random.default_rng(case)
    spec = PolicySpec(3, 2, (8, 5), "tanh", log_std_mode, -0.3)
    take = lambda tree: jax.tree_util.tree_map(lambda leaf: np.asarray(leaf[0], np.float64), tree)
    params = {"policy": take(init_population_policy(spec, 1, rng, out_gain=1.0)),
              "value": take(init_population_value(spec, 1, rng))}
    real, slots = 6, 8
    obs = rng.normal(size=(slots, 3))
    mean, log_std = (np.asarray(x) for x in member_distribution(spec, params["policy"], obs))
    old_mean, old_log_std = mean + 0.3 * rng.normal(size=mean.shape), log_std + 0.2 * rng.normal(size=mean.shape)
    actions = old_mean + np.exp(old_log_std) * rng.normal(size=mean.shape)
    values = np.asarray(member_value(spec, params["value"], obs))
    minibatch = PPOBatch(obs=obs, actions=actions,
                         log_probs=np.asarray(gaussian_log_prob(mean, log_std, actions)) + 0.5 * rng.normal(size=slots),
                         advantages=rng.normal(size=slots), returns=rng.normal(size=slots),
                         values=values + 0.5 * rng.normal(size=slots), mean=old_mean, log_std=old_log_std,
                         member_index=np.zeros(slots, np.int32))
    weights = np.where(np.arange(slots) < real, 1.0 / real, 0.0)
    terms = PPOHyperParams(clip_coef=0.2, vf_clip=vf_clip, vf_coef=0.5, ent_coef=ent_coef,
                           kl_penalty=kl_penalty).loss_terms
    loss = lambda p: ppo_member_loss(p, minibatch, weights, 0.7, spec=spec, terms=terms)[0]
    flat, unravel = jax.flatten_util.ravel_pytree(params)
    assert flat.dtype == np.float64
    grad = np.asarray(jax.flatten_util.ravel_pytree(jax.grad(loss)(params))[0])
    coordinates = rng.choice(flat.size, size=25, replace=False)
    step = 1e-6
    finite = []
    for i in coordinates:
        e = np.zeros(flat.size)
        e[i] = step
        finite.append((float(loss(unravel(flat + e))) - float(loss(unravel(flat - e)))) / (2 * step))
    clip_fraction = float(ppo_member_loss(params, minibatch, weights, 0.7, spec=spec, terms=terms)[1]["clip_fraction"])
    results.append({"grad": grad[coordinates].tolist(), "finite": finite, "clip_fraction": clip_fraction})
print(json.dumps(results))
"""


def test_member_loss_gradient_equals_finite_differences_in_float64():
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    completed = subprocess.run([sys.executable, "-c", FINITE_DIFFERENCE_SCRIPT], capture_output=True, text=True,
                               env=env, timeout=300, check=False)
    assert completed.returncode == 0, completed.stderr
    for case in json.loads(completed.stdout.strip().splitlines()[-1]):
        np.testing.assert_allclose(case["grad"], case["finite"], rtol=1e-6, atol=1e-9)
        assert np.abs(case["grad"]).max() > 1e-3
        assert 0 < case["clip_fraction"] < 1  # both branches of the clipped surrogate were exercised


# ---- the update against plain per-member Adam written out ----


def jnp_mlp(net: dict, x):
    for layer, (weight, bias) in enumerate(zip(net["weights"], net["biases"])):
        x = x @ weight + bias
        if layer != len(net["weights"]) - 1:
            x = jnp.tanh(x)
    return x


def plain_loss(params: dict, data: dict, kl_coef: float, hp: PPOHyperParams):
    """One member's PPO loss, plain means over its samples, written from the formulas (no rap loss or Gaussian)."""
    mean = jnp_mlp(params["policy"]["net"], data["obs"])
    log_std = params["policy"]["log_std"]
    log_prob = (-0.5 * ((data["actions"] - mean) / jnp.exp(log_std)) ** 2 - log_std - LOG_SQRT_2PI).sum(-1)
    ratio = jnp.exp(log_prob - data["log_probs"])
    advantages = data["advantages"]
    clipped_ratio = jnp.clip(ratio, 1 - hp.clip_coef, 1 + hp.clip_coef)
    policy_loss = -jnp.minimum(ratio * advantages, clipped_ratio * advantages).mean()
    values = jnp_mlp(params["value"]["net"], data["obs"])[:, 0]
    value_error = (values - data["returns"]) ** 2
    if hp.vf_clip is not None:
        clipped = data["values"] + jnp.clip(values - data["values"], -hp.vf_clip, hp.vf_clip)
        value_error = jnp.maximum(value_error, (clipped - data["returns"]) ** 2)
    value_loss = value_error.mean()
    entropy = (log_std + 0.5 + LOG_SQRT_2PI).sum()
    old_log_std = data["log_std"]
    kl = (log_std - old_log_std + (jnp.exp(2 * old_log_std) + (data["mean"] - mean) ** 2)
          / (2 * jnp.exp(2 * log_std)) - 0.5).sum(-1).mean()
    loss = policy_loss + hp.vf_coef * value_loss - hp.ent_coef * entropy + (kl_coef * kl if hp.kl_penalty else 0.0)
    aux = {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy, "kl": kl,
           "clip_fraction": (jnp.abs(ratio - 1) > hp.clip_coef).mean(),
           "approx_kl": (ratio - 1 - jnp.log(ratio)).mean()}
    return loss, aux


plain_value_and_grad = jax.jit(jax.value_and_grad(plain_loss, has_aux=True), static_argnums=3)


def reference_update(params: dict, batch: PPOBatch, orders: np.ndarray, learning_rate: float, hp: PPOHyperParams,
                     kl_coef: np.ndarray):
    """The update as P separate learners: member p standardises its advantages, then each epoch splits its part of
    the order with np.array_split into ceil(n_p / M) minibatches, each one step of jax.grad of `plain_loss`,
    global-norm clipping and Adam (optax's defaults b1 0.9, b2 0.999), written out in float64 numpy."""
    member_index = np.asarray(batch.member_index)
    data = {name: np.asarray(getattr(batch, name)) for name in PPOBatch._fields if name != "member_index"}
    members, diagnostics = [], {name: [] for name in (*DIAGNOSTICS, "grad_norm")}
    for member in range(len(kl_coef)):
        rows = member_index == member
        member_data = dict(data)
        own = data["advantages"][rows]
        member_data["advantages"] = (data["advantages"] - own.mean()) / max(own.std(), 1e-4)
        flat, unravel = ravel_pytree(member_params(params, member))
        theta = np.asarray(flat, np.float64)
        first, second, step = np.zeros_like(theta), np.zeros_like(theta), 0
        totals, norms = {name: 0.0 for name in DIAGNOSTICS}, []
        for epoch in range(hp.epochs):
            own_order = [i for i in orders[epoch] if member_index[i] == member]
            for part in np.array_split(own_order, math.ceil(len(own_order) / hp.minibatch_size)) if own_order else []:
                (_, aux), grad = plain_value_and_grad(unravel(theta.astype(np.float32)),
                                                      {k: v[part] for k, v in member_data.items()}, kl_coef[member], hp)
                grad = np.asarray(ravel_pytree(grad)[0], np.float64)
                norm = np.sqrt((grad**2).sum())
                norms.append(norm)
                if hp.max_grad_norm is not None and norm > hp.max_grad_norm:
                    grad = grad / norm * hp.max_grad_norm
                step += 1
                first = 0.9 * first + 0.1 * grad
                second = 0.999 * second + 0.001 * grad**2
                theta = theta - learning_rate * (first / (1 - 0.9**step)) / (
                    np.sqrt(second / (1 - 0.999**step)) + hp.adam_eps)
                for name in DIAGNOSTICS:
                    totals[name] += float(aux[name]) * len(part)
        members.append(unravel(theta.astype(np.float32)))
        for name in DIAGNOSTICS:
            diagnostics[name].append(totals[name] / (hp.epochs * rows.sum()))
        diagnostics["grad_norm"].append(np.mean(norms))
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *members)
    return stacked, {name: np.array(values) for name, values in diagnostics.items()}


# one epoch, minibatches of 6, Adam's eps large so that a step's size depends on the gradient's (clipping shows)
ONE_EPOCH = dict(epochs=1, minibatch_size=6, clip_coef=0.2, vf_clip=1.0, vf_coef=0.5, ent_coef=0.01,
                 kl_penalty=True, adam_eps=0.1)
CLIPPED_HP = PPOHyperParams(**ONE_EPOCH, max_grad_norm=2.5)
UNCLIPPED_HP = PPOHyperParams(**ONE_EPOCH, max_grad_norm=None)
SINGLE_SAMPLE_HP = dataclasses.replace(CLIPPED_HP, minibatch_size=1)  # the smallest minibatch the update takes
REFERENCE_LR = 0.05


def reference_case(counts, member_0_return_scale: float = 1.0):
    params = make_params(2, seed=3)
    parts = [member_samples(params, 0, counts[0], seed=30, return_scale=member_0_return_scale),
             member_samples(params, 1, counts[1], seed=31)]
    batch = make_batch(parts, interleave_seed=4)
    return params, batch, member_major_orders(np.asarray(batch.member_index), 2, 1, seed=5)


@pytest.mark.parametrize("hp, counts, member_0_return_scale", [
    (UNCLIPPED_HP, (6, 5), 1.0),  # one minibatch per member: one plain Adam step
    (CLIPPED_HP, (6, 5), 30.0),  # one step, member 0's huge value gradient clipped, member 1's not
    (CLIPPED_HP, (8, 3), 30.0),  # member 0: two (clipped) minibatches of 4 (array_split, not 6 + 2); member 1: one
    # minibatches of one sample: member 0 takes three steps, member 1 one on its lone sample, whose advantage
    # standardised over its own samples is 0 (centred on itself, std 0 floored at 1e-4)
    (SINGLE_SAMPLE_HP, (3, 1), 1.0),
], ids=["one-step", "one-step-clipped", "uneven-minibatches", "one-sample-minibatches"])
def test_update_equals_plain_per_member_adam_steps(hp, counts, member_0_return_scale):
    params, batch, orders = reference_case(counts, member_0_return_scale)
    kl_coef = np.array([0.2, 0.5], np.float32)
    state = init_ppo_state(params, hp)._replace(kl_coef=jnp.asarray(kl_coef))
    new_state, diagnostics = ppo_update_with_orders(state, batch, orders, REFERENCE_LR, spec=SPEC, hp=hp)
    expected_params, expected = reference_update(params, batch, orders, REFERENCE_LR, hp, kl_coef)

    for (path, new), reference in zip(jax.tree_util.tree_leaves_with_path(new_state.params), leaves(expected_params)):
        np.testing.assert_allclose(np.asarray(new), reference, atol=2e-6, rtol=1e-5, err_msg=jax.tree_util.keystr(path))
    moved = max(np.abs(new - old).max() for new, old in zip(leaves(expected_params), leaves(params)))
    assert moved > 1e-3  # the comparison is of real steps, not of parameters left in place
    assert set(diagnostics) == {*DIAGNOSTICS, "grad_norm"}
    for name, value in expected.items():
        np.testing.assert_allclose(np.asarray(diagnostics[name]), value, rtol=1e-5, atol=1e-6, err_msg=name)
    np.testing.assert_array_equal(adam_count(new_state), [math.ceil(count / hp.minibatch_size) for count in counts])
    if member_0_return_scale != 1.0:
        assert diagnostics["grad_norm"][0] > hp.max_grad_norm > diagnostics["grad_norm"][1]
    # with the penalty, each member's coefficient is adapted from its own KL (the rule is tested by hand below)
    np.testing.assert_allclose(np.asarray(new_state.kl_coef), update_kl_coef(kl_coef, expected["kl"], hp.kl_target))
    assert not np.array_equal(np.asarray(new_state.kl_coef), kl_coef)


def test_per_member_clipping_does_not_shrink_another_members_step():
    # member 0's gradient is clipped hard (a global clip over the population would shrink member 1's step too)
    results = []
    for scale in (1.0, 30.0):
        params, batch, orders = reference_case((6, 5), member_0_return_scale=scale)
        state = init_ppo_state(params, CLIPPED_HP)
        results.append(ppo_update_with_orders(state, batch, orders, REFERENCE_LR, spec=SPEC, hp=CLIPPED_HP))
    (calm, calm_diagnostics), (wild, wild_diagnostics) = results
    assert wild_diagnostics["grad_norm"][0] > 10 * CLIPPED_HP.max_grad_norm
    assert wild_diagnostics["grad_norm"][1] < CLIPPED_HP.max_grad_norm
    for calm_leaf, wild_leaf in zip(leaves(calm.params), leaves(wild.params)):
        np.testing.assert_array_equal(wild_leaf[1], calm_leaf[1])
        assert not np.array_equal(wild_leaf[0], calm_leaf[0])


# ---- members stay independent ----

MAIN_HP = PPOHyperParams(epochs=3, minibatch_size=6, clip_coef=0.2, vf_clip=100.0, vf_coef=0.5, ent_coef=0.0,
                         kl_penalty=True, max_grad_norm=0.5)
MAIN_KL_COEF = np.array([0.2, 0.2, 0.0], np.float32)  # member 2: no KL term (with zero advantages, no signal)


def independence_batch(other_counts, other_seed: int) -> tuple[dict, PPOBatch]:
    """Member 0: 30 fixed samples; member 1: ``other_counts[0]`` samples drawn from ``other_seed``; member 2:
    ``other_counts[1]`` samples with zero advantages; interleaved differently for each ``other_seed``."""
    params = make_params(3, seed=0)
    parts = [member_samples(params, 0, 30, seed=1),
             member_samples(params, 1, other_counts[0], seed=other_seed),
             member_samples(params, 2, other_counts[1], seed=other_seed + 1, zero_advantages=True)]
    return params, make_batch(parts, interleave_seed=other_seed)


def run_main_update(other_counts, other_seed: int):
    params, batch = independence_batch(other_counts, other_seed)
    state = init_ppo_state(params, MAIN_HP)._replace(kl_coef=jnp.asarray(MAIN_KL_COEF))
    new_state, diagnostics = ppo_update(state, batch, jax.random.PRNGKey(7), 1e-2, spec=SPEC, hp=MAIN_HP)
    return params, new_state, diagnostics


def assert_member_identical(first_state, second_state, member: int) -> None:
    for first, second in zip(leaves(first_state), leaves(second_state)):  # params, Adam moments and count, kl_coef
        np.testing.assert_array_equal(first[member], second[member])


def test_update_keeps_members_independent():
    # the same N = 67 split differently between members 1 and 2, with other data: member 0 is bit-identical
    initial, first, first_diagnostics = run_main_update((20, 17), other_seed=100)
    _, second, second_diagnostics = run_main_update((27, 10), other_seed=200)
    assert_member_identical(first, second, member=0)
    for name in first_diagnostics:
        assert first_diagnostics[name][0] == second_diagnostics[name][0], name
    for first_leaf, second_leaf, initial_leaf in zip(leaves(first.params), leaves(second.params), leaves(initial)):
        assert not np.array_equal(first_leaf[1], second_leaf[1])  # member 1 saw other data
        assert not np.array_equal(first_leaf[0], initial_leaf[0])  # member 0 trained
    np.testing.assert_array_equal(adam_count(first), [3 * 5, 3 * 4, 3 * 3])

    # member 2 had zero advantages, no entropy bonus and no KL weight: its policy never moves, its value trains
    for trained, untrained in zip(leaves(first.params["policy"]), leaves(initial["policy"])):
        np.testing.assert_array_equal(trained[2], untrained[2])
    assert not np.array_equal(np.asarray(first.params["value"]["net"]["weights"][0][2]),
                              initial["value"]["net"]["weights"][0][2])
    assert all(np.isfinite(np.asarray(value)).all() for value in first_diagnostics.values())
    assert first_diagnostics["kl"][0] > 0.0


def test_update_member_is_unaffected_by_the_other_members_counts():
    # as test_update_keeps_members_independent, but the others' counts change N: member 0 should not notice
    _, first, _ = run_main_update((20, 17), other_seed=100)  # N = 67
    _, second, _ = run_main_update((33, 9), other_seed=200)  # N = 72
    assert_member_identical(first, second, member=0)


def test_update_with_orders_member_is_unaffected_by_the_other_members_counts():
    # The same, with member 0's relative order fixed by hand: what the update does apart from the shuffle.
    states = []
    for other_counts, other_seed in [((20, 17), 100), ((7, 13), 200)]:  # N = 67 and 50
        params, batch = independence_batch(other_counts, other_seed)
        orders = member_major_orders(np.asarray(batch.member_index), 3, MAIN_HP.epochs, seed=9)
        state = init_ppo_state(params, MAIN_HP)._replace(kl_coef=jnp.asarray(MAIN_KL_COEF))
        states.append(ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=MAIN_HP)[0])
    assert_member_identical(*states, member=0)


def test_member_with_fewer_minibatches_trains_as_its_own_learner():
    # Member 0 has one minibatch an epoch, member 1 two: member 0 must sit out step 2 (no Adam step, no count),
    # and end exactly where a learner trained on its samples alone ends, given the same shuffle.
    params = make_params(2, seed=8)
    member_0, member_1 = member_samples(params, 0, 5, seed=20), member_samples(params, 1, 12, seed=21)
    batch = make_batch([member_0, member_1], interleave_seed=22)
    member_index = np.asarray(batch.member_index)
    orders = member_major_orders(member_index, 2, MAIN_HP.epochs, seed=23)
    own = np.flatnonzero(member_index == 0)  # the lone learner's batch: member 0's samples in batch order
    alone_batch = PPOBatch(*(np.asarray(field)[own] for field in batch))
    alone_orders = np.searchsorted(own, orders[:, :len(own)]).astype(np.int32)  # member 0's part, as own indices
    assert np.array_equal(own[alone_orders], orders[:, :len(own)])

    state = init_ppo_state(params, MAIN_HP, initial_kl_coef=0.2)
    alone_state = init_ppo_state(jax.tree_util.tree_map(lambda leaf: leaf[:1], params), MAIN_HP, initial_kl_coef=0.2)
    new_state, diagnostics = ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=MAIN_HP)
    alone, alone_diagnostics = ppo_update_with_orders(alone_state, alone_batch, alone_orders, 1e-2, spec=SPEC,
                                                      hp=MAIN_HP)

    np.testing.assert_array_equal(adam_count(new_state), [3, 6])
    for leaf, alone_leaf in zip(leaves(new_state), leaves(alone)):
        np.testing.assert_allclose(leaf[:1], alone_leaf, atol=1e-7, rtol=1e-6)  # P=2 vs P=1 kernels: rounding
    for name in diagnostics:
        np.testing.assert_allclose(diagnostics[name][:1], alone_diagnostics[name], atol=1e-7, rtol=1e-6)
    assert not np.allclose(np.asarray(new_state.params["value"]["net"]["weights"][0][0]),
                           params["value"]["net"]["weights"][0][0])


def packed_case():
    """Five members with 0, 3, 14, 9 and 26 samples, minibatches of 4: K_p = 0, 1, 4, 3, 7 (15 in all)."""
    counts = (0, 3, 14, 9, 26)
    hp = dataclasses.replace(MAIN_HP, epochs=2, minibatch_size=4)
    params = make_params(len(counts), seed=12)
    batch = make_batch([member_samples(params, member, count, seed=50 + member)
                        for member, count in enumerate(counts) if count], interleave_seed=51)
    orders = member_major_orders(np.asarray(batch.member_index), len(counts), hp.epochs, seed=52)
    state = init_ppo_state(params, hp, initial_kl_coef=0.2)
    return params, batch, orders, state, hp, counts


@pytest.mark.parametrize("num_rows", [1, 2, 3, 4])
def test_packed_rows_train_each_member_as_the_lockstep_layout_does(num_rows):
    # R = 5 is the lockstep layout (step j: every member's minibatch j, 7 steps of 5 rows); R = 2 packs the 15
    # minibatches onto 2 rows of max(7, ceil(15 / 2)) = 8 steps (row 0: members 1, 2, 3; row 1: member 4); R = 3
    # and 4 onto rows of 7 steps, members 3 and 4 wrapping from one row to the next (their first minibatch at
    # step 0 of the row below); R = 1 runs them one after another. Each member must take the same steps in the
    # same order.
    params, batch, orders, state, hp, counts = packed_case()
    lockstep, lockstep_diagnostics = ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=hp,
                                                            num_rows=len(counts))
    packed, diagnostics = ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=hp, num_rows=num_rows)
    np.testing.assert_array_equal(adam_count(packed), [hp.epochs * math.ceil(count / 4) for count in counts])
    for (path, leaf), lockstep_leaf in zip(jax.tree_util.tree_leaves_with_path(packed), leaves(lockstep)):
        np.testing.assert_allclose(np.asarray(leaf), lockstep_leaf, rtol=1e-5, atol=1e-7,
                                   err_msg=jax.tree_util.keystr(path))
    for name in diagnostics:
        np.testing.assert_allclose(diagnostics[name], lockstep_diagnostics[name], rtol=1e-5, atol=1e-7, err_msg=name)
    for new, old in zip(leaves(packed.params), leaves(params)):
        np.testing.assert_array_equal(new[0], old[0])  # member 0 has no samples: untouched, wherever rows fall


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # member 0: no steps, mean of none
@pytest.mark.parametrize("num_rows", [5, 3, 1], ids=["lockstep", "wrapped", "one-row"])
def test_packed_rows_equal_plain_per_member_adam_steps(num_rows):
    # the packed layout against the numpy reference itself (each member a separate learner). R = 5 = P is the
    # lockstep layout, row p member p at every step with no gather or scatter of weights. R = 3, the default
    # for P = 5: rows of max(7, ceil(15 / 3)) = 7 steps, K = 0, 1, 4, 3, 7 laid end to end (slots 0 | 1-4 | 5-7 |
    # 8-14), so member 3 runs its minibatch 0 at row 1, step 0 and its 1 and 2 at row 0, steps 5-6, and member 4
    # its 0 at row 2, step 0 and its 1-6 at row 1, steps 1-6. R = 1: one member a step, 15 steps.
    params, batch, orders, state, hp, counts = packed_case()
    assert rows_per_step(len(counts)) == 3
    kl_coef = np.full(len(counts), 0.2, np.float32)
    packed, diagnostics = ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=hp, num_rows=num_rows)
    expected_params, expected = reference_update(params, batch, orders, 1e-2, hp, kl_coef)
    for (path, leaf), reference in zip(jax.tree_util.tree_leaves_with_path(packed.params), leaves(expected_params)):
        np.testing.assert_allclose(np.asarray(leaf)[1:], reference[1:], atol=2e-6, rtol=1e-5,
                                   err_msg=jax.tree_util.keystr(path))
    for name in ("policy_loss", "value_loss", "grad_norm"):
        np.testing.assert_allclose(np.asarray(diagnostics[name])[1:], expected[name][1:], rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(adam_count(packed), [hp.epochs * math.ceil(count / 4) for count in counts])
    for new_leaf, old_leaf in zip(leaves(packed.params), leaves(params)):
        np.testing.assert_array_equal(new_leaf[0], old_leaf[0])  # member 0 has no samples: untouched



def test_flat_member_weights_round_trip_through_the_optimizer_state():
    # the population's update carries each member's weights and Adam moments as one flat row [P, W]; row p must
    # be member p's leaves end to end, and both conversions must give back the trees exactly
    from rap.ppo.update import _flat_like, _flat_members, _unflat_like
    params = make_params(3, seed=30)
    state = init_ppo_state(params, MAIN_HP)
    state = state._replace(opt_state=jax.tree_util.tree_map(lambda leaf: leaf + 1, state.opt_state))  # not zeros
    flat, unravel = _flat_members(params)
    member_1 = np.concatenate([leaf[1].ravel() for leaf in leaves(params)])
    assert flat.shape == (3, member_1.size)
    np.testing.assert_array_equal(np.asarray(flat[1]), member_1)
    for back, leaf in zip(leaves(jax.vmap(unravel)(flat)), leaves(params)):
        np.testing.assert_array_equal(back, leaf)
    flat_opt_state = _flat_like(state.opt_state, params)
    assert any(np.shape(leaf) == (3, member_1.size) for leaf in leaves(flat_opt_state))  # Adam's moments, flat
    restored = _unflat_like(flat_opt_state, state.opt_state, params, unravel)
    assert jax.tree_util.tree_structure(restored) == jax.tree_util.tree_structure(state.opt_state)
    for back, leaf in zip(leaves(restored), leaves(state.opt_state)):
        np.testing.assert_array_equal(back, leaf)


def test_rows_per_step_is_half_the_members_and_at_least_two():
    assert [rows_per_step(members) for members in (1, 2, 3, 4, 5, 11)] == [1, 2, 2, 2, 3, 6]
    params, batch, orders, state, hp, _ = packed_case()
    with pytest.raises(ValueError, match="num_rows must be in"):
        ppo_update_with_orders(state, batch, orders, 1e-2, spec=SPEC, hp=hp, num_rows=6)


# ---- shuffles and the minibatch split ----


def relative_order(orders: np.ndarray, member_index: np.ndarray, member: int) -> np.ndarray:
    """Each epoch's order of ``member``'s samples as ranks among its own samples (0 = its first in the batch)."""
    rank = np.cumsum(member_index == member) - 1
    return np.array([rank[row[member_index[row] == member]] for row in orders])


def shuffles(member_index, epochs: int = 3, seed: int = 0) -> np.ndarray:
    return np.asarray(member_shuffles(jax.random.PRNGKey(seed), jnp.asarray(member_index, jnp.int32),
                                      num_members=4, epochs=epochs))


def test_member_shuffles_are_member_major_permutations():
    member_index = np.random.default_rng(0).choice([0, 1, 3], size=50, p=[0.2, 0.5, 0.3])  # member 2: none
    orders = shuffles(member_index)
    assert orders.shape == (3, 50) and orders.dtype == np.int32
    for row in orders:
        np.testing.assert_array_equal(np.sort(row), np.arange(50))
        assert np.all(np.diff(member_index[row]) >= 0)  # member 0's samples first, then member 1's, ...
    assert not np.array_equal(orders[0], orders[1])  # each epoch reshuffles
    assert not np.array_equal(shuffles(member_index, seed=1), orders)  # the key matters
    assert not np.array_equal(relative_order(orders, member_index, 1)[0], np.arange((member_index == 1).sum()))
    # each member has its own stream: two members with as many samples are shuffled differently
    twins = np.array([0, 1] * 12)
    twin_orders = shuffles(twins)
    assert not np.array_equal(relative_order(twin_orders, twins, 0), relative_order(twin_orders, twins, 1))


def test_member_shuffles_take_a_typed_key_as_its_raw_words():
    # jax.random.key(s) (typed) and jax.random.PRNGKey(s) (raw uint32[2]) hold the same words: the same orders
    member_index = np.random.default_rng(2).choice([0, 1, 3], size=30)
    for seed in (0, 7):
        typed = member_shuffles(jax.random.key(seed), member_index, num_members=4, epochs=2)
        np.testing.assert_array_equal(typed, shuffles(member_index, epochs=2, seed=seed))


def test_member_shuffles_relative_order_ignores_how_the_others_split_a_batch():
    # member 0: 10 samples in both batches; members 1 and 3 split the other 25 differently, N = 35 both times
    first = np.array([0] * 10 + [1] * 20 + [3] * 5)
    second = np.random.default_rng(1).permutation(np.array([1] * 7 + [0] * 10 + [3] * 18))
    np.testing.assert_array_equal(relative_order(shuffles(first), first, 0),
                                  relative_order(shuffles(second), second, 0))


def test_member_shuffles_relative_order_ignores_the_other_members_counts():
    first = np.array([0] * 10 + [1] * 20 + [3] * 5)  # N = 35
    second = np.array([0] * 10 + [1] * 7 + [3] * 5)  # N = 22
    np.testing.assert_array_equal(relative_order(shuffles(first), first, 0),
                                  relative_order(shuffles(second), second, 0))


def test_each_member_takes_ceil_n_over_m_steps_per_epoch():
    counts = [0, 5, 64, 65, 130]
    hp = PPOHyperParams(epochs=2, minibatch_size=64, max_grad_norm=0.5)
    params = make_params(5, seed=4)
    batch = make_batch([member_samples(params, member, count, seed=40 + member)
                        for member, count in enumerate(counts) if count], interleave_seed=41)
    state = init_ppo_state(params, hp)
    new_state, diagnostics = ppo_update(state, batch, jax.random.PRNGKey(0), 1e-3, spec=SPEC, hp=hp)
    np.testing.assert_array_equal(adam_count(new_state), [2 * math.ceil(count / 64) for count in counts])  # 0 2 2 4 6
    for name, value in diagnostics.items():
        assert np.isnan(value[0]) and np.isfinite(value[1:]).all(), name
    for new, old in zip(leaves(new_state.params), leaves(params)):
        np.testing.assert_array_equal(new[0], old[0])  # no samples, no step
        assert all(not np.array_equal(new[member], old[member]) for member in (1, 2, 3, 4))


# ---- KL control, hyperparameters, compilation ----


def test_kl_coefficient_rule_per_member():
    kl_coef = jnp.array([0.2, 0.2, 0.2, 0.2, 0.2])
    kl = jnp.array([0.03, 0.004, 0.01, float("nan"), 0.0201])  # target 0.01: grow, halve, keep, keep (NaN), grow
    np.testing.assert_allclose(np.asarray(update_kl_coef(kl_coef, kl, 0.01)), [0.3, 0.1, 0.2, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(update_kl_coef(kl_coef, jnp.array([0.02, 0.005, 0.0049, 0.019, 1.0]), 0.01)),
                               [0.2, 0.2, 0.1, 0.2, 0.3], rtol=1e-6)  # the thresholds are strict
    with pytest.raises(ValueError, match="same shape"):
        update_kl_coef(kl_coef, kl[:3], 0.01)


def test_update_adapts_the_kl_coefficients_with_the_penalty():
    # small steps: member 0's behaviour policy is far from it (KL above 2 * target), member 1's is its own and it
    # has nothing to learn (KL ~ 0, below target / 2), member 2 has no samples (KL NaN)
    params = make_params(3, seed=0)
    batch = make_batch([member_samples(params, 0, 40, seed=1, off_policy=0.3),
                        member_samples(params, 1, 27, seed=2, off_policy=0.0, zero_advantages=True)])
    state = init_ppo_state(params, MAIN_HP, initial_kl_coef=0.2)
    new_state, diagnostics = ppo_update(state, batch, jax.random.PRNGKey(0), 1e-4, spec=SPEC, hp=MAIN_HP)
    kl = np.asarray(diagnostics["kl"])
    assert kl[0] > 2 * MAIN_HP.kl_target and kl[1] < 0.5 * MAIN_HP.kl_target and np.isnan(kl[2])
    np.testing.assert_allclose(np.asarray(new_state.kl_coef), [0.3, 0.1, 0.2], rtol=1e-6)
    # without the penalty the coefficients are left alone
    no_penalty = dataclasses.replace(MAIN_HP, kl_penalty=False)
    unchanged, _ = ppo_update(init_ppo_state(params, no_penalty, 0.2), batch, jax.random.PRNGKey(0), 1e-4, spec=SPEC,
                              hp=no_penalty)
    np.testing.assert_array_equal(np.asarray(unchanged.kl_coef), np.float32(0.2))


@pytest.mark.parametrize("bad", [dict(epochs=0), dict(minibatch_size=0), dict(clip_coef=-0.1), dict(clip_coef=0.0),
                                 dict(vf_clip=0.0), dict(max_grad_norm=-1.0), dict(max_grad_norm=0.0),
                                 dict(adam_eps=0.0)])
def test_hyperparameters_reject_bad_values(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        PPOHyperParams(**bad)


def test_hyperparameters_accept_the_smallest_good_values():
    # one epoch of one-sample minibatches is a valid update (the update's test with them is
    # test_update_equals_plain_per_member_adam_steps[one-sample-minibatches]); the bounds on floats are strict
    hp = PPOHyperParams(epochs=1, minibatch_size=1, clip_coef=1e-6, vf_clip=1e-6, max_grad_norm=1e-6, adam_eps=1e-12)
    assert (hp.epochs, hp.minibatch_size) == (1, 1)


def test_hyperparameter_defaults_are_cleanrls_as_the_configs_defaults():
    # PPOHyperParams() is CleanRL's MuJoCo PPO (ppo_continuous_action.py: 10 epochs, minibatch 64, clip 0.2, value
    # coefficient 0.5, no entropy bonus, gradient norm 0.5, Adam eps 1e-5, advantages standardised) but for value
    # clipping (none; the fast preset sets CleanRL's 0.2), with no KL penalty (its target RLlib's 0.01 for when one
    # is switched on): the same update as PPOConfig()'s, and as the fast preset's with its value clip
    from rap.train.config import PPOConfig, make_config

    assert dataclasses.astuple(PPOHyperParams()) == (10, 64, 0.2, None, 0.5, 0.0, False, 0.01, 0.5, 1e-5, True)
    assert PPOConfig().hyperparams == PPOHyperParams()
    fast = make_config("hopper", preset="fast")
    assert fast.agent.hyperparams == fast.adversary.hyperparams == dataclasses.replace(PPOHyperParams(), vf_clip=0.2)


def test_a_fresh_state_is_the_given_weights_with_zero_moments_and_no_kl_weight():
    params = make_params(3, seed=0)
    state = init_ppo_state(params, MAIN_HP)
    for leaf, given in zip(leaves(state.params), leaves(params)):
        np.testing.assert_array_equal(leaf, given)
    np.testing.assert_array_equal(adam_count(state), [0, 0, 0])
    for moment in ("mu", "nu"):
        assert all(not leaf.any() for leaf in leaves(optax.tree_utils.tree_get(state.opt_state, moment)))
    # no initial coefficient given: the KL term has weight 0 (the learner passes its config's, 0 without one)
    assert state.kl_coef.shape == (3,) and state.kl_coef.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(state.kl_coef), 0.0)
    np.testing.assert_array_equal(np.asarray(init_ppo_state(params, MAIN_HP, 0.2).kl_coef), np.float32(0.2))


def test_no_recompilation_across_member_splits():
    # one adversary is drawn per episode, so every iteration splits the same N differently between members
    sizes = []
    for other_counts, other_seed in [((20, 17), 100), ((27, 10), 200), ((37, 0), 300)]:  # N = 67 each time
        params, batch = independence_batch(other_counts, other_seed)
        state = init_ppo_state(params, MAIN_HP)
        jax.block_until_ready(ppo_update(state, batch, jax.random.PRNGKey(other_seed), 1e-2, spec=SPEC, hp=MAIN_HP))
        sizes.append(ppo_update_with_orders._cache_size())
    assert sizes[0] == sizes[1] == sizes[2]
    # the probe sees compilations: another N is one more entry
    params, batch = independence_batch((7, 13), 400)
    jax.block_until_ready(ppo_update(init_ppo_state(params, MAIN_HP), batch, jax.random.PRNGKey(0), 1e-2, spec=SPEC,
                                     hp=MAIN_HP))
    assert ppo_update_with_orders._cache_size() == sizes[-1] + 1

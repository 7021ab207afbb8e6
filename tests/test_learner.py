"""`rap.train.learner` piece by piece, without a training loop: the learning-rate schedule, the values of a
rollout's observations against each member's own network, the actions `act_members` draws, the KL
coefficients' start and the checkpoint state's refusals.

Values and actions are checked against the networks evaluated in numpy from the parameters, through each
member's filter, so neither the member sort, the fixed-size chunks nor the compiled forward pass is reused."""

import numpy as np
import pytest

from rap.train.config import PPOConfig
from rap.train.learner import VALUE_CHUNK, Learner, act_members

OBS, ACT, MEMBERS = 4, 2, 3


def learner(num_members: int = MEMBERS, **config) -> Learner:
    out = Learner(num_members, OBS, ACT, PPOConfig(hidden_sizes=(8, 8), **config), seed=0)
    # filters away from the identity, each member its own, so a value through the wrong filter is wrong
    rng = np.random.default_rng(1)
    out.update_filter(rng.normal(size=(600, OBS)) * [1, 2, 3, 4] + 5, np.arange(600) % num_members)
    return out


def numpy_value(learner: Learner, member: int, raw_obs: np.ndarray) -> np.ndarray:
    """The value network, by hand: tanh hidden layers and a linear output, member `member`'s weights and filter."""
    return numpy_mlp(learner.state.params["value"]["net"], member, normalised(learner, member, raw_obs))[..., 0]


def normalised(learner: Learner, member: int, raw_obs: np.ndarray) -> np.ndarray:
    mean, inv_std = learner.normalizer.affine()
    return (raw_obs - mean[member]) * inv_std[member]


def numpy_mlp(net: dict, member: int, x: np.ndarray) -> np.ndarray:
    """{"weights": ([P, in, out], ...), "biases": ([P, out], ...)}, member `member`'s rows, in float64."""
    weights = [np.asarray(w, np.float64)[member] for w in net["weights"]]
    biases = [np.asarray(b, np.float64)[member] for b in net["biases"]]
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        x = x @ w + b
        if i < len(weights) - 1:
            x = np.tanh(x)
    return x


@pytest.mark.parametrize(("config", "fraction", "expected"), [
    ({"anneal_lr": True}, 0.25, 3e-4 * 0.75),
    ({"anneal_lr": True}, 0.0, 3e-4),
    ({"anneal_lr": False}, 0.75, 3e-4),
    ({"anneal_lr": True, "learning_rate": 1e-3}, 0.5, 5e-4),
])
def test_the_rate_is_annealed_linearly_over_the_run_or_kept(config, fraction, expected):
    subject = learner(**config)
    assert subject.set_learning_rate(fraction) == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(subject.learning_rate, np.full(MEMBERS, expected), rtol=1e-12)


def test_a_kl_adapted_rate_is_left_as_the_last_update_set_it():
    subject = learner(anneal_lr=False, lr_target_kl=0.01)
    subject.learning_rate = np.array([1e-4, 2e-4, 3e-4])  # as adapt_learning_rate left them
    assert subject.set_learning_rate(0.9) == pytest.approx(1e-4)  # member 0's
    np.testing.assert_array_equal(subject.learning_rate, [1e-4, 2e-4, 3e-4])


def test_values_are_each_rows_own_members_network_and_zero_for_no_member():
    subject = learner()
    rng = np.random.default_rng(2)
    rows = VALUE_CHUNK + 300  # more than one chunk for a member, and the members interleaved
    raw_obs = rng.normal(size=(rows, OBS)) * 3 + 5
    members = rng.integers(0, MEMBERS + 1, size=rows)  # MEMBERS: an episode without an adversary
    members[:VALUE_CHUNK + 10] = 1  # member 1 alone fills more than one chunk
    rng.shuffle(members)
    got = subject.values(raw_obs, members)
    assert got.shape == (rows,) and got.dtype == np.float32
    assert (got[members == MEMBERS] == 0).all()
    for member in range(MEMBERS):
        own = members == member
        np.testing.assert_allclose(got[own], numpy_value(subject, member, raw_obs[own]), rtol=2e-4, atol=2e-4)
    # and not another member's: the members' networks differ on these rows
    assert not np.allclose(numpy_value(subject, 0, raw_obs[:50]), numpy_value(subject, 2, raw_obs[:50]), atol=1e-3)


@pytest.mark.parametrize("num_members", [1, 2])
def test_values_with_rows_of_no_member_interleaved(num_members):
    # one learner too: a single adversary's rollout holds rows of the episodes without it (member 1, nominal_share)
    # between its own; before 22 Dec such rows shifted its values onto the wrong observations
    subject = learner(num_members=num_members)
    raw_obs = np.random.default_rng(3).normal(size=(37, OBS))
    members = np.arange(37) % (num_members + 1)
    got = subject.values(raw_obs, members)
    assert (got[members == num_members] == 0).all()
    for member in range(num_members):
        own = members == member
        np.testing.assert_allclose(got[own], numpy_value(subject, member, raw_obs[own]), rtol=2e-4, atol=2e-4)


def test_values_when_the_last_members_ran_nothing():
    subject = learner()
    raw_obs = np.random.default_rng(4).normal(size=(9, OBS))
    got = subject.values(raw_obs, np.zeros(9, np.int32))  # members 1 and 2 ran no episode this rollout
    np.testing.assert_allclose(got, numpy_value(subject, 0, raw_obs), rtol=2e-4, atol=2e-4)


def test_values_refuse_observations_and_members_of_different_lengths():
    # a row of no member would otherwise get 0 silently (the loop passes every step's rows and the final ones)
    subject = learner()
    raw_obs = np.zeros((4, OBS))
    for members in (np.zeros(3, np.int32), np.zeros(5, np.int32), np.zeros((4, 1), np.int32)):
        with pytest.raises(ValueError, match=r"^values of 4 observations need one member each"):
            subject.values(raw_obs, members)


def test_act_members_draws_mean_plus_std_times_noise_from_each_envs_own_member():
    subject = learner()
    rng = np.random.default_rng(5)
    raw_obs = (rng.normal(size=(6, OBS)) * 2 + 5).astype(np.float32)
    members = np.array([2, 0, 1, 1, 2, 0], np.int32)
    noise = rng.standard_normal((6, ACT)).astype(np.float32)
    params, mean, inv_std = subject.act_inputs()
    step = act_members(subject.spec, params, mean, inv_std, raw_obs, members, noise)
    policy = subject.state.params["policy"]
    for env, member in enumerate(members):
        x = normalised(subject, member, raw_obs[env].astype(np.float64))
        want_mean = numpy_mlp(policy["net"], member, x)
        want_log_std = np.asarray(policy["log_std"], np.float64)[member]
        want_action = want_mean + np.exp(want_log_std) * noise[env]
        want_log_prob = float(np.sum(-0.5 * ((want_action - want_mean) / np.exp(want_log_std)) ** 2 - want_log_std
                                     - 0.5 * np.log(2 * np.pi)))
        np.testing.assert_allclose(np.asarray(step.obs[env]), x, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(step.mean[env]), want_mean, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.asarray(step.log_std[env]), want_log_std, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(step.actions[env]), want_action, rtol=1e-4, atol=1e-5)
        assert float(step.log_probs[env]) == pytest.approx(want_log_prob, rel=1e-4, abs=1e-4)


def test_a_state_round_trip_restores_the_rates_and_an_older_checkpoint_keeps_its_own():
    source = learner(anneal_lr=False, lr_target_kl=0.01)
    source.learning_rate = np.array([1e-4, 2e-4, 3e-4])
    target = learner(anneal_lr=False, lr_target_kl=0.01)
    target.load_state_arrays(source.state_arrays())
    np.testing.assert_array_equal(target.learning_rate, [1e-4, 2e-4, 3e-4])
    older = {k: v for k, v in source.state_arrays().items() if k != "learning_rate"}
    fresh = learner(anneal_lr=False, lr_target_kl=0.01)
    fresh.load_state_arrays(older)
    np.testing.assert_array_equal(fresh.learning_rate, np.full(MEMBERS, 3e-4))  # the config's, as before


@pytest.mark.parametrize("damage", ["missing", "shape", "rates"])
def test_a_damaged_state_is_refused_naming_what_is_wrong(damage):
    arrays = learner().state_arrays()
    name = next(k for k in arrays if k.startswith("state"))
    if damage == "missing":
        del arrays[name]
        match = f"the checkpoint has no {name}"
    elif damage == "shape":
        arrays[name] = np.zeros((7, 7, 7))
        match = rf"the checkpoint's {name} has shape \(7, 7, 7\)"
    else:
        arrays["learning_rate"] = np.zeros(MEMBERS + 1)
        match = r"learning_rate has shape \(4,\), expected \(3,\)"
    with pytest.raises(ValueError, match=match.replace("[", r"\[").replace("]", r"\]")):
        learner().load_state_arrays(arrays)


@pytest.mark.parametrize(("kl_coef", "initial"), [(0.2, 0.2), (0.0, 0.0), (None, 0.0)])
def test_each_members_kl_coefficient_starts_at_the_configs(kl_coef, initial):
    # 0.0 is a penalty whose coefficient stays 0 (the adaptation multiplies it); None is no penalty (unused)
    subject = learner(kl_coef=kl_coef, kl_target=0.01)
    np.testing.assert_array_equal(np.asarray(subject.state.kl_coef), np.full(MEMBERS, initial, np.float32))

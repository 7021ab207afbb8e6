"""`rap.train.learner.Learner` piece by piece, without a training loop: its learning-rate schedule, the values
of a rollout's observations against each member's own network, and its checkpoint state's refusals.

The values are checked against `member_values` called one row at a time, and against the value network
evaluated in numpy from the parameters, so neither the member sort nor the fixed-size chunks are reused."""

import numpy as np
import pytest

from rap.train.config import PPOConfig
from rap.train.learner import VALUE_CHUNK, Learner

OBS, ACT, MEMBERS = 4, 2, 3


def learner(num_members: int = MEMBERS, **config) -> Learner:
    out = Learner(num_members, OBS, ACT, PPOConfig(hidden_sizes=(8, 8), **config), seed=0)
    # filters away from the identity, each member its own, so a value through the wrong filter is wrong
    rng = np.random.default_rng(1)
    out.update_filter(rng.normal(size=(600, OBS)) * [1, 2, 3, 4] + 5, np.arange(600) % num_members)
    return out


def numpy_value(learner: Learner, member: int, raw_obs: np.ndarray) -> np.ndarray:
    """The value network, by hand: tanh hidden layers and a linear output, member `member`'s weights and filter."""
    mean, inv_std = learner.normalizer.affine()
    x = (raw_obs - mean[member]) * inv_std[member]
    net = learner.state.params["value"]["net"]  # {"weights": ([P, in, out], ...), "biases": ([P, out], ...)}
    weights = [np.asarray(w, np.float64)[member] for w in net["weights"]]
    biases = [np.asarray(b, np.float64)[member] for b in net["biases"]]
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        x = x @ w + b
        if i < len(weights) - 1:
            x = np.tanh(x)
    return x[..., 0]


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


def test_values_of_a_single_learner():
    subject = learner(num_members=1)
    raw_obs = np.random.default_rng(3).normal(size=(37, OBS))
    np.testing.assert_allclose(subject.values(raw_obs, np.zeros(37, np.int32)), numpy_value(subject, 0, raw_obs),
                               rtol=2e-4, atol=2e-4)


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

"""Population networks: stacked members equal separate MLPs, stay independent, and normalise per member."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from rap.nets import (
    PopulationGaussianPolicy,
    PopulationMLP,
    PopulationValue,
    RunningMeanStd,
    gaussian_kl,
)

torch.set_num_threads(1)

NUM_MEMBERS = 4
IN_DIM = 5
OUT_DIM = 3
HIDDEN_SIZES = (8, 6)


def separate_mlps(population: PopulationMLP) -> list[nn.Sequential]:
    """One ordinary nn.Sequential per member, holding copies of that member's weights."""
    models = []
    for member in range(population.num_members):
        layers = []
        for layer, (weight, bias) in enumerate(zip(population.weights, population.biases)):
            linear = nn.Linear(weight.shape[1], weight.shape[2])
            with torch.no_grad():
                linear.weight.copy_(weight[member].T)
                linear.bias.copy_(bias[member, 0])
            layers.append(linear)
            if layer != len(population.weights) - 1:
                layers.append(nn.Tanh())
        models.append(nn.Sequential(*layers))
    return models


@pytest.mark.parametrize("init", ["orthogonal", "xavier"])
def test_stacked_forward_equals_separate_mlps(init):
    torch.manual_seed(0)
    population = PopulationMLP(NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES, init=init)
    models = separate_mlps(population)
    x = torch.randn(NUM_MEMBERS, 7, IN_DIM)
    expected = torch.stack([model(x[member]) for member, model in enumerate(models)])
    torch.testing.assert_close(population(x), expected, atol=1e-6, rtol=0)


def test_forward_members_equals_separate_mlps():
    torch.manual_seed(1)
    population = PopulationMLP(NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES)
    models = separate_mlps(population)
    x = torch.randn(11, IN_DIM)
    member_index = torch.tensor([3, 0, 0, 2, 1, 3, 3, 0, 2, 1, 0])
    expected = torch.stack([models[int(member)](row) for row, member in zip(x, member_index)])
    torch.testing.assert_close(population.forward_members(x, member_index), expected, atol=1e-6, rtol=0)


def test_members_are_initialised_independently_with_the_requested_gain():
    torch.manual_seed(2)
    population = PopulationMLP(3, 6, 6, (6,), init="orthogonal", out_gain=0.01)
    hidden, last = population.weights
    assert not torch.allclose(hidden[0], hidden[1])
    for member in range(3):
        # A square orthogonal matrix times gain g satisfies W^T W = g^2 I.
        torch.testing.assert_close(hidden[member].T @ hidden[member], 2.0 * torch.eye(6), atol=1e-5, rtol=0)
        torch.testing.assert_close(last[member].T @ last[member], 1e-4 * torch.eye(6), atol=1e-8, rtol=0)
    xavier = PopulationMLP(3, 6, 6, (6,), init="xavier")
    bound = math.sqrt(6.0 / (6 + 6))  # Glorot-uniform bound for gain 1
    assert xavier.weights[0].abs().max() <= bound
    assert all(bias.abs().max() == 0 for bias in xavier.biases)


@pytest.mark.parametrize("layout", ["stacked", "indexed"])
def test_loss_on_one_member_leaves_the_others_untouched(layout):
    torch.manual_seed(3)
    population = PopulationMLP(NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES)
    before = [param.detach().clone() for param in population.parameters()]
    member = 2
    if layout == "stacked":
        loss = population(torch.randn(NUM_MEMBERS, 9, IN_DIM))[member].pow(2).sum()
    else:
        member_index = torch.tensor([0, 2, 1, 2, 3, 2])
        out = population.forward_members(torch.randn(6, IN_DIM), member_index)
        loss = out[member_index == member].pow(2).sum()
    optimizer = torch.optim.Adam(population.parameters(), lr=1e-2)
    loss.backward()
    others = [m for m in range(NUM_MEMBERS) if m != member]
    for param in population.parameters():
        assert torch.count_nonzero(param.grad[others]) == 0
        assert torch.count_nonzero(param.grad[member]) > 0
    optimizer.step()
    for param, old in zip(population.parameters(), before):
        assert torch.equal(param[others], old[others])
        assert not torch.equal(param[member], old[member])


def test_running_mean_std_matches_numpy_per_member():
    rng = np.random.default_rng(0)
    num_members, dim = 3, 4
    filters = RunningMeanStd(num_members, dim)
    seen = [[] for _ in range(num_members)]
    # Uneven updates: member 2 is absent from the first batch, member 0 has a single row in the second.
    for member_index in ([0, 1, 1, 0, 1], [1, 2, 2, 0, 2, 2, 1], [2] * 9 + [0, 1]):
        member_index = np.array(member_index)
        spread = member_index[:, None]
        x = rng.normal(loc=3.0 * spread, scale=1.0 + spread, size=(len(member_index), dim))
        filters.update(torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(member_index))
        for row, member in zip(x.astype(np.float32), member_index):
            seen[member].append(row)
    for member in range(num_members):
        rows = np.stack(seen[member]).astype(np.float64)
        np.testing.assert_allclose(filters.mean[member].numpy(), rows.mean(0), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(filters.var[member].numpy(), rows.var(0), rtol=1e-10, atol=1e-12)
        assert filters.count[member] == len(rows)

    x = torch.randn(5, dim)
    member_index = torch.tensor([0, 1, 2, 2, 0])
    expected = (x.double() - filters.mean[member_index]) / torch.sqrt(filters.var[member_index] + 1e-8)
    torch.testing.assert_close(filters.normalize(x, member_index), expected.float())
    assert filters.normalize(100 * x, member_index, clip=5.0).abs().max() <= 5.0

    restored = RunningMeanStd(num_members, dim)
    restored.load_state_dict(filters.state_dict())
    torch.testing.assert_close(restored.normalize(x, member_index), filters.normalize(x, member_index))


def test_fresh_filter_leaves_observations_unchanged():
    x = torch.randn(4, 3)
    torch.testing.assert_close(RunningMeanStd(2, 3).normalize(x, torch.tensor([0, 1, 1, 0])), x)


@pytest.mark.parametrize("log_std_mode", ["state_independent", "network"])
def test_gaussian_policy_matches_torch_normal_in_both_layouts(log_std_mode):
    torch.manual_seed(4)
    act_dim = 2
    policy = PopulationGaussianPolicy(
        NUM_MEMBERS, IN_DIM, act_dim, HIDDEN_SIZES, log_std_mode=log_std_mode, initial_log_std=-0.5, out_gain=1.0
    )
    if log_std_mode == "state_independent":
        with torch.no_grad():
            policy.log_std.copy_(torch.randn(NUM_MEMBERS, act_dim))
    obs = torch.randn(NUM_MEMBERS, 6, IN_DIM)
    mean, log_std = policy.distribution_params(obs)
    assert mean.shape == log_std.shape == (NUM_MEMBERS, 6, act_dim)
    draw = policy.sample(obs, generator=torch.Generator().manual_seed(0))
    normal = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(draw.log_prob, normal.log_prob(draw.actions).sum(-1))
    torch.testing.assert_close(policy.log_prob(obs, draw.actions), normal.log_prob(draw.actions).sum(-1))
    torch.testing.assert_close(policy.entropy(obs), normal.entropy().sum(-1))

    # Indexed layout: row b of member m gives what the stacked layout gives for member m.
    member_index = torch.tensor([1, 3, 0, 1])
    rows = torch.tensor([0, 5, 2, 4])
    flat_obs = obs[member_index, rows]
    flat_mean, flat_log_std = policy.distribution_params(flat_obs, member_index)
    torch.testing.assert_close(flat_mean, mean[member_index, rows], atol=1e-6, rtol=0)
    torch.testing.assert_close(flat_log_std, log_std[member_index, rows], atol=1e-6, rtol=0)
    actions = draw.actions[member_index, rows]
    torch.testing.assert_close(
        policy.log_prob(flat_obs, actions, member_index), draw.log_prob[member_index, rows], atol=1e-5, rtol=0
    )
    torch.testing.assert_close(policy.entropy(flat_obs, member_index), normal.entropy().sum(-1)[member_index, rows])


def test_gaussian_kl_matches_torch():
    torch.manual_seed(5)
    mean_p, mean_q, log_std_p, log_std_q = torch.randn(4, 7, 3)
    p = torch.distributions.Normal(mean_p, log_std_p.exp())
    q = torch.distributions.Normal(mean_q, log_std_q.exp())
    expected = torch.distributions.kl_divergence(p, q).sum(-1)
    torch.testing.assert_close(gaussian_kl(mean_p, log_std_p, mean_q, log_std_q), expected)


def test_population_value_shapes_agree_across_layouts():
    torch.manual_seed(6)
    value_fn = PopulationValue(NUM_MEMBERS, IN_DIM, HIDDEN_SIZES, init="xavier")
    obs = torch.randn(NUM_MEMBERS, 5, IN_DIM)
    values = value_fn(obs)
    assert values.shape == (NUM_MEMBERS, 5)
    member_index = torch.tensor([2, 0, 3])
    rows = torch.tensor([4, 1, 0])
    torch.testing.assert_close(
        value_fn(obs[member_index, rows], member_index), values[member_index, rows], atol=1e-6, rtol=0
    )


def test_constructor_rejects_bad_arguments():
    with pytest.raises(ValueError, match="init"):
        PopulationMLP(2, 3, 1, init="he")
    with pytest.raises(ValueError, match="log_std_mode"):
        PopulationGaussianPolicy(2, 3, 1, log_std_mode="learned")
    with pytest.raises(ValueError, match=r"\[P=2, B, in_dim=3\]"):
        PopulationMLP(2, 3, 1)(torch.zeros(3, 4, 3))


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_hand_written_backward_equals_autograd(activation):
    torch.manual_seed(3)
    population = PopulationMLP(NUM_MEMBERS, IN_DIM, OUT_DIM, HIDDEN_SIZES, activation=activation)
    x = torch.randn(NUM_MEMBERS, 7, IN_DIM)
    grad_out = torch.randn(NUM_MEMBERS, 7, OUT_DIM)
    expected = torch.autograd.grad((population(x) * grad_out).sum(), list(population.parameters()))
    with torch.no_grad():
        out, layer_inputs = population.forward_cached(x)
        torch.testing.assert_close(out, population(x))
        population.backward_into_grads(layer_inputs, grad_out)
    for param, grad in zip(population.parameters(), expected):
        torch.testing.assert_close(param.grad, grad)
    # a second call overwrites the gradients (no accumulation), also through existing strided .grad views
    for param in population.parameters():
        param.grad = torch.full((param.shape[0] * 2, *param.shape[1:]), 7.0)[::2]
    with torch.no_grad():
        population.backward_into_grads(layer_inputs, grad_out)
    for param, grad in zip(population.parameters(), expected):
        assert not param.grad.is_contiguous()
        torch.testing.assert_close(param.grad, grad)

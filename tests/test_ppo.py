"""PPO pure functions: GAE by hand, time-limit bootstrapping, the clipped loss, per-member clipping and update."""

import copy
import math

import pytest
import torch
from torch import nn

from rap.nets import (
    PopulationGaussianPolicy,
    PopulationMLP,
    PopulationValue,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
)
from rap.ppo import (
    BATCH_KEYS,
    clip_grad_norm_per_member,
    compute_gae,
    per_member_grad_norm,
    ppo_losses,
    ppo_update,
    update_kl_coef,
)
from rap.ppo.members import PopulationParameters
from rap.ppo.losses import member_weights, stacked_ppo_loss_gradients, stacked_ppo_losses
from rap.ppo.update import _minibatch_layout

torch.set_num_threads(1)

# Two envs, four steps, gamma 0.5.
# env 0: truncated at t=1 (final observation's value 10, not the next episode's first value 6), terminated at t=3.
# env 1: terminated at t=0; the rollout ends mid-episode at t=3 and bootstraps from next_values[3] = 2.
GAMMA = 0.5
REWARDS = torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [4.0, 1.0]])
VALUES = torch.tensor([[2.0, 1.0], [4.0, 1.0], [6.0, 1.0], [8.0, 1.0]])
NEXT_VALUES = torch.tensor([[4.0, 50.0], [10.0, 1.0], [8.0, 1.0], [100.0, 2.0]])
TERMINATED = torch.tensor([[False, True], [False, False], [False, False], [True, False]])
TRUNCATED = torch.tensor([[False, False], [True, False], [False, False], [False, False]])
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
    advantages, returns = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, GAMMA, gae_lambda)
    expected = torch.tensor(EXPECTED_ADVANTAGES[gae_lambda])
    torch.testing.assert_close(advantages, expected)
    torch.testing.assert_close(returns, expected + VALUES)


def test_gae_lambda_one_is_the_bootstrapped_discounted_return():
    _, returns = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, GAMMA, 1.0)
    assert returns[0, 0] == 1.0 + 0.5 * 2.0 + 0.25 * 10.0  # truncated at t=1: bootstrap the final value
    assert returns[1, 1] == 1.0 + 0.5 * 1.0 + 0.25 * 1.0 + 0.125 * 2.0  # rollout end: bootstrap next_values


def test_gae_truncation_as_termination_drops_the_bootstrap():
    # The released code's behaviour (REFERENCE 2): pass terminated | truncated as terminated.
    advantages, _ = compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED | TRUNCATED, TRUNCATED, GAMMA, 0.0)
    assert advantages[1, 0] == 2.0 - 4.0


def fitted_value_under_time_limit(truncation_bootstraps: bool) -> float:
    """Fit V of a single-state, reward-1 problem cut by a 50-step time limit, by iterating GAE returns."""
    gamma, gae_lambda, time_limit, rollout_len, num_envs = 0.9, 0.95, 50, 64, 4
    episode_step = torch.tensor([0, 13, 26, 39])  # envs out of phase; episodes straddle rollouts
    value = 0.0
    for _ in range(200):
        truncated = torch.zeros(rollout_len, num_envs, dtype=torch.bool)
        for t in range(rollout_len):
            episode_step = episode_step + 1
            truncated[t] = episode_step == time_limit
            episode_step = torch.where(truncated[t], 0, episode_step)
        # The single state never terminates; the final observation is that state again, with value V.
        values = torch.full((rollout_len, num_envs), value)
        terminated = truncated if not truncation_bootstraps else torch.zeros_like(truncated)
        _, returns = compute_gae(
            torch.ones(rollout_len, num_envs), values, values, terminated, truncated, gamma, gae_lambda
        )
        value = returns.mean().item()
    return value


def test_time_limit_bootstrap_reaches_the_infinite_horizon_value():
    assert fitted_value_under_time_limit(truncation_bootstraps=True) == pytest.approx(1.0 / (1.0 - 0.9), rel=0.02)


def test_time_limit_as_termination_stays_at_the_truncated_returns():
    # Average over the 50 steps of an episode of the discounted sum left to the limit: 10 * (1 - 0.9^k).
    truncated_average = sum(10.0 * (1.0 - 0.9**k) for k in range(1, 51)) / 50  # 8.21
    value = fitted_value_under_time_limit(truncation_bootstraps=False)
    assert value < 9.0
    assert value == pytest.approx(truncated_average, rel=0.03)


def test_clipped_surrogate_and_value_clipping_by_hand():
    # Samples 0, 1 belong to member 0; 2, 3 to member 1. clip_coef 0.2.
    ratios = torch.tensor([1.5, 0.5, 1.1, 0.5])
    advantages = torch.tensor([1.0, -1.0, 2.0, 1.0])
    # min(ratio * A, clip(ratio) * A): 1.2 (clipped), -0.8 (clipped), 2.2, 0.5 (unclipped is smaller)
    new_values = torch.tensor([3.0, 0.5, 1.0, 1.0])
    old_values = torch.tensor([0.0, 0.0, 1.0, 1.0])
    returns = torch.tensor([4.0, 0.0, 2.0, 1.0])
    # vf_clip 1: sample 0 clipped prediction 1 -> max((3-4)^2, (1-4)^2) = 9; sample 1 max(.25, .25) = .25;
    # samples 2, 3 unchanged: 1, 0.
    entropy = torch.tensor([1.0, 3.0, 0.5, 0.5])
    kl = torch.tensor([0.2, 0.4, 0.0, 0.1])
    old_log_prob = torch.tensor([-1.0, -2.0, -0.5, 0.3])
    member_index = torch.tensor([0, 0, 1, 1])
    common = dict(
        member_index=member_index, num_members=2, clip_coef=0.2, vf_coef=0.5, entropy=entropy, ent_coef=0.01, kl=kl
    )
    losses, diagnostics = ppo_losses(
        old_log_prob + ratios.log(), old_log_prob, advantages, new_values, old_values, returns,
        vf_clip=1.0, kl_coef=torch.tensor([2.0, 0.0]), **common,
    )
    torch.testing.assert_close(diagnostics["policy_loss"], torch.tensor([-(1.2 - 0.8) / 2, -(2.2 + 0.5) / 2]))
    torch.testing.assert_close(diagnostics["value_loss"], torch.tensor([(9.0 + 0.25) / 2, 0.5]))
    torch.testing.assert_close(diagnostics["clip_fraction"], torch.tensor([1.0, 0.5]))
    torch.testing.assert_close(diagnostics["kl"], torch.tensor([0.3, 0.05]))
    expected = torch.tensor([
        -0.2 + 0.5 * 4.625 - 0.01 * 2.0 + 2.0 * 0.3,
        -1.35 + 0.5 * 0.5 - 0.01 * 0.5 + 0.0 * 0.05,
    ])
    torch.testing.assert_close(losses, expected)

    _, unclipped = ppo_losses(
        old_log_prob + ratios.log(), old_log_prob, advantages, new_values, old_values, returns,
        vf_clip=None, kl_coef=None, **common,
    )
    torch.testing.assert_close(unclipped["value_loss"], torch.tensor([(1.0 + 0.25) / 2, 0.5]))


def test_member_without_samples_gets_zero_loss_and_nan_diagnostics():
    ones = torch.ones(3)
    losses, diagnostics = ppo_losses(
        ones, ones, ones, ones, ones, ones, member_index=torch.tensor([0, 0, 2]), num_members=3,
        clip_coef=0.2, vf_clip=None, vf_coef=1.0, entropy=ones, ent_coef=0.0,
    )
    assert losses[1] == 0.0
    assert math.isnan(diagnostics["policy_loss"][1]) and diagnostics["num_samples"].tolist() == [2, 0, 1]


def test_kl_coefficient_rule_per_member():
    kl_coef = torch.tensor([0.2, 0.2, 0.2, 0.2])
    kl = torch.tensor([0.03, 0.004, 0.01, float("nan")])  # target 0.01: grow, halve, keep, keep (no samples)
    torch.testing.assert_close(update_kl_coef(kl_coef, kl, 0.01), torch.tensor([0.3, 0.1, 0.2, 0.2]))


def test_per_member_clipping_matches_clip_grad_norm_on_separate_copies():
    torch.manual_seed(0)
    num_members, max_norm = 3, 0.5
    population = PopulationMLP(num_members, 4, 2, (5,))
    scales = torch.tensor([10.0, 0.01, 1.0])  # member 1 stays below max_norm and must be left as it is
    (population(torch.randn(num_members, 6, 4)).pow(2).sum((1, 2)) * scales).sum().backward()
    copies = []
    for member in range(num_members):
        member_params = [nn.Parameter(param[member].detach().clone()) for param in population.parameters()]
        for member_copy, param in zip(member_params, population.parameters()):
            member_copy.grad = param.grad[member].clone()
        copies.append((member_params, nn.utils.clip_grad_norm_(member_params, max_norm)))
    norms = clip_grad_norm_per_member(population.parameters(), max_norm, num_members)
    for member, (member_params, expected_norm) in enumerate(copies):
        torch.testing.assert_close(norms[member], expected_norm)
        for member_copy, param in zip(member_params, population.parameters()):
            torch.testing.assert_close(param.grad[member], member_copy.grad)
    assert norms[1] < max_norm < norms[0]


OBS_DIM, ACT_DIM, NUM_MEMBERS = 3, 2, 3


def make_member_data(
    policy: PopulationGaussianPolicy, member: int, num_samples: int, seed: int, zero_advantages: bool = False
) -> dict:
    """One member's rollout samples, acted by ``policy`` itself so the stored behaviour distribution is its own."""
    generator = torch.Generator().manual_seed(seed)
    obs = torch.randn(num_samples, OBS_DIM, generator=generator)
    member_index = torch.full((num_samples,), member, dtype=torch.long)
    with torch.no_grad():
        draw = policy.sample(obs, member_index, generator=generator)
    advantages = torch.randn(num_samples, generator=generator)
    return {
        "obs": obs,
        "actions": draw.actions,
        "log_probs": draw.log_prob,
        "advantages": torch.zeros(num_samples) if zero_advantages else advantages,
        "returns": torch.randn(num_samples, generator=generator),
        "values": torch.zeros(num_samples),
        "member_index": member_index,
        "mean": draw.mean,
        "log_std": draw.log_std,
    }


def member_adam(policy, value_fn, **adam_kwargs) -> tuple[PopulationParameters, torch.optim.Adam]:
    """The policy's and value function's parameters in member rows, and an Adam stepping them (as a Learner)."""
    parameters = PopulationParameters([*policy.parameters(), *value_fn.parameters()], policy.num_members)
    return parameters, torch.optim.Adam(parameters.members, **adam_kwargs)


def run_update(member_0_samples: int, member_0_seed: int) -> tuple[PopulationGaussianPolicy, PopulationValue, dict]:
    torch.manual_seed(0)
    policy = PopulationGaussianPolicy(NUM_MEMBERS, OBS_DIM, ACT_DIM, (8, 8), out_gain=1.0)
    value_fn = PopulationValue(NUM_MEMBERS, OBS_DIM, (8, 8))
    parameters, optimizer = member_adam(policy, value_fn, lr=1e-2)
    # Member 2 has no advantage signal.
    parts = [
        make_member_data(policy, 0, member_0_samples, member_0_seed),
        make_member_data(policy, 1, 20, seed=100),
        make_member_data(policy, 2, 17, seed=200, zero_advantages=True),
    ]
    batch = {key: torch.cat([part[key] for part in parts]) for key in BATCH_KEYS}
    # Interleave the members, as a rollout stores them, keeping each member's own samples in time order.
    member_index = batch["member_index"]
    interleaving = torch.randperm(len(member_index), generator=torch.Generator().manual_seed(member_0_seed))
    slot_members = member_index[interleaving]
    order = torch.empty_like(member_index)
    for member in range(NUM_MEMBERS):
        order[slot_members == member] = torch.nonzero(member_index == member).squeeze(1)
    batch = {key: value[order] for key, value in batch.items()}
    diagnostics = ppo_update(
        policy, value_fn, parameters, optimizer, batch, num_members=NUM_MEMBERS, epochs=3, minibatch_size=6,
        clip_coef=0.2, vf_clip=100.0, vf_coef=0.5, ent_coef=0.0,
        # no KL weight for member 2: the update evaluates the policy in its stacked [P, M] layout, whose float
        # rounding differs from the draw's by ~1e-7, and Adam's scale invariance would turn that KL noise into
        # lr-sized steps; with it off, member 2's policy gradient is exactly zero unless another member leaks in
        kl_coef=torch.tensor([0.2, 0.2, 0.0]),
        max_grad_norm=0.5, generator=torch.Generator().manual_seed(7),
    )
    return policy, value_fn, diagnostics


def test_ppo_update_keeps_members_independent():
    initial_policy, initial_value_fn, _ = run_update(member_0_samples=30, member_0_seed=1)
    torch.manual_seed(0)
    untrained_policy = PopulationGaussianPolicy(NUM_MEMBERS, OBS_DIM, ACT_DIM, (8, 8), out_gain=1.0)
    untrained_value_fn = PopulationValue(NUM_MEMBERS, OBS_DIM, (8, 8))
    other_policy, other_value_fn, diagnostics = run_update(member_0_samples=30, member_0_seed=2)

    param_triples = [
        (initial_policy.parameters(), other_policy.parameters(), untrained_policy.parameters()),
        (initial_value_fn.parameters(), other_value_fn.parameters(), untrained_value_fn.parameters()),
    ]
    for first_params, second_params, untrained_params in param_triples:
        for first, second, untrained in zip(first_params, second_params, untrained_params):
            assert not torch.equal(first[0], second[0])  # member 0 saw different data
            assert torch.equal(first[1], second[1])  # member 1 saw the same data: bit-identical weights
            assert not torch.equal(first[1], untrained[1])
    # Member 2 had zero advantages (and no entropy bonus): its policy never moves, its value function trains.
    for trained, untrained in zip(initial_policy.parameters(), untrained_policy.parameters()):
        assert torch.equal(trained[2], untrained[2])
    assert not torch.equal(initial_value_fn.net.weights[0][2], untrained_value_fn.net.weights[0][2])
    assert set(diagnostics) >= {"approx_kl", "kl", "clip_fraction", "value_loss", "entropy", "grad_norm"}
    assert all(value.shape == (NUM_MEMBERS,) and torch.isfinite(value).all() for value in diagnostics.values())
    assert diagnostics["kl"][2] == 0.0 and diagnostics["kl"][0] > 0.0


def test_ppo_update_member_is_unaffected_by_another_members_sample_count():
    first_policy, _, _ = run_update(member_0_samples=30, member_0_seed=1)
    second_policy, _, _ = run_update(member_0_samples=45, member_0_seed=2)
    # Member 0's count changes the padded minibatch width, so kernels may differ in rounding: compare closely.
    for first, second in zip(first_policy.parameters(), second_policy.parameters()):
        torch.testing.assert_close(first[1], second[1], atol=1e-6, rtol=0)


def test_member_with_fewer_minibatches_trains_as_its_own_learner():
    # Member 0 has one minibatch an epoch, member 1 two: member 0 must sit out step 2 (no Adam momentum step),
    # and end exactly where one learner trained on its samples alone ends.
    torch.manual_seed(8)
    policy = PopulationGaussianPolicy(2, OBS_DIM, ACT_DIM, (8, 8), out_gain=1.0)
    value_fn = PopulationValue(2, OBS_DIM, (8, 8))
    alone_policy = PopulationGaussianPolicy(1, OBS_DIM, ACT_DIM, (8, 8), out_gain=1.0)
    alone_value_fn = PopulationValue(1, OBS_DIM, (8, 8))
    with torch.no_grad():
        for alone, param in zip([*alone_policy.parameters(), *alone_value_fn.parameters()],
                                [*policy.parameters(), *value_fn.parameters()]):
            alone.copy_(param[:1])
    member_0 = make_member_data(policy, 0, 5, seed=20)
    member_1 = make_member_data(policy, 1, 12, seed=21)
    batch = {key: torch.cat([member_0[key], member_1[key]]) for key in BATCH_KEYS}
    settings = dict(epochs=3, minibatch_size=6, clip_coef=0.2, vf_clip=1.0, vf_coef=0.5, ent_coef=0.01,
                    max_grad_norm=0.5)

    diagnostics = ppo_update(policy, value_fn, *member_adam(policy, value_fn, lr=1e-2), batch, num_members=2,
                             kl_coef=torch.tensor([0.2, 0.2]), generator=torch.Generator().manual_seed(1),
                             **settings)
    alone_diagnostics = ppo_update(alone_policy, alone_value_fn, *member_adam(alone_policy, alone_value_fn, lr=1e-2),
                                   member_0, num_members=1, kl_coef=torch.tensor([0.2]),
                                   generator=torch.Generator().manual_seed(2), **settings)

    for alone, param in zip([*alone_policy.parameters(), *alone_value_fn.parameters()],
                            [*policy.parameters(), *value_fn.parameters()]):
        torch.testing.assert_close(param[:1], alone, atol=1e-6, rtol=1e-5)
        assert not torch.allclose(param[1:], param[:1])
    for name in ("policy_loss", "value_loss", "kl", "grad_norm"):
        torch.testing.assert_close(diagnostics[name][:1], alone_diagnostics[name], atol=1e-6, rtol=1e-5)


def test_ppo_update_rejects_an_incomplete_batch():
    policy = PopulationGaussianPolicy(1, OBS_DIM, ACT_DIM)
    value_fn = PopulationValue(1, OBS_DIM)
    batch = make_member_data(policy, 0, 8, seed=0)
    del batch["mean"]
    with pytest.raises(ValueError, match="missing \\['mean'\\]"):
        ppo_update(
            policy, value_fn, *member_adam(policy, value_fn), batch, num_members=1, epochs=1,
            minibatch_size=4, clip_coef=0.2, vf_clip=None, vf_coef=1.0, ent_coef=0.0, kl_coef=None,
            max_grad_norm=None, generator=torch.Generator(),
        )


# ---- The stacked layout of the update, pinned against the plain per-sample computation. ----


@pytest.mark.parametrize("counts, minibatch_size", [([7, 0, 12], 4), ([5], 5), ([3, 1], 8), ([20, 19, 21], 3)])
def test_minibatch_layout_holds_the_tensor_split_parts(counts, minibatch_size):
    positions, mask = _minibatch_layout(torch.tensor(counts), minibatch_size)
    total = sum(counts)
    concatenated = torch.randperm(total)
    shuffled = concatenated.split(counts)
    num_parts = [math.ceil(count / minibatch_size) for count in counts]
    steps = positions.shape[0]
    assert steps == max(num_parts)
    assert positions.shape[2] <= minibatch_size
    assert (positions[~mask] == total).all()
    padded = torch.cat([concatenated, torch.tensor([-1])])
    for member, rows in enumerate(shuffled):
        parts = torch.tensor_split(rows, max(num_parts[member], 1))
        assert all(part.numel() <= minibatch_size for part in parts)
        for step in range(steps):
            expected = parts[step] if step < num_parts[member] else rows[:0]
            assert torch.equal(padded[positions[step, member][mask[step, member]]], expected)


def test_stacked_losses_ignore_padded_slots():
    torch.manual_seed(4)
    mask = torch.tensor([[True, True, True, False], [True, False, False, False], [False] * 4])
    weights = member_weights(mask)
    inputs = [torch.randn(3, 4, requires_grad=True) for _ in range(6)]
    entropy, kl = torch.rand(3, 4), torch.rand(3, 4)
    kwargs = dict(clip_coef=0.2, vf_clip=1.0, vf_coef=0.5, ent_coef=0.01, kl_coef=torch.tensor([0.3, 0.2, 0.1]))
    losses, diagnostics = stacked_ppo_losses(*inputs, weights=weights, entropy=entropy, kl=kl, **kwargs)
    losses.sum().backward()
    # Garbage in the padded slots (large, but finite) changes neither the losses nor the real slots' gradients.
    garbage = [torch.where(mask, value.detach(), 50.0 * torch.randn(3, 4)).requires_grad_() for value in inputs]
    other_losses, other = stacked_ppo_losses(
        *garbage, weights=weights, entropy=torch.where(mask, entropy, 7.0), kl=torch.where(mask, kl, 7.0), **kwargs
    )
    other_losses.sum().backward()
    torch.testing.assert_close(other_losses, losses)
    for name in diagnostics:
        torch.testing.assert_close(other[name], diagnostics[name])
    for value, noisy_value in zip(inputs, garbage):
        torch.testing.assert_close(noisy_value.grad, value.grad)
        assert (noisy_value.grad[~mask] == 0).all()
    assert losses[2] == 0 and all(value[2] == 0 for value in diagnostics.values())
    # Member 0's mean is over its 3 samples: the flat loss on those samples alone agrees.
    flat_losses, flat = ppo_losses(
        *(value.detach()[0, :3] for value in inputs), member_index=torch.zeros(3, dtype=torch.long),
        num_members=1, entropy=entropy[0, :3], kl=kl[0, :3], **{**kwargs, "kl_coef": kwargs["kl_coef"][:1]},
    )
    torch.testing.assert_close(flat_losses, losses[:1].detach())
    torch.testing.assert_close(flat["value_loss"], diagnostics["value_loss"][:1])


# autograd (used here as the reference) warns that it accumulates into strided .grad views; the update writes them
@pytest.mark.filterwarnings("ignore:grad and param do not obey the gradient layout contract")
@pytest.mark.parametrize("num_members", [1, 3])
def test_population_parameters_match_the_per_parameter_norms_and_clipping(num_members):
    torch.manual_seed(5)
    policy = PopulationGaussianPolicy(num_members, OBS_DIM, ACT_DIM, (8, 6))
    value_fn = PopulationValue(num_members, OBS_DIM, (8, 6))
    params = [*policy.parameters(), *value_fn.parameters()]
    initial = [param.detach().clone() for param in params]
    parameters = PopulationParameters(params, num_members)
    obs = torch.randn(num_members, 5, OBS_DIM)
    scales = torch.tensor([30.0, 0.01, 1.0])[:num_members]

    def backward():
        parameters.zero_grad()
        mean, log_std = policy.distribution_params(obs)
        ((mean.pow(2).sum((1, 2)) + log_std.sum((1, 2)) + value_fn(obs).pow(2).sum(1)) * scales).sum().backward()

    # the values survive the move into the member rows, and every parameter's slice p is a view of row p
    assert all(torch.equal(param, before) for param, before in zip(params, initial))
    assert parameters.values.shape == (num_members, sum(param[0].numel() for param in params))
    with torch.no_grad():
        parameters.members[-1].add_(1.0)
    for param, before in zip(params, initial):
        assert torch.equal(param[:-1], before[:-1]) and torch.equal(param[-1], before[-1] + 1.0)
    backward()
    backward()  # the buffer is zeroed, not accumulated into
    assert parameters.bound()
    assert all(param.grad.shape == param.shape and param.grad.stride() == param.stride() for param in params)
    copies = [param.grad.clone() for param in params]
    for param, saved in zip(params, copies):
        param.grad = saved
    assert not parameters.bound()
    expected_norms = clip_grad_norm_per_member(params, 0.5, num_members)
    expected = [param.grad.clone() for param in params]
    parameters = PopulationParameters(params, num_members)  # rebinds .grad to a fresh buffer
    backward()
    torch.testing.assert_close(parameters.norms(), per_member_grad_norm(params, num_members))
    torch.testing.assert_close(parameters.clip_(0.5), expected_norms)
    for param, grad in zip(params, expected):
        torch.testing.assert_close(param.grad, grad)


def test_ppo_update_is_one_plain_ppo_step_with_one_minibatch():
    # One epoch of one minibatch: exactly one step of the per-sample (flat) loss, clipping and Adam.
    torch.manual_seed(6)
    policy = PopulationGaussianPolicy(2, OBS_DIM, ACT_DIM, (8, 8), out_gain=1.0)
    value_fn = PopulationValue(2, OBS_DIM, (8, 8))
    parts = [make_member_data(policy, 0, 9, seed=10), make_member_data(policy, 1, 6, seed=11)]
    batch = {key: torch.cat([part[key] for part in parts]) for key in BATCH_KEYS}
    reference_policy, reference_value_fn = copy.deepcopy(policy), copy.deepcopy(value_fn)
    kl_coef = torch.tensor([0.2, 0.5])
    settings = dict(clip_coef=0.2, vf_clip=1.0, vf_coef=0.5, ent_coef=0.01, kl_coef=kl_coef)

    parameters, optimizer = member_adam(policy, value_fn, lr=1e-2, fused=True)
    diagnostics = ppo_update(policy, value_fn, parameters, optimizer, batch, num_members=2, epochs=1, minibatch_size=9,
                             max_grad_norm=0.5, generator=torch.Generator().manual_seed(0), **settings)

    member_index = batch["member_index"]
    advantages = batch["advantages"].clone()
    for member in range(2):
        rows = member_index == member
        centred = advantages[rows] - advantages[rows].mean()
        advantages[rows] = centred / centred.pow(2).mean().sqrt()
    mean, log_std = reference_policy.distribution_params(batch["obs"], member_index)
    losses, expected = ppo_losses(
        reference_policy.log_prob(batch["obs"], batch["actions"], member_index), batch["log_probs"], advantages,
        reference_value_fn(batch["obs"], member_index), batch["values"], batch["returns"],
        member_index=member_index, num_members=2, entropy=gaussian_entropy(log_std),
        kl=gaussian_kl(batch["mean"], batch["log_std"], mean, log_std), **settings,
    )
    reference_params = [*reference_policy.parameters(), *reference_value_fn.parameters()]
    reference_optimizer = torch.optim.Adam(reference_params, lr=1e-2)
    losses.sum().backward()
    grad_norms = clip_grad_norm_per_member(reference_params, 0.5, 2)
    reference_optimizer.step()

    for param, reference in zip([*policy.parameters(), *value_fn.parameters()], reference_params):
        torch.testing.assert_close(param, reference, atol=1e-6, rtol=1e-5)
    for name in ("loss", "policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl", "kl"):
        torch.testing.assert_close(diagnostics[name], expected[name])
    torch.testing.assert_close(diagnostics["grad_norm"], grad_norms)


def test_ppo_update_reports_nan_for_what_it_does_not_compute():
    torch.manual_seed(7)
    policy = PopulationGaussianPolicy(2, OBS_DIM, ACT_DIM, (8, 8))
    value_fn = PopulationValue(2, OBS_DIM, (8, 8))
    batch = make_member_data(policy, 0, 12, seed=3)  # member 1 has no samples
    diagnostics = ppo_update(
        policy, value_fn, *member_adam(policy, value_fn, lr=1e-3), batch, num_members=2, epochs=2, minibatch_size=3, clip_coef=0.2,
        vf_clip=None, vf_coef=0.5, ent_coef=0.0, kl_coef=None, max_grad_norm=None, generator=torch.Generator(),
    )
    assert set(diagnostics) == {"loss", "policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl", "kl",
                                "grad_norm"}
    assert torch.isnan(diagnostics["kl"]).all() and torch.isnan(diagnostics["grad_norm"]).all()
    for name in ("loss", "policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl"):
        assert torch.isfinite(diagnostics[name][0]) and torch.isnan(diagnostics[name][1])


# ---- The hand-derived gradients of the update, pinned to autograd. ----


@pytest.mark.parametrize("log_std_mode", ["state_independent", "network"])
@pytest.mark.parametrize("vf_clip, ent_coef, with_kl", [(None, 0.0, False), (0.3, 0.01, True), (100.0, 0.0, True)])
def test_hand_derived_gradients_equal_autograd(log_std_mode, vf_clip, ent_coef, with_kl):
    torch.manual_seed(9)
    num_members, width = 3, 6
    policy = PopulationGaussianPolicy(num_members, OBS_DIM, ACT_DIM, (8, 5), log_std_mode=log_std_mode,
                                      out_gain=1.0, init="xavier")
    value_fn = PopulationValue(num_members, OBS_DIM, (8, 5))
    obs = torch.randn(num_members, width, OBS_DIM)
    with torch.no_grad():  # behaviour data near the current policy, so ratios fall on both sides of the clip
        mean, log_std = policy.distribution_params(obs)
        old_mean = mean + 0.3 * torch.randn_like(mean)
        old_log_std = log_std + 0.2 * torch.randn_like(log_std)
        actions = old_mean + old_log_std.exp() * torch.randn_like(old_mean)
        old_log_prob = gaussian_log_prob(mean, log_std, actions) + 0.5 * torch.randn(num_members, width)
        old_values = value_fn(obs) + 0.5 * torch.randn(num_members, width)
    advantages, returns = torch.randn(num_members, width), torch.randn(num_members, width)
    mask = torch.tensor([[True] * 6, [True] * 4 + [False] * 2, [True] + [False] * 5])  # member 2: one sample
    weights = member_weights(mask)
    kl_coef = torch.tensor([0.2, 0.5, 1.0]) if with_kl else None
    settings = dict(weights=weights, clip_coef=0.2, vf_clip=vf_clip, vf_coef=0.5, ent_coef=ent_coef, kl_coef=kl_coef)
    params = [*policy.parameters(), *value_fn.parameters()]

    # reference: the autograd loss
    new_mean, new_log_std = policy.distribution_params(obs)
    new_values = value_fn(obs)
    losses, diagnostics = stacked_ppo_losses(
        gaussian_log_prob(new_mean, new_log_std, actions), old_log_prob, advantages, new_values, old_values,
        returns, entropy=gaussian_entropy(new_log_std),
        kl=gaussian_kl(old_mean, old_log_std, new_mean, new_log_std) if with_kl else None, **settings)
    expected = torch.autograd.grad(losses.sum(), params)

    # the update's path: hand-derived loss gradients, hand-written backward
    with torch.no_grad():
        new_mean, new_log_std, policy_cache = policy.distribution_params_cached(obs)
        new_values, value_cache = value_fn.forward_cached(obs)
        hand_losses, hand_diagnostics, (grad_mean, grad_log_std, grad_values) = stacked_ppo_loss_gradients(
            new_mean, new_log_std, actions, old_log_prob, advantages, new_values, old_values, returns,
            old_mean=old_mean, old_log_std=old_log_std, **settings)
        policy.backward_into_grads(policy_cache, grad_mean, grad_log_std)
        value_fn.backward_into_grads(value_cache, grad_values)

    torch.testing.assert_close(hand_losses, losses.detach())
    for name, value in diagnostics.items():
        torch.testing.assert_close(hand_diagnostics[name], value)
    for param, grad in zip(params, expected):
        torch.testing.assert_close(param.grad, grad, atol=1e-6, rtol=1e-5)
    clipped_share = (diagnostics["clip_fraction"][:2] * mask[:2].sum(1)).sum() / mask[:2].sum()
    assert 0 < clipped_share < 1  # both branches of the clipped surrogate were exercised

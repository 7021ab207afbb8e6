"""The PPO update over a population: epochs of minibatch steps, each member on its own samples.

Read top to bottom in phases (PureJaxRL style): check the batch, normalise advantages per member, lay out where
every minibatch slot reads from, then for every epoch shuffle each member's samples and gather the whole batch
into the stacked minibatch layout ``[S, P, M, ...]`` at once, and for every minibatch step slice it and run
forward, loss and gradients, clip, step; last, average the diagnostics.

Everything that only depends on the members' sample counts (the layout, its masks and mean weights) is built once
per call, and everything that depends on the shuffle once per epoch, so a minibatch step runs only the networks,
the loss and the optimizer. At the fast preset's minibatches of 64 the fixed per-step cost dominates, so the
step builds no autograd graph: the loss gives its gradient with respect to the network outputs by hand
(``stacked_ppo_loss_gradients``), the networks back-propagate it by hand into ``.grad`` views of one
member-major gradient matrix (``PopulationParameters``), and one fused Adam call steps every member's row.
"""

from __future__ import annotations

import torch

from rap.nets import PopulationGaussianPolicy, PopulationValue
from rap.ppo.members import PopulationParameters
from rap.ppo.losses import DIAGNOSTICS, member_mean, member_weights, stacked_ppo_loss_gradients

BATCH_KEYS = ("obs", "actions", "log_probs", "advantages", "returns", "values", "member_index", "mean", "log_std")

# RLlib 0.8 standardises advantages with std floored at 1e-4 (REFERENCE 2: the paper ran RLlib 0.8 PPO).
_ADVANTAGE_STD_FLOOR = 1e-4


def _check_batch(batch: dict[str, torch.Tensor], num_members: int) -> None:
    missing = [key for key in BATCH_KEYS if key not in batch]
    if missing:
        raise ValueError(f"batch is missing {missing}; ppo_update needs {list(BATCH_KEYS)}")
    num_samples = batch["obs"].shape[0]
    if num_samples == 0:
        raise ValueError("batch has no samples")
    wrong = [f"{key} {tuple(batch[key].shape)}" for key in BATCH_KEYS if batch[key].shape[0] != num_samples]
    if wrong:
        raise ValueError(f"every batch entry must have N={num_samples} rows (as obs); got {wrong}")
    member_index = batch["member_index"]
    if member_index.dtype != torch.long or member_index.min() < 0 or member_index.max() >= num_members:
        raise ValueError(
            f"member_index must be long in [0, {num_members}); got {member_index.dtype} in "
            f"[{int(member_index.min())}, {int(member_index.max())}]"
        )


def _check_parameters(policy: PopulationGaussianPolicy, value_fn: PopulationValue,
                      parameters: PopulationParameters, optimizer: torch.optim.Optimizer) -> None:
    trainable = {id(param) for param in [*policy.parameters(), *value_fn.parameters()] if param.requires_grad}
    if trainable != {id(param) for param in parameters.params} or not parameters.bound():
        raise ValueError("parameters must be PopulationParameters over exactly the policy's and value function's "
                         "parameters, still bound to its buffers")
    stepped = {id(param) for group in optimizer.param_groups for param in group["params"]}
    if stepped != {id(row) for row in parameters.members}:
        raise ValueError("the optimizer must step exactly parameters.members, the member rows every parameter is a "
                         "view of")


def _normalize_advantages(advantages: torch.Tensor, member_index: torch.Tensor, num_members: int) -> torch.Tensor:
    """Standardise each member's advantages ``[N]`` over its own samples of the whole batch."""
    mean = member_mean(advantages, member_index, num_members)
    centred = advantages - mean[member_index]
    std = member_mean(centred**2, member_index, num_members).sqrt().clamp(min=_ADVANTAGE_STD_FLOOR)
    return centred / std[member_index]


def _minibatch_layout(counts: torch.Tensor, minibatch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each slot of every minibatch step reads from: positions ``[S, P, M]`` long and mask ``[S, P, M]`` bool.

    ``counts`` ``[P]`` long holds each member's sample count n_p. Member p's shuffled samples are split into
    K_p = ceil(n_p / minibatch_size) parts as ``torch.tensor_split(rows, K_p)`` splits them (sizes differ by at
    most one, none above ``minibatch_size``); step j holds part j of every member with K_p > j, in row p of a
    ``[P, M]`` layout, M the longest part. S = max K_p. The positions index the members' shuffled sample
    indices concatenated member after member, plus one pad entry at position ``N = sum(counts)``, where padded
    slots (mask False) point. Member p has samples in steps j < K_p only.
    """
    num_parts = (counts + minibatch_size - 1) // minibatch_size  # [P], K_p
    base, extra = counts // num_parts.clamp(min=1), counts % num_parts.clamp(min=1)  # [P]
    steps = torch.arange(int(num_parts.max()))[:, None]  # [S, 1]
    part_sizes = torch.where(steps < num_parts, base + (steps < extra).long(), 0)  # [S, P]
    part_starts = steps * base + torch.minimum(steps, extra)  # [S, P], within the member's shuffled rows
    slots = torch.arange(int(part_sizes.max()))  # [M]
    mask = slots < part_sizes[..., None]  # [S, P, M]
    member_starts = counts.cumsum(0) - counts  # [P], in the concatenation
    positions = (member_starts + part_starts)[..., None] + slots
    return torch.where(mask, positions, int(counts.sum())), mask


def _shuffled_rows(member_rows: list[torch.Tensor], generator: torch.Generator) -> list[torch.Tensor]:
    """Each member's sample indices, shuffled.

    Each member shuffles with its own generator, seeded from ``generator`` by a fixed number of draws, so a
    member's minibatches depend only on its own sample count, never on the other members'.
    """
    seeds = torch.randint(0, 2**62, (len(member_rows),), generator=generator)
    return [
        rows[torch.randperm(rows.numel(), generator=torch.Generator().manual_seed(seed))]
        for rows, seed in zip(member_rows, seeds.tolist())
    ]


@torch.no_grad()  # gradients are derived by hand (module docstring): no autograd graph to build
def ppo_update(
    policy: PopulationGaussianPolicy,
    value_fn: PopulationValue,
    parameters: PopulationParameters,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
    *,
    num_members: int,
    epochs: int,
    minibatch_size: int,
    clip_coef: float,
    vf_clip: float | None,
    vf_coef: float,
    ent_coef: float,
    kl_coef: torch.Tensor | None,
    max_grad_norm: float | None,
    normalize_advantages: bool = True,
    generator: torch.Generator,
) -> dict[str, torch.Tensor]:
    """Run ``epochs`` passes of minibatch PPO over a batch of N samples from P members; returns diagnostics.

    ``batch`` holds flat tensors over N samples: ``obs`` ``[N, obs_dim]`` (already normalised), ``actions``
    ``[N, A]``, ``log_probs`` ``[N]``, ``advantages`` ``[N]``, ``returns`` ``[N]``, ``values`` ``[N]``,
    ``member_index`` ``[N]`` long (the member that produced each sample; all zeros for the agent), and the
    behaviour distribution ``mean`` ``[N, A]`` and ``log_std`` ``[N, A]`` for the KL term.

    Members may have unequal sample counts (one adversary is drawn uniformly per episode, REFERENCE 1). Each
    member trains as its own PPO learner would, as RLlib 0.8 trains each policy of a multi-agent run on its own
    batch (REFERENCE 2: SGD minibatch 640): every epoch splits its shuffled samples into
    ceil(n_p / minibatch_size) minibatches of at most ``minibatch_size``, and takes one optimizer step on each.
    Minibatch step j holds minibatch j of every member that has one, laid out stacked ``[P, M, ...]`` (M = the
    largest) so one batched kernel serves all members; the member losses are summed (DESIGN decision 2), and a
    member without a minibatch j is left out of step j's optimizer step. So a member's weights depend only on its
    own samples (and its shuffle), never on how many samples the other members had.

    ``kl_coef`` ``[P]`` (or None for no penalty) weights the KL(old || new) penalty; ``max_grad_norm`` (or None)
    clips each member's gradient norm over policy and value parameters together, as RLlib clips the whole
    model's gradient (REFERENCE 2: grad clip). ``parameters`` must hold every parameter of ``policy`` and
    ``value_fn`` (``PopulationParameters([*policy.parameters(), *value_fn.parameters()], P)``) and the optimizer
    must step ``parameters.members``; the gradients are left holding the last step's (clipped) gradient.

    Returns per-member diagnostics, each ``[P]``: the sample-weighted means over all steps of the loss'
    ``loss``, ``policy_loss``, ``value_loss``, ``entropy``, ``clip_fraction``, ``approx_kl`` and ``kl`` (mean
    analytic KL, what ``update_kl_coef`` takes, as RLlib 0.8's controller; NaN when ``kl_coef`` is None, as it
    is then never computed), and ``grad_norm`` (mean norm before clipping over the steps where the member had
    samples; NaN when ``max_grad_norm`` is None, as nothing is clipped: pass ``float("inf")`` for the norms
    without clipping); NaN for a member without samples.
    """
    # Phase 1: check the inputs.
    if policy.num_members != num_members or value_fn.num_members != num_members:
        raise ValueError(
            f"num_members={num_members} but the policy has {policy.num_members} and the value function "
            f"{value_fn.num_members} members"
        )
    if epochs < 1 or minibatch_size < 1:
        raise ValueError(f"epochs and minibatch_size must be at least 1, got {epochs} and {minibatch_size}")
    _check_batch(batch, num_members)
    _check_parameters(policy, value_fn, parameters, optimizer)
    member_index = batch["member_index"]
    num_samples = member_index.numel()

    # Phase 2: advantages, standardised per member over the whole batch (RLlib 0.8 standardises per policy).
    advantages = batch["advantages"]
    if normalize_advantages:
        advantages = _normalize_advantages(advantages, member_index, num_members)

    # Phase 3: the stacked minibatch layout, fixed by the member counts: positions, masks, mean weights [S, P, M].
    member_rows = [torch.nonzero(member_index == member).squeeze(1) for member in range(num_members)]
    counts = torch.tensor([rows.numel() for rows in member_rows])  # [P]
    positions, mask = _minibatch_layout(counts, minibatch_size)
    dtype = batch["log_probs"].dtype
    weights = member_weights(mask, dtype).unbind(0)  # S x [P, M]: 1 / n on a member's n real slots, else 0
    step_counts = mask.sum(-1).to(dtype)  # [S, P]
    step_has_samples = (step_counts > 0).to(dtype)  # [S, P]
    step_members = (step_counts > 0).tolist()  # S x P bools: who takes an optimizer step at each step
    # Row N of every batch tensor is a zero pad row, where padded slots read (finite, and masked out).
    samples = {key: batch[key] for key in ("obs", "actions", "log_probs", "returns", "values", "mean", "log_std")}
    samples["advantages"] = advantages
    padded = {key: torch.cat([value, value.new_zeros(1, *value.shape[1:])]) for key, value in samples.items()}
    pad_row = torch.tensor([num_samples])

    # Phase 4: the running sums of the diagnostics.
    names = DIAGNOSTICS if kl_coef is not None else tuple(name for name in DIAGNOSTICS if name != "kl")
    totals = torch.zeros(len(names), num_members, dtype=dtype)  # [D, P], sample-weighted sums
    grad_norm_total = torch.zeros(num_members)

    for _ in range(epochs):
        # Phase 5: shuffle each member's samples and gather the whole batch into the layout [S, P, M, ...].
        rows = torch.cat([*_shuffled_rows(member_rows, generator), pad_row])[positions].view(-1)  # [S * P * M]
        epoch_batch = {  # S steps of [P, M, ...] each
            key: value.index_select(0, rows).view(*positions.shape, *value.shape[1:]).unbind(0)
            for key, value in padded.items()
        }
        for step in range(positions.shape[0]):
            minibatch = {key: value[step] for key, value in epoch_batch.items()}

            # Phase 6: forward every member at once, keeping what the backward pass needs.
            new_mean, new_log_std, policy_cache = policy.distribution_params_cached(minibatch["obs"])  # [P, M, A]
            new_values, value_cache = value_fn.forward_cached(minibatch["obs"])  # [P, M]

            # Phase 7: per-member losses and the gradient of their sum with respect to the network outputs; the
            # sum, as each member's gradient is then its own loss's.
            _, diagnostics, (grad_mean, grad_log_std, grad_values) = stacked_ppo_loss_gradients(
                new_mean, new_log_std, minibatch["actions"], minibatch["log_probs"], minibatch["advantages"],
                new_values, minibatch["values"], minibatch["returns"], weights=weights[step],
                clip_coef=clip_coef, vf_clip=vf_clip, vf_coef=vf_coef, ent_coef=ent_coef,
                old_mean=minibatch["mean"], old_log_std=minibatch["log_std"], kl_coef=kl_coef,
            )

            # Phase 8: backward into the gradient matrix (every .grad is overwritten), per-member clipping,
            # one optimizer step for the members with samples in this step.
            policy.backward_into_grads(policy_cache, grad_mean, grad_log_std)
            value_fn.backward_into_grads(value_cache, grad_values)
            if max_grad_norm is not None:
                grad_norm_total.addcmul_(parameters.clip_(max_grad_norm), step_has_samples[step])
            parameters.step(optimizer, step_members[step])

            # Phase 9: accumulate sample-weighted diagnostics (each a member mean, 0 without samples).
            totals.addcmul_(torch.stack([diagnostics[name] for name in names]), step_counts[step])

    # Phase 10: per-member means; 0 / 0 leaves NaN for a member that had no samples.
    results = dict(zip(names, totals / (epochs * counts.to(dtype))))
    if kl_coef is None:
        results["kl"] = torch.full((num_members,), torch.nan)
    if max_grad_norm is not None:
        results["grad_norm"] = grad_norm_total / (epochs * step_has_samples.sum(0))
    else:
        results["grad_norm"] = torch.full((num_members,), torch.nan)
    return results

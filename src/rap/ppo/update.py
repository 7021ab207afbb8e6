"""The PPO update over a population: epochs of minibatch steps, each member on its own samples.

Read top to bottom in phases (PureJaxRL style): check the batch, normalise advantages per member, then for every
epoch shuffle each member's samples, and for every minibatch run forward, loss, backward, clip, step; last,
average the diagnostics.
"""

from __future__ import annotations

import torch

from rap.nets import PopulationGaussianPolicy, PopulationValue, gaussian_entropy, gaussian_kl, gaussian_log_prob
from rap.ppo.grad_clip import clip_grad_norm_per_member, per_member_grad_norm
from rap.ppo.losses import member_mean, ppo_losses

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


def _normalize_advantages(advantages: torch.Tensor, member_index: torch.Tensor, num_members: int) -> torch.Tensor:
    """Standardise each member's advantages ``[N]`` over its own samples of the whole batch."""
    mean = member_mean(advantages, member_index, num_members)
    centred = advantages - mean[member_index]
    std = member_mean(centred**2, member_index, num_members).sqrt().clamp(min=_ADVANTAGE_STD_FLOOR)
    return centred / std[member_index]


def _shuffled_parts(
    member_rows: list[torch.Tensor], num_minibatches: int, generator: torch.Generator
) -> list[tuple[torch.Tensor, ...]]:
    """Shuffle each member's sample indices and split them into num_minibatches parts.

    Each member shuffles with its own generator, seeded from ``generator`` by a fixed number of draws, so a
    member's minibatches depend only on its own sample count, never on the other members'.
    """
    seeds = torch.randint(0, 2**62, (len(member_rows),), generator=generator)
    parts = []
    for rows, seed in zip(member_rows, seeds.tolist()):
        member_generator = torch.Generator().manual_seed(seed)
        shuffled = rows[torch.randperm(rows.numel(), generator=member_generator)]
        parts.append(torch.tensor_split(shuffled, num_minibatches))
    return parts


def ppo_update(
    policy: PopulationGaussianPolicy,
    value_fn: PopulationValue,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
    *,
    num_members: int,
    epochs: int,
    num_minibatches: int,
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

    Members may have unequal sample counts (one adversary is drawn uniformly per episode, REFERENCE 1). Every
    epoch splits each member's shuffled samples into ``num_minibatches`` parts, and minibatch step j holds part j
    of every member, laid out stacked ``[P, M, ...]`` (M = the largest part) so one batched kernel serves all
    members. So each member takes the same number of optimizer steps per epoch and its loss uses only its own
    samples; the member losses are summed (DESIGN decision 2). A member with fewer than num_minibatches samples
    has empty parts; on those steps its loss is 0, though Adam's momentum still moves it.

    ``kl_coef`` ``[P]`` (or None for no penalty) weights the KL(old || new) penalty; ``max_grad_norm`` (or None)
    clips each member's gradient norm over policy and value parameters together, as RLlib clips the whole
    model's gradient (REFERENCE 2: grad clip). The optimizer must hold ``policy`` and ``value_fn`` parameters.

    Returns per-member diagnostics, each ``[P]``: the sample-weighted means over all steps of ``ppo_losses``'
    ``loss``, ``policy_loss``, ``value_loss``, ``entropy``, ``clip_fraction``, ``approx_kl`` and ``kl`` (mean
    analytic KL, what ``update_kl_coef`` takes, as RLlib 0.8's controller), and ``grad_norm`` (mean norm before
    clipping over the steps where the member had samples); NaN for a member without samples.
    """
    # Phase 1: check the inputs.
    if policy.num_members != num_members or value_fn.num_members != num_members:
        raise ValueError(
            f"num_members={num_members} but the policy has {policy.num_members} and the value function "
            f"{value_fn.num_members} members"
        )
    if epochs < 1 or num_minibatches < 1:
        raise ValueError(f"epochs and num_minibatches must be at least 1, got {epochs} and {num_minibatches}")
    _check_batch(batch, num_members)
    member_index = batch["member_index"]

    # Phase 2: advantages, standardised per member over the whole batch (RLlib 0.8 standardises per policy).
    advantages = batch["advantages"]
    if normalize_advantages:
        advantages = _normalize_advantages(advantages, member_index, num_members)

    # Phase 3: each member's own sample indices.
    member_rows = [torch.nonzero(member_index == member).squeeze(1) for member in range(num_members)]
    params = [*policy.parameters(), *value_fn.parameters()]
    members = torch.arange(num_members)
    totals: dict[str, torch.Tensor] = {}
    total_samples = torch.zeros(num_members)
    grad_norm_total = torch.zeros(num_members)
    steps_with_samples = torch.zeros(num_members)

    for _ in range(epochs):
        # Phase 4: shuffle each member's samples; step j takes part j of every member.
        parts = _shuffled_parts(member_rows, num_minibatches, generator)
        for part in range(num_minibatches):
            member_parts = [member_parts[part] for member_parts in parts]
            part_sizes = torch.tensor([rows.numel() for rows in member_parts])
            max_part_size = int(part_sizes.max())
            if max_part_size == 0:
                continue

            # Phase 5: stacked minibatch [P, M]; padded slots are masked out of the loss.
            valid = torch.arange(max_part_size)[None, :] < part_sizes[:, None]  # [P, M]
            stacked_rows = torch.zeros(num_members, max_part_size, dtype=torch.long)
            stacked_rows[valid] = torch.cat(member_parts)
            rows = stacked_rows[valid]  # [B], member by member
            minibatch_members = members[:, None].expand_as(stacked_rows)[valid]  # [B]

            # Phase 6: forward every member at once.
            stacked_obs = batch["obs"][stacked_rows]  # [P, M, obs_dim]
            new_mean, new_log_std = policy.distribution_params(stacked_obs)  # [P, M, A]
            new_values = value_fn(stacked_obs)[valid]  # [B]
            new_mean, new_log_std = new_mean[valid], new_log_std[valid]  # [B, A]

            # Phase 7: per-member losses, summed so each member's gradient is its own loss's.
            losses, diagnostics = ppo_losses(
                gaussian_log_prob(new_mean, new_log_std, batch["actions"][rows]),
                batch["log_probs"][rows],
                advantages[rows],
                new_values,
                batch["values"][rows],
                batch["returns"][rows],
                member_index=minibatch_members,
                num_members=num_members,
                clip_coef=clip_coef,
                vf_clip=vf_clip,
                vf_coef=vf_coef,
                entropy=gaussian_entropy(new_log_std),
                ent_coef=ent_coef,
                kl=gaussian_kl(batch["mean"][rows], batch["log_std"][rows], new_mean, new_log_std),
                kl_coef=kl_coef,
            )

            # Phase 8: backward, per-member clipping, one optimizer step for all members.
            optimizer.zero_grad()
            losses.sum().backward()
            if max_grad_norm is None:
                grad_norms = per_member_grad_norm(params, num_members)
            else:
                grad_norms = clip_grad_norm_per_member(params, max_grad_norm, num_members)
            optimizer.step()

            # Phase 9: accumulate sample-weighted diagnostics.
            samples = diagnostics.pop("num_samples")
            for name, value in diagnostics.items():
                totals[name] = totals.get(name, torch.zeros(num_members)) + torch.nan_to_num(value) * samples
            total_samples += samples
            has_samples = (samples > 0).to(grad_norm_total)
            grad_norm_total += grad_norms * has_samples
            steps_with_samples += has_samples

    # Phase 10: per-member means; 0 / 0 leaves NaN for a member that had no samples.
    results = {name: total / total_samples for name, total in totals.items()}
    results["grad_norm"] = grad_norm_total / steps_with_samples
    return results

"""The PPO loss, one loss per population member (DESIGN decision 2).

Each member's loss is the mean over its own samples; the caller sums the members' losses (never averages them),
so a member's gradient is exactly the gradient of its own loss, whatever the other members' sample counts.

Three functions of the same loss:

- stacked (``stacked_ppo_losses``, the autograd reference): every per-sample input is ``[P, M]``, member p's
  samples in row p, padded to the widest member; ``weights`` ``[P, M]`` (``member_weights``) holds
  ``1 / n_p`` on member p's ``n_p`` real slots and 0 on padding, so a member's mean is one weighted sum over M;
- flat (``ppo_losses``): every per-sample input is ``[B]`` with ``member_index`` ``[B]``; it lays the samples out
  stacked and calls ``stacked_ppo_losses``;
- stacked with hand-derived gradients (``stacked_ppo_loss_gradients``, what ``ppo_update`` runs): the losses and
  diagnostics of ``stacked_ppo_losses`` together with d loss / d (mean, log_std, value), the network outputs, so
  no autograd graph is built. ``stacked_ppo_losses`` with autograd is its reference (tests/test_ppo.py).
"""

from __future__ import annotations

import math

import torch

from rap.nets import gaussian_entropy

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

# The per-member diagnostics of the loss, in the order ``stacked_ppo_losses`` returns them ("kl" only with kl).
DIAGNOSTICS = ("loss", "policy_loss", "value_loss", "entropy", "clip_fraction", "approx_kl", "kl")


def member_mean(values: torch.Tensor, member_index: torch.Tensor, num_members: int) -> torch.Tensor:
    """Mean of ``values`` ``[B]`` over each member's rows -> ``[P]``; 0 for a member without rows.

    Sums with ``index_add`` so each member's sum runs over its own rows in order, independent of the others.
    """
    counts = torch.bincount(member_index, minlength=num_members).to(values.dtype)
    sums = torch.zeros(num_members, dtype=values.dtype, device=values.device).index_add(0, member_index, values)
    return sums / counts.clamp(min=1.0)


def member_weights(mask: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Mean weights of a stacked layout: mask ``[..., P, M]`` bool (real slots) -> ``1 / n_p`` there, else 0.

    ``(x * weights).sum(-1)`` is then each member's mean of ``x`` over its own real slots (0 without any).
    """
    counts = mask.sum(-1, keepdim=True).clamp(min=1).to(dtype)
    return mask.to(dtype) / counts


def stacked_ppo_losses(
    new_log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    *,
    weights: torch.Tensor,
    clip_coef: float,
    vf_clip: float | None,
    vf_coef: float,
    entropy: torch.Tensor,
    ent_coef: float,
    kl: torch.Tensor | None = None,
    kl_coef: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-member PPO losses ``[P]`` and per-member diagnostics, from the stacked layout ``[P, M]``.

    Every per-sample input is ``[P, M]``: row p holds member p's samples, padded to M. ``weights`` ``[P, M]``
    (``member_weights``) is ``1 / n_p`` on member p's real slots and 0 on padded ones; padded slots may hold any
    finite values and never reach a loss, a diagnostic or a gradient. For member p, with means over its own
    samples only (RLlib 0.8's PPO loss, REFERENCE 2):

        loss_p = -mean(min(ratio * A, clip(ratio, 1 - clip_coef, 1 + clip_coef) * A))
                 + vf_coef * mean(max((V - R)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - R)^2))
                 + kl_coef_p * mean(kl) - ent_coef * mean(entropy)

    ``vf_clip=None`` drops the clipped branch (plain squared error). ``kl`` ``[P, M]`` is KL(old || new) per
    sample (``rap.nets.gaussian_kl``); ``kl_coef`` ``[P]`` weights it per member and may be None for no penalty
    (``kl`` is then only reported). A member without samples gets loss 0 and diagnostics 0.

    Diagnostics, each ``[P]`` and detached, in the order of ``DIAGNOSTICS``: ``loss``, ``policy_loss``,
    ``value_loss``, ``entropy``, ``clip_fraction`` (share of samples with ``|ratio - 1| > clip_coef``),
    ``approx_kl`` (the ``(ratio - 1) - log ratio`` estimator) and ``kl`` (mean analytic KL, only when given).
    """
    num_members = weights.shape[0]
    if kl_coef is not None and kl is None:
        raise ValueError("kl_coef was given without kl: pass the per-sample KL(old || new) to penalise")
    if kl_coef is not None and kl_coef.shape != (num_members,):
        raise ValueError(f"kl_coef must have shape [P={num_members}], got {tuple(kl_coef.shape)}")

    def mean_per_member(values: torch.Tensor) -> torch.Tensor:
        return (values * weights).sum(-1)

    # Padded slots get log ratio 0 (ratio 1), so nothing there can overflow into a loss or gradient.
    log_ratio = torch.where(weights > 0, new_log_prob - old_log_prob, 0.0)
    ratio = torch.exp(log_ratio)
    surrogate = torch.min(ratio * advantages, torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages)
    policy_loss = -mean_per_member(surrogate)

    value_error = (new_values - returns) ** 2
    if vf_clip is not None:
        # RLlib 0.8 clips the prediction around the rollout-time value (vf_clip_param, 100 in REFERENCE 2).
        clipped_values = old_values + torch.clamp(new_values - old_values, -vf_clip, vf_clip)
        value_error = torch.max(value_error, (clipped_values - returns) ** 2)
    value_loss = mean_per_member(value_error)

    mean_entropy = mean_per_member(entropy)
    losses = policy_loss + vf_coef * value_loss
    if ent_coef != 0.0:  # subtracting 0 * entropy would change nothing
        losses = losses - ent_coef * mean_entropy
    mean_kl = mean_per_member(kl) if kl is not None else None
    if kl_coef is not None:
        losses = losses + kl_coef * mean_kl

    with torch.no_grad():
        ratio_change = ratio - 1.0
        diagnostics = {
            "loss": losses.detach(),
            "policy_loss": policy_loss.detach(),
            "value_loss": value_loss.detach(),
            "entropy": mean_entropy.detach(),
            "clip_fraction": mean_per_member((ratio_change.abs() > clip_coef).to(ratio.dtype)),
            "approx_kl": mean_per_member(ratio_change - log_ratio),
        }
        if mean_kl is not None:
            diagnostics["kl"] = mean_kl.detach()
    return losses, diagnostics


def stacked_ppo_loss_gradients(
    new_mean: torch.Tensor,
    new_log_std: torch.Tensor,
    actions: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    *,
    weights: torch.Tensor,
    clip_coef: float,
    vf_clip: float | None,
    vf_coef: float,
    ent_coef: float,
    old_mean: torch.Tensor | None = None,
    old_log_std: torch.Tensor | None = None,
    kl_coef: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """``stacked_ppo_losses`` of a diagonal Gaussian policy, with the gradient of the summed losses by hand.

    Inputs are the networks' outputs in the stacked layout: ``new_mean``, ``new_log_std``, ``actions``,
    ``old_mean`` and ``old_log_std`` ``[P, M, A]``; the rest ``[P, M]``; ``weights`` ``[P, M]`` as in
    ``stacked_ppo_losses``. The KL(old || new) penalty is computed when ``kl_coef`` ``[P]`` is given, from the
    behaviour distribution (``old_mean``, ``old_log_std``). Returns ``(losses [P], diagnostics,
    (grad_mean [P, M, A], grad_log_std [P, M, A], grad_values [P, M]))``, the gradients being those of
    ``losses.sum()``; losses and diagnostics equal ``stacked_ppo_losses``' on the same inputs.

    Why by hand: a minibatch of 64 samples makes autograd's per-node bookkeeping cost more than the arithmetic
    (the update is most of a training iteration, BENCHMARKS.md). Where autograd splits a gradient between tied
    branches of a min or max, so does this (a tie inside the clip range gives the unclipped branch the whole
    gradient, since the clamp passes the other half through).
    """
    if kl_coef is not None and (old_mean is None or old_log_std is None):
        raise ValueError("kl_coef was given without old_mean and old_log_std: the KL penalty needs the old policy")
    real = weights > 0
    inv_std = torch.exp(-new_log_std)
    z = (actions - new_mean) * inv_std  # [P, M, A]
    new_log_prob = (-0.5 * z**2 - new_log_std - _LOG_SQRT_2PI).sum(-1)  # gaussian_log_prob's formula

    # Policy: d(-min(r A, clip(r) A)) / d log_prob is -r A where the unclipped term is the minimum, else 0.
    # Padded slots get log ratio 0 (ratio 1), so nothing there can overflow; their weight 0 drops them.
    log_ratio = torch.where(real, new_log_prob - old_log_prob, 0.0)
    ratio = torch.exp(log_ratio)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages
    surrogate = torch.minimum(unclipped, clipped)
    policy_loss = -(surrogate * weights).sum(-1)
    grad_log_prob = torch.where(unclipped <= clipped, unclipped * -weights, 0.0)[..., None]  # [P, M, 1]
    grad_mean = grad_log_prob * z * inv_std  # d log_prob / d mean = (a - mean) / std^2
    grad_log_std = grad_log_prob * (z**2 - 1.0)  # d log_prob / d log_std = z^2 - 1

    # Value: squared error, or RLlib 0.8's max with the error of the prediction clipped around the old value.
    error = new_values - returns
    value_error = error**2
    grad_value_error = 2.0 * error
    if vf_clip is not None:
        change = new_values - old_values
        clipped_error = old_values + torch.clamp(change, -vf_clip, vf_clip) - returns
        clipped_value_error = clipped_error**2
        grad_clipped = torch.where(change.abs() <= vf_clip, 2.0 * clipped_error, 0.0)
        grad_value_error = torch.where(value_error > clipped_value_error, grad_value_error,
                                       torch.where(value_error < clipped_value_error, grad_clipped,
                                                   0.5 * (grad_value_error + grad_clipped)))
        value_error = torch.maximum(value_error, clipped_value_error)
    value_loss = (value_error * weights).sum(-1)
    grad_values = grad_value_error * (vf_coef * weights)

    mean_entropy = (gaussian_entropy(new_log_std) * weights).sum(-1)
    losses = policy_loss + vf_coef * value_loss
    if ent_coef != 0.0:
        losses = losses - ent_coef * mean_entropy
        grad_log_std = grad_log_std - ent_coef * weights[..., None]  # d entropy / d log_std = 1 per action dim
    mean_kl = None
    if kl_coef is not None:
        # KL(old || new) = sum(log_std - old_log_std + (old_var + (old_mean - mean)^2) / (2 var) - 1/2)
        var_ratio = torch.exp(2.0 * (old_log_std - new_log_std))
        mean_gap = new_mean - old_mean
        inv_var = inv_std**2
        mean_term = mean_gap**2 * inv_var
        kl = (new_log_std - old_log_std + 0.5 * (var_ratio + mean_term - 1.0)).sum(-1)
        mean_kl = (kl * weights).sum(-1)
        losses = losses + kl_coef * mean_kl
        kl_weights = (kl_coef[:, None] * weights)[..., None]  # [P, M, 1]
        grad_mean = grad_mean + kl_weights * mean_gap * inv_var
        grad_log_std = grad_log_std + kl_weights * (1.0 - var_ratio - mean_term)

    ratio_change = ratio - 1.0
    diagnostics = {
        "loss": losses,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": mean_entropy,
        "clip_fraction": ((ratio_change.abs() > clip_coef).to(ratio.dtype) * weights).sum(-1),
        "approx_kl": ((ratio_change - log_ratio) * weights).sum(-1),
    }
    if mean_kl is not None:
        diagnostics["kl"] = mean_kl
    return losses, diagnostics, (grad_mean, grad_log_std, grad_values)


def ppo_losses(
    new_log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    *,
    member_index: torch.Tensor,
    num_members: int,
    clip_coef: float,
    vf_clip: float | None,
    vf_coef: float,
    entropy: torch.Tensor,
    ent_coef: float,
    kl: torch.Tensor | None = None,
    kl_coef: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Per-member PPO losses ``[P]`` and per-member diagnostics, from B samples in the flat layout.

    Every per-sample input is ``[B]``; ``member_index`` ``[B]`` long names the member that produced each sample.
    The loss is ``stacked_ppo_losses``' (see there): the samples are laid out ``[P, M]``, each member's in its own
    row in their order here. A member without samples gets loss 0 and NaN diagnostics.

    Diagnostics, each ``[P]`` and detached: ``loss``, ``policy_loss``, ``value_loss``, ``entropy``,
    ``clip_fraction``, ``approx_kl``, ``kl`` (mean analytic KL, when given) and ``num_samples``.
    """
    if kl_coef is not None and kl is None:
        raise ValueError("kl_coef was given without kl: pass the per-sample KL(old || new) to penalise")
    if kl_coef is not None and kl_coef.shape != (num_members,):
        raise ValueError(f"kl_coef must have shape [P={num_members}], got {tuple(kl_coef.shape)}")

    # Lay the samples out [P, M]: sample b goes to row member_index[b], at its rank among that member's samples.
    num_samples = torch.bincount(member_index, minlength=num_members)
    order = torch.argsort(member_index, stable=True)
    first_of_member = num_samples.cumsum(0) - num_samples
    slots = torch.empty_like(member_index)
    slots[order] = torch.arange(member_index.numel(), device=member_index.device) - first_of_member[member_index[order]]
    width = max(int(num_samples.max()), 1)
    mask = torch.zeros(num_members, width, dtype=torch.bool, device=member_index.device)
    mask[member_index, slots] = True

    def stacked(values: torch.Tensor) -> torch.Tensor:
        out = values.new_zeros(num_members, width)
        return out.index_put((member_index, slots), values)

    losses, diagnostics = stacked_ppo_losses(
        stacked(new_log_prob), stacked(old_log_prob), stacked(advantages), stacked(new_values),
        stacked(old_values), stacked(returns), weights=member_weights(mask, new_log_prob.dtype),
        clip_coef=clip_coef, vf_clip=vf_clip, vf_coef=vf_coef, entropy=stacked(entropy), ent_coef=ent_coef,
        kl=stacked(kl) if kl is not None else None, kl_coef=kl_coef,
    )
    has_samples = num_samples > 0
    diagnostics = {name: torch.where(has_samples, value, torch.nan) for name, value in diagnostics.items()}
    diagnostics["num_samples"] = num_samples.to(losses.dtype)
    return losses, diagnostics

"""The PPO loss, one loss per population member (DESIGN decision 2).

Each member's loss is the mean over its own samples; the caller sums the members' losses (never averages them),
so a member's gradient is exactly the gradient of its own loss, whatever the other members' sample counts.
"""

from __future__ import annotations

import torch


def member_mean(values: torch.Tensor, member_index: torch.Tensor, num_members: int) -> torch.Tensor:
    """Mean of ``values`` ``[B]`` over each member's rows -> ``[P]``; 0 for a member without rows.

    Sums with ``index_add`` so each member's sum runs over its own rows in order, independent of the others.
    """
    counts = torch.bincount(member_index, minlength=num_members).to(values.dtype)
    sums = torch.zeros(num_members, dtype=values.dtype, device=values.device).index_add(0, member_index, values)
    return sums / counts.clamp(min=1.0)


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
    """Per-member PPO losses ``[P]`` and per-member diagnostics, from B samples.

    Every per-sample input is ``[B]``; ``member_index`` ``[B]`` long names the member that produced each sample.
    For member p, with means over its own samples only (RLlib 0.8's PPO loss, REFERENCE 2):

        loss_p = -mean(min(ratio * A, clip(ratio, 1 - clip_coef, 1 + clip_coef) * A))
                 + vf_coef * mean(max((V - R)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - R)^2))
                 + kl_coef_p * mean(kl) - ent_coef * mean(entropy)

    ``vf_clip=None`` drops the clipped branch (plain squared error). ``kl`` ``[B]`` is KL(old || new) per sample
    (``rap.nets.gaussian_kl``); ``kl_coef`` ``[P]`` weights it per member and may be None for no penalty (``kl``
    is then only reported). A member without samples gets loss 0 and NaN diagnostics.

    Diagnostics, each ``[P]`` and detached: ``loss``, ``policy_loss``, ``value_loss``, ``entropy``,
    ``clip_fraction`` (share of samples with ``|ratio - 1| > clip_coef``), ``approx_kl`` (the
    ``(ratio - 1) - log ratio`` estimator), ``kl`` (mean analytic KL, when given) and ``num_samples``.
    """
    if kl_coef is not None and kl is None:
        raise ValueError("kl_coef was given without kl: pass the per-sample KL(old || new) to penalise")
    if kl_coef is not None and kl_coef.shape != (num_members,):
        raise ValueError(f"kl_coef must have shape [P={num_members}], got {tuple(kl_coef.shape)}")

    def mean_per_member(values: torch.Tensor) -> torch.Tensor:
        return member_mean(values, member_index, num_members)

    log_ratio = new_log_prob - old_log_prob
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
    losses = policy_loss + vf_coef * value_loss - ent_coef * mean_entropy
    mean_kl = mean_per_member(kl) if kl is not None else None
    if kl_coef is not None:
        losses = losses + kl_coef * mean_kl

    num_samples = torch.bincount(member_index, minlength=num_members).to(losses.dtype)
    has_samples = num_samples > 0
    with torch.no_grad():
        diagnostics = {
            "loss": losses,
            "policy_loss": policy_loss,
            "value_loss": value_loss,
            "entropy": mean_entropy,
            "clip_fraction": mean_per_member(((ratio - 1.0).abs() > clip_coef).to(ratio.dtype)),
            "approx_kl": mean_per_member((ratio - 1.0) - log_ratio),
        }
        if mean_kl is not None:
            diagnostics["kl"] = mean_kl
        diagnostics = {
            name: torch.where(has_samples, value.detach(), torch.nan) for name, value in diagnostics.items()
        }
        diagnostics["num_samples"] = num_samples
    return losses, diagnostics

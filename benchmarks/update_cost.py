"""Cost of one PPO update per sample and epoch: `rap.ppo.ppo_update` against an earlier implementation.

For P in {1, 3, 11} members and total minibatch sizes {66, 264, 1056, 4224} (K = N / size minibatch steps an
epoch), on N = 8448 samples of a 14-d observation and 3-d action, 64x64 tanh policy and value nets, fused Adam
(as the trainer builds them): microseconds per sample per epoch of `ppo_update(epochs=2)` after one warm-up
update. The members get equal shares of the samples, interleaved at random, so that both implementations split
each member into the same K minibatches (the baseline splits every member into K parts; `ppo_update` into
minibatches of `minibatch_size = size / P`, which with equal counts is the same K parts): same mathematics.

BASELINE below is a copy of an earlier `ppo_update` (autograd through the networks and the loss, per-step
gather/stack/cat of every batch tensor, flat losses with bincount/index_add member means, KL and per-parameter
grad norms always computed, Adam over every parameter tensor), with the previous network forward, kept only for
this comparison (input checks dropped). Both run in this process on identical
copies of the networks; every repeat runs every configuration, baseline then new, each cost is the median over
the repeats and each speedup the median of the repeats' baseline/new ratios, so that load on a shared machine
hits all alike. max|dW| is the largest weight difference between the two after the identical warm-up update:
rounding only, as the mathematics is the same.

    python benchmarks/update_cost.py [--repeats 5] [--members 1 3 11] [--minibatches 66 264 1056 4224]
                                     [--preset fast|paper] [--threads 1]

`--preset paper` uses the paper's loss settings (KL penalty, value clipping, no grad clipping, network log-std).
"""

from __future__ import annotations

import argparse
import copy
import math
import platform
import statistics
import time

import torch

from rap.nets import PopulationGaussianPolicy, PopulationValue
from rap.ppo import BATCH_KEYS, PopulationParameters, ppo_update

NUM_SAMPLES, OBS_DIM, ACT_DIM, EPOCHS = 8448, 14, 3, 2  # 8448 = 2^8 * 3 * 11

PRESETS = {
    "fast": dict(clip_coef=0.2, vf_clip=None, vf_coef=0.5, ent_coef=0.0, kl=None, max_grad_norm=0.5,
                 log_std_mode="state_independent", init="orthogonal"),
    "paper": dict(clip_coef=0.3, vf_clip=100.0, vf_coef=1.0, ent_coef=0.0, kl=0.2, max_grad_norm=None,
                  log_std_mode="network", init="xavier"),
}


# ---------------------------------------------------------------------------------------------------------------
# BASELINE: the previous implementation, copied (networks' forward, distributions, losses, clipping and the
# update; input checks and comments dropped), for comparison only.
# ---------------------------------------------------------------------------------------------------------------
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def _baseline_mlp(mlp, x):
    hidden = x
    last_layer = len(mlp.weights) - 1
    for layer, (weight, bias) in enumerate(zip(mlp.weights, mlp.biases)):
        hidden = torch.baddbmm(bias, hidden, weight)
        if layer != last_layer:
            hidden = mlp._activation(hidden)
    return hidden


def _baseline_distribution_params(policy, obs):
    out = _baseline_mlp(policy.net, obs)
    if policy.log_std_mode == "network":
        mean, raw_log_std = out.split(policy.act_dim, dim=-1)
        return mean, raw_log_std + policy.initial_log_std
    return out, policy.log_std[:, None, :].expand_as(out)


def _baseline_log_prob(mean, log_std, actions):
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - _LOG_SQRT_2PI).sum(-1)


def _baseline_entropy(log_std):
    return (log_std + 0.5 + _LOG_SQRT_2PI).sum(-1)


def _baseline_kl(mean_p, log_std_p, mean_q, log_std_q):
    var_ratio = torch.exp(2.0 * (log_std_p - log_std_q))
    mean_term = (mean_p - mean_q) ** 2 * torch.exp(-2.0 * log_std_q)
    return (log_std_q - log_std_p + 0.5 * (var_ratio + mean_term - 1.0)).sum(-1)


def _baseline_member_mean(values, member_index, num_members):
    counts = torch.bincount(member_index, minlength=num_members).to(values.dtype)
    sums = torch.zeros(num_members, dtype=values.dtype, device=values.device).index_add(0, member_index, values)
    return sums / counts.clamp(min=1.0)


def _baseline_losses(new_log_prob, old_log_prob, advantages, new_values, old_values, returns, *, member_index,
                     num_members, clip_coef, vf_clip, vf_coef, entropy, ent_coef, kl=None, kl_coef=None):
    def mean_per_member(values):
        return _baseline_member_mean(values, member_index, num_members)

    log_ratio = new_log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    surrogate = torch.min(ratio * advantages, torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages)
    policy_loss = -mean_per_member(surrogate)
    value_error = (new_values - returns) ** 2
    if vf_clip is not None:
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
            "loss": losses, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": mean_entropy,
            "clip_fraction": mean_per_member(((ratio - 1.0).abs() > clip_coef).to(ratio.dtype)),
            "approx_kl": mean_per_member((ratio - 1.0) - log_ratio),
        }
        if mean_kl is not None:
            diagnostics["kl"] = mean_kl
        diagnostics = {name: torch.where(has_samples, v.detach(), torch.nan) for name, v in diagnostics.items()}
        diagnostics["num_samples"] = num_samples
    return losses, diagnostics


def _baseline_grad_norm(params, num_members):
    squared_norms = torch.zeros(num_members)
    for param in params:
        if param.grad is None:
            continue
        squared_norms = squared_norms + param.grad.detach().reshape(num_members, -1).pow(2).sum(1).to(squared_norms)
    return squared_norms.sqrt()


def _baseline_clip(params, max_norm, num_members):
    params = [param for param in params if param.grad is not None]
    norms = _baseline_grad_norm(params, num_members)
    scales = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for param in params:
        param.grad.mul_(scales.to(param.grad).view(num_members, *([1] * (param.grad.dim() - 1))))
    return norms


def _baseline_normalize_advantages(advantages, member_index, num_members):
    mean = _baseline_member_mean(advantages, member_index, num_members)
    centred = advantages - mean[member_index]
    std = _baseline_member_mean(centred**2, member_index, num_members).sqrt().clamp(min=1e-4)
    return centred / std[member_index]


def _baseline_shuffled_parts(member_rows, num_minibatches, generator):
    seeds = torch.randint(0, 2**62, (len(member_rows),), generator=generator)
    parts = []
    for rows, seed in zip(member_rows, seeds.tolist()):
        member_generator = torch.Generator().manual_seed(seed)
        shuffled = rows[torch.randperm(rows.numel(), generator=member_generator)]
        parts.append(torch.tensor_split(shuffled, num_minibatches))
    return parts


def baseline_ppo_update(policy, value_fn, optimizer, batch, *, num_members, epochs, num_minibatches, clip_coef,
                        vf_clip, vf_coef, ent_coef, kl_coef, max_grad_norm, normalize_advantages=True, generator):
    member_index = batch["member_index"]
    advantages = batch["advantages"]
    if normalize_advantages:
        advantages = _baseline_normalize_advantages(advantages, member_index, num_members)
    member_rows = [torch.nonzero(member_index == member).squeeze(1) for member in range(num_members)]
    params = [*policy.parameters(), *value_fn.parameters()]
    members = torch.arange(num_members)
    totals = {}
    total_samples = torch.zeros(num_members)
    grad_norm_total = torch.zeros(num_members)
    steps_with_samples = torch.zeros(num_members)
    for _ in range(epochs):
        parts = _baseline_shuffled_parts(member_rows, num_minibatches, generator)
        for part in range(num_minibatches):
            member_parts = [member_parts[part] for member_parts in parts]
            part_sizes = torch.tensor([rows.numel() for rows in member_parts])
            max_part_size = int(part_sizes.max())
            if max_part_size == 0:
                continue
            valid = torch.arange(max_part_size)[None, :] < part_sizes[:, None]
            stacked_rows = torch.zeros(num_members, max_part_size, dtype=torch.long)
            stacked_rows[valid] = torch.cat(member_parts)
            rows = stacked_rows[valid]
            minibatch_members = members[:, None].expand_as(stacked_rows)[valid]
            stacked_obs = batch["obs"][stacked_rows]
            new_mean, new_log_std = _baseline_distribution_params(policy, stacked_obs)
            new_values = _baseline_mlp(value_fn.net, stacked_obs).squeeze(-1)[valid]
            new_mean, new_log_std = new_mean[valid], new_log_std[valid]
            losses, diagnostics = _baseline_losses(
                _baseline_log_prob(new_mean, new_log_std, batch["actions"][rows]), batch["log_probs"][rows],
                advantages[rows], new_values, batch["values"][rows], batch["returns"][rows],
                member_index=minibatch_members, num_members=num_members, clip_coef=clip_coef, vf_clip=vf_clip,
                vf_coef=vf_coef, entropy=_baseline_entropy(new_log_std), ent_coef=ent_coef,
                kl=_baseline_kl(batch["mean"][rows], batch["log_std"][rows], new_mean, new_log_std),
                kl_coef=kl_coef,
            )
            optimizer.zero_grad()
            losses.sum().backward()
            if max_grad_norm is None:
                grad_norms = _baseline_grad_norm(params, num_members)
            else:
                grad_norms = _baseline_clip(params, max_grad_norm, num_members)
            optimizer.step()
            samples = diagnostics.pop("num_samples")
            for name, value in diagnostics.items():
                totals[name] = totals.get(name, torch.zeros(num_members)) + torch.nan_to_num(value) * samples
            total_samples += samples
            has_samples = (samples > 0).to(grad_norm_total)
            grad_norm_total += grad_norms * has_samples
            steps_with_samples += has_samples
    results = {name: total / total_samples for name, total in totals.items()}
    results["grad_norm"] = grad_norm_total / steps_with_samples
    return results


# ---------------------------------------------------------------------------------------------------------------
# The benchmark.
# ---------------------------------------------------------------------------------------------------------------
def make_learner(num_members: int, preset: dict) -> tuple:
    """Policy, value function and their fused Adam, seeded so every call builds the same weights."""
    torch.manual_seed(0)
    policy = PopulationGaussianPolicy(num_members, OBS_DIM, ACT_DIM, (64, 64), init=preset["init"],
                                      log_std_mode=preset["log_std_mode"])
    value_fn = PopulationValue(num_members, OBS_DIM, (64, 64), init=preset["init"])
    return policy, value_fn


def make_batch(policy: PopulationGaussianPolicy, num_members: int) -> dict[str, torch.Tensor]:
    """N samples acted by ``policy``, N / P from each member, interleaved at random."""
    generator = torch.Generator().manual_seed(1)
    member_index = torch.randperm(NUM_SAMPLES, generator=generator) % num_members
    obs = torch.randn(NUM_SAMPLES, OBS_DIM, generator=generator)
    with torch.no_grad():
        draw = policy.sample(obs, member_index, generator=generator)
    batch = {"obs": obs, "actions": draw.actions, "log_probs": draw.log_prob, "member_index": member_index,
             "mean": draw.mean, "log_std": draw.log_std}
    for key in ("advantages", "returns", "values"):
        batch[key] = torch.randn(NUM_SAMPLES, generator=generator)
    assert set(batch) == set(BATCH_KEYS)
    return batch


class Runner:
    """One implementation on its own copy of the networks and optimizer state."""

    def __init__(self, update, policy, value_fn, batch, num_members, minibatch, preset):
        self.update, self.batch = update, batch
        self.policy, self.value_fn = copy.deepcopy(policy), copy.deepcopy(value_fn)
        params = [*self.policy.parameters(), *self.value_fn.parameters()]
        if update is ppo_update:  # as rap.train.Learner builds it: member rows, Adam per member row
            parameters = PopulationParameters(params, num_members)
            self.state = (parameters, torch.optim.Adam(parameters.members, lr=3e-4, eps=1e-5, fused=True))
            split = dict(minibatch_size=minibatch // num_members)
        else:
            self.state = (torch.optim.Adam(params, lr=3e-4, eps=1e-5, fused=True),)
            split = dict(num_minibatches=NUM_SAMPLES // minibatch)
        kl = preset["kl"]
        self.kwargs = dict(num_members=num_members, **split,
                           clip_coef=preset["clip_coef"], vf_clip=preset["vf_clip"], vf_coef=preset["vf_coef"],
                           ent_coef=preset["ent_coef"], max_grad_norm=preset["max_grad_norm"],
                           kl_coef=torch.full((num_members,), kl) if kl is not None else None)
        self.generator = torch.Generator().manual_seed(2)

    def run(self, epochs: int) -> float:
        start = time.perf_counter()
        self.update(self.policy, self.value_fn, *self.state, self.batch, epochs=epochs,
                    generator=self.generator, **self.kwargs)
        return time.perf_counter() - start

    def params(self) -> list[torch.Tensor]:
        return [*self.policy.parameters(), *self.value_fn.parameters()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--members", type=int, nargs="+", default=[1, 3, 11])
    parser.add_argument("--minibatches", type=int, nargs="+", default=[66, 264, 1056, 4224])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="fast")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    uneven = [(n, size) for n in args.members for size in args.minibatches
              if NUM_SAMPLES % size or size % n or (NUM_SAMPLES // n) % (size // n)]
    if uneven:
        parser.error(f"each minibatch size must divide N={NUM_SAMPLES} and split evenly over the members and their "
                     f"samples; not so for (members, minibatch) {uneven}")
    preset = PRESETS[args.preset]
    print(f"# update_cost: N={NUM_SAMPLES}, obs {OBS_DIM}, act {ACT_DIM}, 64x64 tanh policy + value, fused Adam, "
          f"{args.preset} preset {preset}; us per sample per epoch of ppo_update(epochs={EPOCHS}) after a warm-up, "
          f"median of {args.repeats} interleaved repeats; {torch.get_num_threads()} torch thread(s), "
          f"{platform.machine()}, torch {torch.__version__}")
    configs = [(num_members, minibatch) for num_members in args.members for minibatch in args.minibatches]
    runners, weight_gaps = {}, {}
    for num_members in args.members:
        policy, value_fn = make_learner(num_members, preset)
        batch = make_batch(policy, num_members)
        for minibatch in args.minibatches:
            pair = {name: Runner(update, policy, value_fn, batch, num_members, minibatch, preset)
                    for name, update in (("baseline", baseline_ppo_update), ("new", ppo_update))}
            for runner in pair.values():
                runner.run(epochs=1)  # warm-up, from identical weights and shuffles
            weight_gaps[num_members, minibatch] = max(
                (a - b).abs().max().item() for a, b in zip(pair["baseline"].params(), pair["new"].params()))
            runners[num_members, minibatch] = pair
    # Every repeat runs every configuration, baseline then new, so slow phases of the machine hit all alike.
    times = {(config, name): [] for config in configs for name in ("baseline", "new")}
    for _ in range(args.repeats):
        for config in configs:
            for name, runner in runners[config].items():
                times[config, name].append(runner.run(epochs=EPOCHS) / (NUM_SAMPLES * EPOCHS) * 1e6)
    cost = {key: statistics.median(values) for key, values in times.items()}
    print(f"{'P':>3} {'minibatch':>9} {'baseline':>9} {'new':>8} {'speedup':>8} {'max|dW|':>9}")
    for config in configs:
        # The speedup is the median of each repeat's baseline/new pair, run back to back: robust to load drift.
        speedup = statistics.median(b / n for b, n in zip(times[config, "baseline"], times[config, "new"]))
        print(f"{config[0]:>3} {config[1]:>9} {cost[config, 'baseline']:>9.2f} {cost[config, 'new']:>8.2f} "
              f"{speedup:>7.2f}x {weight_gaps[config]:>9.1e}")
    if 1 in args.members:
        print("# population cost, us/sample/epoch of P members over P = 1 on the same N samples:")
        for minibatch in args.minibatches:
            ratios = ", ".join(
                f"P={n}/P=1 new {cost[(n, minibatch), 'new'] / cost[(1, minibatch), 'new']:.2f} "
                f"(baseline {cost[(n, minibatch), 'baseline'] / cost[(1, minibatch), 'baseline']:.2f})"
                for n in args.members if n != 1
            )
            print(f"#   minibatch {minibatch}: {ratios}")

if __name__ == "__main__":
    main()

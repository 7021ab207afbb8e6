"""Where one PPO minibatch step's time goes: forward, loss and its gradient, backward, clipping, Adam.

One `ppo_update` minibatch step, split into the calls it makes (rap.ppo.update, phases 6-8), each timed alone
over many repeats on a fixed minibatch: P members x M samples, 14-d observation, 3-d action, 64x64 tanh policy
and value, the `fast` preset's loss (value clipping 0.2, no KL), per-member clipping at 0.5, fused Adam on the
member rows, 1 torch thread. Also counts the top-level torch ops of each piece (torch.profiler).

    python benchmarks/update_breakdown.py [--members 1] [--minibatch 64] [--repeats 500]
"""

from __future__ import annotations

import argparse
import platform
import time

import torch
from torch.profiler import ProfilerActivity, profile

from rap.nets import PopulationGaussianPolicy, PopulationValue
from rap.ppo import PopulationParameters, stacked_ppo_loss_gradients

OBS_DIM, ACT_DIM = 14, 3


def microseconds(fn, repeats: int) -> float:
    for _ in range(20):
        fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1e6


def top_level_ops(fn) -> int:
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        fn()
    return sum(1 for event in prof.events() if event.cpu_parent is None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--members", type=int, default=1)
    parser.add_argument("--minibatch", type=int, default=64, help="samples per member")
    parser.add_argument("--repeats", type=int, default=500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    members, width = args.members, args.minibatch
    policy, value_fn = PopulationGaussianPolicy(members, OBS_DIM, ACT_DIM), PopulationValue(members, OBS_DIM)
    parameters = PopulationParameters([*policy.parameters(), *value_fn.parameters()], members)
    optimizer = torch.optim.Adam(parameters.members, lr=3e-4, eps=1e-5, fused=True)
    shape = (members, width)
    obs, actions = torch.randn(*shape, OBS_DIM), torch.randn(*shape, ACT_DIM)
    old_log_prob, advantages, returns, old_values = (torch.randn(shape) for _ in range(4))
    weights = torch.full(shape, 1.0 / width)

    with torch.no_grad():
        def forward():
            return policy.distribution_params_cached(obs), value_fn.forward_cached(obs)

        (mean, log_std, policy_cache), (values, value_cache) = forward()

        def loss():
            return stacked_ppo_loss_gradients(mean, log_std, actions, old_log_prob, advantages, values, old_values,
                                              returns, weights=weights, clip_coef=0.2, vf_clip=0.2, vf_coef=0.5,
                                              ent_coef=0.0)

        _, _, (grad_mean, grad_log_std, grad_values) = loss()

        def backward():
            policy.backward_into_grads(policy_cache, grad_mean, grad_log_std)
            value_fn.backward_into_grads(value_cache, grad_values)

        pieces = {"forward": forward, "loss and its gradient": loss, "backward": backward,
                  "per-member clipping": lambda: parameters.clip_(0.5), "Adam": lambda: parameters.step(optimizer)}
        print(f"# update_breakdown: P={members} x M={width}, fast-preset loss, 1 torch thread, "
              f"{args.repeats} repeats; {platform.machine()}, torch {torch.__version__}")
        total = 0.0
        for name, fn in pieces.items():
            cost = microseconds(fn, args.repeats)
            total += cost
            print(f"{name:<22} {cost:7.0f} us  ({top_level_ops(fn)} top-level torch ops)")
        print(f"{'sum of the pieces':<22} {total:7.0f} us a minibatch step (ppo_update adds its loop's bookkeeping)")


if __name__ == "__main__":
    main()

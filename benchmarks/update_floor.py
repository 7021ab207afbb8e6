"""A lower bound on the fast preset's training iteration: the matrix products of its PPO update alone.

In the `fast` preset, RAP-3 on Hopper, an iteration's update is the agent's 10 epochs over 2048 samples in
minibatches of 64 (320 steps) and the population's: each of the 3 adversaries has about 683 samples, so 10
epochs of 11 stacked steps of [3, 64] samples. Each step is a forward and backward pass of the 64x64 tanh
policy (14 -> 3) and value (14 -> 1) networks. This times exactly those matrix products and activations
(`torch.baddbmm`/`torch.bmm`/`tanh`: nothing else, no loss, no optimizer, no data movement) on one thread, and
the physics-only rate of the preset's 32-env batch (benchmarks/physics_baseline.py), in this process. It prints
the best training/physics ratio an iteration could reach if everything else (the loss, Adam, the rollout's
policy inference, Python) cost nothing:

    ratio <= physics time / (physics time + agent's products + adversaries' products)

    python benchmarks/update_floor.py [--repeats 5]

Issue 3 asks for 0.60 at RAP-3. The products are timed on one thread, as the update runs: a second torch
thread slows products this small down (REFERENCE 6, threads), and the physics needs both cores.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from physics_baseline import time_rollout
from rap.nets import PopulationGaussianPolicy, PopulationValue
from rap.train.config import make_config

SAMPLES, EPOCHS = 2048, 10


def products_seconds(num_members: int, minibatch: int, steps: int, obs_dim: int, act_dim: int) -> float:
    """Seconds for `steps` stacked forward+backward products of P policy and value MLPs on [P, minibatch]."""
    torch.manual_seed(0)
    nets = [PopulationGaussianPolicy(num_members, obs_dim, act_dim).net, PopulationValue(num_members, obs_dim).net]
    x = torch.randn(num_members, minibatch, obs_dim)
    grads = [torch.randn(num_members, minibatch, net.out_dim) for net in nets]
    with torch.no_grad():
        for _ in range(3):
            _products(nets, x, grads)
        start = time.perf_counter()
        for _ in range(steps):
            _products(nets, x, grads)
        return time.perf_counter() - start


def _products(nets, x, grads) -> None:
    for net, grad_out in zip(nets, grads):
        _, layer_inputs = net.forward_cached(x)
        grad = grad_out
        for layer in range(len(net.weights) - 1, -1, -1):
            weight = net.weights[layer]
            torch.bmm(layer_inputs[layer].transpose(1, 2), grad)
            if layer > 0:
                grad = torch.bmm(grad, weight.transpose(1, 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = make_config("hopper", num_adversaries=3, preset="fast")
    obs_dim, act_dim = 14, 3  # Hopper: 11 observation + 3 previous action; 3 actuators
    minibatch, members = config.agent.minibatch_size, config.num_adversaries
    agent_steps = EPOCHS * SAMPLES // minibatch
    adversary_steps = EPOCHS * -(-SAMPLES // members // minibatch)  # ceil: each member's ~683 samples
    agent, adversaries, whole, physics = [], [], [], []
    for _ in range(args.repeats):
        agent.append(products_seconds(1, minibatch, agent_steps, obs_dim, act_dim))
        adversaries.append(products_seconds(members, minibatch, adversary_steps, obs_dim, act_dim))
        whole.append(products_seconds(1, SAMPLES, EPOCHS, obs_dim, act_dim))
        physics.append(SAMPLES / time_rollout("hopper", config.num_envs, config.physics_threads, 300))
    agent_s, adversaries_s, whole_s, physics_s = (statistics.median(v) for v in (agent, adversaries, whole, physics))
    print(f"# update_floor: hopper fast preset RAP-{members}, {EPOCHS} epochs x {SAMPLES} samples per learner, "
          f"1 torch thread; medians of {args.repeats}; {platform.machine()}, torch {torch.__version__}")
    print(f"agent's products, {agent_steps} steps of {minibatch}: {agent_s * 1e3:.1f} ms "
          f"({agent_s / agent_steps * 1e6:.0f} us a step; the same samples at minibatch {SAMPLES}: "
          f"{whole_s * 1e3:.1f} ms)")
    print(f"adversaries' products, {adversary_steps} steps of [{members}, {minibatch}]: {adversaries_s * 1e3:.1f} ms")
    print(f"physics of one iteration ({config.num_envs} envs x {config.rollout_len} steps, {config.physics_threads} "
          f"threads): {physics_s * 1e3:.1f} ms")
    print(f"best possible RAP-{members} training/physics ratio: agent's products alone "
          f"{physics_s / (physics_s + agent_s):.2f}, with the adversaries' "
          f"{physics_s / (physics_s + agent_s + adversaries_s):.2f} (target 0.60)")

if __name__ == "__main__":
    main()

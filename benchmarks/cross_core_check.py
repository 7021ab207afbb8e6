"""The JAX learning core against the PyTorch core it replaced (commit 040980c), whole training iterations at a time.

tests/test_ppo_reference.py pins one compiled update to the previous core's numbers. This script checks what that
test cannot: the rest of an iteration (the rollout, the truncation bootstrap, GAE, the reward scaling, the filters)
and the updates that follow the first (Adam's carried state, the annealed learning rate). Both cores train RAP-3
Hopper with the `fast` preset from the same initial weights, with the same action noise and the same minibatch
orders, and every iteration's batches, weights, Adam moments and filters are compared.

The only randomness of an iteration is replaced, in both cores, by one shared stream:

- action noise: one numpy stream (seed 123) drawn in call order, the agent's ``[E, A]`` then the adversaries'
  at every step (the JAX loop's `Trainer.action_noise`, replaced; both loops act T times a rollout);
- minibatch orders: recorded from the PyTorch core (each member's rows permuted by
  ``numpy.random.default_rng([learner, iteration, epoch, member])``) and handed to the JAX update.

Run (the old core needs torch and its own source tree; about 1 min each on 2 cores):

    git worktree add /tmp/rap-040980c 040980c
    python3 -m venv /tmp/rap-040980c/.venv
    /tmp/rap-040980c/.venv/bin/pip install torch==2.13.0 -e /tmp/rap-040980c
    PYTHONPATH=/tmp/rap-040980c/src /tmp/rap-040980c/.venv/bin/python benchmarks/cross_core_check.py \\
        record --out /tmp/torch_core.npz
    python benchmarks/cross_core_check.py compare /tmp/torch_core.npz

`compare` prints, per iteration and learner, the largest difference of each quantity next to its scale, then
replays the agent's last update as a plain loop (one `jax.grad` of `rap.ppo.losses.ppo_member_loss` and one
optax step per minibatch, no packing): the compiled update must equal that loop, and where the PyTorch core
parts from it the script names the first optimizer step that does and how close that minibatch's samples sit to
a clipping boundary, where float32 rounding picks the branch (BENCHMARKS.md, "The PyTorch core on more seeds,
and the two cores compared a whole iteration at a time").
"""

from __future__ import annotations

import argparse

import numpy as np

NOISE_SEED = 123
LEARNERS = ("agent", "adversaries")


def make_trainer():
    from rap.train.config import make_config
    from rap.train.loop import Trainer
    return Trainer(make_config("hopper", num_adversaries=3, preset="fast", total_steps=10**6, seed=0,
                               physics_threads=1))


def permuted_rows(learner: int, iteration: int, epoch: int, member: int, count: int) -> np.ndarray:
    return np.random.default_rng([learner, iteration, epoch, member]).permutation(count)


# --------------------------------------------------------------------------------------------- the old core
def record(out_path: str, iterations: int) -> None:
    """Runs under the PyTorch core (commit 040980c): writes its initial weights, every iteration's batches,
    weights, Adam moments, filters and minibatch orders, and the agent's weights after every optimizer step."""
    import torch

    import rap.ppo.grad_clip as grad_clip
    import rap.ppo.update as old_update
    import rap.train.learner as old_learner

    trainer = make_trainer()
    out: dict[str, np.ndarray] = {}
    learners = {"agent": trainer.agent, "adversaries": trainer.adversaries}

    def weights(prefix: str) -> None:
        for name, learner in learners.items():
            for net_name, net in (("policy", learner.policy.net), ("value", learner.value.net)):
                for layer, (w, b) in enumerate(zip(net.weights, net.biases)):
                    out[f"{prefix}/{name}/{net_name}/w{layer}"] = w.detach().numpy().copy()  # [P, in, out]
                    out[f"{prefix}/{name}/{net_name}/b{layer}"] = b.detach()[:, 0].numpy().copy()  # [P, out]
            out[f"{prefix}/{name}/log_std"] = learner.policy.log_std.detach().numpy().copy()  # [P, A]

    weights("init")
    noise = np.random.default_rng(NOISE_SEED)
    old_learner.torch.randn = lambda shape, generator=None: torch.from_numpy(
        noise.standard_normal(tuple(shape)).astype(np.float32))
    context = {"learner": 0, "iteration": 0, "epoch": 0}

    def shuffled_rows(member_rows, generator):
        epoch = context["epoch"]
        context["epoch"] += 1
        shuffled = [rows[torch.from_numpy(permuted_rows(context["learner"], context["iteration"], epoch, member,
                                                        rows.numel()))]
                    for member, rows in enumerate(member_rows)]
        out[f"orders/{context['iteration']}/{context['learner']}/{epoch}"] = torch.cat(shuffled).numpy().copy()
        return shuffled

    old_update._shuffled_rows = shuffled_rows
    agent_trace: list[np.ndarray] = []
    step = grad_clip.PopulationParameters.step

    def traced_step(self, optimizer, active=None):
        step(self, optimizer, active)
        if len(self.members) == 1:  # the agent's member row: every weight, flat
            agent_trace.append(self.members[0].detach().numpy().copy())

    grad_clip.PopulationParameters.step = traced_step
    for name, learner in learners.items():
        update = learner.update

        def recorded_update(batch, name=name, learner=learner, update=update):
            iteration = trainer.iteration
            for key, value in batch.items():
                out[f"batch/{iteration}/{name}/{key}"] = value.numpy().copy()
            state = learner.optimizer.state_dict()["state"]
            for member, moments in state.items():
                out[f"adam/{iteration}/{name}/m{member}"] = moments["exp_avg"].numpy().copy()
                out[f"adam/{iteration}/{name}/v{member}"] = moments["exp_avg_sq"].numpy().copy()
            context.update(learner=LEARNERS.index(name), iteration=iteration, epoch=0)
            return update(batch)

        learner.update = recorded_update
    for iteration in range(iterations):
        trainer.iterate()
        weights(f"after/{iteration}")
        for name, learner in learners.items():
            out[f"filter/{iteration}/{name}/mean"] = learner.normalizer.mean.numpy().copy()
            out[f"filter/{iteration}/{name}/var"] = learner.normalizer.var.numpy().copy()
    out["agent_trace"] = np.stack(agent_trace)  # [iterations * steps, S]
    out["iterations"] = np.array(iterations)
    np.savez_compressed(out_path, **out)
    print(f"recorded {iterations} iterations of the PyTorch core in {out_path}")


# --------------------------------------------------------------------------------------------- the new core
def flat_weights(params) -> np.ndarray:
    """One member's weights as one row ``[S]``, in the PyTorch core's parameter order (log-std, the policy's
    weights then biases, the value's weights then biases)."""
    policy, value = params["policy"], params["value"]
    leaves = [policy["log_std"], *policy["net"]["weights"], *policy["net"]["biases"], *value["net"]["weights"],
              *value["net"]["biases"]]
    return np.concatenate([np.asarray(leaf).ravel() for leaf in leaves])


def member_rows_of(params, num_members: int) -> np.ndarray:
    """Every member's `flat_weights` of stacked ``[P, ...]`` params: ``[P, S]``."""
    import jax
    return np.stack([flat_weights(jax.tree_util.tree_map(lambda x: x[p], params)) for p in range(num_members)])


def compare(record_path: str) -> None:
    import jax
    import jax.numpy as jnp

    import rap.ppo.update as new_update

    ref = np.load(record_path)
    iterations = int(ref["iterations"])
    trainer = make_trainer()
    learners = {"agent": trainer.agent, "adversaries": trainer.adversaries}
    for name, learner in learners.items():
        params = jax.tree_util.tree_map(np.asarray, learner.state.params)
        for net_name in ("policy", "value"):
            layers = range(len(params[net_name]["net"]["weights"]))
            params[net_name]["net"]["weights"] = tuple(ref[f"init/{name}/{net_name}/w{k}"] for k in layers)
            params[net_name]["net"]["biases"] = tuple(ref[f"init/{name}/{net_name}/b{k}"] for k in layers)
        params["policy"]["log_std"] = ref[f"init/{name}/log_std"]
        learner.state = learner.state._replace(params=jax.tree_util.tree_map(jnp.asarray, params))

    noise = np.random.default_rng(NOISE_SEED)

    def shared_noise(num_envs, action_dims):
        # the agent's draw, then the adversaries', each in float64 as the PyTorch core's recorded stream drew them
        return np.concatenate([noise.standard_normal((num_envs, dim)) for dim in action_dims],
                              axis=1).astype(np.float32)

    trainer.action_noise = shared_noise

    def recorded_orders(key, member_index, *, num_members, epochs):
        learner = 0 if num_members == 1 else 1
        return np.stack([ref[f"orders/{trainer.iteration}/{learner}/{e}"] for e in range(epochs)]).astype(np.int32)

    new_update.member_shuffles = recorded_orders
    seen: dict[str, np.ndarray] = {}
    last_agent_call = {}
    for name, learner in learners.items():
        update = learner.update

        def checked_update(batch, name=name, learner=learner, update=update):
            iteration = trainer.iteration
            for key, value in batch._asdict().items():
                seen[f"batch/{iteration}/{name}/{key}"] = np.asarray(value)
            moments = [s for s in jax.tree_util.tree_leaves(learner.state.opt_state, is_leaf=lambda x: hasattr(x, "mu"))
                       if hasattr(s, "mu")][0]
            mu, nu = member_rows_of(moments.mu, learner.num_members), member_rows_of(moments.nu, learner.num_members)
            for member in range(learner.num_members):
                if f"adam/{iteration}/{name}/m{member}" in ref:
                    seen[f"adam/{iteration}/{name}/m{member}"] = mu[member]
                    seen[f"adam/{iteration}/{name}/v{member}"] = nu[member]
            if name == "agent":
                last_agent_call.update(state=learner.state, batch=batch, learning_rate=learner.learning_rate,
                                       iteration=iteration)
            return update(batch)

        learner.update = checked_update
    for iteration in range(iterations):
        trainer.iterate()
        for name, learner in learners.items():
            params = jax.tree_util.tree_map(np.asarray, learner.state.params)
            for net_name in ("policy", "value"):
                for k, (w, b) in enumerate(zip(params[net_name]["net"]["weights"], params[net_name]["net"]["biases"])):
                    seen[f"after/{iteration}/{name}/{net_name}/w{k}"] = w
                    seen[f"after/{iteration}/{name}/{net_name}/b{k}"] = b
            seen[f"after/{iteration}/{name}/log_std"] = params["policy"]["log_std"]
            seen[f"filter/{iteration}/{name}/mean"] = learner.normalizer.mean
            seen[f"filter/{iteration}/{name}/var"] = learner.normalizer.var
    trainer.close()

    print(f"{'quantity':44s} {'max |jax - torch|':>18s} {'max |torch|':>12s}")
    for key in sorted(seen):
        if key not in ref:
            continue
        a, b = np.asarray(ref[key], np.float64), np.asarray(seen[key], np.float64).reshape(np.shape(ref[key]))
        print(f"{key:44s} {np.abs(a - b).max():18.3g} {np.abs(a).max():12.3g}")
    replay_agent_update(ref, last_agent_call, trainer.agent)


def replay_agent_update(ref, call: dict, agent) -> None:
    """The agent's last update again as a plain loop over minibatches; where the PyTorch core parts from it,
    the first step that does and the nearest clipping boundary in that step's minibatch."""
    from functools import partial

    import jax
    import jax.numpy as jnp

    from rap.nets.distributions import gaussian_log_prob
    from rap.nets.policies import member_distribution, member_value
    from rap.ppo.losses import ppo_member_loss
    from rap.ppo.update import _standardized_advantages, make_optimizer

    hp, spec, iteration = agent.hyperparams, agent.spec, call["iteration"]
    batch = jax.tree_util.tree_map(np.asarray, call["batch"])
    if hp.normalize_advantages:  # the update's own standardisation (over the whole batch; one member)
        count = len(batch.advantages)
        batch = batch._replace(advantages=np.asarray(_standardized_advantages(
            jnp.asarray(batch.advantages), jnp.zeros(count, jnp.int32), jnp.array([count]))))
    orders = np.stack([ref[f"orders/{iteration}/0/{e}"] for e in range(hp.epochs)])
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x[0]), call["state"].params)
    opt_state = jax.tree_util.tree_map(lambda x: jnp.asarray(x[0]), call["state"].opt_state)
    optimizer = make_optimizer(hp)
    grad = jax.value_and_grad(partial(ppo_member_loss, spec=spec, terms=hp.loss_terms), has_aux=True)
    learning_rate = call["learning_rate"]

    @jax.jit
    def step(params, opt_state, minibatch):
        weights = jnp.full(minibatch.log_probs.shape, 1.0 / minibatch.log_probs.shape[0], minibatch.log_probs.dtype)
        (_, _), grads = grad(params, minibatch, weights, 0.0)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return jax.tree_util.tree_map(lambda p, u: p - learning_rate * u, params, updates), opt_state

    size = hp.minibatch_size
    steps_per_epoch = batch.obs.shape[0] // size
    trace, minibatches = [], []
    for epoch in range(hp.epochs):
        for k in range(steps_per_epoch):
            rows = orders[epoch, k * size:(k + 1) * size]
            minibatch = jax.tree_util.tree_map(lambda x: jnp.asarray(x[rows]), batch)
            minibatches.append((params, minibatch))
            params, opt_state = step(params, opt_state, minibatch)
            trace.append(flat_weights(params))
    compiled = member_rows_of(jax.tree_util.tree_map(np.asarray, agent.state.params), 1)[0]
    print(f"\nthe agent's update of iteration {iteration} as a plain loop ({len(trace)} optimizer steps): "
          f"compiled update - plain loop, max {np.abs(compiled - trace[-1]).max():.3g}")
    torch_trace = ref["agent_trace"][iteration * len(trace):(iteration + 1) * len(trace)]
    parted = np.abs(torch_trace - np.stack(trace)).max(axis=1)
    print(f"PyTorch core - plain loop, max over the update {parted.max():.3g}")
    first = int(np.argmax(parted > 1e-5)) if (parted > 1e-5).any() else None
    if first is None:
        print("the PyTorch core follows the plain loop at every step (1e-5)")
        return
    before, minibatch = minibatches[first]
    mean, log_std = member_distribution(spec, before["policy"], minibatch.obs)
    values = np.asarray(member_value(spec, before["value"], minibatch.obs))
    ratio = np.exp(np.asarray(gaussian_log_prob(mean, log_std, minibatch.actions)) - np.asarray(minibatch.log_probs))
    value_step = np.abs(values - np.asarray(minibatch.values))
    print(f"they part at step {first} (epoch {first // steps_per_epoch}, minibatch {first % steps_per_epoch}): "
          f"{parted[first - 1] if first else 0:.3g} before it, {parted[first]:.3g} after; in that minibatch the "
          f"nearest |V - V_old| to the value clip {hp.vf_clip} is {np.abs(value_step - hp.vf_clip).min():.3g} away, "
          f"the nearest ratio to 1 +- {hp.clip_coef} is {np.abs(np.abs(ratio - 1) - hp.clip_coef).min():.3g} away")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    rec = commands.add_parser("record", help="run under the PyTorch core (040980c): record its iterations")
    rec.add_argument("--out", required=True)
    rec.add_argument("--iterations", type=int, default=2)
    cmp_ = commands.add_parser("compare", help="run under this core: replay and compare")
    cmp_.add_argument("record")
    args = parser.parse_args()
    if args.command == "record":
        record(args.out, args.iterations)
    else:
        compare(args.record)


if __name__ == "__main__":
    main()

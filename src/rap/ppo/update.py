"""The PPO update over a population as one compiled call: epochs of minibatch steps, each member on its own samples.

Read top to bottom in phases (PureJaxRL style): normalise advantages per member; per epoch, take each member's
shuffled samples; per minibatch step, gather every member's minibatch into the stacked layout ``[P, M, ...]``,
take each member's loss gradient (`jax.grad`, mapped over members with `jax.vmap`), clip it per member and step
Adam per member (optax, also mapped over members), keeping the members without a minibatch at this step as they
were; last, average the diagnostics and adapt the KL coefficients. `ppo_update` is jitted whole, so Python drives
iterations, not minibatches (DESIGN decision 8).

Fixed shapes, variable counts. A compiled function is specialised on its input shapes, and one adversary is
drawn per episode (REFERENCE 1), so each member's share of an iteration's N samples varies from iteration to
iteration. Every array here is sized by N and the minibatch size M, never by a member's count: member p splits
its n_p samples into K_p = ceil(n_p / M) minibatches (sizes differ by at most one, as `numpy.array_split`
splits them), and the loop runs max_p K_p steps (a `fori_loop` whose trip count is a traced value), each over
all P rows of M slots with a mask. So the work is about N samples per epoch whatever P is, and no
iteration recompiles.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from rap.nets import PolicySpec
from rap.ppo.kl_control import update_kl_coef
from rap.ppo.losses import DIAGNOSTICS, LossTerms, ppo_member_loss
from rap.util.errors import UserError

__all__ = ["PPOBatch", "PPOHyperParams", "PPOState", "init_ppo_state", "make_optimizer", "member_shuffles",
           "ppo_update", "ppo_update_with_orders"]

# RLlib 0.8 standardises advantages with std floored at 1e-4 (REFERENCE 2: the paper ran RLlib 0.8 PPO).
_ADVANTAGE_STD_FLOOR = 1e-4


class PPOBatch(NamedTuple):
    """N flat samples of a learner's P members (a pytree; the rollout's ``[T, E]`` flattened to N = T * E).

    obs          [N, obs_dim]  float  normalised, as the policy saw them
    actions      [N, A]        float  the sampled actions (before any clipping by the simulator)
    log_probs    [N]           float  their log-probability under the behaviour policy
    advantages   [N]           float  GAE advantages (standardised per member by the update)
    returns      [N]           float  value targets
    values       [N]           float  the behaviour value function's predictions
    mean         [N, A]        float  the behaviour distribution, for the KL term
    log_std      [N, A]        float
    member_index [N]           int32  the member that produced each sample (all 0 for the agent)
    """

    obs: jax.Array
    actions: jax.Array
    log_probs: jax.Array
    advantages: jax.Array
    returns: jax.Array
    values: jax.Array
    mean: jax.Array
    log_std: jax.Array
    member_index: jax.Array


@dataclass(frozen=True)
class PPOHyperParams:
    """What one PPO update does (hashable: the compiled update is specialised on it).

    Per member: ``epochs`` passes over its own samples in minibatches of at most ``minibatch_size``; the
    clipped surrogate with ``clip_coef``; value loss weighted ``vf_coef``, clipped around the old value by
    ``vf_clip`` (None: unclipped); entropy bonus ``ent_coef``; the adaptive KL penalty when ``kl_penalty``
    (coefficient in `PPOState`, adapted towards ``kl_target`` after each update); each member's gradient
    clipped to global norm ``max_grad_norm`` (None: unclipped) over policy and value together, as RLlib clips
    the whole model's gradient (REFERENCE 2); Adam with ``adam_eps``.
    """

    epochs: int = 10
    minibatch_size: int = 64
    clip_coef: float = 0.2
    vf_clip: float | None = None
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    kl_penalty: bool = False
    kl_target: float = 0.01
    max_grad_norm: float | None = 0.5
    adam_eps: float = 1e-5
    normalize_advantages: bool = True

    def __post_init__(self) -> None:
        checks = [
            (self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}"),
            (self.minibatch_size >= 1, f"minibatch_size must be >= 1, got {self.minibatch_size}"),
            (self.clip_coef > 0, f"clip_coef must be > 0, got {self.clip_coef}"),
            (self.vf_clip is None or self.vf_clip > 0, f"vf_clip must be > 0 or None, got {self.vf_clip}"),
            (self.max_grad_norm is None or self.max_grad_norm > 0,
             f"max_grad_norm must be > 0 or None, got {self.max_grad_norm}"),
            (self.adam_eps > 0, f"adam_eps must be > 0, got {self.adam_eps}"),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)

    @property
    def loss_terms(self) -> LossTerms:
        return LossTerms(self.clip_coef, self.vf_clip, self.vf_coef, self.ent_coef, self.kl_penalty)


class PPOState(NamedTuple):
    """A learner's trainable state (a pytree, every leaf with the member axis P first).

    params    {"policy": ..., "value": ...}, stacked `rap.nets` pytrees
    opt_state each member's optax state (clipping and Adam moments, step count [P])
    kl_coef   [P] the adaptive KL coefficients (unused without the penalty)
    """

    params: dict
    opt_state: optax.OptState
    kl_coef: jax.Array


def make_optimizer(hp: PPOHyperParams) -> optax.GradientTransformation:
    """One member's optimizer without its learning rate: global-norm clipping, then Adam's scaling.

    The learning rate is applied by the update (it is annealed per iteration, an input, not a constant).
    """
    adam = optax.scale_by_adam(eps=hp.adam_eps)
    return adam if hp.max_grad_norm is None else optax.chain(optax.clip_by_global_norm(hp.max_grad_norm), adam)


def init_ppo_state(params: dict, hp: PPOHyperParams, initial_kl_coef: float = 0.0) -> PPOState:
    """The state of a fresh learner: ``params`` stacked ``[P, ...]``, one optimizer state per member."""
    params = jax.tree_util.tree_map(jnp.asarray, params)
    num_members = jax.tree_util.tree_leaves(params)[0].shape[0]
    opt_state = jax.vmap(make_optimizer(hp).init)(params)
    dtype = jax.tree_util.tree_leaves(params)[0].dtype
    return PPOState(params, opt_state, jnp.full((num_members,), initial_kl_coef, dtype))


@partial(jax.jit, static_argnames=("num_members", "epochs"))
def member_shuffles(key, member_index, *, num_members: int, epochs: int):
    """Each epoch's sample order: ``[epochs, N]`` int32 indices into the batch, member-major.

    Row e lists member 0's samples in a random order, then member 1's, and so on. Each sample's sort key is a
    hash of (key, epoch, its member, its rank among that member's samples), so member p's order depends only on
    its own sample count, never on the other members' (members stay independent, DESIGN decision 2); a draw of
    shape ``[epochs, N]`` would not do, as its entries depend on N.
    """
    num_samples = member_index.shape[0]
    member_index = member_index.astype(jnp.int32)
    one_hot = member_index[:, None] == jnp.arange(num_members)  # [N, P]
    rank = (jnp.cumsum(one_hot, axis=0) - 1)[jnp.arange(num_samples), member_index]  # [N], within the member

    def sample_key(epoch_key, member, position):
        return jax.random.bits(jax.random.fold_in(jax.random.fold_in(epoch_key, member), position), (), jnp.uint32)

    def epoch_order(epoch):
        draws = jax.vmap(sample_key, in_axes=(None, 0, 0))(jax.random.fold_in(key, epoch), member_index, rank)
        return jnp.lexsort((draws, member_index))

    return jax.vmap(epoch_order)(jnp.arange(epochs)).astype(jnp.int32)


def _standardized_advantages(advantages, member_index, counts):
    """Each member's advantages ``[N]`` standardised over its own samples of the whole batch."""
    num_members = counts.shape[0]
    safe = jnp.maximum(counts, 1).astype(advantages.dtype)
    mean = jax.ops.segment_sum(advantages, member_index, num_members) / safe
    centred = advantages - mean[member_index]
    std = jnp.sqrt(jax.ops.segment_sum(centred**2, member_index, num_members) / safe)
    return centred / jnp.maximum(std, _ADVANTAGE_STD_FLOOR)[member_index]


def _select_members(active, new, old):
    """Leaf by leaf: member p's slice from ``new`` where ``active[p]``, else from ``old`` (leaves ``[P, ...]``)."""
    def pick(a, b):
        return jnp.where(active.reshape(-1, *([1] * (a.ndim - 1))), a, b)
    return jax.tree_util.tree_map(pick, new, old)


@partial(jax.jit, static_argnames=("spec", "hp"))
def ppo_update_with_orders(state: PPOState, batch: PPOBatch, orders, learning_rate, *, spec: PolicySpec,
                           hp: PPOHyperParams):
    """`ppo_update` with the epochs' sample orders given (``[epochs, N]``, as `member_shuffles` makes them).

    Returns ``(state, diagnostics)``; diagnostics are each ``[P]``: the sample-weighted means over all steps of
    the loss's `DIAGNOSTICS`, and ``grad_norm``, the mean norm before clipping over the steps where the member
    had samples. NaN for a member without samples.
    """
    num_members = state.kl_coef.shape[0]
    num_samples = batch.obs.shape[0]
    size = hp.minibatch_size
    dtype = batch.log_probs.dtype
    optimizer = make_optimizer(hp)
    member_index = batch.member_index.astype(jnp.int32)

    # Phase 1: per-member counts, the minibatch split, and advantages standardised per member (RLlib 0.8 does
    # so per policy); a zero row appended at index N is where padded slots read.
    counts = jnp.bincount(member_index, length=num_members)  # [P]
    num_parts = (counts + size - 1) // size  # [P], K_p
    base, extra = counts // jnp.maximum(num_parts, 1), counts % jnp.maximum(num_parts, 1)
    member_starts = jnp.cumsum(counts) - counts  # [P], where member p's samples start in an epoch's order
    advantages = batch.advantages
    if hp.normalize_advantages:
        advantages = _standardized_advantages(advantages, member_index, counts)
    padded = jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.zeros_like(x[:1])]),
                                    batch._replace(advantages=advantages))
    slots = jnp.arange(size)

    member_grad = jax.vmap(jax.value_and_grad(partial(ppo_member_loss, spec=spec, terms=hp.loss_terms),
                                              has_aux=True))
    member_step = jax.vmap(optimizer.update)

    def minibatch_step(step, carry):
        params, opt_state, totals, norm_total, order = carry
        # Phase 3: where every slot of this step reads from, and which slots are real (mask [P, M]).
        sizes = jnp.where(step < num_parts, base + (step < extra), 0)  # [P]
        starts = member_starts + step * base + jnp.minimum(step, extra)  # [P]
        mask = slots < sizes[:, None]  # [P, M]
        positions = jnp.clip(starts[:, None] + slots, 0, num_samples - 1)
        rows = jnp.where(mask, order[positions], num_samples)  # [P, M]
        minibatch = jax.tree_util.tree_map(lambda x: x[rows], padded)  # [P, M, ...]
        weights = mask.astype(dtype) / jnp.maximum(sizes, 1).astype(dtype)[:, None]

        # Phase 4: every member's loss gradient, clipped per member, one Adam step per member that has samples.
        (_, diagnostics), grads = member_grad(params, minibatch, weights, state.kl_coef)
        updates, new_opt_state = member_step(grads, opt_state, params)
        new_params = jax.tree_util.tree_map(lambda p, u: p - learning_rate * u, params, updates)
        active = sizes > 0
        params = _select_members(active, new_params, params)
        opt_state = _select_members(active, new_opt_state, opt_state)

        # Phase 5: sample-weighted running sums of the diagnostics.
        totals = totals + jnp.stack([diagnostics[name] for name in DIAGNOSTICS]) * sizes.astype(dtype)
        norm_total = norm_total + jax.vmap(optax.tree.norm)(grads) * active
        return params, opt_state, totals, norm_total, order

    def epoch(index, carry):
        params, opt_state, totals, norm_total = carry
        # Phase 2: this epoch's member-major shuffled order; max_p K_p steps cover every member's minibatches.
        carry = (params, opt_state, totals, norm_total, orders[index])
        params, opt_state, totals, norm_total, _ = jax.lax.fori_loop(0, num_parts.max(), minibatch_step, carry)
        return params, opt_state, totals, norm_total

    zeros = (jnp.zeros((len(DIAGNOSTICS), num_members), dtype), jnp.zeros((num_members,), dtype))
    params, opt_state, totals, norm_total = jax.lax.fori_loop(0, hp.epochs, epoch,
                                                              (state.params, state.opt_state, *zeros))

    # Phase 6: per-member means (0 / 0 is NaN for a member without samples) and the KL coefficients.
    diagnostics = dict(zip(DIAGNOSTICS, totals / (hp.epochs * counts.astype(dtype))))
    diagnostics["grad_norm"] = norm_total / (hp.epochs * num_parts.astype(dtype))
    kl_coef = update_kl_coef(state.kl_coef, diagnostics["kl"], hp.kl_target) if hp.kl_penalty else state.kl_coef
    return PPOState(params, opt_state, kl_coef), diagnostics


@partial(jax.jit, static_argnames=("spec", "hp"))
def ppo_update(state: PPOState, batch: PPOBatch, key, learning_rate, *, spec: PolicySpec, hp: PPOHyperParams):
    """One PPO update of a learner's P members on a batch of N samples: shuffle, then `ppo_update_with_orders`.

    Each member trains as its own PPO learner would, as RLlib 0.8 trains each policy of a multi-agent run on
    its own batch (REFERENCE 2: SGD minibatch 640): every epoch splits its shuffled samples into
    ceil(n_p / minibatch_size) minibatches and takes one optimizer step on each; the member losses are summed
    (DESIGN decision 2) and a member without a minibatch at a step is left out of that step, so a member's
    weights depend only on its own samples and its own shuffle. ``key`` is a JAX PRNG key; ``learning_rate``
    a scalar (annealed by the caller). Returns ``(state, diagnostics)`` (see `ppo_update_with_orders`).
    """
    orders = member_shuffles(key, batch.member_index, num_members=state.kl_coef.shape[0], epochs=hp.epochs)
    return ppo_update_with_orders(state, batch, orders, learning_rate, spec=spec, hp=hp)

"""The PPO update over a population as one compiled call: epochs of minibatch steps, each member on its own samples.

Read top to bottom in phases (PureJaxRL style): normalise advantages per member; per epoch, take each member's
shuffled samples; per minibatch step, gather every member's minibatch into the stacked layout ``[P, M, ...]``,
take each member's loss gradient (`jax.grad`, mapped over members with `jax.vmap`), clip it per member and step
Adam per member (optax, also mapped over members), keeping the members without a minibatch at this step as they
were; last, average the diagnostics and adapt the KL coefficients. `ppo_update_with_orders` is jitted whole, so
Python drives iterations, not minibatches (DESIGN decision 8); `ppo_update` draws the epochs' shuffles on the
host and makes that one call.

Fixed shapes, variable counts. A compiled function is specialised on its input shapes, and one adversary is
drawn per episode (REFERENCE 1), so each member's share of an iteration's N samples varies from iteration to
iteration. Every array here is sized by N, the minibatch size M and P, never by a member's count: member p splits
its n_p samples into K_p = ceil(n_p / M) minibatches (sizes differ by at most one, as `numpy.array_split`
splits them), and each step of the loop (a `fori_loop` whose trip count is a traced value) runs R rows of M
slots with a mask. So no iteration recompiles.

Packed rows. A member's minibatches must run one after another (each is an Adam step from the last one's
weights), but different members' are independent, so a step's R rows may hold any R different members. Laying
the members' minibatches end to end (K_0 of member 0, then K_1 of member 1, ...) and wrapping that line onto R
rows of S = max(max_p K_p, ceil(sum_p K_p / R)) steps (McNaughton's wrap-around rule for preemptive scheduling)
puts no member twice in one step, since K_p <= S; each member's minibatches keep their order because each one
is given the minibatch index of its step's rank among the member's steps. R = P is the lockstep layout instead:
row p is member p at every step (step j holds every member's minibatch j), so no weights or Adam states are
gathered or scattered, and a member whose minibatches have run out keeps its own by a select. The default R
(`rows_per_step`) is about half of P, because members' counts differ: at P = 11 on the fast preset K_p runs
from 0 to 7 and lockstep rows hold real samples in only about half their slots (docs/research/speed-history.md,
"Packed rows in the population's update"). A single learner (P = 1, the agent) is lockstep with every step real:
its update is plain minibatch SGD, about a tenth faster than through one packed row
(docs/research/speed-history.md, "The agent's update without packing, flat member weights, ...").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from rap.nets import PolicySpec
from rap.ppo.kl_control import update_kl_coef
from rap.ppo.losses import DIAGNOSTICS, LossTerms, ppo_member_loss
from rap.util.errors import UserError

__all__ = ["PPOBatch", "PPOHyperParams", "PPOState", "init_ppo_state", "make_optimizer", "member_shuffles",
           "ppo_update", "ppo_update_with_orders", "rows_per_step"]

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
    member_index [N]           int32  the member that produced each sample (all 0 for the agent); P, one past the
                                      last member, marks a sample of no member (an episode without an
                                      adversary), which no member's loss, count or statistics include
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


def member_shuffles(key, member_index, *, num_members: int, epochs: int) -> np.ndarray:
    """Each epoch's sample order: ``[epochs, N]`` int32 indices into the batch, member-major, drawn on the host.

    Row e lists member 0's samples in a random order, then member 1's, and so on. Member p's permutations of its
    own samples come from a numpy generator seeded by (``key``'s words, p), one epoch after another, so they
    depend only on its own sample count, never on the other members' (members stay independent, DESIGN
    decision 2). Drawn with numpy, not in the compiled update: XLA's CPU sort took 0.4 s of a 3.6 s profiled
    `paper` update to order 10 x 100k keys, numpy takes 26 ms (docs/research/speed-history.md, "The paper
    preset's remaining overheads"). ``key`` is a JAX PRNG key (raw ``uint32[2]`` or typed); ``member_index``
    ``[N]`` ints in [0, num_members).
    """
    key = jnp.asarray(key)
    words = np.asarray(jax.random.key_data(key) if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) else key)
    seed = [int(word) for word in words.reshape(-1)]
    member_index = np.asarray(member_index)
    own = np.argsort(member_index, kind="stable")  # member-major, each member's samples in batch order
    counts = np.bincount(member_index, minlength=num_members)[:num_members]
    ends = np.cumsum(counts)
    orders = np.zeros((epochs, len(member_index)), np.int32)  # positions of no member (index P) stay 0, unread
    for member in range(num_members):
        lo, hi = ends[member] - counts[member], ends[member]
        if hi > lo:  # every epoch's permutation of the member's own samples, from its own generator
            generator = np.random.default_rng([*seed, member])
            for epoch in range(epochs):
                orders[epoch, lo:hi] = own[lo:hi][generator.permutation(hi - lo)]
    return orders


def _standardized_advantages(advantages, member_index, counts):
    """Each member's advantages ``[N]`` standardised over its own samples of the whole batch."""
    num_members = counts.shape[0]
    safe = jnp.maximum(counts, 1).astype(advantages.dtype)
    mean = jax.ops.segment_sum(advantages, member_index, num_members) / safe
    centred = advantages - mean[member_index]
    std = jnp.sqrt(jax.ops.segment_sum(centred**2, member_index, num_members) / safe)
    return centred / jnp.maximum(std, _ADVANTAGE_STD_FLOOR)[member_index]


def rows_per_step(num_members: int) -> int:
    """The default R of the packed layout: half the members, rounded up, and at least 2 (at most P).

    R rows of S = max(max_p K_p, ceil(sum_p K_p / R)) steps hold every member's minibatches. A step's cost
    grows with its rows, and each step has a fixed part too (gathering and scattering the rows' weights and
    optimizer states, the loop): fewer rows fill more slots but take more steps. Measured on Hopper's own
    batches (`benchmarks/update_packing.py`, docs/research/speed-history.md, "Packed rows in the population's
    update"): at P = 11 (K_p from 0 to 7, 36-39 minibatches an epoch) R = 4-6 cost 0.62-0.66 of the lockstep
    R = 11 and R = 8 0.76; at P = 3, R = 2 costs 0.77-0.89 and R = 1 1.13-1.14, one-row steps paying their fixed
    part 34 times an epoch.
    """
    return min(num_members, max(2, math.ceil(num_members / 2)))


def _flat_members(params):
    """Stacked member pytrees (leaves ``[P, ...]``) -> ``([P, W] flat vectors, unravel)``, where ``unravel`` maps one
    member's ``[W]`` back to its pytree."""
    _, unravel = ravel_pytree(jax.tree_util.tree_map(lambda leaf: leaf[0], params))
    return jax.vmap(lambda member: ravel_pytree(member)[0])(params), unravel


def _shaped_like(params):
    """A predicate: does a node of another pytree have ``params``' structure (as Adam's moments do)?"""
    structure = jax.tree_util.tree_structure(params)
    return lambda node: jax.tree_util.tree_structure(node) == structure


def _flat_like(tree, params):
    """``tree`` (an optimizer state) with every subtree shaped like ``params`` made ``[P, W]`` (`_flat_members`)."""
    like_params = _shaped_like(params)
    return jax.tree_util.tree_map(lambda node: _flat_members(node)[0] if like_params(node) else node, tree,
                                  is_leaf=like_params)


def _unflat_like(flat_tree, tree, params, unravel):
    """Inverse of `_flat_like`: ``flat_tree``'s ``[P, W]`` parts back into the pytrees they were in ``tree``."""
    like_params = _shaped_like(params)
    return jax.tree_util.tree_map(lambda node, flat: jax.vmap(unravel)(flat) if like_params(node) else flat, tree,
                                  flat_tree, is_leaf=like_params)


def _gather(tree, index):
    """Rows ``index`` ``[R]`` of every leaf ``[P, ...]`` (indices past the end read member P - 1)."""
    return jax.tree_util.tree_map(lambda x: x[jnp.minimum(index, x.shape[0] - 1)], tree)


def _keep_unless(real, new, old):
    """Every leaf ``[P, ...]`` of ``new`` where ``real`` ``[P]``, of ``old`` elsewhere."""
    return jax.tree_util.tree_map(lambda n, o: jnp.where(real.reshape((-1,) + (1,) * (n.ndim - 1)), n, o), new, old)


def _scatter(tree, index, rows):
    """Every leaf of ``tree`` ``[P, ...]`` with ``rows`` ``[R, ...]`` written at ``index`` ``[R]``; an index of P
    (a padded row) writes nothing. The indices of real rows are distinct (one row per member a step)."""
    return jax.tree_util.tree_map(lambda x, r: x.at[index].set(r, mode="drop"), tree, rows)


@partial(jax.jit, static_argnames=("spec", "hp", "num_rows"))
def ppo_update_with_orders(state: PPOState, batch: PPOBatch, orders, learning_rate, *, spec: PolicySpec,
                           hp: PPOHyperParams, num_rows: int | None = None):
    """`ppo_update` with the epochs' sample orders given (``[epochs, N]``, as `member_shuffles` makes them).

    ``num_rows`` is R, the members a step trains at once (default `rows_per_step`; P gives the lockstep
    layout); the result does not depend on it beyond rounding. Returns ``(state, diagnostics)``; diagnostics
    are each ``[P]``: the sample-weighted means over all steps of the loss's `DIAGNOSTICS`, and ``grad_norm``,
    the mean norm before clipping over the steps where the member had samples. NaN for a member without samples.
    """
    num_members = state.kl_coef.shape[0]
    num_samples = batch.obs.shape[0]
    size = hp.minibatch_size
    if num_rows is None:
        num_rows = rows_per_step(num_members)
    if not 1 <= num_rows <= num_members:
        raise ValueError(f"num_rows must be in [1, {num_members}] (the members), got {num_rows}")
    dtype = batch.log_probs.dtype
    optimizer = make_optimizer(hp)
    member_index = batch.member_index.astype(jnp.int32)
    rates = jnp.broadcast_to(jnp.asarray(learning_rate, dtype), (num_members,))  # a scalar, or one per member [P]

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

    # The wrap-around layout (module docstring): member p's minibatches are slots [first_p, first_p + K_p) of a
    # line cut into rows of num_steps; slot t sits at row t // num_steps, step t % num_steps.
    total_parts = num_parts.sum()
    # R = P is the lockstep layout: row p is member p at every step, so the rows need no gather or scatter
    lockstep = num_rows == num_members
    num_steps = jnp.maximum(num_parts.max(), (total_parts + num_rows - 1) // num_rows)
    part_ends = jnp.cumsum(num_parts)  # [P]
    first_slot = part_ends - num_parts  # [P]
    first_row, first_step = first_slot // num_steps, first_slot % num_steps  # [P], where member p's first slot sits
    wrapped = jnp.maximum(first_step + num_parts - num_steps, 0)  # [P], its minibatches in the row below
    row_index = jnp.arange(num_rows)

    # Each member's weights, and each weight-shaped part of its optimizer state (Adam's moments), as one flat
    # vector [P, W]: a step's rows gather, scatter or keep three arrays rather than every leaf of three trees
    # (3-9% off the population's update at P = 3 and 11). A lone member's steps move no rows, so it keeps its
    # pytrees (flat, it gains nothing: docs/research/speed-history.md, "The agent's update without packing, flat
    # member weights").
    flatten = num_members > 1
    if flatten:
        start_params, unravel = _flat_members(state.params)
        start_opt_state = _flat_like(state.opt_state, state.params)
    else:
        start_params, start_opt_state, unravel = state.params, state.opt_state, None

    def member_loss(own_params, minibatch, weights, kl_coef):
        member_params = unravel(own_params) if flatten else own_params
        return ppo_member_loss(member_params, minibatch, weights, kl_coef, spec=spec, terms=hp.loss_terms)

    member_grad = jax.vmap(jax.value_and_grad(member_loss, has_aux=True))
    member_step = jax.vmap(optimizer.update)

    def minibatch_step(step, carry):
        params, opt_state, totals, norm_total, order = carry
        # Phase 3: which member each row trains (P for a padded row), which of its minibatches, where every slot
        # reads from, and which slots are real (mask [R, M]).
        if lockstep:  # row p: member p's minibatch `step`, if it has one
            real = step < num_parts  # [P]
            member, own, part = jnp.where(real, row_index, num_members), row_index, step
        else:
            slot = row_index * num_steps + step  # [R]
            real = slot < total_parts
            member = jnp.where(real, jnp.searchsorted(part_ends, slot, side="right"), num_members)  # [R]
            own = jnp.minimum(member, num_members - 1)
            part = jnp.where(row_index == first_row[own], step - first_step[own] + wrapped[own], step)  # [R], < K_p
        sizes = jnp.where(real, base[own] + (part < extra[own]), 0)  # [R]
        starts = member_starts[own] + part * base[own] + jnp.minimum(part, extra[own])  # [R]
        mask = slots < sizes[:, None]  # [R, M]
        positions = jnp.clip(starts[:, None] + slots, 0, num_samples - 1)
        rows = jnp.where(mask, order[positions], num_samples)  # [R, M]
        minibatch = jax.tree_util.tree_map(lambda x: x[rows], padded)  # [R, M, ...]
        weights = mask.astype(dtype) / jnp.maximum(sizes, 1).astype(dtype)[:, None]

        # Phase 4: each row's member's loss gradient, clipped per member, one Adam step per real row.
        row_params, row_opt_state = (params, opt_state) if lockstep else (_gather(params, member),
                                                                          _gather(opt_state, member))
        (_, diagnostics), grads = member_grad(row_params, minibatch, weights, state.kl_coef[own])
        updates, new_opt_state = member_step(grads, row_opt_state, row_params)
        row_rate = rates[own]  # [R], each row's member's rate
        new_params = jax.tree_util.tree_map(lambda p, u: p - row_rate.reshape((-1,) + (1,) * (u.ndim - 1)) * u,
                                            row_params, updates)
        if not lockstep:
            params, opt_state = _scatter(params, member, new_params), _scatter(opt_state, member, new_opt_state)
        elif num_members == 1:  # the loop runs K_0 steps: the one member has a minibatch at every one
            params, opt_state = new_params, new_opt_state
        else:  # a member whose minibatches ran out keeps its weights and Adam state
            params, opt_state = _keep_unless(real, new_params, params), _keep_unless(real, new_opt_state, opt_state)

        # Phase 5: sample-weighted running sums of the diagnostics, per member.
        row_totals = jnp.stack([diagnostics[name] for name in DIAGNOSTICS]) * sizes.astype(dtype)  # [D, R]
        totals = totals.at[:, member].add(row_totals, mode="drop")
        norm_total = norm_total.at[member].add(jax.vmap(optax.tree.norm)(grads), mode="drop")
        return params, opt_state, totals, norm_total, order

    def epoch(index, carry):
        params, opt_state, totals, norm_total = carry
        # Phase 2: this epoch's member-major shuffled order; num_steps steps cover every member's minibatches.
        carry = (params, opt_state, totals, norm_total, orders[index])
        params, opt_state, totals, norm_total, _ = jax.lax.fori_loop(0, num_steps, minibatch_step, carry)
        return params, opt_state, totals, norm_total

    zeros = (jnp.zeros((len(DIAGNOSTICS), num_members), dtype), jnp.zeros((num_members,), dtype))
    params, opt_state, totals, norm_total = jax.lax.fori_loop(0, hp.epochs, epoch,
                                                              (start_params, start_opt_state, *zeros))
    if flatten:
        params = jax.vmap(unravel)(params)
        opt_state = _unflat_like(opt_state, state.opt_state, state.params, unravel)

    # Phase 6: per-member means (0 / 0 is NaN for a member without samples) and the KL coefficients.
    diagnostics = dict(zip(DIAGNOSTICS, totals / (hp.epochs * counts.astype(dtype))))
    diagnostics["grad_norm"] = norm_total / (hp.epochs * num_parts.astype(dtype))
    kl_coef = update_kl_coef(state.kl_coef, diagnostics["kl"], hp.kl_target) if hp.kl_penalty else state.kl_coef
    return PPOState(params, opt_state, kl_coef), diagnostics


def ppo_update(state: PPOState, batch: PPOBatch, key, learning_rate, *, spec: PolicySpec, hp: PPOHyperParams,
               num_rows: int | None = None):
    """One PPO update of a learner's P members on a batch of N samples: shuffle on the host (`member_shuffles`),
    then one compiled call (`ppo_update_with_orders`).

    Each member trains as its own PPO learner would, as RLlib 0.8 trains each policy of a multi-agent run on
    its own batch (REFERENCE 2: SGD minibatch 640): every epoch splits its shuffled samples into
    ceil(n_p / minibatch_size) minibatches and takes one optimizer step on each; the member losses are summed
    (DESIGN decision 2) and a member without a minibatch at a step is left out of that step, so a member's
    weights depend only on its own samples and its own shuffle. ``key`` is a JAX PRNG key; ``learning_rate``
    a scalar, or ``[P]``, one per member (annealed or KL-adapted by the caller, `rap.ppo.adapt_learning_rate`);
    ``num_rows`` the packed layout's R. Returns ``(state, diagnostics)``; both as in `ppo_update_with_orders`.
    """
    orders = member_shuffles(key, batch.member_index, num_members=state.kl_coef.shape[0], epochs=hp.epochs)
    return ppo_update_with_orders(state, batch, jnp.asarray(orders), learning_rate, spec=spec, hp=hp,
                                  num_rows=num_rows)

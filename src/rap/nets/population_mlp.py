"""MLPs stacked over a population axis (DESIGN decision 2: the population is a tensor axis).

A member's MLP is a pytree ``{"weights": (W_0, ..., W_L), "biases": (b_0, ..., b_L)}`` with ``W_l``
``[in_l, out_l]`` and ``b_l`` ``[out_l]``; a population of P stacks every leaf on a leading axis
(``[P, in_l, out_l]``, ``[P, out_l]``). The forward pass is written for one member and `jax.vmap` maps it over
the population, so P members run as one batched matrix product per layer and RAP with 11 adversaries costs
about what 1 costs.

Initial weights are drawn with numpy from the run's seed, member after member, so that they do not depend on
JAX's random-number implementation and each member is an independent draw.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import jax.numpy as jnp
import numpy as np

__all__ = ["ACTIVATIONS", "INITS", "init_population_mlp", "mlp_forward"]

ACTIVATIONS: dict[str, Callable] = {"tanh": jnp.tanh, "relu": lambda x: jnp.maximum(x, 0.0)}
INITS = ("orthogonal", "xavier")


def _orthogonal(rng: np.random.Generator, fan_in: int, fan_out: int, gain: float) -> np.ndarray:
    """A (semi-)orthogonal ``[fan_in, fan_out]`` matrix times ``gain`` (Saxe et al. 2014; the QR construction
    with the sign fix that makes the draw uniform over orthogonal matrices)."""
    rows, cols = max(fan_in, fan_out), min(fan_in, fan_out)
    q, r = np.linalg.qr(rng.standard_normal((rows, cols)))
    q = q * np.sign(np.diag(r))
    return gain * (q if fan_in >= fan_out else q.T)


def _xavier_uniform(rng: np.random.Generator, fan_in: int, fan_out: int, gain: float) -> np.ndarray:
    """Glorot-uniform ``[fan_in, fan_out]``: U(-a, a), a = gain * sqrt(6 / (fan_in + fan_out))."""
    bound = gain * math.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-bound, bound, size=(fan_in, fan_out))


def init_population_mlp(rng: np.random.Generator, num_members: int, in_dim: int, out_dim: int,
                        hidden_sizes: Sequence[int] = (64, 64), *, init: str = "orthogonal",
                        out_gain: float = 1.0) -> dict:
    """P independent MLPs as one stacked pytree of float32 numpy arrays (weights ``[P, in, out]``, biases
    ``[P, out]``, biases zero).

    - ``"orthogonal"`` (fast preset, CleanRL/SB3 style): orthogonal matrices with gain sqrt(2) on hidden layers
      and ``out_gain`` on the last (0.01 for a policy mean, 1.0 for a value).
    - ``"xavier"`` (paper preset, Algorithm 1's RLlib models): Glorot-uniform with gain 1 on hidden layers and
      ``out_gain`` on the last.
    """
    if num_members < 1:
        raise ValueError(f"num_members must be at least 1, got {num_members}")
    if in_dim < 1 or out_dim < 1 or any(size < 1 for size in hidden_sizes):
        raise ValueError(f"layer sizes must be positive, got in_dim={in_dim}, hidden_sizes={tuple(hidden_sizes)}, "
                         f"out_dim={out_dim}")
    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    draw = _orthogonal if init == "orthogonal" else _xavier_uniform
    hidden_gain = math.sqrt(2.0) if init == "orthogonal" else 1.0
    sizes = [in_dim, *hidden_sizes, out_dim]
    weights, biases = [], []
    for layer, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        gain = out_gain if layer == len(sizes) - 2 else hidden_gain
        weights.append(np.stack([draw(rng, fan_in, fan_out, gain) for _ in range(num_members)]).astype(np.float32))
        biases.append(np.zeros((num_members, fan_out), dtype=np.float32))
    return {"weights": tuple(weights), "biases": tuple(biases)}


def mlp_forward(params: dict, x, activation: str = "tanh"):
    """One member's MLP: x ``[..., in]`` -> ``[..., out]``; the activation follows every layer but the last."""
    act = ACTIVATIONS[activation]
    last = len(params["weights"]) - 1
    for layer, (weight, bias) in enumerate(zip(params["weights"], params["biases"])):
        x = x @ weight + bias
        if layer != last:
            x = act(x)
    return x

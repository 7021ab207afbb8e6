"""Runs the compiled PPO update on the reference fixtures (tests/fixtures/make_ppo_reference.py) and prints, per
case, the largest relative difference of the final weights from the previous implementation's, as JSON.

Run by tests/test_ppo_reference.py in a subprocess with JAX_ENABLE_X64=1: the fixtures are float64, so the
comparison measures the mathematics, not float32 rounding.
"""

import ast
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rap.nets import PolicySpec
from rap.ppo import PPOBatch, PPOHyperParams, init_ppo_state, ppo_update_with_orders

FIXTURES = Path(__file__).parent / "fixtures"


def tree_of(arrays: dict, prefix: str) -> dict:
    def net(name):
        layers = sorted({int(k.split("/")[-1]) for k in arrays if k.startswith(f"{prefix}/{name}/weights/")})
        return {"weights": tuple(arrays[f"{prefix}/{name}/weights/{i}"] for i in layers),
                "biases": tuple(arrays[f"{prefix}/{name}/biases/{i}"] for i in layers)}
    policy = {"net": net("policy")}
    if f"{prefix}/policy/log_std" in arrays:
        policy["log_std"] = arrays[f"{prefix}/policy/log_std"]
    return {"policy": policy, "value": {"net": net("value")}}


def check(name: str) -> dict:
    arrays = dict(np.load(FIXTURES / f"ppo_reference_{name}.npz"))
    case = ast.literal_eval(str(arrays["case"]))
    start, final = tree_of(arrays, "start"), tree_of(arrays, "final")
    batch = PPOBatch(**{field: jnp.asarray(arrays[f"batch/{field}"]) for field in PPOBatch._fields})
    batch = batch._replace(member_index=batch.member_index.astype(jnp.int32))
    spec = PolicySpec(batch.obs.shape[1], batch.actions.shape[1], (64, 64), "tanh", case["log_std_mode"],
                      case["initial_log_std"])
    hp = PPOHyperParams(epochs=case["epochs"], minibatch_size=case["minibatch_size"], clip_coef=case["clip_coef"],
                        vf_clip=case["vf_clip"], vf_coef=case["vf_coef"], ent_coef=case["ent_coef"],
                        kl_penalty=case["kl_coef"] is not None, max_grad_norm=case["max_grad_norm"],
                        adam_eps=case["eps"])
    state = init_ppo_state(start, hp)
    if case["kl_coef"] is not None:
        state = state._replace(kl_coef=jnp.asarray(case["kl_coef"], jnp.float64))
    new_state, diagnostics = ppo_update_with_orders(state, batch, jnp.asarray(arrays["orders"], jnp.int32),
                                                    case["lr"], spec=spec, hp=hp)
    got, want, began = (jax.tree_util.tree_leaves(t) for t in (new_state.params, final, start))
    # relative to how far the update moved each tensor: a wrong step is then visible even where weights are large
    errors = [float(np.abs(np.asarray(g) - w).max() / np.abs(w - b).max()) for g, w, b in zip(got, want, began)]
    weight_errors = [float(np.abs(np.asarray(g) - w).max() / np.abs(w).max()) for g, w in zip(got, want)]
    diag = {k: float(np.max(np.abs(np.asarray(diagnostics[k]) - arrays[f"diagnostics/{k}"])
                            / np.maximum(np.abs(arrays[f"diagnostics/{k}"]), 1e-12)))
            for k in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl")}
    return {"dtype": str(got[0].dtype), "max_relative_to_step": max(errors),
            "max_relative_to_weight": max(weight_errors), "diagnostics": diag}


if __name__ == "__main__":
    names = sys.argv[1:] or ["fast_agent", "population"]
    print(json.dumps({name: check(name) for name in names}))

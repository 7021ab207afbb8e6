"""PPO as pure functions over arrays: GAE, the per-member loss, KL control, the compiled population update."""

from rap.ppo.gae import compute_gae
from rap.ppo.kl_control import ADAPTIVE_LR_BOUNDS, adapt_learning_rate, update_kl_coef
from rap.ppo.losses import DIAGNOSTICS, LossTerms, ppo_member_loss
from rap.ppo.update import (PPOBatch, PPOHyperParams, PPOState, init_ppo_state, make_optimizer, member_shuffles,
                            ppo_update, ppo_update_with_orders, rows_per_step)

__all__ = [
    "ADAPTIVE_LR_BOUNDS",
    "DIAGNOSTICS",
    "LossTerms",
    "PPOBatch",
    "PPOHyperParams",
    "PPOState",
    "adapt_learning_rate",
    "compute_gae",
    "init_ppo_state",
    "make_optimizer",
    "member_shuffles",
    "ppo_member_loss",
    "ppo_update",
    "ppo_update_with_orders",
    "rows_per_step",
    "update_kl_coef",
]

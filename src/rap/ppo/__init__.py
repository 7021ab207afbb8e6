"""PPO as pure functions over tensors: GAE, the per-member loss, KL control, per-member clipping, the update."""

from rap.ppo.gae import compute_gae
from rap.ppo.members import PopulationParameters, clip_grad_norm_per_member, per_member_grad_norm
from rap.ppo.kl_control import update_kl_coef
from rap.ppo.losses import member_mean, ppo_losses, stacked_ppo_loss_gradients
from rap.ppo.update import BATCH_KEYS, ppo_update

__all__ = [
    "BATCH_KEYS",
    "PopulationParameters",
    "clip_grad_norm_per_member",
    "compute_gae",
    "member_mean",
    "per_member_grad_norm",
    "ppo_losses",
    "ppo_update",
    "stacked_ppo_loss_gradients",
    "update_kl_coef",
]

"""Training: rollouts, the loop, method presets, checkpoints, resume and export."""

from rap.train.config import PPOConfig, TrainConfig, make_config
from rap.train.loop import Trainer
from rap.train.run import resume_run, start_run

__all__ = ["PPOConfig", "TrainConfig", "Trainer", "make_config", "resume_run", "start_run"]

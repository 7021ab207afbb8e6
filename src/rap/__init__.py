"""rap: robust reinforcement learning with adversarial populations (RAP, Vinitsky et al. 2020)."""

__version__ = "0.1.0"

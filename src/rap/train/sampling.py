"""Which adversary an env runs in its next episode: the population schedule.

- `uniform` (the paper, Algorithm 1): each episode's adversary is drawn uniformly from the P members.
- `worst-k`: the agent meets the K members it currently does worst against (the "percent worst" schedule of
  population-based RARL code, ROSE's `--algo_type percent_worst`; worst-k averaging in adversarial herding,
  arXiv 2306.07408; REFERENCE 10). Our definition:
  - each member's return estimate is an exponential moving average, with weight `ALPHA` on the newest, of the
    agent's (raw, undiscounted) return over the episodes that member ran; a member with no finished episode
    yet has no estimate and ranks worst, so every member is tried early;
  - an episode's adversary is, with probability `floor`, drawn uniformly from all P members (so that no member
    stops learning: each keeps at least floor / P of the episodes in expectation), and otherwise drawn
    uniformly from the K members with the lowest estimates (ties broken by member index).
Either schedule can leave a share of the episodes to the agent alone (`nominal_share`, ours, not the paper's:
docs/REFERENCE.md section 13): such an episode draws no member, `NO_ADVERSARY` (= P) stands in its place, and
no adversary acts or learns from it.

Every draw uses the trainer's numpy generator, so a run repeats from its seed and resumes exactly.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ALPHA", "SAMPLINGS", "AdversarySampler", "no_adversary"]

SAMPLINGS = ("uniform", "worst-k")
ALPHA = 0.1  # weight of the newest episode in a member's return estimate (about the last 10 episodes)


def no_adversary(num_members: int) -> int:
    """The member index of an episode without an adversary: P, one past the last member (the update ignores
    samples of index P: `rap.ppo.ppo_update`)."""
    return num_members


class AdversarySampler:
    """Draws each new episode's adversary and keeps the per-member return estimates (`worst-k`)."""

    def __init__(self, num_members: int, sampling: str = "uniform", worst_k: int | None = None,
                 floor: float = 0.2, nominal_share: float = 0.0):
        self.num_members = max(num_members, 1)
        self.sampling, self.worst_k, self.floor = sampling, worst_k, floor
        self.nominal_share = nominal_share
        self.estimates = np.full(self.num_members, np.nan)  # NaN: no finished episode yet
        self.started = np.zeros(self.num_members, dtype=np.int64)  # episodes started, this iteration

    def ranked_worst(self) -> np.ndarray:
        """The `worst_k` members with the lowest return estimates (no estimate counts as lowest)."""
        keys = np.where(np.isnan(self.estimates), -np.inf, self.estimates)
        return np.argsort(keys, kind="stable")[: self.worst_k]

    def draw(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Adversaries ``[count]`` int32 for episodes that start now."""
        if self.sampling == "uniform":
            members = rng.integers(self.num_members, size=count)
        else:
            worst = self.ranked_worst()
            uniform = rng.random(count) < self.floor
            members = np.where(uniform, rng.integers(self.num_members, size=count),
                               worst[rng.integers(len(worst), size=count)])
        members = members.astype(np.int32)
        if self.nominal_share > 0:  # drawn only then, so that a run without it repeats the draws of before
            members = np.where(rng.random(count) < self.nominal_share, no_adversary(self.num_members),
                               members).astype(np.int32)
        np.add.at(self.started, members[members < self.num_members], 1)
        return members

    def observe(self, members: np.ndarray, returns: np.ndarray) -> None:
        """Fold in finished episodes: ``members`` ``[n]`` that ran them, the agent's ``returns`` ``[n]``."""
        for member, episode_return in zip(members.tolist(), returns.tolist()):
            if member >= self.num_members:  # an episode without an adversary ranks no member
                continue
            old = self.estimates[member]
            self.estimates[member] = episode_return if np.isnan(old) else (1 - ALPHA) * old + ALPHA * episode_return

    def metrics(self) -> dict[str, float]:
        """This iteration's share of started episodes and the return estimate per member; resets the shares."""
        total = max(int(self.started.sum()), 1)
        row = {}
        for member in range(self.num_members):
            row[f"adversary_{member}_share"] = round(float(self.started[member]) / total, 4)
            row[f"adversary_{member}_return_estimate"] = float(self.estimates[member])
        self.started[:] = 0
        return row

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"estimates": self.estimates.copy(), "started": self.started.copy()}

    def load_state_arrays(self, state: dict) -> None:
        estimates = np.asarray(state["estimates"], dtype=np.float64)
        if estimates.shape != self.estimates.shape:
            raise ValueError(f"sampler state for {estimates.shape} members, expected {self.estimates.shape}")
        self.estimates = estimates.copy()
        self.started = np.asarray(state["started"], dtype=np.int64).copy()

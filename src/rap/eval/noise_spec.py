"""`NoiseSpec`: one noise of the `noise` suite (rap.eval.noise), on its own so that a suite case can carry one
(rap.eval.suites.SuiteCase.noise) without the suite's module and the noise suite importing each other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rap.util.errors import UserError

__all__ = ["DEFAULT_NOISE_SCALES", "NOISE_DISTRIBUTIONS", "NOISE_TARGETS", "NoiseSpec"]

NOISE_TARGETS = ("observation", "action")
NOISE_DISTRIBUTIONS = ("gaussian", "uniform")
DEFAULT_NOISE_SCALES = (0.01, 0.05, 0.1, 0.2)


@dataclass(frozen=True)
class NoiseSpec:
    """Noise on `target` drawn from `distribution` with `scale` (Gaussian std or uniform half-width), on the
    episode steps t >= start with (t - start) % every == 0."""

    target: str
    distribution: str
    scale: float
    start: int = 0
    every: int = 1

    def __post_init__(self) -> None:
        if self.target not in NOISE_TARGETS:
            raise UserError(f"unknown noise target {self.target!r}; choose {' or '.join(NOISE_TARGETS)}")
        if self.distribution not in NOISE_DISTRIBUTIONS:
            raise UserError(f"unknown noise distribution {self.distribution!r}; choose "
                            f"{' or '.join(NOISE_DISTRIBUTIONS)}")
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise UserError(f"noise scales must be finite and >= 0, got {self.scale!r}")
        for name in ("start", "every"):
            value = getattr(self, name)
            lowest = 0 if name == "start" else 1
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
                raise UserError(f"noise {name} must be an integer >= {lowest}, got {value!r}")

    @property
    def label(self) -> str:
        """`observation gaussian 0.05` (with `from 100 every 5` for a schedule): the case's setting name."""
        schedule = "" if (self.start, self.every) == (0, 1) else f" from {self.start} every {self.every}"
        return f"{self.target} {self.distribution} {self.scale:g}{schedule}"

    def applies(self, step: int) -> bool:
        return step >= self.start and (step - self.start) % self.every == 0

    def draw(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        if self.distribution == "gaussian":
            return self.scale * rng.standard_normal(shape)
        return rng.uniform(-self.scale, self.scale, size=shape)

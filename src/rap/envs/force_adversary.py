"""The force adversary as data (`ForceAdversary`): bounded external forces on named bodies, and what a force
adversary's outputs mean (`ForceAdversary.forces`).

It sits below the robots (`rap.envs.robot_spec`, `rap.envs.robots`), because a robot's spec holds its default
force adversary; `rap.envs.adversaries` explains the adversary kinds, why a force adversary's output is scaled to
its bound rather than clipped, and where each robot's default comes from, and builds a robot's adversary with
any of its fields replaced (`force_adversary_for`). Both names are importable from there, as before.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from rap.util.errors import UserError

__all__ = ["FORCE_AXES", "ForceAdversary"]

# the six columns of a row of MuJoCo's xfrc_applied: force xyz, then torque xyz, world frame
FORCE_AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class ForceAdversary:
    """Bounded external forces on named bodies: what a force adversary's outputs mean.

    Attributes:
        bodies: the K bodies pushed, by name.
        axes: which entries of each body's `xfrc_applied` row the adversary sets (`FORCE_AXES`), the same for
            every body; the others stay 0.
        bound: the largest magnitude of each entry (N for forces, N m for torques); must be > 0.
    """

    bodies: tuple[str, ...]
    axes: tuple[str, ...]
    bound: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "bodies", tuple(self.bodies))
        object.__setattr__(self, "axes", tuple(self.axes))
        if not self.bodies:
            raise UserError("a force adversary needs at least one body to push (--force-bodies NAME[,NAME...])")
        if len(set(self.bodies)) != len(self.bodies):
            raise UserError(f"--force-bodies names a body twice: {', '.join(self.bodies)}")
        unknown = [axis for axis in self.axes if axis not in FORCE_AXES]
        if unknown or not self.axes or len(set(self.axes)) != len(self.axes):
            raise UserError(f"force axes must be distinct names from {', '.join(FORCE_AXES)}, got "
                            f"{', '.join(self.axes) or 'none'}")
        bound = self.bound
        if isinstance(bound, bool) or not isinstance(bound, numbers.Real) or not math.isfinite(bound) or bound <= 0:
            raise UserError(f"the force bound must be a finite number > 0 (newtons), got {bound!r} "
                            "(--force-bound N)")
        object.__setattr__(self, "bound", float(bound))

    @property
    def output_dim(self) -> int:
        """The adversary's output size: K bodies times the axes."""
        return len(self.bodies) * len(self.axes)

    @property
    def axis_columns(self) -> np.ndarray:
        """`[len(axes)]` the xfrc_applied columns the axes name."""
        return np.array([FORCE_AXES.index(axis) for axis in self.axes], dtype=np.int64)

    def forces(self, outputs: np.ndarray) -> np.ndarray:
        """Adversary outputs `[N, K * len(axes)]` (body-major) -> `xfrc_applied` rows `[N, K, 6]`:
        bound * clip(output, -1, 1) in the named columns, 0 elsewhere."""
        outputs = np.asarray(outputs, dtype=np.float64)
        if outputs.ndim != 2 or outputs.shape[1] != self.output_dim:
            raise ValueError(f"force adversary outputs must be [N, {self.output_dim}] ({len(self.bodies)} bodies x "
                             f"{len(self.axes)} axes), got {outputs.shape}")
        rows = np.zeros((outputs.shape[0], len(self.bodies), len(FORCE_AXES)))
        rows[:, :, self.axis_columns] = self.bound * np.clip(outputs, -1.0, 1.0).reshape(
            outputs.shape[0], len(self.bodies), len(self.axes))
        return rows

    def to_dict(self) -> dict:
        return {"bodies": list(self.bodies), "axes": list(self.axes), "bound": self.bound}

    @classmethod
    def from_dict(cls, data: dict) -> ForceAdversary:
        try:
            return cls(tuple(data["bodies"]), tuple(data["axes"]), data["bound"])
        except (KeyError, TypeError) as error:
            raise UserError(f"a force adversary is described by bodies, axes and bound; got {data!r}") from error

"""Adversary kinds as data: the paper's action adversary, and RARL's force adversary.

- `action` (the paper's NR-MDP perturbation, REFERENCE 1): the adversary outputs `[A]`, clipped to
  [-eps, eps] and added to the agent's action. Its bound is the robot's `adversary_strength`.
- `force` (RARL, Pinto et al. 2017; REFERENCE 10): the adversary outputs `[K * len(axes)]` numbers in
  [-1, 1], scaled by `bound` into external forces (newtons; torques in newton-metres) on K named bodies,
  written into MuJoCo's `xfrc_applied` (world frame) for the agent step they are given in. The agent's own
  action reaches the motors unperturbed.

Why a force adversary's output is scaled instead of clipped at the bound as the action adversary's is: a
Gaussian policy starts with unit standard deviation, so a raw output clipped at +-5 N would start out pushing
about +-1 N, a fifth of what it may, while an action adversary's raw output (eps = 0.25) saturates its bound
from the start. Scaling [-1, 1] to the bound gives the force adversary the same reach from its first
episode, and its exported ONNX file outputs [-1, 1] (`policy.json` records the bound).

The per-robot defaults are RARL's own environments' (`lerrel/gym-adv:gym/envs/adversarial/mujoco/`, the code
released with the RARL paper): a force on the torso in the sagittal plane (x and z), at most 5 N, for Hopper,
Walker2d and HalfCheetah; on the torso in x, y and z for Swimmer (5 N) and Humanoid (10 N). RARL's Ant
environment there has no adversary; Ant's default is RRLS's "uncertainty set provided by the RARL paper"
(`SuReLI/RRLS` README, `AntParamsBound.RARL`): x and y on the torso and the two front legs, each at most 3 N.
docs/REFERENCE.md section 10 records these sources and what they leave open (how much a 5 N push matters to a
16 kg Hopper).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from rap.util.errors import UserError

__all__ = ["ADVERSARY_KINDS", "FORCE_AXES", "ForceAdversary", "force_adversary_for"]

ADVERSARY_KINDS = ("action", "force")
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


def force_adversary_for(robot, bodies: tuple[str, ...] | None = None, bound: float | None = None,
                        axes: tuple[str, ...] | None = None) -> ForceAdversary:
    """The robot's default force adversary (`RobotSpec.force_adversary`) with any of its fields replaced;
    every body must be one of the robot's (a UserError lists them)."""
    from rap.envs.robots import get_robot, nominal_model  # robots imports this module for its defaults

    robot = get_robot(robot)
    default = robot.force_adversary
    spec = ForceAdversary(default.bodies if bodies is None else tuple(bodies),
                          default.axes if axes is None else tuple(axes),
                          default.bound if bound is None else bound)
    model = nominal_model(robot.name)
    names = [model.body(i).name for i in range(1, model.nbody) if model.body(i).name]
    for name in spec.bodies:
        if name not in names:
            raise UserError(f"unknown force body {name!r} for {robot.name}; its bodies are {', '.join(names)}")
    return spec

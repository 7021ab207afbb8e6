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

# the data type lives below the robots, whose specs hold their defaults; this module reads the robots (one
# direction only, tests/test_layers.py), and keeps both names importable from here
from rap.envs.force_adversary import FORCE_AXES, ForceAdversary
from rap.envs.robots import get_robot, nominal_model
from rap.util.errors import UserError

__all__ = ["ADVERSARY_KINDS", "FORCE_AXES", "ForceAdversary", "force_adversary_for"]

ADVERSARY_KINDS = ("action", "force")


def force_adversary_for(robot, bodies: tuple[str, ...] | None = None, bound: float | None = None,
                        axes: tuple[str, ...] | None = None) -> ForceAdversary:
    """The robot's default force adversary (`RobotSpec.force_adversary`) with any of its fields replaced;
    every body must be one of the robot's (a UserError lists them)."""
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

"""Training configurations: frozen dataclasses, presets not forks (DESIGN decision 5).

A run is described by a `TrainConfig`: which robot, how many adversaries (0 = plain PPO, 1 = one adversary,
n >= 2 = RAP), domain randomization or not, the budget and seed, and one `PPOConfig` each for the agent and the
adversaries. `make_config` resolves a preset into a full config; every run writes the resolved config.

Presets:
- `paper`: REFERENCE 2 exactly (RLlib 0.8 PPO as the paper ran it: 100k samples per iteration, minibatch 640,
  10 epochs, adaptive KL, value clip 100, Xavier init, network-output log-std), with the per-configuration
  (GAE lambda, learning rate) from the paper's validation-set selection. One deliberate difference: a
  time-limit end bootstraps from the final observation's value (`bootstrap_truncation=True`); the released code
  treated it as terminal, which `--no-bootstrap-truncation` reproduces.
- `fast`: CleanRL-style small-budget settings for 1-5M steps on a laptop (REFERENCE 2, last paragraph): 2048
  samples per iteration, minibatches of 64 (32 of them for the agent), 10 epochs. Measured on Hopper, these
  reach about twice the 1M-step return of 8192-sample iterations with minibatch 1024, at a higher update cost
  per sample (ad hoc, 13 Dec; no committed record holds the figure).

Minibatch sizes are per policy, as RLlib trains each policy of a multi-agent run on its own batch: adversary k
splits the samples of its own episodes into minibatches of `minibatch_size`, so with n adversaries each takes
about 1/n of the agent's optimizer steps.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
from dataclasses import dataclass, field

from rap.envs.adversaries import ADVERSARY_KINDS, ForceAdversary, force_adversary_for
from rap.envs.robots import get_robot
from rap.nets.policies import is_std_floor
from rap.ppo import PPOHyperParams
from rap.train.settings import convert_value, field_types, parse_assignment, read_settings_file, suggest
from rap.util.errors import UserError
from rap.util.names import DR, method_family

__all__ = ["FIELD_HELP", "LEARNERS", "PPOConfig", "TrainConfig", "PRESETS", "PAPER_LAMBDA_LR", "apply_settings",
           "config_from_dict", "describe_settings", "make_config", "setting_names", "settings_from_command_line"]

PRESETS = ("fast", "paper")
# the fast preset's choices of issue 23, by the validation grid on development seeds 0-4 (docs/DESIGN.md decision 11)
FAST_TARGET_KL = 0.01  # the KL-adaptive rate's target, both learners (REFERENCE 12)
FAST_AGENT_MIN_STD = 0.1  # the agent's std floor, std + 0.1 (REFERENCE 12, 15)
# robots whose floor the validation grid chose otherwise: Ant's eight actuators pay for 0.1 of added noise on
# every one (docs/research/learning-over-budget.md, "The candidate on HalfCheetah and Ant"), as the paper chose
# its lambda and rate per robot (REFERENCE 2)
FAST_AGENT_MIN_STD_BY_ROBOT: dict[str, float] = {"ant": 0.05}
FAST_NOMINAL_SHARE = 0.2  # with adversaries: the share of episodes without one (REFERENCE 13)
FAST_VALIDATION_EVERY = 100  # iterations between validations of the agent (rap.train.validation; DESIGN decision 12)
MAX_SEED = 2**31
INTEGER_FIELDS = ("num_adversaries", "total_steps", "seed", "num_envs", "rollout_len", "max_episode_steps",
                  "physics_threads", "checkpoint_every", "return_window", "validation_every", "validation_points",
                  "validation_episodes")


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters of one learner (the agent, or the adversary population)."""

    learning_rate: float = 3e-4  # the initial rate (annealed or KL-adapted from there)
    anneal_lr: bool = True
    lr_target_kl: float | None = None  # the KL-adaptive rate's target KL per update (REFERENCE 12); None: no adapting
    gamma: float = 0.99
    gae_lambda: float = 0.95
    epochs: int = 10
    minibatch_size: int = 64  # per member: each policy splits its own samples into minibatches this size
    clip_coef: float = 0.2
    vf_clip: float | None = None
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    kl_coef: float | None = None  # initial adaptive-KL coefficient; None: no KL penalty
    kl_target: float = 0.01
    max_grad_norm: float | None = 0.5
    hidden_sizes: tuple[int, ...] = (64, 64)
    init: str = "orthogonal"
    log_std_mode: str = "state_independent"
    initial_log_std: float = 0.0
    # a smooth floor on the action std, std + min_std (0: off; the fast preset floors its agent at 0.1). Without
    # it the fast preset's agent std fell to 0.04 by 5M steps, the paper preset's keeps 0.16 at 70M, and
    # robustness fell with it (docs/research/learning-over-budget.md, 'The ctrlrange clamp'); Brax floors its
    # std with softplus + 1e-3 (REFERENCE 11/12). rap.nets.PolicySpec applies it.
    min_std: float = 0.0
    adam_eps: float = 1e-5

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        checks = [
            (self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}"),
            (0 < self.gamma <= 1, f"gamma must be in (0, 1], got {self.gamma}"),
            (0 <= self.gae_lambda <= 1, f"gae_lambda must be in [0, 1], got {self.gae_lambda}"),
            (self.epochs >= 1, f"epochs must be >= 1, got {self.epochs}"),
            (self.minibatch_size >= 1, f"minibatch_size must be >= 1, got {self.minibatch_size}"),
            (self.clip_coef > 0, f"clip_coef must be > 0, got {self.clip_coef}"),
            (self.vf_coef >= 0, f"vf_coef must be >= 0, got {self.vf_coef}"),
            (self.ent_coef >= 0, f"ent_coef must be >= 0 (a bonus for entropy), got {self.ent_coef}"),
            (self.kl_coef is None or self.kl_coef >= 0, f"kl_coef must be >= 0 or none, got {self.kl_coef}"),
            (self.kl_target > 0, f"kl_target must be > 0, got {self.kl_target}"),
            (self.lr_target_kl is None or self.lr_target_kl > 0,
             f"lr_target_kl must be > 0 or none, got {self.lr_target_kl}"),
            (self.lr_target_kl is None or not self.anneal_lr,
             "lr_target_kl (the KL-adaptive rate) and anneal_lr are two schedules of one rate; set anneal_lr=false "
             "with it, or lr_target_kl=none"),
            (len(self.hidden_sizes) >= 1 and all(isinstance(size, numbers.Integral) and not isinstance(size, bool)
                                                 and size >= 1 for size in self.hidden_sizes),
             f"hidden_sizes must be one or more layer widths >= 1, got {list(self.hidden_sizes)}"),
            (self.init in ("orthogonal", "xavier"), f"init must be orthogonal or xavier, got {self.init!r}"),
            (self.log_std_mode in ("state_independent", "network"),
             f"log_std_mode must be state_independent or network, got {self.log_std_mode!r}"),
            (is_std_floor(self.min_std), f"min_std must be a finite number >= 0 (0: no floor), got {self.min_std!r}"),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)
        self.hyperparams  # validates the update's own constraints

    @property
    def hyperparams(self) -> PPOHyperParams:
        """What `rap.ppo.ppo_update` needs of this config (the ppo layer's own type)."""
        return PPOHyperParams(epochs=self.epochs, minibatch_size=self.minibatch_size, clip_coef=self.clip_coef,
                              vf_clip=self.vf_clip, vf_coef=self.vf_coef, ent_coef=self.ent_coef,
                              kl_penalty=self.kl_coef is not None, kl_target=self.kl_target,
                              max_grad_norm=self.max_grad_norm, adam_eps=self.adam_eps)


# REFERENCE 2: (GAE lambda, learning rate) per robot and number of adversaries, selected on the validation set;
# key "dr" is domain randomization. HalfCheetah has one table per friction range.
PAPER_LAMBDA_LR: dict[str, dict[int | str, tuple[float, float]]] = {
    "hopper": {0: (1.0, 5e-5), 1: (1.0, 5e-4), 2: (0.5, 5e-5), 3: (0.5, 5e-4), 5: (0.5, 5e-4), 7: (0.9, 5e-4),
               9: (1.0, 5e-5), 11: (0.9, 5e-4), DR: (0.9, 5e-4)},
    "halfcheetah/bad": {0: (0.95, 5e-4), 1: (0.95, 3e-4), 3: (0.9, 3e-4), 5: (0.9, 5e-4), DR: (1.0, 3e-4)},
    "halfcheetah/good": {0: (0.95, 5e-4), 1: (0.9, 5e-4), 3: (0.9, 3e-4), 5: (0.9, 3e-4), DR: (0.9, 5e-4)},
    "ant": {0: (0.5, 5e-4), 1: (0.5, 5e-4), 3: (0.5, 5e-4), 5: (0.5, 5e-4), DR: (0.9, 5e-5)},
}


@dataclass(frozen=True)
class TrainConfig:
    """One training run. Derived sizes are properties; `to_dict` is what `config.json` holds."""

    robot: str
    num_adversaries: int = 0
    domain_randomization: bool = False
    friction_range: str | None = None  # the robot's named friction range: evaluation's, and DR's unless below
    dr_friction_range: str | None = None  # DR over another named range than friction_range (method dr-RANGE)
    total_steps: int = 1_000_000
    seed: int = 0
    preset: str = "fast"
    num_envs: int = 64
    rollout_len: int = 128
    agent: PPOConfig = field(default_factory=PPOConfig)
    adversary: PPOConfig = field(default_factory=PPOConfig)
    adversary_strength: float | None = None
    observe_previous_action: bool = True
    # False: the adversary's push reaches the robot whole where the agent saturates (ours: REFERENCE 14)
    clamp_perturbed_action: bool = True
    normalize_rewards: bool = True
    bootstrap_truncation: bool = True
    max_episode_steps: int = 1000
    physics_threads: int = 2
    checkpoint_every: int = 10
    return_window: int = 20
    sampling: str = "uniform"  # the population schedule (rap.train.sampling): uniform or worst-k
    worst_k: int | None = None  # with worst-k: how many of the hardest members the agent meets
    sampling_floor: float = 0.2  # with worst-k: the probability that an episode draws uniformly from all members
    # the share of episodes the agent runs alone, with no adversary (ours, not the paper's: REFERENCE 13)
    nominal_share: float = 0.0
    adversary_kind: str = "action"  # the paper's action adversary, or RARL's force adversary (rap.envs.adversaries)
    force_bodies: tuple[str, ...] | None = None  # with force: the bodies pushed (None: the robot's default)
    force_bound: float | None = None  # with force: the bound in newtons (None: the robot's default)
    # the delivered agent (rap.train.validation, ours: docs/DESIGN.md decision 12): every `validation_every`
    # iterations and at the last, the agent runs `validation_episodes` episodes on each cell of a
    # `validation_points` x `validation_points` sub-grid of the validation grid, and the best is kept (0: none; the
    # last iterate is delivered, as the paper reports)
    validation_every: int = 0
    validation_points: int = 4
    validation_episodes: int = 3
    # keep every validated agent as validated/agent_<iteration>.onnx, so that another rule can choose among them
    # afterwards (`python -m rap_research choose`); off by default: the choice above needs only the best
    validation_keep_agents: bool = False
    # what was set by name beyond the preset (rap.train.settings), sorted (name, value) pairs: config.json's record
    settings: tuple[tuple[str, object], ...] = ()

    def __post_init__(self) -> None:
        get_robot(self.robot)
        object.__setattr__(self, "settings", tuple(sorted((str(name), _frozen(value))
                                                          for name, value in dict(self.settings).items())))
        if self.force_bodies is not None:  # a JSON list in config.json
            bodies = (self.force_bodies,) if isinstance(self.force_bodies, str) else self.force_bodies
            object.__setattr__(self, "force_bodies", tuple(bodies))
        for name in INTEGER_FIELDS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise UserError(f"{name} must be an integer, got {value!r}")
        checks = [
            (self.num_adversaries >= 0,
             f"the number of adversaries must be an integer >= 0, got {self.num_adversaries!r}"),
            (self.total_steps > 0, f"total steps must be > 0, got {self.total_steps}"),
            # one seed, one run: seeds beyond 2**31 would reach JAX's 32-bit keys (with their offsets) as
            # the key of a smaller seed
            (0 <= self.seed < MAX_SEED, f"seed must be an integer >= 0 and < 2**31, got {self.seed}"),
            (self.preset in PRESETS, f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}"),
            (self.num_envs >= 1, f"num_envs must be >= 1, got {self.num_envs}"),
            (self.rollout_len >= 1, f"rollout_len must be >= 1, got {self.rollout_len}"),
            (self.checkpoint_every >= 1, f"checkpoint_every must be >= 1, got {self.checkpoint_every}"),
            (self.adversary_strength is None or self.adversary_strength >= 0,
             f"adversary_strength must be >= 0, got {self.adversary_strength}"),
            (self.physics_threads >= 1, f"physics_threads must be >= 1, got {self.physics_threads}"),
            (self.max_episode_steps >= 1, f"max_episode_steps must be >= 1, got {self.max_episode_steps}"),
            (self.return_window >= 1, f"return_window must be >= 1, got {self.return_window}"),
            (self.validation_every >= 0,
             f"validation_every is iterations between validations of the agent, >= 0 (0: none), got "
             f"{self.validation_every}"),
            (2 <= self.validation_points <= 11,
             f"validation_points is the validation sub-grid's values per axis, from 2 to 11 (the grid's), got "
             f"{self.validation_points}"),
            (self.validation_episodes >= 1,
             f"validation_episodes is episodes per validation cell, >= 1, got {self.validation_episodes}"),
            (not self.validation_keep_agents or self.validation_every > 0,
             "validation_keep_agents keeps the agents that validation_every validates: set validation_every > 0 "
             "too"),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)
        if self.sampling not in ("uniform", "worst-k"):
            raise UserError(f"unknown sampling {self.sampling!r}; choose uniform or worst-k")
        if self.sampling == "worst-k":
            if self.num_adversaries < 1:
                raise UserError("worst-k sampling ranks adversaries: give --num-adversaries >= 1")
            if isinstance(self.worst_k, bool) or not isinstance(self.worst_k, numbers.Integral) or \
                    not 1 <= self.worst_k <= self.num_adversaries:
                raise UserError(f"--worst-k must be an integer from 1 to the number of adversaries "
                                f"({self.num_adversaries}), got {self.worst_k!r}")
            if not 0 < self.sampling_floor <= 1:
                raise UserError(f"sampling_floor must be in (0, 1] so that every member keeps learning, got "
                                f"{self.sampling_floor}")
        elif self.worst_k is not None:
            raise UserError("--worst-k goes with --sampling worst-k")
        if not 0 <= self.nominal_share < 1:
            raise UserError(f"nominal_share is the share of episodes without an adversary, in [0, 1); got "
                            f"{self.nominal_share}")
        if self.nominal_share > 0 and self.num_adversaries < 1:
            raise UserError("nominal_share leaves episodes without an adversary: give --num-adversaries >= 1")
        if self.adversary_kind not in ADVERSARY_KINDS:
            raise UserError(f"unknown adversary kind {self.adversary_kind!r}; choose {' or '.join(ADVERSARY_KINDS)}")
        if self.adversary_kind == "force":
            if self.num_adversaries < 1:
                raise UserError("--adversary force trains force adversaries: give --num-adversaries >= 1")
            self.force_adversary  # checks the bodies and the bound against the robot
        elif self.force_bodies is not None or self.force_bound is not None:
            raise UserError("--force-bodies and --force-bound go with --adversary force")
        if self.domain_randomization and self.num_adversaries:
            raise UserError("domain randomization is a baseline without adversaries: use "
                            "--num-adversaries 0 with --domain-randomization")
        get_robot(self.robot).named_friction_range(self.friction_range)
        if self.dr_friction_range is not None:
            if not self.domain_randomization:
                raise UserError("a DR friction range goes with domain randomization (method dr-RANGE, or "
                                "--domain-randomization)")
            get_robot(self.robot).named_friction_range(self.dr_friction_range)

    @property
    def training_friction_range(self) -> str | None:
        """The named friction range domain randomization draws from (REFERENCE 3)."""
        return self.friction_range if self.dr_friction_range is None else self.dr_friction_range

    @property
    def force_adversary(self) -> ForceAdversary | None:
        """The force adversary's bodies, axes and bound (the robot's defaults unless overridden); None for
        action adversaries."""
        if self.adversary_kind != "force":
            return None
        return force_adversary_for(self.robot, self.force_bodies, self.force_bound)

    @property
    def method(self) -> str:
        """`ppo` (no adversary), `adversary` (one), `rap` (n >= 2) or `dr` (domain randomization)."""
        return method_family(self.num_adversaries, self.domain_randomization)

    @property
    def samples_per_iteration(self) -> int:
        return self.num_envs * self.rollout_len

    @property
    def num_iterations(self) -> int:
        return math.ceil(self.total_steps / self.samples_per_iteration)

    @property
    def resolved_adversary_strength(self) -> float:
        if self.adversary_strength is not None:
            return float(self.adversary_strength)
        return get_robot(self.robot).adversary_strength

    def to_dict(self) -> dict:
        data = dataclasses.asdict(self)
        # the record of named settings, as a JSON object; left out when empty, so that a config of before it
        # existed and one with nothing set read the same
        data.pop("settings")
        if self.settings:
            data["settings"] = {name: list(value) if isinstance(value, tuple) else value
                                for name, value in self.settings}
        data["method"] = self.method
        data["samples_per_iteration"] = self.samples_per_iteration
        data["num_iterations"] = self.num_iterations
        data["adversary_strength"] = self.resolved_adversary_strength
        force = self.force_adversary
        data["force_adversary"] = None if force is None else force.to_dict()  # derived: the resolved defaults
        return data

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def config_from_dict(data: dict) -> TrainConfig:
    """Inverse of `TrainConfig.to_dict` (derived keys are dropped); raises ValueError on a malformed config."""
    for learner in ("agent", "adversary"):
        if isinstance(data.get(learner), dict) and "num_minibatches" in data[learner]:
            raise UserError(f"this run's config.json is from an older rap whose {learner} split its batch into "
                            "num_minibatches parts (now minibatch_size per member); retrain the run with this "
                            "version")
    try:
        known = {f.name for f in dataclasses.fields(TrainConfig)}
        values = {k: v for k, v in data.items() if k in known}
        values["agent"] = PPOConfig(**values["agent"])
        values["adversary"] = PPOConfig(**values["adversary"])
        if not isinstance(values.get("settings", {}), dict):
            raise TypeError("settings is not a JSON object")
        return TrainConfig(**values)
    except (KeyError, TypeError) as error:
        raise UserError(f"malformed run config ({error}); the run directory's config.json is damaged") from error


def _paper_ppo(robot: str, num_adversaries: int, domain_randomization: bool,
               friction_range: str | None) -> PPOConfig:
    cheetah = robot == "halfcheetah"
    table_key = f"halfcheetah/{friction_range or 'bad'}" if cheetah else robot
    if table_key not in PAPER_LAMBDA_LR:
        raise UserError(f"the paper ran no {robot} (its preset's GAE lambda and learning rate are the paper's "
                        f"selection for {', '.join(sorted({k.split('/')[0] for k in PAPER_LAMBDA_LR}))}); "
                        "use preset 'fast'")
    table = PAPER_LAMBDA_LR[table_key]
    key: int | str = DR if domain_randomization else num_adversaries
    if key not in table:
        # the paper tuned only the listed configurations; use the nearest tuned population size
        tuned = sorted(k for k in table if isinstance(k, int))
        key = min(tuned, key=lambda k: (abs(k - num_adversaries), k))
    gae_lambda, learning_rate = table[key]
    return PPOConfig(
        learning_rate=learning_rate, anneal_lr=False,
        gamma=0.99 if cheetah else 0.995, gae_lambda=gae_lambda,
        epochs=10, minibatch_size=640,  # SGD minibatch 640 per policy, each on its own samples (REFERENCE 2)
        clip_coef=0.2 if cheetah else 0.3, vf_clip=100.0, vf_coef=0.5 if cheetah else 1.0, ent_coef=0.0,
        kl_coef=1.0 if cheetah else 0.2, kl_target=0.01, max_grad_norm=0.5 if cheetah else None,
        hidden_sizes=(64, 64), init="xavier", log_std_mode="network", initial_log_std=0.0, adam_eps=1e-8,
    )


# ------------------------------------------------------------------------------------------- settings
LEARNERS = ("agent", "adversary")  # the learners whose PPOConfig a setting names as `agent.FIELD`, `adversary.FIELD`
# the run's identity, which make_config resolves the preset from: a setting of these is passed to it as an argument
CORE_FIELDS = ("robot", "num_adversaries", "total_steps", "seed", "preset", "domain_randomization",
               "friction_range", "dr_friction_range")

# What each field means (`rap settings`); a test keeps every field of TrainConfig and PPOConfig described here.
FIELD_HELP: dict[str, str] = {
    # TrainConfig
    "robot": "the robot (`rap robots`), or a robot file's path",
    "num_adversaries": "0: plain PPO; 1: one adversary; n >= 2: RAP with a population of n",
    "domain_randomization": "the DR baseline: a validation-grid cell per episode, no adversary (REFERENCE 3)",
    "friction_range": "the robot's named friction range for evaluation and DR (HalfCheetah: bad or good)",
    "dr_friction_range": "with DR: draw from this named friction range instead of friction_range",
    "total_steps": "env steps to train, rounded up to whole iterations",
    "seed": "seeds the weights, resets, adversary draws and action noise (0 <= seed < 2**31)",
    "preset": "fast (our small-budget default) or paper (REFERENCE 2 exactly)",
    "num_envs": "envs stepped together; samples per iteration = num_envs x rollout_len",
    "rollout_len": "steps per env per iteration",
    "adversary_strength": "the adversary's action bound eps (none: the robot's, REFERENCE 1)",
    "observe_previous_action": "append the previous perturbed action to the observation, as the paper did",
    "clamp_perturbed_action": "MuJoCo clamps agent + adversary to the actuators' range, as in the paper's code; "
                              "false widens the range by the adversary's bound (ours, REFERENCE 14)",
    "normalize_rewards": "divide rewards by the running std of the discounted return (learners only)",
    "bootstrap_truncation": "a time-limit end bootstraps from the final observation's value (DESIGN decision 3)",
    "max_episode_steps": "the time limit, in agent steps",
    "physics_threads": "MuJoCo threads stepping the batch",
    "checkpoint_every": "iterations between checkpoints",
    "return_window": "episodes in the logged moving-average return",
    "sampling": "each episode's adversary: uniform (the paper) or worst-k (rap.train.sampling)",
    "worst_k": "with worst-k: how many of the hardest members the agent meets",
    "sampling_floor": "with worst-k: the probability that an episode draws uniformly from all members",
    "nominal_share": "the share of episodes the agent runs alone, without an adversary (ours; REFERENCE 13); the "
                     "fast preset's is 0.2 with adversaries, 0 without",
    "adversary_kind": "action (the paper's bounded action) or force (RARL's external forces)",
    "force_bodies": "with force: the bodies pushed (none: the robot's default)",
    "force_bound": "with force: the largest force per axis in newtons (none: the robot's default)",
    "validation_every": "iterations between validations of the agent on a sub-grid of the validation grid; the run "
                        "delivers the best validated agent as agent.onnx (0: none, the last iterate; ours, "
                        "docs/DESIGN.md decision 12)",
    "validation_points": "the validation sub-grid's values per axis, both ends included (2-11; 11: the whole grid)",
    "validation_episodes": "sampled-action episodes per validation cell",
    "validation_keep_agents": "keep every validated agent in the run's validated/ folder, not only the best "
                              "(docs/RUN_DIR.md)",
    # PPOConfig, for agent.FIELD and adversary.FIELD
    "learning_rate": "Adam's learning rate (the initial one when annealed)",
    "anneal_lr": "decay the learning rate linearly to 0 over the run's iterations",
    "lr_target_kl": "adapt the learning rate to keep each update's KL near this: /1.5 above 2x, x1.5 below half, "
                    "within [1e-5, 1e-2] (REFERENCE 12); none: fixed or annealed",
    "gamma": "discount factor",
    "gae_lambda": "GAE's lambda",
    "epochs": "passes over the iteration's samples",
    "minibatch_size": "samples per minibatch, per member (each member splits its own samples)",
    "clip_coef": "PPO's ratio clip epsilon",
    "vf_clip": "clip the value around its old prediction by this much (none: unclipped)",
    "vf_coef": "weight of the value loss",
    "ent_coef": "weight of the entropy bonus (>= 0)",
    "kl_coef": "initial adaptive-KL penalty coefficient (none: no KL penalty)",
    "kl_target": "the adaptive KL penalty's target KL",
    "max_grad_norm": "clip each member's gradient to this global norm (none: unclipped)",
    "hidden_sizes": "hidden layer widths of the policy and value networks, e.g. 64,64",
    "init": "weight initialisation: orthogonal (CleanRL) or xavier (RLlib)",
    "log_std_mode": "state_independent (a learned vector) or network (the policy outputs it, RLlib)",
    "initial_log_std": "the policy's initial log standard deviation",
    "min_std": "a smooth floor on the action std: std + min_std (0: off; "
               "docs/research/learning-over-budget.md, 'The ctrlrange clamp')",
    "adam_eps": "Adam's epsilon",
}


def _frozen(value):
    """A setting's value as a config holds it: lists become tuples, so that the config stays hashable."""
    return tuple(value) if isinstance(value, list) else value


def _setting_types() -> dict:
    """Every settable dotted name and its type: TrainConfig's plain fields and each learner's PPO fields."""
    top = {name: kind for name, kind in field_types(TrainConfig).items() if name != "settings"}
    ppo = field_types(PPOConfig)
    return {**top, **{f"{learner}.{name}": kind for learner in LEARNERS for name, kind in ppo.items()}}


def setting_names() -> list[str]:
    """Every name `--set`, `--config`, a study's overrides and `make_config(settings=...)` accept."""
    return list(_setting_types())


def settings_from_command_line(config_file, assignments) -> dict:
    """`--config FILE` (a settings TOML; None for none) with `--set NAME=VALUE`s on top, each checked and typed
    (`check_settings`); UserError for a setting given twice by `--set`, an unknown name or a wrong type. Used by
    `rap train` and the research tool's `ladder`, so both read settings alike."""
    settings = check_settings(read_settings_file(config_file)) if config_file is not None else {}
    typed = [parse_assignment(text) for text in assignments]
    names = [name for name, _ in typed]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise UserError(f"--set gives {', '.join(twice)} more than once; give each setting once")
    settings.update(check_settings(dict(typed), from_text=True))
    return settings


def check_settings(settings: dict, *, from_text: bool = False) -> dict:
    """Settings (dotted name -> value) with each value converted to its field's type; UserError naming the
    first unknown name or wrong type. `from_text`: the values are the command line's strings."""
    types_by_name = _setting_types()
    out = {}
    for name, value in settings.items():
        if name not in types_by_name:
            raise UserError(f"unknown setting {name!r}{suggest(name, types_by_name)}; `rap settings` lists them")
        out[name] = convert_value(name, value, types_by_name[name], from_text=from_text)
    return out


def apply_settings(config: TrainConfig, settings: dict, record: dict | None = None) -> TrainConfig:
    """`config` with the named settings replaced (typed values; `check_settings` converts), recorded in
    `config.settings` (with `record`, those instead: make_config also records the identity settings it took as
    arguments). Range errors are the configs' own checks, named by the setting's learner."""
    settings = check_settings(settings)
    top = {name: value for name, value in settings.items() if "." not in name}
    learners = {}
    for learner in LEARNERS:
        fields = {name.split(".", 1)[1]: value for name, value in settings.items()
                  if name.startswith(learner + ".")}
        if fields:
            try:
                learners[learner] = dataclasses.replace(getattr(config, learner), **fields)
            except UserError as error:
                raise UserError(f"{learner}.{error}") from None
    record = {**dict(config.settings), **(settings if record is None else record)}
    return dataclasses.replace(config, **top, **learners, settings=tuple(record.items()))


def describe_settings(robot: str = "hopper", num_adversaries: int = 0) -> list[tuple[str, str, str, str]]:
    """(name, fast default, paper default, meaning) of every setting; the paper preset's (GAE lambda, learning
    rate) depend on the robot and the number of adversaries (REFERENCE 2)."""
    fast = make_config(robot, num_adversaries=num_adversaries, preset="fast")
    try:
        paper = make_config(robot, num_adversaries=num_adversaries, preset="paper")
    except UserError:  # a robot the paper did not run has no paper preset
        paper = None

    def value_of(config, name):
        if config is None:
            return "-"
        learner, _, field_name = name.rpartition(".")
        value = getattr(getattr(config, learner) if learner else config, field_name)
        if isinstance(value, tuple):
            return ",".join(map(str, value))
        return "none" if value is None else str(value).lower() if isinstance(value, bool) else f"{value:g}" \
            if isinstance(value, float) else str(value)

    return [(name, value_of(fast, name), value_of(paper, name), FIELD_HELP[name.rpartition(".")[2]])
            for name in setting_names()]


def make_config(robot: str, *, num_adversaries: int = 0, total_steps: int = 1_000_000, seed: int = 0,
                preset: str = "fast", domain_randomization: bool = False, friction_range: str | None = None,
                settings: dict | None = None, **overrides) -> TrainConfig:
    """The full config of a run from a preset.

    `settings` (dotted names, `{"agent.ent_coef": 0.01, "num_envs": 16}`; `rap settings` lists them) replace
    fields after the preset is resolved and are recorded in the config; a setting of the run's identity
    (`num_adversaries`, `seed`, ...) counts as the argument of that name. `overrides` replace any TrainConfig
    field (whole `agent=PPOConfig(...)` values included) without being recorded; a dotted name there is a
    setting. Unknown names are a UserError naming them."""
    settings = dict(settings or {})
    settings.update({name: overrides.pop(name) for name in [k for k in overrides if "." in k]})
    settings = check_settings(settings)
    known = {f.name for f in dataclasses.fields(TrainConfig)} - {"settings"}
    for name in overrides:
        if name not in known:
            raise UserError(f"unknown config field {name!r}{suggest(name, [*known, *setting_names()])}; "
                            "`rap settings` lists them")
    core = dict(robot=robot, num_adversaries=num_adversaries, total_steps=total_steps, seed=seed, preset=preset,
                domain_randomization=domain_randomization, friction_range=friction_range)
    recorded = dict(settings)
    for name in CORE_FIELDS:
        if name in settings:
            (core if name in core else overrides)[name] = settings.pop(name)
    config = _preset_config(**core, **overrides)
    return apply_settings(config, settings, record=recorded) if recorded else config


def _preset_config(robot: str, *, num_adversaries: int, total_steps: int, seed: int, preset: str,
                   domain_randomization: bool, friction_range: str | None, **overrides) -> TrainConfig:
    robot = get_robot(robot).key  # a robot file's path, so that a resumed run finds it again
    if preset not in PRESETS:
        raise UserError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if isinstance(num_adversaries, bool) or not isinstance(num_adversaries, int) or num_adversaries < 0:
        raise UserError(f"the number of adversaries must be an integer >= 0, got {num_adversaries!r}")
    common = dict(robot=robot, num_adversaries=num_adversaries, total_steps=total_steps, seed=seed, preset=preset,
                  domain_randomization=domain_randomization, friction_range=friction_range)
    if preset == "paper":
        # the paper selected DR's hyper-parameters per training range (REFERENCE 2)
        ppo = _paper_ppo(robot, num_adversaries, domain_randomization,
                         overrides.get("dr_friction_range") or friction_range)
        base = dict(num_envs=100, rollout_len=1000, agent=ppo, adversary=ppo, normalize_rewards=False,
                    checkpoint_every=1)
    else:
        # CleanRL's MuJoCo PPO (2048 samples per iteration, minibatch 64, 10 epochs, lr 3e-4 (annealed there), value
        # clipping 0.2 on normalised rewards), spread over 32 envs so that the physics runs batched; each
        # adversary takes minibatches of 64 of its own samples, as the paper's RLlib did at its own size.
        # Three changes keep a longer budget from giving a worse agent (issue 23; docs/DESIGN.md decision 11):
        # the rate adapts to a target KL instead of annealing over the budget (REFERENCE 12), the agent's std
        # is floored (std + 0.1, Ant's 0.05; REFERENCE 12 and 15), and the adversary's push reaches the robot unclamped
        # (REFERENCE 14). With adversaries, a fifth of the episodes run without one (REFERENCE 13): that is a
        # change of the method, so such runs are named `rap-N-nominal-20` (rap.util.names), and a study's
        # `rap-N` is the paper's RAP (its methods set nominal_share themselves).
        ppo = PPOConfig(minibatch_size=64, vf_clip=0.2, anneal_lr=False, lr_target_kl=FAST_TARGET_KL)
        floor = FAST_AGENT_MIN_STD_BY_ROBOT.get(robot, FAST_AGENT_MIN_STD)
        base = dict(num_envs=32, rollout_len=64, agent=dataclasses.replace(ppo, min_std=floor),
                    adversary=ppo, normalize_rewards=True, checkpoint_every=20, clamp_perturbed_action=False,
                    nominal_share=FAST_NOMINAL_SHARE if num_adversaries >= 1 else 0.0,
                    validation_every=FAST_VALIDATION_EVERY)
    base.update(common)
    base.update(overrides)
    return TrainConfig(**base)

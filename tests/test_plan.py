"""`rap experiment STUDY --plan` (issue 24): a study's jobs, env steps, CPU-hours and wall time, counted by hand
for a small study; the wall time on K nodes of C cores; bad values refused in one line, nothing written."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.experiments import load_study
from rap.util.errors import UserError
from rap.experiments.plan import (EVAL_RATE_HOPPER, FAST_RUN_RATES, PHYSICS_SHARE, SIMULATOR_RATES, TRAIN_RATES_HOPPER, eval_rate,
                                  plan_study, schedule_seconds, train_rate)

# 4 envs x 16 steps = 64 samples an iteration: 150 env steps round up to 3 iterations, 192 env steps
SMALL = {"name": "small", "environments": ["hopper"], "methods": ["ppo", "rap-2"], "seeds": [0, 1],
         "total_steps": 150, "suites": ["nominal", "holdout"], "episodes": 2, "swap_methods": ["rap-2"],
         "attack_methods": ["rap-2"], "attack_steps": 1000, "attack_seeds": 2,
         "train_overrides": {"num_envs": 4, "rollout_len": 16, "physics_threads": 1}}
# by hand, per run: evaluation (cases x 2 episodes x the 1000-step time limit), at most
PPO_EVAL = (1 + 8) * 2 * 1000                      # nominal + holdouts A-H
RAP_EVAL = PPO_EVAL + (1 + 2) * 2 * 1000            # + the attack suite: the agent alone and 2 attackers
ATTACK = 2 * 2048                                   # 2 attackers of 1000 steps, one fast iteration (32 x 64) each
SWAP = 2 * (2 * 2) * 2 * 1000                       # 2 agents x (2 runs x 2 adversaries) x 2 episodes


def small_study(tmp_path: Path, **changes) -> Path:
    path = tmp_path / "small.json"
    path.write_text(json.dumps({**SMALL, **changes}))
    return path


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_a_small_studys_env_steps_and_cpu_hours_are_the_hand_count(tmp_path):
    plan = plan_study(load_study(str(small_study(tmp_path))), rate=1000)
    runs = {job.label: job for job in plan.phase("runs")}
    assert list(runs) == ["runs/hopper/ppo/seed0", "runs/hopper/ppo/seed1", "runs/hopper/rap2/seed0",
                          "runs/hopper/rap2/seed1"]
    assert {job.cpus for job in runs.values()} == {2}  # physics_threads 1, and a run asks for 2 CPUs at least
    ppo, rap = runs["runs/hopper/ppo/seed0"], runs["runs/hopper/rap2/seed1"]
    assert (ppo.train_steps, ppo.attack_steps, ppo.eval_steps) == (192, 0, PPO_EVAL)
    assert (rap.train_steps, rap.attack_steps, rap.eval_steps) == (192, ATTACK, RAP_EVAL)
    assert ppo.cpu_seconds == pytest.approx((192 + PPO_EVAL) / 1000)
    assert rap.cpu_seconds == pytest.approx((192 + ATTACK + RAP_EVAL) / 1000)
    (swap,) = plan.phase("swap matrices")
    assert (swap.label, swap.cpus, swap.eval_steps) == ("swap/hopper/rap2", 1, SWAP)
    assert plan.phase("hyper-parameter trials") == []
    total = 2 * (192 + PPO_EVAL) + 2 * (192 + ATTACK + RAP_EVAL) + SWAP
    assert plan.cpu_hours == pytest.approx(total / 1000 / 3600)

    trials = plan_study(load_study(str(small_study(tmp_path)), select_hparams=True), rate=1000)
    chosen = trials.phase("hyper-parameter trials")
    assert len(chosen) == 2 * 6  # 2 methods x Hopper's 3 lambdas x 2 learning rates, seed 0 (REFERENCE 2)
    assert {(job.train_steps, job.eval_steps) for job in chosen} == {(192, 121 * 2 * 1000)}  # the grid only


def test_measured_rates_are_the_cited_figures():
    assert train_rate("paper", "hopper") == pytest.approx(7_695 / 2)
    # the fast preset: each kind's median run rate over the run's 2 CPUs (rap.experiments.plan, FAST_RUN_RATES)
    assert train_rate("fast", "hopper", adversarial=False) == pytest.approx(15_943 / 2)
    assert train_rate("fast", "hopper", adversarial=True) == pytest.approx(12_140 / 2)
    assert train_rate("fast", "halfcheetah", adversarial=False) == pytest.approx(17_896 / 2)
    assert train_rate("fast", "ant", adversarial=True) == pytest.approx(6_215 / 2)
    assert eval_rate("hopper") == pytest.approx(1_119_209 / 66.6 / 2) == pytest.approx(EVAL_RATE_HOPPER)
    # another robot: Hopper's iteration with its physics share scaled by the simulator's speed ratio
    ratio = SIMULATOR_RATES["hopper"] / SIMULATOR_RATES["ant"]
    share = PHYSICS_SHARE["paper"]
    assert train_rate("paper", "ant") == pytest.approx(TRAIN_RATES_HOPPER["paper"] / (share * ratio + 1 - share))
    assert train_rate("paper", "halfcheetah") > train_rate("paper", "hopper") > train_rate("paper", "ant")
    walker = SIMULATOR_RATES["hopper"] / SIMULATOR_RATES["walker2d"]
    fast_share = PHYSICS_SHARE["fast"]
    assert train_rate("fast", "walker2d", adversarial=False) == pytest.approx(
        FAST_RUN_RATES[("hopper", False)] / 2 / (fast_share * walker + 1 - fast_share))
    plan = plan_study(load_study("hopper-main", seeds="0"))
    ppo, adversary = plan.phase("runs")[:2]
    assert ppo.cpu_seconds == pytest.approx(ppo.train_steps / train_rate("fast", "hopper", adversarial=False)
                                            + ppo.attack_steps / train_rate("fast", "hopper", adversarial=True)
                                            + ppo.eval_steps / eval_rate("hopper"))
    assert adversary.cpu_seconds == pytest.approx(adversary.train_steps / train_rate("fast", "hopper")
                                                  + adversary.attack_steps / train_rate("fast", "hopper")
                                                  + adversary.eval_steps / eval_rate("hopper"))


def test_wall_time_on_k_nodes_of_c_cores_counts_runs_as_whole_tasks(tmp_path):
    five = [(10.0, 2)] * 5
    assert schedule_seconds(five, nodes=1, cpus_per_node=2) == 50  # one at a time
    assert schedule_seconds(five, nodes=1, cpus_per_node=4) == 30  # 2 at once: waves of 2, 2, 1
    assert schedule_seconds(five, nodes=1, cpus_per_node=5) == 30  # a fifth core holds no run
    assert schedule_seconds(five, nodes=2, cpus_per_node=4) == 20  # 4 at once
    assert schedule_seconds(five, nodes=3, cpus_per_node=4) == 10  # all at once
    assert schedule_seconds([(10.0, 2), (4.0, 2), (4.0, 2), (4.0, 2)], nodes=1, cpus_per_node=4) == 12
    assert schedule_seconds([], nodes=1, cpus_per_node=1) == 0
    with pytest.raises(ValueError, match="asks for 2 CPUs, more than a node's 1"):
        schedule_seconds(five, nodes=4, cpus_per_node=1)

    plan = plan_study(load_study(str(small_study(tmp_path))), rate=1000)
    ppo, rap = (job.seconds for job in plan.phase("runs")[1:3])  # (192 + 18,000) / 1000 / 2 CPUs, and rap-2's
    assert plan.wall_seconds(1, 2) == pytest.approx({"hyper-parameter trials": 0, "runs": 2 * ppo + 2 * rap,
                                                     "swap matrices": SWAP / 1000})
    assert plan.wall_seconds(1, 4)["runs"] == pytest.approx(ppo + rap)  # two waves of two
    assert plan.wall_seconds(2, 4)["runs"] == pytest.approx(rap)


def test_plan_prints_the_study_and_writes_nothing(tmp_path):
    out = tmp_path / "study"
    result = invoke("experiment", small_study(tmp_path), "--plan", "--rate", 1000, "--nodes", 2,
                    "--cpus-per-node", 4, "--out", out)
    assert result.exit_code == 0, result.output
    assert "4 runs, 0 hyper-parameter trials" in result.output and ", 1 swap matrix" in result.output
    assert "env steps: training 768, attackers 8,192, evaluation at most 100,000" in result.output
    assert "rate: 1,000 env steps per CPU-second for every env step (--rate)" in result.output
    assert "wall time on 2 nodes of 4 CPUs" in result.output and "1 wave of 4 at once (2 a node)" in result.output
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["small.json"]
    measured = invoke("experiment", "paper-main", "--plan", "--preset", "paper", "--seeds", "0-9")
    assert measured.exit_code == 0, measured.output
    assert "150 runs" in measured.output and "BENCHMARKS.md" in measured.output and "done.json" in measured.output
    assert "rate, training (paper), env steps per CPU-second: hopper 3,848, halfcheetah" in measured.output
    fast = invoke("experiment", "paper-main", "--plan", "--seeds", "0-9")
    assert ("rate, training (fast), env steps per CPU-second: hopper without adversaries 7,972, hopper with "
            "adversaries 6,070, halfcheetah without adversaries 8,948") in fast.output


PLAN = ["{study}", "--plan", "--out", "{dir}/study"]


@pytest.mark.parametrize("args, message", [
    (PLAN + ["--nodes", "0"], "--nodes must be a positive integer, got 0"),
    (PLAN + ["--cpus-per-node", "-2"], "--cpus-per-node must be a positive integer, got -2"),
    (PLAN + ["--rate", "0"], "--rate is env steps per CPU-second and must be a positive number, got 0.0"),
    (PLAN + ["--rate", "-10"], "must be a positive number, got -10.0"),
    (PLAN + ["--rate", "nan"], "must be a positive number, got nan"),
    (PLAN + ["--cpus-per-node", "1"], "a job asks for 2 CPUs, more than a node's 1; give --cpus-per-node 2 or more"),
    (PLAN + ["--rate", "fast"], "Invalid value for '--rate': 'fast' is not a valid float"),
    (["nope", "--plan"], "unknown study 'nope'"),
    (["examples/robots/inverted-double-pendulum.toml.json", "--plan"], "no study file"),
    (["{study}", "--rate", "100", "--out", "{dir}/study"], "--rate goes with --plan"),
    (["{study}", "--nodes", "2", "--cpus-per-node", "4", "--out", "{dir}/study"],
     "--nodes, --cpus-per-node go with --plan"),
    (["{study}"], "Missing option '--out' (the study directory; only --plan goes without it)"),
])
def test_bad_values_are_refused_in_one_line_and_nothing_is_written(tmp_path, args, message):
    study = small_study(tmp_path)
    result = invoke("experiment", *[a.format(study=study, dir=tmp_path) for a in args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rap: error: ") and message in lines[0], result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.json"]


def test_a_robot_without_a_measured_rate_needs_one(tmp_path):
    study = small_study(tmp_path, environments=["examples/robots/inverted-double-pendulum.toml"], methods=["ppo"],
                        swap_methods=[], attack_methods=[])
    result = invoke("experiment", study, "--plan")
    assert result.exit_code == 2 and "no measured rate for robot" in result.stderr
    assert "give --rate STEPS_PER_CPU_SECOND" in result.stderr
    given = invoke("experiment", study, "--plan", "--rate", 500)
    assert given.exit_code == 0, given.output
    assert "2 runs, 0 hyper-parameter trials" in given.output


def test_a_plan_on_a_one_cpu_machine_takes_a_node_as_large_as_its_largest_job(tmp_path, monkeypatch):
    """The local backend runs a run (2 CPUs asked) on one core too, so the default node is never smaller than a
    job; a node given as too small is still refused."""
    from rap.experiments.plan import plan_command
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0})
    lines = plan_command(load_study(str(small_study(tmp_path))))
    assert any(line.startswith("wall time on 1 node of 2 CPUs") for line in lines)
    with pytest.raises(UserError, match="more than a node's 1"):
        plan_command(load_study(str(small_study(tmp_path))), cpus_per_node=1)

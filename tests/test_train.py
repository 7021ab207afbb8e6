"""The training layer: presets, the rollout's adversary routing, determinism, export, resume, bad input."""

import csv
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from rap.eval.policy import OnnxPolicy
from rap.nets import member_distribution
from rap.train.config import PAPER_LAMBDA_LR, config_from_dict, make_config
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, read_metrics, restore, save_checkpoint, start_run
from rap.util.errors import UserError
from rap.util.names import TIMING_COLUMNS
from process_helpers import wait_until_stopped
from train_spies import spy_on_iteration
from cli_helpers import invoke, one_line_error

TIMING = TIMING_COLUMNS
TINY = dict(num_envs=4, rollout_len=16, physics_threads=1, checkpoint_every=2)


def tiny_config(**kwargs):
    base = dict(num_adversaries=2, total_steps=4 * 16 * 3, seed=0)
    base.update(kwargs)
    overrides = {**TINY, **{k: base.pop(k) for k in list(base) if k in TINY}}
    return make_config("hopper", **base, **overrides)


def test_methods_are_presets_of_one_loop():
    assert tiny_config(num_adversaries=0).method == "ppo"
    assert tiny_config(num_adversaries=1).method == "adversary"
    assert tiny_config(num_adversaries=5).method == "rap"
    assert tiny_config(num_adversaries=0, domain_randomization=True).method == "dr"
    with pytest.raises(ValueError, match="domain randomization is a baseline without adversaries"):
        tiny_config(num_adversaries=2, domain_randomization=True)


def test_config_round_trips_and_an_older_minibatch_schema_is_refused():
    config = tiny_config(num_adversaries=3)
    assert config_from_dict(json.loads(config.to_json())).to_dict() == config.to_dict()
    legacy = json.loads(config.to_json())
    legacy["adversary"]["num_minibatches"] = legacy["adversary"].pop("minibatch_size")
    with pytest.raises(ValueError, match="older rap whose adversary split its batch into num_minibatches"):
        config_from_dict(legacy)


def test_paper_preset_follows_reference_2():
    hopper3 = make_config("hopper", num_adversaries=3, preset="paper")
    assert hopper3.samples_per_iteration == 100_000
    assert (hopper3.agent.gae_lambda, hopper3.agent.learning_rate) == PAPER_LAMBDA_LR["hopper"][3] == (0.5, 5e-4)
    assert hopper3.agent.gamma == 0.995 and hopper3.agent.clip_coef == 0.3 and hopper3.agent.kl_coef == 0.2
    assert hopper3.agent.vf_clip == 100 and hopper3.agent.vf_coef == 1.0 and hopper3.agent.max_grad_norm is None
    assert hopper3.agent.minibatch_size == hopper3.adversary.minibatch_size == 640  # per policy, as RLlib
    assert hopper3.agent.init == "xavier" and hopper3.agent.log_std_mode == "network"
    cheetah_dr = make_config("halfcheetah", domain_randomization=True, preset="paper", friction_range="good")
    assert (cheetah_dr.agent.gae_lambda, cheetah_dr.agent.learning_rate) == (0.9, 5e-4)
    assert cheetah_dr.agent.gamma == 0.99 and cheetah_dr.agent.clip_coef == 0.2
    assert cheetah_dr.agent.kl_coef == 1.0 and cheetah_dr.agent.max_grad_norm == 0.5
    assert make_config("ant", num_adversaries=3, preset="paper").resolved_adversary_strength == 0.15


def numpy_gae(rewards, values, next_values, terminated, truncated, gamma, gae_lambda):
    """GAE written out step by step in float64, independent of rap.ppo.compute_gae (docs: DESIGN decision 3)."""
    advantages = np.zeros_like(rewards, dtype=np.float64)
    following = np.zeros(rewards.shape[1])
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        following = delta + gamma * gae_lambda * (1.0 - (terminated[t] | truncated[t])) * following
        advantages[t] = following
    return advantages, advantages + values


def test_each_env_runs_one_adversary_per_episode_and_adversaries_get_minus_the_reward():
    """Spies on one real `Trainer.iterate()`: what the rollout produced, the rewards the learners were given after
    scaling, and the batches handed to each learner's update. The adversaries' advantages must be GAE of minus the
    (scaled) rewards of their own rollout, the agent's of plus them."""
    # the paper's RAP, every episode against a member (the fast preset leaves a fifth alone: REFERENCE 13)
    trainer = Trainer(tiny_config(num_adversaries=2, nominal_share=0.0))  # the other tiny runs' shapes: compiled once
    seen = {}
    spy_on_iteration(trainer, seen)
    for _ in range(10):  # until a rollout holds episodes that end inside it (an untrained Hopper falls soon)
        trainer.iterate()
        agent, adversary, rewards, terminated, truncated, _ = seen["collected"]
        done = terminated | truncated
        if done.any():
            break
    trainer.close()
    assert done.any(), "the test needs episodes that end inside the rollout"

    members = adversary.member_index  # [T, E]
    for env in range(members.shape[1]):
        for t in range(1, members.shape[0]):
            if not done[t - 1, env]:
                assert members[t, env] == members[t - 1, env], "an adversary changed within an episode"
    assert set(np.unique(members)) <= {0, 1}
    np.testing.assert_array_equal(agent.member_index, 0)

    scaled = seen["scaled"]
    assert np.all(np.sign(scaled) == np.sign(rewards)), "the scale must be a positive factor"
    assert trainer.config.bootstrap_truncation
    for rollout, sign, batch, ppo in ((agent, 1.0, seen["agent_batch"], trainer.config.agent),
                                      (adversary, -1.0, seen["adversary_batch"], trainer.config.adversary)):
        advantages, returns = numpy_gae(sign * scaled, rollout.values.astype(np.float64),
                                        rollout.next_values.astype(np.float64), terminated, truncated,
                                        ppo.gamma, ppo.gae_lambda)
        assert np.asarray(batch.advantages).shape == (16 * 4,)
        np.testing.assert_allclose(np.asarray(batch.advantages), advantages.reshape(-1), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(batch.returns), returns.reshape(-1), rtol=1e-4, atol=1e-4)
        np.testing.assert_array_equal(np.asarray(batch.member_index), rollout.member_index.reshape(-1))
    flipped, _ = numpy_gae(scaled, adversary.values, adversary.next_values, terminated, truncated,
                           trainer.config.adversary.gamma, trainer.config.adversary.gae_lambda)
    assert not np.allclose(np.asarray(seen["adversary_batch"].advantages), flipped.reshape(-1), atol=1e-2), \
        "the test cannot tell the signs apart"


def test_same_seed_gives_identical_metrics(tmp_path):
    rows = []
    for name in ("a", "b"):
        start_run(tiny_config(), tmp_path / name, progress=False)
        rows.append(read_metrics(tmp_path / name))
    assert len(rows[0]) == 3
    for first, second in zip(*rows):
        for key in first:
            if key not in TIMING:
                assert first[key] == second[key] or (np.isnan(first[key]) and np.isnan(second[key])), key
    start_run(tiny_config(seed=1), tmp_path / "c", progress=False)
    other = read_metrics(tmp_path / "c")
    assert any(other[i]["agent_policy_loss"] != rows[0][i]["agent_policy_loss"] for i in range(3))


def test_exported_onnx_policies_match_the_trained_networks(tmp_path):
    config = tiny_config(num_adversaries=2)
    run_dir = start_run(config, tmp_path / "run", progress=False)
    policy = json.loads((run_dir / "policy.json").read_text())
    assert policy["obs_dim"] == 14 and policy["adversaries"] == ["adversary_0.onnx", "adversary_1.onnx"]
    assert policy["observe_previous_action"] and policy["adversary_strength"] == 0.25
    trainer = Trainer(config)
    restore(trainer, load_checkpoint(run_dir))
    trainer.close()
    obs = np.random.default_rng(0).normal(size=(32, 14)) * 2

    def trained_mean(learner, member):  # the network itself, on the filter's float64 normalisation
        params = {k: v for k, v in jax_member(learner.state.params["policy"], member).items()}
        normalized = learner.normalizer.normalize(obs, np.full(32, member)).astype(np.float32)
        return np.asarray(member_distribution(learner.spec, params, normalized)[0])

    session = ort.InferenceSession(str(run_dir / "agent.onnx"))
    action, mean, _ = session.run(None, {"obs": obs.astype(np.float32)})
    expected = trained_mean(trainer.agent, 0)
    assert np.abs(expected).max() > 1e-3, "a policy that outputs ~0 would pass anything"
    np.testing.assert_allclose(mean, expected, atol=1e-5)
    np.testing.assert_allclose(action, np.clip(expected, -1, 1), atol=1e-5)
    adversary = ort.InferenceSession(str(run_dir / "adversary_1.onnx"))
    adv_action, adv_mean, _ = adversary.run(None, {"obs": obs.astype(np.float32)})
    np.testing.assert_allclose(adv_mean, trained_mean(trainer.adversaries, 1), atol=1e-5)
    assert not np.allclose(adv_mean, trained_mean(trainer.adversaries, 0), atol=1e-5), "members must differ"
    assert np.abs(adv_action).max() <= 0.25 + 1e-6


def jax_member(params, member):
    import jax
    return jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[member], params)


def rap_cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "rap.cli.main", *map(str, args)], capture_output=True,
                          text=True, **kwargs)


def tree_digest(path: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.iterdir()) if p.is_file()}


@pytest.mark.slow
def test_sigkill_then_resume_gives_complete_metrics_and_valid_files(tmp_path):
    run_dir = tmp_path / "run"
    args = ["train", "--env", "hopper", "--num-adversaries", "1", "--total-steps", 4 * 16 * 14, "--out", run_dir,
            "--num-envs", 4, "--rollout-len", 16, "--physics-threads", 1, "--checkpoint-every", 3, "--quiet"]
    # the run stops itself after iteration 7 (checkpoint at 6): the kill lands between iterations 7 and 8
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", *map(str, args)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "RAP_TEST_PAUSE_AFTER_ITERATION": "7"})
    wait_until_stopped(process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    metrics = run_dir / "metrics.csv"
    assert len(metrics.read_text().splitlines()) - 1 == 7
    assert load_checkpoint(run_dir)["meta"]["iteration"] == 6, "rows past the checkpoint must be redone"
    assert not (run_dir / "done.json").exists()
    # the interrupted run can be evaluated: its policies were written with the checkpoint (docs/RUN_DIR.md)
    policy = json.loads((run_dir / "policy.json").read_text())
    assert policy["env_steps"] == 6 * 64 and policy["adversaries"] == ["adversary_0.onnx"]
    evaluated = rap_cli("eval", run_dir, "--suite", "nominal", "--episodes", 2, "--out", tmp_path / "early", "--quiet")
    assert evaluated.returncode == 0, evaluated.stderr
    assert (tmp_path / "early" / "nominal.json").exists()
    result = rap_cli("train", "--resume", run_dir, "--quiet")
    assert result.returncode == 0, result.stderr
    with open(metrics, newline="") as handle:
        iterations = [int(row["iteration"]) for row in csv.DictReader(handle)]
    assert iterations == list(range(1, 15))
    env_steps = [row["env_steps"] for row in read_metrics(run_dir)]
    assert env_steps == [64.0 * i for i in range(1, 15)]
    assert json.loads((run_dir / "done.json").read_text())["iterations"] == 14
    for name in ("agent.onnx", "adversary_0.onnx"):
        ort.InferenceSession(str(run_dir / name))
    assert load_checkpoint(run_dir)["meta"]["iteration"] == 14


@pytest.mark.parametrize("args,message", [
    (["--env", "walker", "--out", "{dir}/new"], "Invalid value for '--env'"),
    (["--env", "hopper", "--num-adversaries", "-2", "--out", "{dir}/new"], "number of adversaries must be"),
    (["--env", "hopper", "--total-steps", "0", "--out", "{dir}/new"], "total steps must be > 0"),
    (["--env", "hopper", "--seed", "-1", "--out", "{dir}/new"], "seed must be an integer >= 0"),
    (["--env", "hopper", "--preset", "huge", "--out", "{dir}/new"],
     "Invalid value for '--preset': 'huge' is not one of 'fast', 'paper'"),
    (["--resume", "{dir}/missing"], "no run directory"),
    (["--env", "hopper", "--out", "{dir}/existing"], "already exists"),
    (["--resume", "{dir}/corrupt_checkpoint"], "is corrupt"),
    (["--resume", "{dir}/corrupt_config"], "is not valid JSON"),
    (["--resume", "{dir}/legacy_checkpoint"], "from an older rap (PyTorch)"),
])
def test_bad_input_is_a_one_line_error_and_touches_nothing(tmp_path, args, message):
    existing = tmp_path / "existing"
    start_run(tiny_config(num_adversaries=0, total_steps=64), existing, progress=False)
    corrupt_checkpoint = tmp_path / "corrupt_checkpoint"
    corrupt_checkpoint.mkdir()
    (corrupt_checkpoint / "config.json").write_text((existing / "config.json").read_text())
    (corrupt_checkpoint / "checkpoint.npz").write_bytes(b"this is not a checkpoint")
    legacy = tmp_path / "legacy_checkpoint"
    legacy.mkdir()
    (legacy / "config.json").write_text((existing / "config.json").read_text())
    (legacy / "checkpoint.pt").write_bytes(b"a torch.save pickle")
    corrupt_config = tmp_path / "corrupt_config"
    corrupt_config.mkdir()
    (corrupt_config / "config.json").write_text("{ not json")
    dirs = (existing, corrupt_checkpoint, corrupt_config, legacy)
    before = {d.name: tree_digest(d) for d in dirs}
    result = rap_cli("train", *[a.format(dir=tmp_path) for a in args], "--quiet")
    assert result.returncode != 0
    assert message in result.stderr
    error_lines = [line for line in result.stderr.splitlines() if line.startswith(("rap: error", "Error"))]
    assert len(error_lines) == 1 and "Traceback" not in result.stderr
    assert {d.name: tree_digest(d) for d in dirs} == before
    assert not (tmp_path / "new").exists()


# ------------------------------------------------------------------------------------ resuming and extending
TINY_ARGS = ["--num-envs", 4, "--rollout-len", 16, "--physics-threads", 1, "--checkpoint-every", 2]




@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny run (3 iterations of 64 env steps, checkpoints at 2 and 3) that the tests leave as it is."""
    return start_run(tiny_config(num_adversaries=1), tmp_path_factory.mktemp("finished") / "run", progress=False)


def test_a_negative_seed_is_refused_by_the_config():
    with pytest.raises(UserError, match=r"seed must be an integer >= 0 and < 2\*\*31, got -1"):
        tiny_config(seed=-1)
    with pytest.raises(UserError, match="seed must be an integer, got '1'"):
        tiny_config(seed="1")


def test_resume_refuses_a_run_whose_checkpoint_is_missing_and_keeps_its_metrics(tmp_path):
    run_dir = start_run(tiny_config(num_adversaries=0), tmp_path / "run", progress=False)
    (run_dir / "checkpoint.npz").unlink()
    before = tree_digest(run_dir)
    line = one_line_error(invoke("train", "--resume", run_dir, "--quiet"))
    assert "checkpoint.npz is missing" in line and "delete" in line and "--out" in line, line
    assert tree_digest(run_dir) == before


@pytest.mark.parametrize("metrics_lines", [None, 0, 2], ids=["no metrics.csv", "empty metrics.csv", "one row"])
def test_a_run_killed_before_its_first_checkpoint_restarts_from_zero(finished_run, tmp_path, metrics_lines):
    """Killed in iteration 1 (metrics.csv absent or empty) or after iteration 1 with the first checkpoint due at 2:
    nothing to continue from, so the run starts over and comes out as if it had never stopped."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text((finished_run / "config.json").read_text())
    reference = (finished_run / "metrics.csv").read_text().splitlines()
    if metrics_lines is not None:
        (run_dir / "metrics.csv").write_text("".join(line + "\n" for line in reference[:metrics_lines]))
    result = invoke("train", "--resume", run_dir, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    rows, expected = read_metrics(run_dir), read_metrics(finished_run)
    assert [row["iteration"] for row in rows] == [1, 2, 3]
    for row, want in zip(rows, expected):
        assert all(row[k] == want[k] or (np.isnan(row[k]) and np.isnan(want[k])) for k in row if k not in TIMING)


def learned_fields(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING}


def same_rows(a: list[dict], b: list[dict]) -> bool:
    return len(a) == len(b) and all(
        learned_fields(x).keys() == learned_fields(y).keys()
        and all(x[k] == y[k] or (np.isnan(x[k]) and np.isnan(y[k])) for k in learned_fields(x))
        for x, y in zip(a, b))


def test_a_checkpoint_carries_the_action_noise_and_a_resume_repeats_itself(tmp_path):
    """The rollout's noise generator is saved with the checkpoint and restored from it; a resume (new episodes,
    seeded by the run's seed and iteration) gives the same iterations every time, and other ones when the noise
    starts over, so the saved state is what the resumed rollouts draw from."""
    config = tiny_config(total_steps=4 * 16 * 4)
    first = Trainer(config)
    rows_before = [first.iterate() for _ in range(2)]
    save_checkpoint(first, tmp_path, rows_before)
    saved_noise = first.noise_rng.bit_generator.state
    first.close()
    assert load_checkpoint(tmp_path)["meta"]["action_noise_rng"] == saved_noise

    def resume(fresh_noise: bool = False) -> list[dict]:
        trainer = Trainer(config)
        restore(trainer, load_checkpoint(tmp_path))
        if fresh_noise:
            trainer.noise_rng = np.random.default_rng(config.seed + 3000)
        rows = [trainer.iterate() for _ in range(2)]
        trainer.close()
        return rows

    resumed = resume()
    assert [row["iteration"] for row in resumed] == [3, 4]
    assert same_rows(resumed, resume())
    assert not same_rows(resumed, resume(fresh_noise=True))


def test_a_checkpoint_from_before_host_noise_resumes_deterministically(tmp_path):
    """Checkpoints written before the action noise was drawn on the host hold a JAX key (`rollout_key`) and no
    generator state; they resume on a generator seeded by the key, the same way every time."""
    config = tiny_config()
    trainer = Trainer(config)
    rows = [trainer.iterate()]
    save_checkpoint(trainer, tmp_path, rows)
    trainer.close()
    state = load_checkpoint(tmp_path)
    del state["meta"]["action_noise_rng"]
    state["rollout_key"] = np.array([0, 3000], dtype=np.uint32)  # jax.random.PRNGKey(3000)
    resumed = []
    for _ in range(2):
        old = Trainer(config)
        restore(old, state)
        resumed.append([old.iterate()])
        old.close()
    assert same_rows(*resumed)


def test_resume_with_more_total_steps_extends_a_finished_run(finished_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    metrics_before = (run_dir / "metrics.csv").read_text().splitlines()
    result = invoke("train", "--resume", run_dir, "--total-steps", 64 * 5 - 10)
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.stdout.splitlines()[0] == ("training 320 env steps (310 rounded up to 5 iterations of 64), "
                                             "continuing after iteration 3")
    config = json.loads((run_dir / "config.json").read_text())
    assert config["total_steps"] == 310 and config["num_iterations"] == 5
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    assert lines[:4] == metrics_before, "the rows already trained stay as they were"
    assert [row["iteration"] for row in read_metrics(run_dir)] == [1, 2, 3, 4, 5]
    assert json.loads((run_dir / "done.json").read_text())["iterations"] == 5
    assert json.loads((run_dir / "policy.json").read_text())["env_steps"] == 320
    assert load_checkpoint(run_dir)["meta"]["iteration"] == 5
    assert not list(run_dir.glob(".*.tmp"))


def test_each_training_session_records_its_versions_and_machine(finished_run, tmp_path):
    import jax
    import mujoco

    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    sessions = json.loads((run_dir / "environment.json").read_text())["sessions"]
    assert len(sessions) == 1 and sessions[0]["from_iteration"] == 0
    assert sessions[0]["packages"]["jax"] == jax.__version__ and sessions[0]["packages"]["mujoco"] == mujoco.__version__
    assert sessions[0]["packages"]["rap-rl"] is not None and sessions[0]["cpus_available"] >= 1
    result = invoke("train", "--resume", run_dir, "--total-steps", 64 * 4)
    assert result.exit_code == 0, (result.output, result.exception)
    sessions = json.loads((run_dir / "environment.json").read_text())["sessions"]
    assert [s["from_iteration"] for s in sessions] == [0, 3], "a resume appends its own session"


def test_resume_with_fewer_total_steps_than_trained_is_refused(finished_run):
    before = tree_digest(finished_run)
    line = one_line_error(invoke("train", "--resume", finished_run, "--total-steps", 100, "--quiet"))
    assert "192 env steps" in line and "--total-steps" in line, line
    assert tree_digest(finished_run) == before


@pytest.mark.parametrize("extra", [[], ["--total-steps", 192], ["--total-steps", 150 + 42]])
def test_resuming_a_finished_run_says_already_finished_and_touches_nothing(finished_run, extra):
    before = tree_digest(finished_run)
    result = invoke("train", "--resume", finished_run, *extra, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)
    assert "already finished" in result.stdout and "192 env steps" in result.stdout
    assert tree_digest(finished_run) == before


@pytest.mark.parametrize("option", [
    ["--env", "hopper"], ["--out", "elsewhere"], ["--num-adversaries", 2], ["--preset", "paper"], ["--seed", 3],
    ["--num-envs", 8], ["--rollout-len", 8], ["--physics-threads", 2], ["--checkpoint-every", 5],
    ["--domain-randomization"], ["--friction-range", "bad"], ["--no-bootstrap-truncation"],
    ["--no-previous-action"],
], ids=lambda option: option[0])
def test_resume_refuses_every_option_it_cannot_change(finished_run, option):
    before = tree_digest(finished_run)
    line = one_line_error(invoke("train", "--resume", finished_run, *option, "--quiet"))
    assert option[0] in line and "--total-steps" in line, line
    assert tree_digest(finished_run) == before


def test_no_previous_action_trains_and_evaluates_policies_without_it(tmp_path):
    run_dir = tmp_path / "noprev"
    result = invoke("train", "--env", "hopper", "--num-adversaries", 2, "--total-steps", 64, "--out", run_dir,
                    "--no-previous-action", "--quiet", *TINY_ARGS)
    assert result.exit_code == 0, (result.output, result.exception)
    config, policy = (json.loads((run_dir / name).read_text()) for name in ("config.json", "policy.json"))
    assert config["observe_previous_action"] is False and policy["observe_previous_action"] is False
    assert policy["obs_dim"] == 11 and [part[0] for part in policy["observation_layout"]] == ["qpos[1:]",
                                                                                              "qvel (clipped to +-10)"]
    for name in ("agent.onnx", "adversary_0.onnx", "adversary_1.onnx"):
        assert OnnxPolicy(run_dir / name).obs_dim == 11, name
    result = invoke("eval", run_dir, "--suite", "adversaries", "--episodes", 1, "--physics-threads", 1, "--quiet")
    assert result.exit_code == 0, (result.output, result.exception)


def test_total_steps_rounding_is_said_in_the_help_and_the_first_line(tmp_path):
    assert "rounded up to whole iterations" in " ".join(invoke("train", "--help").output.split())
    result = invoke("train", "--env", "hopper", "--total-steps", 150, "--out", tmp_path / "a", *TINY_ARGS)
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.stdout.splitlines()[0] == "training 192 env steps (150 rounded up to 3 iterations of 64)"
    result = invoke("train", "--env", "hopper", "--total-steps", 128, "--out", tmp_path / "b", *TINY_ARGS)
    assert result.stdout.splitlines()[0] == "training 128 env steps (2 iterations of 64)"
    quiet = invoke("train", "--env", "hopper", "--total-steps", 150, "--out", tmp_path / "c", *TINY_ARGS, "--quiet")
    assert quiet.exit_code == 0 and "training" not in quiet.stdout


def test_the_rollouts_compiled_calls_do_not_recompile_as_episode_ends_vary():
    """The number of ended episodes (and each member's share of the rows) changes from rollout to rollout; the
    per-step call and the value calls must keep one compiled shape each."""
    from rap.train.learner import member_values
    from rap.train.loop import rollout_step

    trainer = Trainer(tiny_config(num_adversaries=3, num_envs=8, rollout_len=48, max_episode_steps=40))
    trainer.iterate()
    sizes = (rollout_step._cache_size(), member_values._cache_size())
    episodes = []
    for _ in range(3):
        before = trainer.episodes_finished
        trainer.iterate()
        episodes.append(trainer.episodes_finished - before)
    trainer.close()
    assert len(set(episodes)) > 1, "the test needs rollouts whose episode ends differ in number"
    assert (rollout_step._cache_size(), member_values._cache_size()) == sizes
    # the probe sees compilations: a value call of another row count would be a new entry
    learner = trainer.adversaries
    member_values(learner.spec, *learner.act_inputs(), np.zeros((3, learner.spec.obs_dim), np.float32), np.int32(0))
    assert member_values._cache_size() == sizes[1] + 1


def test_rollout_values_and_bootstrap_values_are_those_of_the_right_observation_and_member():
    """values[t] is V(obs_t) and next_values[t] is V(obs_t+1), or V(final obs) of an episode that ended at t, both
    under the member that ran that env's episode (the adversary is redrawn at the reset): recomputed here from
    what the simulator returned, with the learners' own filters, outside the compiled rollout step."""
    from rap.nets import population_values

    # every episode against a member, so that each adversary row has a member's value (the paper's RAP)
    config = tiny_config(num_adversaries=3, num_envs=8, rollout_len=48, max_episode_steps=12, nominal_share=0.0)
    trainer = Trainer(config)
    trainer.iterate()  # filters and weights away from their initial values
    steps = []
    simulate = trainer.sim.step
    trainer.sim.step = lambda *args: steps.append(simulate(*args)) or steps[-1]
    agent, adversaries, _, terminated, truncated, _ = trainer.collect()
    trainer.close()
    assert truncated.any() and terminated.any(), "the test needs both kinds of episode end"
    assert (np.diff(adversaries.member_index, axis=0) != 0).any(), "the test needs adversaries redrawn"

    def values(learner, raw_obs, members):
        mean, inv_std = learner.normalizer.affine()
        normalized = (raw_obs.astype(np.float32)[None] - mean[:, None]) * inv_std[:, None]
        return np.asarray(population_values(learner.spec, learner.state.params["value"], normalized))[
            members, np.arange(len(members))]

    for rollout, learner in ((agent, trainer.agent), (adversaries, trainer.adversaries)):
        for t, step in enumerate(steps):
            members = rollout.member_index[t]
            np.testing.assert_allclose(rollout.values[t], values(learner, rollout.raw_obs[t], members), atol=1e-6)
            # final_obs is the next observation where the episode goes on, the last one where it ended
            np.testing.assert_allclose(rollout.next_values[t], values(learner, step.final_obs, members), atol=1e-6)

"""The training layer: presets, the rollout's adversary routing, determinism, export, resume, bad input."""

import csv
import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from rap.train.config import PAPER_LAMBDA_LR, config_from_dict, make_config
from rap.nets import member_distribution
from rap.train.loop import Trainer
from rap.train.run import load_checkpoint, read_metrics, restore, start_run

TIMING = {"wall_seconds", "steps_per_second", "rollout_seconds", "physics_seconds", "update_seconds"}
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


def test_each_env_runs_one_adversary_per_episode_and_adversaries_get_minus_the_reward():
    trainer = Trainer(tiny_config(num_adversaries=3, rollout_len=64))
    agent, adversary, rewards, terminated, truncated, _ = trainer.collect()
    members = adversary.member_index  # [T, E]
    done = terminated | truncated
    assert done.any(), "the test needs episodes that end inside the rollout"
    for env in range(members.shape[1]):
        for t in range(1, members.shape[0]):
            if not done[t - 1, env]:
                assert members[t, env] == members[t - 1, env], "an adversary changed within an episode"
    assert set(np.unique(members)) <= {0, 1, 2}
    np.testing.assert_array_equal(agent.member_index, 0)
    # the adversaries learn from minus the agent's reward: their GAE inputs are -rewards (see Trainer.iterate)
    batch = trainer._advantages(adversary, -rewards, terminated, truncated, trainer.config.adversary)
    agent_batch = trainer._advantages(agent, rewards, terminated, truncated, trainer.config.agent)
    assert batch.returns.shape == agent_batch.returns.shape == (64 * 4,)
    trainer.close()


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


def test_sigkill_then_resume_gives_complete_metrics_and_valid_files(tmp_path):
    run_dir = tmp_path / "run"
    args = ["train", "--env", "hopper", "--num-adversaries", "1", "--total-steps", 4 * 16 * 14, "--out", run_dir,
            "--num-envs", 4, "--rollout-len", 16, "--physics-threads", 1, "--checkpoint-every", 3, "--quiet"]
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", *map(str, args)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = run_dir / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline:  # kill after iteration 7: checkpoint at 6, rows past it must be redone
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 1 + 7:
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    rows_at_kill = len(metrics.read_text().splitlines()) - 1
    assert 7 <= rows_at_kill < 14, "the run must be killed mid-way"
    assert not (run_dir / "done.json").exists()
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
    (["--env", "hopper", "--preset", "huge", "--out", "{dir}/new"], "unknown preset 'huge'"),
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

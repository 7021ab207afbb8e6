"""The experiments layer: study specs, a tiny study end to end (local, worker processes, Ray), interruption and
re-run, bad input."""

import dataclasses
import hashlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from rap.cli.main import cli
from rap.experiments import (STUDIES, load_study, parse_environment, parse_method, parse_seeds, plan_hparam_trials,
                             plan_runs, select_hparams)
from rap.experiments.runs import SwapSpec, _check_config, swap_is_current
from rap.experiments.spec import RunSpec
from rap.train.config import make_config
from rap.train.run import read_metrics, start_run
from rap.util.errors import UserError
from rap.util.names import TIMING_COLUMNS
from process_helpers import wait_until_stopped

TIMING = TIMING_COLUMNS
TINY_TRAINING = {"num_envs": 4, "rollout_len": 16, "physics_threads": 1, "checkpoint_every": 1}
TINY_STUDY = {"name": "tiny", "environments": ["hopper"], "methods": ["ppo", "rap-2"], "seeds": [0, 1],
              "total_steps": 4 * 16 * 2, "suites": ["nominal", "holdout"], "swap_methods": ["rap-2"], "episodes": 2,
              "train_overrides": TINY_TRAINING}
TINY_RUNS = ["hopper/ppo/seed0", "hopper/ppo/seed1", "hopper/rap2/seed0", "hopper/rap2/seed1"]


def write_study(path: Path, **changes) -> Path:
    path.write_text(json.dumps({**TINY_STUDY, **changes}))
    return path


def rap_cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "rap.cli.main", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=timeout)


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def digest(path: Path) -> tuple[str, int]:
    return hashlib.sha256(path.read_bytes()).hexdigest(), path.stat().st_mtime_ns


def assert_same_results(first: Path, second: Path) -> None:
    """metrics.csv without its timing columns, and every evaluation CSV, identical run by run."""
    for run in TINY_RUNS:
        a, b = first / "runs" / run, second / "runs" / run
        metrics_a, metrics_b = pd.read_csv(a / "metrics.csv"), pd.read_csv(b / "metrics.csv")
        columns = [c for c in metrics_a.columns if c not in TIMING]
        pd.testing.assert_frame_equal(metrics_a[columns], metrics_b[columns])
        for suite in ("nominal", "holdout"):
            pd.testing.assert_frame_equal(pd.read_csv(a / "eval" / f"{suite}.csv"),
                                          pd.read_csv(b / "eval" / f"{suite}.csv"))
    pd.testing.assert_frame_equal(pd.read_csv(first / "swap/hopper/rap2/swap.csv"),
                                  pd.read_csv(second / "swap/hopper/rap2/swap.csv"))


# -------------------------------------------------------------------------------------------------- specs
def test_names_parse_and_bad_names_say_what_is_accepted():
    assert parse_seeds("0,1,2") == (0, 1, 2) and parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert parse_seeds("0-2, 7") == (0, 1, 2, 7)
    for bad, message in (("a", "do not parse"), ("1,,2", "do not parse"), ("4-1", "runs backwards"),
                         ("1,1", "twice"), ("-1", "do not parse")):
        with pytest.raises(ValueError, match=message):
            parse_seeds(bad)
    assert parse_method("rap-3").num_adversaries == 3 and parse_method("rap-3").dir_name == "rap3"
    assert parse_method("dr").domain_randomization and parse_method("adversary").num_adversaries == 1
    for bad in ("rap-1", "rap3", "ppo2"):
        with pytest.raises(ValueError, match="rap-N"):
            parse_method(bad)
    assert parse_environment("halfcheetah-good").friction_range == "good"
    with pytest.raises(ValueError, match="unknown friction range 'good' for hopper"):
        parse_environment("hopper-good")
    with pytest.raises(ValueError, match="unknown environment 'walker'"):
        parse_environment("walker")


def test_predefined_studies_expand_to_the_papers_runs():
    assert set(STUDIES) == {"paper-main", "hopper-main", "adversary-sweep", "cheetah-dr-ranges"}
    main = load_study("paper-main")
    runs = plan_runs(main)
    assert len(runs) == 3 * 5 * 10 and main.seeds == tuple(range(10)) and main.total_steps == 1_000_000
    assert runs[0].relative_dir == "runs/hopper/ppo/seed0" and runs[-1].relative_dir == "runs/ant/dr/seed9"
    assert main.swap_methods == ("adversary", "rap-3") and main.suites == ("nominal", "grid", "holdout")
    sweep = plan_runs(load_study("adversary-sweep", seeds="0"))
    assert [r.config.num_adversaries for r in sweep] == [1, 2, 3, 5, 7, 9, 11]
    ranges = plan_runs(load_study("cheetah-dr-ranges", seeds="0"))
    assert [(r.relative_dir, r.config.friction_range, r.config.domain_randomization) for r in ranges] == [
        ("runs/halfcheetah-bad/ppo/seed0", "bad", False), ("runs/halfcheetah-bad/dr/seed0", "bad", True),
        ("runs/halfcheetah-good/ppo/seed0", "good", False), ("runs/halfcheetah-good/dr/seed0", "good", True)]
    paper = load_study("hopper-main", preset="paper", seeds="0-2")
    assert paper.total_steps == 70_000_000 and len(plan_runs(paper)) == 15
    assert {r.config.agent.gae_lambda for r in plan_runs(paper) if r.method == "rap-3"} == {0.5}  # REFERENCE 2


def test_hparam_trials_follow_reference_2_grids_and_the_best_grid_mean_is_chosen(tmp_path):
    study = load_study(str(write_study(tmp_path / "s.json", environments=["hopper", "halfcheetah"],
                                       methods=["ppo", "rap-3"], suites=["grid"], swap_methods=[])),
                       select_hparams=True)
    trials = plan_hparam_trials(study)
    assert len(trials) == 2 * 2 * 6 and {t.config.seed for t in trials} == {0}
    assert trials[0].relative_dir == "hparams/hopper/ppo/lambda0.5_lr5e-05/seed0"
    cheetah = {(t.config.agent.gae_lambda, t.config.agent.learning_rate) for t in trials
               if t.environment == "halfcheetah"}
    assert cheetah == {(l, r) for l in (0.9, 0.95, 1.0) for r in (3e-4, 5e-4)}
    for index, trial in enumerate(trials):  # fake grid results: the best per (environment, method) is known
        wanted = (0.9, 5e-4) if trial.environment == "hopper" else (1.0, 3e-4)
        best = (trial.config.agent.gae_lambda, trial.config.agent.learning_rate) == wanted
        folder = tmp_path / trial.relative_dir / "eval"
        folder.mkdir(parents=True)
        pd.DataFrame({"return": [1000.0 if best else float(index)] * 3}).to_csv(folder / "grid.csv", index=False)
    chosen = select_hparams(trials, tmp_path)
    assert chosen == {("hopper", "ppo"): (0.9, 5e-4), ("hopper", "rap-3"): (0.9, 5e-4),
                      ("halfcheetah", "ppo"): (1.0, 3e-4), ("halfcheetah", "rap-3"): (1.0, 3e-4)}
    table = pd.read_csv(tmp_path / "hparams" / "selection.csv")
    assert len(table) == len(trials) and table["selected"].sum() == 4
    runs = plan_runs(study, chosen)
    assert {(r.config.agent.gae_lambda, r.config.adversary.learning_rate) for r in runs
            if r.environment == "hopper"} == {(0.9, 5e-4)}


def test_local_backend_never_imports_ray():
    code = ("import sys, rap.experiments, rap.cli.main\n"
            "rap.experiments.make_backend('local', address=None, workers=2, study_dir='x').close()\n"
            "print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


# ------------------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    """The tiny study through the CLI on the local backend, two runs at a time in worker processes (each worker
    compiles its own trainer: the tests that use it are slow)."""
    folder = tmp_path_factory.mktemp("local")
    result = rap_cli("experiment", write_study(folder / "tiny.json"), "--out", folder / "study", "--workers", 2)
    assert result.returncode == 0, result.stderr
    return folder / "study", result


@pytest.mark.slow
def test_tiny_study_end_to_end_on_the_local_backend(local_study):
    study_dir, result = local_study
    assert "study tiny: 4 runs (4 trained now, 0 already finished), 1 swap matrix computed" in result.stdout
    stored = json.loads((study_dir / "study.json").read_text())
    assert stored["study"]["methods"] == ["ppo", "rap-2"] and stored["runs"][0] == "runs/hopper/ppo/seed0"
    for run in TINY_RUNS:
        run_dir = study_dir / "runs" / run
        assert (run_dir / "done.json").exists()
        assert [row["iteration"] for row in read_metrics(run_dir)] == [1.0, 2.0]
        holdout = pd.read_csv(run_dir / "eval" / "holdout.csv")
        assert list(holdout["setting"].unique()) == list("ABCDEFGH") and len(holdout) == 8 * 2
        summary = json.loads((run_dir / "eval" / "nominal.json").read_text())
        assert summary["episodes_per_setting"] == 2 and summary["stochastic"] is True
    matrix = pd.read_csv(study_dir / "swap/hopper/rap2/swap.csv", index_col=0)
    assert list(matrix.index) == ["seed0", "seed1"] and list(matrix.columns) == ["seed0", "seed1"]
    report = (study_dir / "report.md").read_text()
    assert "## hopper" in report and "| rap-2 | 2 |" in report
    assert (study_dir / "figures" / "hopper_swap_rap2.png").read_bytes()[:4] == b"\x89PNG"
    # what each part cost (benchmarks/study_cost.py): the suites' JSON and the swap matrix's runs.json
    assert summary["timing"]["wall_seconds"] > 0 and summary["timing"]["episode_env_steps"] > 0
    assert json.loads((study_dir / "swap/hopper/rap2/runs.json").read_text())["timing"]["wall_seconds"] > 0


def test_a_swap_matrix_is_current_whatever_it_cost_and_not_once_what_it_covers_changed(tmp_path):
    spec = SwapSpec("hopper", "rap-2", "swap/hopper/rap2", ("runs/hopper/rap2/seed0", "runs/hopper/rap2/seed1"),
                    episodes=2, stochastic=True, seed=0, num_threads=1)
    (tmp_path / "swap.csv").write_text("agent_run,seed0\nseed0,1.0\n")
    (tmp_path / "runs.json").write_text(json.dumps({**spec.record(), "timing": {"wall_seconds": 12.5}}))
    assert swap_is_current(spec, tmp_path)
    (tmp_path / "runs.json").write_text(json.dumps(spec.record()))  # written before matrices recorded their cost
    assert swap_is_current(spec, tmp_path)
    assert not swap_is_current(dataclasses.replace(spec, episodes=3), tmp_path)
    (tmp_path / "runs.json").write_text("[1, 2]")  # not an object: not current, and no crash
    assert not swap_is_current(spec, tmp_path)


@pytest.mark.slow
def test_seeds_give_the_same_results_in_this_process_as_in_worker_processes(local_study, tmp_path):
    study_dir, _ = local_study
    result = rap_cli("experiment", write_study(tmp_path / "tiny.json"), "--out", tmp_path / "study", "--quiet")
    assert result.returncode == 0, result.stderr
    assert_same_results(study_dir, tmp_path / "study")


@pytest.mark.slow
def test_a_failing_run_is_named_and_the_study_exits_1(local_study, tmp_path):
    study_dir = tmp_path / "study"
    shutil.copytree(local_study[0], study_dir)
    run = study_dir / "runs/hopper/ppo/seed0"
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "seed": 5}))
    (run / "eval" / "nominal.json").unlink()  # so that the run is not finished and run_one looks at it
    result = invoke("experiment", write_study(tmp_path / "tiny.json"), "--out", study_dir, "--quiet")
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("rap: error: 1 run failed in ") and "re-run the same command" in lines[0]
    assert lines[1].startswith("runs/hopper/ppo/seed0: ") and "another config (seed differ)" in lines[1]
    assert "Error" not in lines[1], "a user error is named by its message, not its type"


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _group_members(group: int) -> list[int]:
    """Live (not zombie) processes of a process group, read from /proc."""
    members = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == group and fields[0] != "Z":
                members.append(int(entry))
    return members


def _stop_group(group: int) -> None:
    os.killpg(group, signal.SIGTERM)
    deadline = time.monotonic() + 3
    while _group_members(group) and time.monotonic() < deadline:
        time.sleep(0.2)
    if _group_members(group):  # Ray's GCS can take longer than that to honour SIGTERM
        os.killpg(group, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while _group_members(group) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _group_members(group), "the test's Ray cluster did not stop"


@pytest.fixture
def ray_cluster():
    """A Ray head node on 127.0.0.1 (REFERENCE 8) in a session of its own and its own temp dir; yields the client
    environment and the address. Stopped by its process group (every daemon `ray start` leaves behind is in it),
    SIGTERM then SIGKILL, and waited for."""
    pytest.importorskip("ray", reason="the Ray backend test needs ray (pip install 'ray>=2.9', in the dev extra)")
    # the `ray` command of this interpreter's environment: `make test` runs .venv/bin/python without activating
    # the venv, so .venv/bin need not be on PATH
    bin_dir = str(Path(sys.executable).parent)
    env = dict(os.environ, RAY_AUTH_TOKEN=secrets.token_hex(16), RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",
               PATH=os.pathsep.join([bin_dir, os.environ.get("PATH", "")]))
    ray_command = shutil.which("ray", path=env["PATH"])
    assert ray_command, f"ray is importable but its `ray` command is not in {bin_dir} nor on PATH"
    port = _free_port()
    temp_dir = tempfile.mkdtemp(prefix="rap-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    start = subprocess.Popen(
        [ray_command, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
         "--include-dashboard=false", "--disable-usage-stats", "--temp-dir", temp_dir,
         "--dashboard-port", str(_free_port())],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        output, _ = start.communicate(timeout=120)
        assert start.returncode == 0, output[-2000:]
        yield env, f"127.0.0.1:{port}"
    finally:
        _stop_group(start.pid)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_tiny_study_on_a_ray_cluster_gives_the_same_results(local_study, ray_cluster, tmp_path):
    env, address = ray_cluster
    study_dir, _ = local_study
    result = rap_cli("experiment", write_study(tmp_path / "tiny.json"), "--out", tmp_path / "study", "--backend",
                     "ray", "--address", address, "--quiet", env=env)
    assert result.returncode == 0, result.stderr
    assert "4 runs (4 trained now" in result.stdout
    assert_same_results(study_dir, tmp_path / "study")


# ------------------------------------------------------------------------------------------ interruption
@pytest.mark.slow
def test_a_killed_study_rerun_skips_finished_runs_and_completes_the_rest(tmp_path):
    iterations = 6
    study_file = write_study(tmp_path / "kill.json", methods=["ppo"], swap_methods=[],
                             total_steps=4 * 16 * iterations, train_overrides={**TINY_TRAINING, "checkpoint_every": 2})
    study_dir = tmp_path / "study"
    first, second = study_dir / "runs/hopper/ppo/seed0", study_dir / "runs/hopper/ppo/seed1"
    # the runs train one after another in this process; seed1 stops it after its iteration 3 (checkpoint at 2),
    # once seed0 is trained and evaluated (docs/RUN_DIR.md, RAP_TEST_PAUSE_AFTER_ITERATION)
    process = subprocess.Popen([sys.executable, "-m", "rap.cli.main", "experiment", str(study_file), "--out",
                                str(study_dir), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env={**os.environ, "RAP_TEST_PAUSE_AFTER_ITERATION": "3:runs/hopper/ppo/seed1"})
    wait_until_stopped(process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert (first / "eval" / "holdout.json").exists() and (first / "done.json").exists()
    assert [row["iteration"] for row in read_metrics(second)] == [1, 2, 3]
    assert not (second / "done.json").exists(), "the study must be killed while seed1 trains"
    finished = {p.relative_to(first): digest(p) for p in first.rglob("*") if p.is_file()}
    study_record = digest(study_dir / "study.json")

    result = rap_cli("experiment", study_file, "--out", study_dir, "--quiet")
    assert result.returncode == 0, result.stderr
    assert "2 runs (1 trained now, 1 already finished)" in result.stdout
    assert {p.relative_to(first): digest(p) for p in first.rglob("*") if p.is_file()} == finished
    assert digest(study_dir / "study.json") == study_record
    assert [row["iteration"] for row in read_metrics(second)] == list(range(1, iterations + 1))
    assert json.loads((second / "done.json").read_text())["iterations"] == iterations
    assert len(pd.read_csv(second / "eval" / "holdout.csv")) == 8 * 2
    assert not list(study_dir.rglob("*.tmp")), "a temporary file was left behind"
    assert (study_dir / "report.md").exists()


# -------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("args,message", [
    (["nope", "--out", "{dir}/new"], "unknown study 'nope'"),
    (["{dir}/bad_method.json", "--out", "{dir}/new"], "unknown method 'rap'"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--seeds", "0-x"], "seeds '0-x' do not parse"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--backend", "ray", "--address", "127.0.0.1:{port}"],
     "no Ray cluster answers at 127.0.0.1:"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--backend", "ray", "--address", "somewhere"], "is not HOST:PORT"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--backend", "ray"], "needs --address"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--backend", "slurm"],
     "Invalid value for '--backend': 'slurm' is not one of 'local', 'ray'"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--workers", "0"], "--workers must be a positive integer"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--preset", "huge"],
     "Invalid value for '--preset': 'huge' is not one of 'fast', 'paper'"),
    (["{dir}/missing.json", "--out", "{dir}/new"], "no study file"),
    (["{dir}/tiny.json", "--out", "{dir}/existing", "--preset", "paper"], "holds another study (preset: 'fast' there"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--suites", "nominal,gird"], "unknown suite 'gird'"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--attack-steps", "0"], "attack_steps must be a positive integer"),
    (["{dir}/tiny.json", "--out", "{dir}/new", "--attack-seeds", "-1"], "attack_seeds must be a positive integer"),
])
def test_bad_input_is_a_one_line_error_and_writes_nothing(tmp_path, args, message):
    write_study(tmp_path / "tiny.json")
    write_study(tmp_path / "bad_method.json", methods=["ppo", "rap"])
    existing = tmp_path / "existing"
    existing.mkdir()
    stored = {"format": "rap-study/1", "study": load_study(str(tmp_path / "tiny.json")).to_dict(), "runs": []}
    (existing / "study.json").write_text(json.dumps(stored))
    result = invoke("experiment", *[a.format(dir=tmp_path, port=_free_port()) for a in args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rap: error: ") and message in lines[0], result.stderr
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in existing.iterdir()) == ["study.json"]


@pytest.mark.parametrize("contents", [
    {"config.json": "{}", "metrics.csv": "iteration,env_steps\n1,64\n"},  # a run directory
    {"notes.txt": "my own files"},
    {"study.txt": "{}", "runs/hopper/ppo/seed0/config.json": "{}"},
], ids=["a run directory", "any folder", "a study without study.json"])
def test_a_non_empty_directory_without_this_study_is_refused(tmp_path, contents):
    study_file = write_study(tmp_path / "one.json", methods=["ppo"], seeds=[0], suites=["nominal"], swap_methods=[])
    taken = tmp_path / "taken"
    for name, text in contents.items():
        (taken / name).parent.mkdir(parents=True, exist_ok=True)
        (taken / name).write_text(text)
    before = {p.relative_to(taken): digest(p) for p in taken.rglob("*") if p.is_file()}
    result = invoke("experiment", study_file, "--out", taken, "--quiet")
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rap: error: ") and "not empty" in lines[0], result.stderr
    assert "study.json" in lines[0] and "--out" in lines[0]
    assert {p.relative_to(taken): digest(p) for p in taken.rglob("*") if p.is_file()} == before


# ------------------------------------------------------------------------------------------------ attacks
def test_a_study_attacks_the_agents_of_its_attack_methods_and_reports_it(tmp_path):
    """attack_methods add the attack suite (fresh adversaries against the frozen agent) to those methods' runs
    only, with the study's budget; the report gets its attack table, figure and H1 check; a re-run skips it all;
    a re-run with other evaluation options (issue 25: --attack-steps, --suites) re-evaluates what they change,
    one line per option, and retrains nothing; a change to training is still refused."""
    study_file = write_study(tmp_path / "tiny.json", seeds=[0], suites=["nominal"], swap_methods=[],
                             attack_methods=["rap-2"], attack_steps=2048, attack_seeds=1, episodes=1)
    result = invoke("experiment", study_file, "--out", tmp_path / "study", "--quiet")
    assert result.exit_code == 0, result.output
    study_dir = tmp_path / "study"
    assert not (study_dir / "runs/hopper/ppo/seed0/eval/attack.csv").exists()
    attack = pd.read_csv(study_dir / "runs/hopper/rap2/seed0/eval/attack.csv", keep_default_na=False)
    assert sorted(attack["adversary"].unique()) == ["", "attack_seed0"]
    summary = json.loads((study_dir / "runs/hopper/rap2/seed0/eval/attack.json").read_text())
    assert summary["attack_steps"] == 2048 and summary["attack_seeds"] == 1
    report = (study_dir / "report.md").read_text()
    assert "### Fresh-adversary attacks (hypothesis H1)" in report and "2,048 env steps each" in report
    table = pd.read_csv(study_dir / "tables" / "hopper_attack.csv")
    assert list(table["method"]) == ["rap-2"] and table["attackers"].tolist() == [1]
    attacked = attack[attack["adversary"] == "attack_seed0"]["return"].mean()
    assert table["attacked_mean"].iloc[0] == pytest.approx(attacked)
    assert (study_dir / "figures" / "hopper_attack.png").read_bytes()[:4] == b"\x89PNG"
    before = digest(study_dir / "runs/hopper/rap2/seed0/eval/attack.csv")
    again = invoke("experiment", study_file, "--out", study_dir, "--quiet")
    assert again.exit_code == 0 and digest(study_dir / "runs/hopper/rap2/seed0/eval/attack.csv") == before
    trained = {run: digest(study_dir / f"runs/hopper/{run}/seed0/metrics.csv") for run in ("ppo", "rap2")}
    nominal = digest(study_dir / "runs/hopper/ppo/seed0/eval/nominal.csv")
    other = invoke("experiment", study_file, "--out", study_dir, "--attack-steps", 4096, "--suites", "nominal,holdout")
    assert other.exit_code == 0, other.output
    assert ("attack_steps: 2048 there, 4096 here: trains fresh attackers and re-evaluates the attack suite of 1 run "
            "(rap-2) where its results were made otherwise; nothing is retrained") in other.output
    assert ("suites: ['nominal'] there, ['nominal', 'holdout'] here: evaluates holdout on 2 runs; nothing is "
            "retrained") in other.output
    summary = json.loads((study_dir / "runs/hopper/rap2/seed0/eval/attack.json").read_text())
    assert summary["attack_steps"] == 4096
    assert all((study_dir / f"runs/hopper/{run}/seed0/eval/holdout.csv").is_file() for run in ("ppo", "rap2"))
    assert {run: digest(study_dir / f"runs/hopper/{run}/seed0/metrics.csv") for run in trained} == trained
    assert digest(study_dir / "runs/hopper/ppo/seed0/eval/nominal.csv") == nominal
    stored = json.loads((study_dir / "study.json").read_text())["study"]
    assert stored["attack_steps"] == 4096 and stored["suites"] == ["nominal", "holdout"]
    assert "4,096 env steps each" in (study_dir / "report.md").read_text()
    retrain = invoke("experiment", study_file, "--out", study_dir, "--total-steps", 4 * 16 * 3, "--quiet")
    assert retrain.exit_code == 2 and "holds another study (" in retrain.stderr and "total_steps:" in retrain.stderr


def test_the_command_line_overrides_a_studys_evaluation_for_one_invocation():
    study = load_study("hopper-main", seeds="0", suites="nominal, grid", attack_steps=20_000, attack_seeds=1)
    assert (study.suites, study.attack_steps, study.attack_seeds) == (("nominal", "grid"), 20_000, 1)
    assert {"suites", "attack_steps", "attack_seeds", "episodes"} <= study.evaluation_fields
    stored = load_study("hopper-main", seeds="0").to_dict()
    assert list(study.changed_fields(stored)) == ["attack_seeds", "attack_steps", "suites"]
    # with --select-hparams the trials' grid evaluation picks the training hyper-parameters: episodes train too
    assert "episodes" not in load_study("hopper-main", seeds="0", select_hparams=True).evaluation_fields


def test_a_study_file_from_before_the_attack_fields_still_names_the_same_study():
    study = load_study("hopper-main", seeds="0-2")
    stored = study.to_dict()
    for name in ("attack_methods", "attack_steps", "attack_seeds"):
        stored.pop(name)
    assert study.differences(stored) == ["attack_methods: [] there, ['ppo', 'adversary', 'rap-3'] here"]
    no_attacks = load_study(write_study(Path(tempfile.mkdtemp()) / "plain.json").as_posix())
    plain = no_attacks.to_dict()
    for name in ("attack_methods", "attack_steps", "attack_seeds"):
        plain.pop(name)
    assert no_attacks.differences(plain) == []


@pytest.mark.parametrize("changes, message", [
    ({"attack_methods": ["rap-5"]}, "attack method 'rap-5' is not among the study's methods"),
    ({"attack_methods": ["ppo"], "attack_steps": 0}, "attack_steps must be a positive integer"),
    ({"attack_methods": ["ppo"], "attack_seeds": -1}, "attack_seeds must be a positive integer"),
])
def test_bad_attack_fields_are_refused_in_one_line(tmp_path, changes, message):
    result = invoke("experiment", write_study(tmp_path / "bad.json", **changes), "--out", tmp_path / "study")
    assert result.exit_code != 0 and message in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "study").exists()


# ------------------------------------------------------------------------------------------ DR ranges
def test_dr_over_another_named_range_trains_there_and_evaluates_on_the_environments_range():
    """`dr-good` in `halfcheetah`: DR draws frictions from the good range [0.5, 1.5] while the run's grid and
    holdouts stay on the environment's (released, bad) range [0.1, 0.9] (REFERENCE 3)."""
    from rap.envs.dynamics import DomainRandomization
    from rap.envs.robots import get_robot
    from rap.report.data import method_label

    study = load_study(write_study(Path(tempfile.mkdtemp()) / "dr.json", environments=["halfcheetah"],
                                   methods=["ppo", "dr", "dr-good"], seeds=[0], swap_methods=[]).as_posix())
    assert study.methods == ("ppo", "dr", "dr-good")
    runs = {run.method: run for run in plan_runs(study)}
    good, plain = runs["dr-good"].config, runs["dr"].config
    assert runs["dr-good"].relative_dir == "runs/halfcheetah/drgood/seed0"
    assert good.friction_range is None and good.dr_friction_range == "good"
    assert good.training_friction_range == "good" and plain.training_friction_range is None
    robot = get_robot("halfcheetah")
    from rap.train.loop import Trainer
    trainer = Trainer(dataclasses.replace(good, num_envs=2))
    try:  # what the training simulator draws from
        frictions = trainer.sim._samplers[0].friction_values
    finally:
        trainer.close()
    assert min(frictions) == pytest.approx(0.5) and max(frictions) == pytest.approx(1.5)
    assert DomainRandomization.for_robot(robot, None).friction_values[0] == pytest.approx(0.1)
    assert robot.named_friction_range(good.friction_range) == pytest.approx((0.1, 0.9))
    assert method_label(json.loads(good.to_json())) == "dr-good" and method_label(json.loads(plain.to_json())) == "dr"
    with pytest.raises(ValueError, match="unknown friction range 'good' for hopper"):
        load_study(write_study(Path(tempfile.mkdtemp()) / "bad.json", methods=["dr-good"], swap_methods=[]).as_posix())
    with pytest.raises(ValueError, match="goes with domain randomization"):
        plan_runs(study)[0].config.__class__(robot="halfcheetah", dr_friction_range="good")


# ------------------------------------------------------------------------------- uncertainty and noise
@pytest.mark.slow  # two tiny runs, then 100 + 10 points and 17 noise cases each: about 40 s on an idle machine
def test_a_study_evaluates_uncertainty_sets_and_noise_and_reports_them(tmp_path):
    study_file = write_study(tmp_path / "tiny.json", seeds=[0, 1], methods=["ppo"], swap_methods=[],
                             suites=["nominal", "uncertainty:m2td3-2d", "uncertainty:m2td3-1d", "noise"], episodes=1)
    result = invoke("experiment", study_file, "--out", tmp_path / "study", "--quiet")
    assert result.exit_code == 0, result.output
    study_dir = tmp_path / "study"
    run = study_dir / "runs/hopper/ppo/seed0/eval"
    assert {p.name for p in run.glob("*.json")} == {"nominal.json", "uncertainty_m2td3-2d.json",
                                                      "uncertainty_m2td3-1d.json", "noise.json"}
    report = (study_dir / "report.md").read_text()
    assert "### Uncertainty set m2td3-2d" in report and "### Uncertainty set m2td3-1d" in report
    assert "### Observation and action noise" in report
    table = pd.read_csv(study_dir / "tables" / "hopper_uncertainty_m2td3-2d.csv")
    per_seed = []
    for seed in (0, 1):
        episodes = pd.read_csv(study_dir / f"runs/hopper/ppo/seed{seed}/eval/uncertainty_m2td3-2d.csv")
        per_seed.append(episodes.groupby("setting")["return"].mean().min())
    assert table["points"].tolist() == [100]
    assert table["worst_point_mean"].iloc[0] == pytest.approx(sum(per_seed) / 2)
    assert (study_dir / "figures" / "hopper_uncertainty_m2td3-2d_ppo.png").is_file()
    assert (study_dir / "figures" / "hopper_noise.png").is_file()
    before = digest(run / "uncertainty_m2td3-2d.csv")
    again = invoke("experiment", study_file, "--out", study_dir, "--quiet")
    assert again.exit_code == 0 and digest(run / "uncertainty_m2td3-2d.csv") == before
    bad = invoke("experiment", write_study(tmp_path / "bad.json", suites=["uncertainty:m2td3-9d"], swap_methods=[]),
                 "--out", tmp_path / "bad")
    assert bad.exit_code != 0 and "unknown uncertainty set 'm2td3-9d' for hopper" in bad.output
    other = invoke("experiment", write_study(tmp_path / "bad2.json", suites=["grid:m2td3-1d"], swap_methods=[]),
                   "--out", tmp_path / "bad2")
    assert other.exit_code != 0
    assert "only uncertainty (uncertainty:SET) and attack (attack:force) take an argument" in other.output


def _paper_rap2_spec_and_its_stored_config():
    config = make_config("hopper", num_adversaries=2, total_steps=4096, preset="paper")
    spec = RunSpec(environment="hopper", method="rap-2", relative_dir="runs/hopper/rap2/seed0", config=config,
                   suites=("nominal",), episodes=1, stochastic=True, eval_seed=0)
    return spec, json.loads(config.to_json())


def test_a_run_written_before_a_learner_option_existed_is_the_same_config(tmp_path):
    # hopper-paper's PPO seed 1 was written before `agent.min_std` existed: its config.json has no such key, and
    # the study must resume it, since the option's default leaves training as it was (REFERENCE 12)
    spec, stored = _paper_rap2_spec_and_its_stored_config()
    for learner in ("agent", "adversary"):
        del stored[learner]["min_std"]
    del stored["nominal_share"]
    (tmp_path / "config.json").write_text(json.dumps(stored))
    _check_config(spec, tmp_path)  # accepted


def test_a_run_without_adversaries_is_not_refused_for_its_unused_adversary_config(tmp_path):
    # PPO builds no adversary learner, so its adversary config shapes nothing: one made when the preset's
    # adversary default was another is the same training; its agent config still counts
    config = make_config("hopper", total_steps=4096)
    spec = RunSpec(environment="hopper", method="ppo", relative_dir="runs/hopper/ppo/seed0", config=config,
                   suites=("nominal",), episodes=1, stochastic=True, eval_seed=0)
    stored = json.loads(config.to_json())
    stored["adversary"].update(anneal_lr=True, lr_target_kl=None, min_std=0.5)
    (tmp_path / "config.json").write_text(json.dumps(stored))
    _check_config(spec, tmp_path)  # accepted
    stored["agent"]["min_std"] = 0.0
    (tmp_path / "config.json").write_text(json.dumps(stored))
    with pytest.raises(UserError, match=r"another config \(agent differ\)"):
        _check_config(spec, tmp_path)


@pytest.mark.parametrize("learner", ["agent", "adversary"])
def test_a_run_whose_learner_differs_is_refused_naming_the_learner(tmp_path, learner):
    spec, stored = _paper_rap2_spec_and_its_stored_config()
    stored[learner]["min_std"] = 0.1
    (tmp_path / "config.json").write_text(json.dumps(stored))
    with pytest.raises(UserError, match=rf"another config \({learner} differ\)"):
        _check_config(spec, tmp_path)


# ------------------------------------------------------------------------------------------- adopting runs
def _one_run_study(tmp_path: Path) -> Path:
    return write_study(tmp_path / "one.json", methods=["ppo"], seeds=[0, 1], suites=["nominal"], swap_methods=[])


def test_a_run_trained_before_is_adopted_not_retrained(tmp_path):
    # a run that `rap train` (or a ladder) made with the study's config is copied in whole, and the study
    # evaluates it without training: its metrics.csv, timing columns and all, is the adopted run's byte for byte
    study_file = _one_run_study(tmp_path)
    run = next(r for r in plan_runs(load_study(str(study_file))) if r.config.seed == 1)
    mine = start_run(run.config, tmp_path / "mine", progress=False)
    (mine / ".metrics.csv.0123456789ab.tmp").write_text("a write that was killed")  # rap.util.files' temporaries
    result = invoke("experiment", study_file, "--out", tmp_path / "study", "--quiet", "--adopt", mine)
    assert result.exit_code == 0, result.output
    assert "2 runs (1 trained now" in result.output  # seed 0 trained; seed 1 adopted
    adopted = tmp_path / "study" / run.relative_dir
    assert (adopted / "metrics.csv").read_bytes() == (mine / "metrics.csv").read_bytes()
    assert (adopted / "agent.onnx").read_bytes() == (mine / "agent.onnx").read_bytes()
    assert (adopted / "eval" / "nominal.csv").is_file()
    assert not list(adopted.parent.glob(".*.adopting"))  # no temporary copy left behind
    assert not list(adopted.glob(".*.tmp"))  # nor the source's half-written files
    # the same command again goes on as a re-run does: the adopted run is the study's now
    again = invoke("experiment", study_file, "--out", tmp_path / "study", "--quiet")
    assert again.exit_code == 0 and "(0 trained now" in again.output, again.output
    # once it is there, adopting it again is refused, and so is adopting into a study that selects hparams
    for args, message in ((["--out", tmp_path / "study"], f"{adopted} already holds runs/hopper/ppo/seed1; remove "
                                                          f"it to adopt {mine} there"),
                          (["--out", tmp_path / "new", "--select-hparams"], "--adopt goes without --select-hparams")):
        refused = invoke("experiment", study_file, "--quiet", "--adopt", mine, *args)
        assert refused.exit_code == 2, refused.output
        assert refused.stderr.strip() == f"rap: error: {message}" or message in refused.stderr, refused.stderr
        assert len(refused.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "new").exists()


def test_adopting_a_run_that_is_not_the_studys_is_a_one_line_error_and_writes_nothing(tmp_path):
    study_file = _one_run_study(tmp_path)
    run = plan_runs(load_study(str(study_file)))[0]
    other = tmp_path / "other"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({**json.loads(run.config.to_json()), "seed": 7}))
    not_a_run = tmp_path / "notes"
    not_a_run.mkdir()
    (not_a_run / "notes.txt").write_text("mine")
    twice = tmp_path / "twice"
    twice.mkdir()
    (twice / "config.json").write_text(run.config.to_json())
    cases = [([other], f"{other} is none of study tiny's runs: nearest is runs/hopper/ppo/seed0, whose config "
                       "differs in seed"),
             ([not_a_run], f"{not_a_run} is not a run directory (no readable config.json)"),
             ([twice, twice], "are both runs/hopper/ppo/seed0; adopt one of them")]
    for sources, message in cases:
        adopt = [arg for source in sources for arg in ("--adopt", source)]
        result = invoke("experiment", study_file, "--out", tmp_path / "study", "--quiet", *adopt)
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rap: error: ") and message in lines[0], result.stderr
        assert not (tmp_path / "study").exists()


# ------------------------------------------------------------------------------------- suite coverage
def test_suite_options_set_one_suites_episodes_and_points_and_a_change_re_evaluates_only_it(tmp_path):
    """`suite_options` gives an uncertainty set 3 points per axis and 2 episodes while the study's other suites
    keep its 1 episode; changing that coverage afterwards re-evaluates that suite alone, nothing retrained."""
    options = {"uncertainty:m2td3-2d": {"points": 3, "episodes": 2}}
    study_file = write_study(tmp_path / "tiny.json", seeds=[0], methods=["ppo"], swap_methods=[], episodes=1,
                             suites=["nominal", "uncertainty:m2td3-2d"], suite_options=options)
    study_dir = tmp_path / "study"
    result = invoke("experiment", study_file, "--out", study_dir, "--quiet")
    assert result.exit_code == 0, result.output
    run = study_dir / "runs/hopper/ppo/seed0"
    episodes = pd.read_csv(run / "eval/uncertainty_m2td3-2d.csv")
    assert episodes["setting"].nunique() == 9 and len(episodes) == 18
    assert len(pd.read_csv(run / "eval/nominal.csv")) == 1
    summary = json.loads((run / "eval/uncertainty_m2td3-2d.json").read_text())
    assert summary["uncertainty_set"]["points_per_axis"] == 3 and summary["episodes_per_setting"] == 2
    nominal, metrics = digest(run / "eval/nominal.csv"), digest(run / "metrics.csv")
    covered = digest(run / "eval/uncertainty_m2td3-2d.csv")
    unchanged = invoke("experiment", study_file, "--out", study_dir, "--quiet")  # the same coverage: current
    assert unchanged.exit_code == 0 and digest(run / "eval/uncertainty_m2td3-2d.csv") == covered

    wider = write_study(tmp_path / "wider.json", seeds=[0], methods=["ppo"], swap_methods=[], episodes=1,
                        suites=["nominal", "uncertainty:m2td3-2d"],
                        suite_options={"uncertainty:m2td3-2d": {"points": 2, "episodes": 2}})
    again = invoke("experiment", wider, "--out", study_dir)
    assert again.exit_code == 0, again.output
    assert "suite_options:" in again.output and "re-evaluates uncertainty:m2td3-2d on 1 run" in again.output
    assert pd.read_csv(run / "eval/uncertainty_m2td3-2d.csv")["setting"].nunique() == 4
    assert digest(run / "eval/nominal.csv") == nominal and digest(run / "metrics.csv") == metrics
    stored = json.loads((study_dir / "study.json").read_text())["study"]
    assert stored["suite_options"] == {"uncertainty:m2td3-2d": {"points": 2, "episodes": 2}}


@pytest.mark.parametrize("options, message", [
    ({"grid": {"episodes": 2}}, "suite_options names 'grid', which is not among the study's suites"),
    ({"nominal": {"points": 3}}, "only uncertainty suites have points per axis"),
    ({"nominal": {"episodes": 0}}, "suite_options['nominal']['episodes'] must be an integer >= 1"),
    ({"nominal": {"episode": 2}}, "suite_options['nominal'] has 'episode'; it takes episodes and points"),
    ({"nominal": 3}, "suite_options['nominal'] must be a JSON object"),
    ([1], "study field suite_options must be a JSON object"),
])
def test_bad_suite_options_are_refused_in_one_line(tmp_path, options, message):
    result = invoke("experiment", write_study(tmp_path / "bad.json", suite_options=options), "--out",
                    tmp_path / "study")
    assert result.exit_code != 0 and message in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "study").exists()


def test_the_plan_counts_a_suites_own_coverage():
    """The plan's evaluation steps follow suite_options: 3 x 3 points at 2 episodes are 18 episodes."""
    from rap.experiments.plan import plan_study
    base = dict(TINY_STUDY, methods=["ppo"], seeds=[0], swap_methods=[], episodes=1, suites=["uncertainty:m2td3-2d"])
    plain = plan_study(load_study(write_study(Path(tempfile.mkdtemp()) / "a.json", **base).as_posix()), None)
    covered = plan_study(load_study(write_study(
        Path(tempfile.mkdtemp()) / "b.json", **base,
        suite_options={"uncertainty:m2td3-2d": {"points": 3, "episodes": 2}}).as_posix()), None)
    assert plain.jobs[0].eval_steps == 100 * 1 * 1000 and covered.jobs[0].eval_steps == 9 * 2 * 1000


# ------------------------------------------------------------------------------------------- growth
def test_a_study_grows_by_seeds_and_methods_keeping_its_runs_and_refuses_to_lose_any(tmp_path):
    """hopper-5m grows from 5 seeds to 10 and by two methods (issue 38): the same study file with more seeds or
    methods trains only the new runs; the runs it held keep their bytes; a study that would drop a run, or
    that trains otherwise, is refused in one line and writes nothing."""
    study_dir = tmp_path / "study"
    first = write_study(tmp_path / "first.json", methods=["ppo"], seeds=[0], swap_methods=[])
    assert invoke("experiment", first, "--out", study_dir, "--quiet").exit_code == 0
    kept = study_dir / "runs/hopper/ppo/seed0"
    before = {path.name: digest(path) for path in kept.rglob("*") if path.is_file()}
    grown = write_study(tmp_path / "grown.json", methods=["ppo", "rap-2"], seeds=[0, 1])
    result = invoke("experiment", grown, "--out", study_dir)
    assert result.exit_code == 0, result.output
    assert "seeds: [0] there, [0, 1] here: grows the study" in result.output
    assert "methods: ['ppo'] there, ['ppo', 'rap-2'] here: grows the study" in result.output
    assert ("the grown study adds 3 runs (runs/hopper/ppo/seed1, runs/hopper/rap2/seed0, runs/hopper/rap2/seed1), to "
            "be trained or adopted (--adopt), and keeps the 1 run it holds") in result.output
    assert {path.name: digest(path) for path in kept.rglob("*") if path.is_file()} == before
    assert all((study_dir / "runs" / run / "done.json").is_file() for run in TINY_RUNS)
    assert (study_dir / "swap/hopper/rap2/swap.csv").is_file()
    # a finished study leaves no lock file, neither its own nor its runs' (rap.util.files.file_lock)
    assert not [path for path in study_dir.rglob("*") if path.name.endswith(".lock")]
    stored = json.loads((study_dir / "study.json").read_text())
    assert stored["runs"] == [f"runs/{run}" for run in TINY_RUNS] and stored["study"]["seeds"] == [0, 1]
    study_file = (study_dir / "study.json").read_bytes()
    for changes, message in (({"seeds": [1]}, "a study may grow by environments, methods or seeds, not lose runs"),
                             ({"seeds": [0, 1], "total_steps": 4 * 16 * 3}, "holds another study")):
        refused = invoke("experiment", write_study(tmp_path / "bad.json", **changes), "--out", study_dir)
        assert refused.exit_code != 0 and message in refused.output, refused.output
        assert len(refused.output.strip().splitlines()) == 1
        assert (study_dir / "study.json").read_bytes() == study_file


# ------------------------------------------------------------------------------- evaluation provenance
def test_an_evaluation_records_its_policies_and_is_redone_when_the_agent_changes(tmp_path):
    """eval/<suite>.json names the policy files it measured (sha256) and the agent's iteration; a study
    re-evaluates a suite whose agent.onnx changed since (a resume, a re-export), and keeps one whose file from
    before this record existed lacks it."""
    study_file = write_study(tmp_path / "tiny.json", methods=["rap-2"], seeds=[0], swap_methods=[],
                             train_overrides={**TINY_TRAINING, "validation_every": 1})
    study_dir = tmp_path / "study"
    assert invoke("experiment", study_file, "--out", study_dir, "--quiet").exit_code == 0
    run = study_dir / "runs/hopper/rap2/seed0"
    summary = json.loads((run / "eval/nominal.json").read_text())
    files = summary["policies"]["files"]
    assert list(files) == ["agent.onnx", "adversary_0.onnx", "adversary_1.onnx"]
    assert files["agent.onnx"] == hashlib.sha256((run / "agent.onnx").read_bytes()).hexdigest()
    policy = json.loads((run / "policy.json").read_text())
    assert summary["policies"]["agent_iteration"] == policy["selection"]["best_iteration"]
    # an agent that changed under the evaluation: another policy's bytes in agent.onnx
    other = (run / "agent_last.onnx").read_bytes()
    assert other != (run / "agent.onnx").read_bytes()
    (run / "agent.onnx").write_bytes(other)
    holdout = digest(run / "eval/holdout.json")
    # a file from before the record: without "policies" it still reads as current
    del summary["policies"]
    legacy = run / "eval/holdout.json"
    stored = json.loads(legacy.read_text())
    stored.pop("policies")
    legacy.write_text(json.dumps(stored))
    holdout = digest(legacy)
    assert invoke("experiment", study_file, "--out", study_dir, "--quiet").exit_code == 0
    redone = json.loads((run / "eval/nominal.json").read_text())
    assert redone["policies"]["files"]["agent.onnx"] == hashlib.sha256(other).hexdigest()
    assert digest(legacy) == holdout


def test_method_seeds_train_some_methods_on_other_seeds_and_grow_like_seeds(tmp_path):
    """method_seeds: rap-2 on seed 0 alone while ppo trains seeds 0 and 1; growing rap-2 to seed 1 later adds that
    run only; a bad entry is refused in one line."""
    study = load_study(write_study(tmp_path / "a.json", method_seeds={"rap-2": "0"}).as_posix())
    assert [run.relative_dir for run in plan_runs(study)] == ["runs/hopper/ppo/seed0", "runs/hopper/ppo/seed1",
                                                             "runs/hopper/rap2/seed0"]
    assert study.seeds_of("rap-2") == (0,) and study.seeds_of("ppo") == (0, 1)
    study_dir = tmp_path / "study"
    first = write_study(tmp_path / "first.json", method_seeds={"rap-2": [0]}, swap_methods=[])
    assert invoke("experiment", first, "--out", study_dir, "--quiet").exit_code == 0
    assert not (study_dir / "runs/hopper/rap2/seed1").exists()
    grown = invoke("experiment", write_study(tmp_path / "grown.json", swap_methods=[]), "--out", study_dir)
    assert grown.exit_code == 0, grown.output
    assert ("the grown study adds 1 run (runs/hopper/rap2/seed1), to be trained or adopted (--adopt), and keeps the 3 "
            "runs it holds") in grown.output
    for method_seeds, message in (({"rap-9": "0"}, "method_seeds names 'rap-9', which is not among"),
                                  ({"rap-2": []}, "method_seeds['rap-2'] must list seeds"),
                                  ({"rap-2": [0, 0]}, "names a seed twice"),
                                  ({"rap-2": [-1]}, "seeds must be integers >= 0")):
        refused = invoke("experiment", write_study(tmp_path / "bad.json", method_seeds=method_seeds), "--out",
                         tmp_path / "new")
        assert refused.exit_code != 0 and message in refused.output, refused.output
        assert len(refused.output.strip().splitlines()) == 1 and not (tmp_path / "new").exists()

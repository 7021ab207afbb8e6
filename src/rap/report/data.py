"""Reading a study directory's saved files, and the paper's published numbers (published.json).

The report reads only files (docs/DESIGN.md, layers: "report: tables and figures drawn from saved result files only"):

- `study.json` (optional): the study's settings, for the report's header and its method order;
- `runs/**/config.json`: one per run; robot, friction range, number of adversaries, DR and seed are read from it,
  not from the directory names;
- `<run>/eval/<suite>.csv`: one row per episode (rap eval), and `<run>/eval/<suite>.json`: how it was measured
  (sampled or deterministic actions, episodes per setting, the attack's budget);
- `<run>/metrics.csv`: one row per training iteration (and, in a run with adversaries, the agent's return against
  each of them);
- `swap/<environment>/<method>/swap.csv` with its `runs.json` (which environment and method it covers);
- `hparams/selection.csv` (optional): the hyper-parameter trials and the selected one.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import pandas as pd

from rap.util import names
from rap.util.errors import UserError
from rap.util.names import (ADVERSARY_STD, AGENT_STD, ENV_STEPS, EPISODE_RETURN_MEAN, MEMBER_RETURN, MEMBER_STD,
                            NOMINAL_RETURN, RESULT_COLUMNS, VALIDATION_RETURN, method_name)

__all__ = [
    "PAPER_HOLDOUT_ROWS_EXCHANGED",
    "discover_runs",
    "environment_label",
    "load_adversary_metrics",
    "load_hparam_selection",
    "load_metrics",
    "load_published",
    "load_published_m2td3",
    "load_suite",
    "load_suite_records",
    "load_swaps",
    "method_label",
    "method_sort_key",
    "published_for",
    "published_m2td3_for",
    "published_for_methods",
    "read_study",
]


# The robots whose App. C table prints the rows of tests G and H under each other's labels, by the physics of the
# paper's own test list (docs/REFERENCE.md section 3, "What the Hopper holdouts measure" and "What the Ant
# holdouts measure"); published.json quotes the printed labels, and what reads them says so
PAPER_HOLDOUT_ROWS_EXCHANGED = {"hopper": ("G", "H"), "ant": ("G", "H")}


def load_published() -> dict:
    """published.json: the paper's numbers with their sources (REFERENCE 5, REFERENCE 2, the paper's tables)."""
    return json.loads(resources.files("rap.report").joinpath("published.json").read_text())


def load_published_m2td3() -> dict:
    """published_m2td3.json: M2TD3's published worst points (and means) on its sets, docs/REFERENCE.md section 16."""
    return json.loads(resources.files("rap.report").joinpath("published_m2td3.json").read_text())


def published_m2td3_for(published: dict, robot: str, set_name: str) -> dict:
    """{"worst": {method: [mean, se or None]}, "mean": {...}} for a robot's built-in set, {} where none."""
    return published["sets"].get(robot, {}).get(set_name, {})


def published_for(published: dict, robot: str, friction_range: str | None) -> dict:
    """The published entry for a robot and friction range ({} where the paper published none)."""
    for entry in published["environments"]:
        if entry["robot"] == robot and friction_range in entry["friction_ranges"]:
            return entry
    return {}


def published_for_methods(entry: dict, methods: list[str]) -> dict:
    """`entry` with the paper's DR numbers also under `dr-RANGE` where RANGE is one of the entry's own friction
    ranges: DR over the range the environment is evaluated on is the paper's DR (its `dr`)."""
    paper_methods = entry.get("methods", {})
    aliases = {}
    for method in methods:
        base, dr_range = names.split_dr_range(method)
        if dr_range is not None and dr_range in entry.get("friction_ranges", ()) and base in paper_methods:
            aliases[method] = paper_methods[base]
    return {**entry, "methods": {**paper_methods, **aliases}} if aliases else entry


def method_label(config: dict) -> str:
    """`ppo`, `adversary`, `rap-N`, `rap-N-worst-K`, `rarl`, `rap-force-N`, `dr` or `dr-RANGE` (with `-nominal-P`
    for a share of episodes without an adversary), from a run's config.json (one written before force
    adversaries has no adversary_kind: action)."""
    worst_k = config.get("worst_k") if config.get("sampling") == "worst-k" else None
    nominal_percent = round(100 * float(config.get("nominal_share") or 0.0)) or None
    return method_name(int(config.get("num_adversaries", 0)), bool(config.get("domain_randomization")), worst_k,
                       config.get("dr_friction_range"), config.get("adversary_kind", "action"), nominal_percent)


def environment_label(config: dict) -> str:
    """`hopper`, or `halfcheetah-good` where the run names a friction range; a robot file's runs (whose robot is
    the file's path) are labelled by the directory the study put them in, `runs/<label>/...`."""
    range_name = config.get("friction_range")
    return config["robot"] if range_name is None else f"{config['robot']}-{range_name}"


def method_sort_key(method: str) -> tuple[int, int]:
    """The paper's column order: PPO, DR, then by number of adversaries."""
    return names.method_sort_key(method)


def read_study(study_dir: Path) -> dict | None:
    """The `study` block of study.json, or None where the directory has none."""
    path = study_dir / "study.json"
    if not path.is_file():
        return None
    try:
        content = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise UserError(f"{path} is not valid JSON ({error.msg}); restore it or remove it") from None
    return content.get("study") if isinstance(content, dict) else None


def discover_runs(study_dir: Path) -> pd.DataFrame:
    """One row per run under `runs/`: environment, robot, friction_range, method, num_adversaries, seed,
    run_dir (relative to the study directory), finished (done.json present); sorted."""
    rows = []
    for config_path in sorted((study_dir / "runs").rglob("config.json")):
        try:
            config = json.loads(config_path.read_text())
        except json.JSONDecodeError as error:
            raise UserError(f"{config_path} is not valid JSON ({error.msg}); repair or remove that run") from None
        run_dir = config_path.parent
        label = environment_label(config)
        if str(config["robot"]).lower().endswith(".toml"):  # runs/<label>/<method>/seed<k>: the study's label
            label = run_dir.relative_to(study_dir / "runs").parts[0]
        rows.append({"environment": label, "robot": config["robot"],
                     "friction_range": config.get("friction_range"), "method": method_label(config),
                     "num_adversaries": int(config.get("num_adversaries", 0)), "seed": int(config["seed"]),
                     "run_dir": run_dir.relative_to(study_dir).as_posix(),
                     "finished": (run_dir / "done.json").is_file()})
    if not rows:
        raise UserError(f"no runs under {study_dir}/runs (no config.json found); give the --out of a `rap "
                        "experiment`")
    return pd.DataFrame(rows)


def load_suite(study_dir: Path, runs: pd.DataFrame, suite: str) -> pd.DataFrame:
    """Every run's eval/<suite>.csv stacked, with environment, method and seed columns; empty if none."""
    tables = []
    for run in runs.itertuples(index=False):
        path = study_dir / run.run_dir / "eval" / f"{suite}.csv"
        if path.is_file():
            table = pd.read_csv(path, dtype={"adversary": str, "setting": str}, keep_default_na=False,
                                na_values={"mass_scale": [""], "friction_scale": [""]})
            tables.append(table.assign(environment=run.environment, method=run.method, seed=run.seed))
    if not tables:
        return pd.DataFrame(columns=["environment", "method", "seed", *RESULT_COLUMNS])
    return pd.concat(tables, ignore_index=True)


RECORD_COLUMNS = ["environment", "method", "seed", "run_dir", "stochastic", "episodes_per_setting", "eval_seed",
                  "action_noise", "attack_steps", "attack_seeds"]


def load_suite_records(study_dir: Path, runs: pd.DataFrame, stem: str) -> pd.DataFrame:
    """How each run's eval/<stem>.json says its results were measured, one row per run that has it:
    environment, method, seed, run_dir, stochastic, episodes_per_setting, eval_seed, action_noise
    ("per-episode"; None for deterministic actions and in files from before rap drew the noise per episode),
    attack_steps and attack_seeds (None outside the attack suites)."""
    rows = []
    for run in runs.itertuples(index=False):
        path = study_dir / run.run_dir / "eval" / f"{stem}.json"
        if not path.is_file():
            continue
        try:
            summary = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise UserError(f"{path} is not valid JSON ({error.msg}); re-run that evaluation or remove it") from None
        rows.append({"environment": run.environment, "method": run.method, "seed": run.seed,
                     "run_dir": run.run_dir, "stochastic": summary.get("stochastic"),
                     "episodes_per_setting": summary.get("episodes_per_setting"), "eval_seed": summary.get("seed"),
                     "action_noise": summary.get("action_noise"), "attack_steps": summary.get("attack_steps"),
                     "attack_seeds": summary.get("attack_seeds")})
    return pd.DataFrame(rows, columns=RECORD_COLUMNS)


def load_metrics(study_dir: Path, runs: pd.DataFrame) -> pd.DataFrame:
    """env_steps, episode_return_mean, agent_std, adversary_std and validation_return of every iteration of every
    run, with environment, method, seed (NaN where a run did not log the column: agent_std before it was logged,
    adversary_std in runs without adversaries, validation_return between validations and in runs without
    them)."""
    columns = (ENV_STEPS, EPISODE_RETURN_MEAN, AGENT_STD, ADVERSARY_STD, VALIDATION_RETURN)
    tables = []
    for run in runs.itertuples(index=False):
        path = study_dir / run.run_dir / "metrics.csv"
        if path.is_file() and path.stat().st_size:
            table = pd.read_csv(path, usecols=lambda column: column in columns)
            for column in (AGENT_STD, ADVERSARY_STD, VALIDATION_RETURN):
                if column not in table:
                    table[column] = float("nan")
            tables.append(table.assign(environment=run.environment, method=run.method, seed=run.seed))
    if not tables:
        return pd.DataFrame(columns=["environment", "method", "seed", *columns])
    return pd.concat(tables, ignore_index=True)


def load_adversary_metrics(study_dir: Path, runs: pd.DataFrame) -> pd.DataFrame:
    """The agent's training returns against each adversary of every run that has adversaries, one row per
    (run, iteration, member): environment, method, seed, env_steps, member (0 to N-1), return (its
    `adversary_<k>_return`), std (its `adversary_<k>_std`, else the iteration's `adversary_std`), and
    nominal_return (the iteration's episodes without an adversary; NaN in a run without them, and where none
    ended). NaN returns are kept: an iteration in which none of a member's episodes ended."""
    columns = ["environment", "method", "seed", ENV_STEPS, "member", "return", "std", NOMINAL_RETURN]
    tables = []
    for run in runs[runs["num_adversaries"] > 0].itertuples(index=False):
        path = study_dir / run.run_dir / "metrics.csv"
        if not (path.is_file() and path.stat().st_size):
            continue
        metrics = pd.read_csv(path)
        nominal = metrics[NOMINAL_RETURN] if NOMINAL_RETURN in metrics else float("nan")
        for member in range(run.num_adversaries):
            returns, std = MEMBER_RETURN.format(member=member), MEMBER_STD.format(member=member)
            if returns not in metrics:
                continue
            std = metrics[std] if std in metrics else metrics[ADVERSARY_STD] if ADVERSARY_STD in metrics else \
                float("nan")
            tables.append(pd.DataFrame({"environment": run.environment, "method": run.method, "seed": run.seed,
                                        ENV_STEPS: metrics[ENV_STEPS], "member": member,
                                        "return": metrics[returns], "std": std, NOMINAL_RETURN: nominal}))
    if not tables:
        return pd.DataFrame(columns=columns)
    return pd.concat(tables, ignore_index=True)[columns]


def load_swaps(study_dir: Path) -> list[dict]:
    """Each swap matrix: {environment, method, matrix (DataFrame, rows agent run, columns adversary run)}."""
    swaps = []
    for record_path in sorted((study_dir / "swap").glob("*/*/runs.json")):
        matrix_path = record_path.parent / "swap.csv"
        if not matrix_path.is_file():
            continue
        record = json.loads(record_path.read_text())
        matrix = pd.read_csv(matrix_path, index_col=0)
        swaps.append({"environment": record["environment"], "method": record["method"], "matrix": matrix,
                      "episodes": record.get("episodes"), "stochastic": record.get("stochastic")})
    return swaps


def load_hparam_selection(study_dir: Path) -> pd.DataFrame | None:
    """hparams/selection.csv (environment, method, gae_lambda, learning_rate, grid_mean, run, selected)."""
    path = study_dir / "hparams" / "selection.csv"
    return pd.read_csv(path) if path.is_file() else None

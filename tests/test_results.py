"""The committed studies under results/ redraw as committed: `rap report` on a copy of each finished study writes
the same report.md and tables, byte for byte (issue 38: a report that `rap report` redraws byte for byte). A study
in flight (a run of its study.json without done.json) is left out: its report is redrawn when it finishes."""

import json
import shutil
from pathlib import Path

import pytest

from rap.report import build_report

RESULTS = Path(__file__).resolve().parents[1] / "results"


def finished_studies() -> list[str]:
    studies = []
    for study_file in sorted(RESULTS.glob("*/study.json")):
        study_dir = study_file.parent
        runs = json.loads(study_file.read_text()).get("runs", [])
        if (study_dir / "report.md").is_file() and runs and all((study_dir / run / "done.json").is_file()
                                                               for run in runs):
            studies.append(study_dir.name)
    return studies


@pytest.mark.slow  # seven studies' reports, figures included: a few minutes
@pytest.mark.parametrize("name", finished_studies())
def test_a_finished_study_redraws_its_committed_report_and_tables(name, tmp_path):
    committed = RESULTS / name
    copy = tmp_path / name
    shutil.copytree(committed, copy, ignore=shutil.ignore_patterns("*.lock", ".*.tmp", "tensorboard"))
    build_report(copy)
    assert (copy / "report.md").read_bytes() == (committed / "report.md").read_bytes(), (
        f"results/{name}/report.md is not what `rap report` draws now: run `rap report results/{name}` and commit")
    tables = sorted(path.name for path in (committed / "tables").glob("*.csv"))
    assert sorted(path.name for path in (copy / "tables").glob("*.csv")) == tables
    for table in tables:
        assert (copy / "tables" / table).read_bytes() == (committed / "tables" / table).read_bytes(), table


# the studies of results/summary (issue 38), as results/README.md draws it:
# `rap summary results/hopper-5m results/halfcheetah-5m results/ant-5m --out results/summary`
SUMMARY_STUDIES = ("hopper-5m", "halfcheetah-5m", "ant-5m")


@pytest.mark.slow
def test_the_committed_summary_is_what_rap_summary_draws_from_the_committed_reports(tmp_path):
    from rap.report.summary import write_summary

    present = [name for name in SUMMARY_STUDIES if name in finished_studies()]
    if not (RESULTS / "summary").is_dir() or not present:
        pytest.skip("results/summary is drawn once a study of issue 38 has finished")
    # what the summary reads of each study (its report's tables, its runs' config.json), copied beside an
    # output folder of the same name, so that its links to the reports read as the committed ones
    copies = []
    for name in present:
        for path in [*(RESULTS / name / "tables").glob("*.csv"), *(RESULTS / name / "runs").rglob("config.json")]:
            target = tmp_path / name / path.relative_to(RESULTS / name)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
        copies.append(tmp_path / name)
    out = tmp_path / "summary"
    write_summary(copies, out)
    committed = sorted(path.name for path in (RESULTS / "summary").iterdir())
    assert sorted(path.name for path in out.iterdir()) == committed
    for name in committed:
        drawn = (out / name).read_text()
        assert drawn == (RESULTS / "summary" / name).read_text(), (
            f"results/summary/{name} is not what `rap summary` draws from {', '.join(present)}: redraw and commit")


def test_the_finished_studies_are_found():
    """The list above is not empty by accident: hopper-small is a finished study."""
    assert "hopper-small" in finished_studies()


def test_results_readme_carries_the_committed_summarys_claims_and_m2td3_tables():
    """results/README.md's Table 1 at 5M and its M2TD3 table are the summary's, row for row (issue 38, items 5
    and 6): a redrawn summary whose rows the README does not carry fails here until the README is updated. The
    summary links each study from results/summary/, the README from results/."""
    summary_file = RESULTS / "summary" / "summary.md"
    if not summary_file.is_file():
        pytest.skip("results/summary is drawn once a study of issue 38 has finished")
    readme = set((RESULTS / "README.md").read_text().splitlines())
    carried, section = [], None
    for line in summary_file.read_text().splitlines():
        if line.startswith("## "):
            section = line
        elif section in ("## The paper's claims, one row each",
                         "## The M2TD3 benchmark: the worst point and the mean over the set") and (
                line.startswith("| ") or line.startswith("### ") or line.startswith("Most robust")):
            carried.append(line.replace("](../", "]("))
    assert len(carried) > 10, "the summary has no claims or M2TD3 rows to carry"
    missing = [line for line in carried if line not in readme]
    assert not missing, f"results/README.md lacks {len(missing)} of the summary's lines, e.g. {missing[0]!r}"

"""The study report: tables and figures drawn from a study directory's saved files only (issue 5).

    from rap.report import build_report
    build_report("results/hopper-main")   # -> results/hopper-main/report.md, figures/*.png, tables/*.csv

This layer imports nothing else from rap, nor JAX or MuJoCo: it reads run configs, metrics.csv, evaluation
CSVs and swap matrices (rap.report.data lists them), and the paper's numbers from published.json.
"""

from rap.report.build import REPORT_FILE, build_report
from rap.report.data import load_published, published_for

__all__ = ["REPORT_FILE", "build_report", "load_published", "published_for"]

"""HTML reports of evaluation runs: metrics with confidence intervals, plots, and an episode browser.

``lingonav report RUN_DIR [RUN_DIR ...]`` (:mod:`lingonav.report.cli`) writes one static page
(:mod:`lingonav.report.build`); several runs are compared on their shared episodes
(:mod:`lingonav.report.runs`); episode details are built by :mod:`lingonav.report.details`;
``--serve`` (:mod:`lingonav.report.serve`) renders details on demand.
"""

from lingonav.report.build import Report, ReportOptions, build_report
from lingonav.report.details import FrameOptions
from lingonav.report.runs import Run, align_runs, load_run, outcome

__all__ = ["FrameOptions", "Report", "ReportOptions", "Run", "align_runs", "build_report", "load_run", "outcome"]

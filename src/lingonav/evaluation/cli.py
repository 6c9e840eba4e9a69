"""``lingonav eval ...``: evaluate result files in the official formats (``r2r``, ``reverie``).

The subcommands' options are declared here and each imports its evaluation module only when
it runs: ``lingonav eval r2r`` never loads the REVERIE readers, and neither loads the
simulator, numba or SciPy (``benchmarks/eval_process_bench.py`` times the whole process).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable


def _run(module: str) -> Callable[[argparse.Namespace], int]:
    """``module.run_cli``, imported when the subcommand runs."""

    def run(args: argparse.Namespace) -> int:
        return importlib.import_module(module).run_cli(args)

    return run


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval r2r`` and ``lingonav eval reverie``."""
    add_r2r_cli(subparsers)
    add_reverie_cli(subparsers)


def add_r2r_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval r2r`` (:func:`lingonav.evaluation.r2r.run_cli` runs it)."""
    from lingonav.metrics.core import R2R_SUCCESS_DISTANCE

    p = subparsers.add_parser(
        "r2r",
        help="score an R2R results file (NE, OSR, SR, SPL, TL, nDTW, SDTW, CLS)",
        description="Score an R2R results file against R2R episodes on the Matterport3D navigation graphs, "
        "as Matterport3DSimulator's tasks/R2R/eval.py does, plus nDTW, SDTW and CLS with bootstrap intervals. "
        "Exit status 1 when trajectories are rejected or missing.",
    )
    p.add_argument("--episodes", required=True, help="R2R episode file (R2R_<split>.json, optionally .gz)")
    p.add_argument("--connectivity", required=True, help="directory of <scan>_connectivity.json files")
    p.add_argument("--results", required=True, help="results file: [{instr_id, trajectory: [[viewpoint, heading, elevation], ...]}]")
    p.add_argument("--out", help="write overall and per-episode metrics to this JSON file")
    p.add_argument("--threshold", type=float, default=R2R_SUCCESS_DISTANCE, help="success distance (default 3.0)")
    p.add_argument("--success-inclusive", action="store_true", help="SR/OSR: NE <= threshold instead of the official NE < threshold")
    p.add_argument("--sdtw-strict", action="store_true", help="SDTW: success NE < threshold instead of dtw.py's <=")
    p.add_argument("--spl-length", choices=["shortest", "reference"], default="shortest",
                   help="SPL's l: shortest start-goal distance (official) or the reference path length")
    p.add_argument("--collapse-repeats", action="store_true", help="drop repeated consecutive viewpoints before DTW")
    p.add_argument("--units", choices=["metres", "hops"], default="metres", help="distances in metres (official) or edges")
    p.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.set_defaults(func=_run("lingonav.evaluation.r2r"))


def add_reverie_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval reverie`` (:func:`lingonav.evaluation.reverie_eval.run_cli` runs it)."""
    p = subparsers.add_parser(
        "reverie",
        help="score a REVERIE results file (SR, OSR, SPL, RGS, RGSPL, TL, steps, NE)",
        description="Score a REVERIE results file against REVERIE episodes, their object box files and the "
        "Matterport3D navigation graphs, as REVERIE's eval_release.py does (plus RGS, RGSPL and navigation error), "
        "with per-episode values and 95% intervals. Exit status 1 when trajectories are rejected or missing.",
    )
    p.add_argument("--episodes", required=True, help="REVERIE episode file (REVERIE_<split>.json, optionally .gz)")
    p.add_argument("--bboxes", required=True, help="directory of REVERIE box files <scan>_<viewpoint>.json")
    p.add_argument("--connectivity", required=True, help="directory of <scan>_connectivity.json files")
    p.add_argument("--results", required=True,
                   help="results file: [{instr_id: <path_id>_<objId>_<k>, trajectory: [[viewpoint, heading, elevation], ...], predObjId}]")
    p.add_argument("--out", help="write overall and per-episode metrics to this JSON file")
    p.add_argument("--spl-length", choices=["shortest", "reference"], default="shortest",
                   help="SPL's l: shortest start-goal distance (eval_release.py) or the ground-truth path length (DUET)")
    p.add_argument("--n-boot", type=int, default=1000, help="bootstrap resamples (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.set_defaults(func=_run("lingonav.evaluation.reverie_eval"))

"""``lingonav bench <family>``: one subcommand per benchmark suite.

Each suite is a module ``lingonav.bench.<family>`` providing ``configure(parser)``; suites
whose module is not present are not listed.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util

SUITES: tuple[tuple[str, str], ...] = (
    ("pointnav", "PointNav: behaviour cloning, DAgger, PPO, classical planner, baselines"),
    ("roomnav", "RoomNav: the LSTM navigator with common-sense and semantic modules, IL / PPO / SIL"),
    ("street", "street route following: procedural cities, seq2seq agent, cross-city matrix"),
    ("navnf", "NAV-NF: infeasible object instructions, ROAM and baselines"),
)


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    for name, help_text in SUITES:
        module = f"lingonav.bench.{name}"
        if importlib.util.find_spec(module) is None:
            continue
        p = subparsers.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).configure(p)

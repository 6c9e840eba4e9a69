"""``lingonav eval ...``: evaluate result files in the official formats."""

from __future__ import annotations

import argparse


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    from lingonav.evaluation import r2r

    r2r.add_cli(subparsers)

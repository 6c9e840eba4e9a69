"""``lingonav eval ...``: evaluate result files in the official formats (``r2r``, ``reverie``)."""

from __future__ import annotations

import argparse


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    """Register ``lingonav eval r2r`` and ``lingonav eval reverie``."""
    from lingonav.evaluation import r2r, reverie_eval

    r2r.add_cli(subparsers)
    reverie_eval.add_cli(subparsers)

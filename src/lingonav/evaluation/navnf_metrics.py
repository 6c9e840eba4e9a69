"""The navnf metric formulas, at their old address: see :mod:`lingonav.metrics.navnf` (moved below
the task layer, which computes per-episode metrics with them)."""

from lingonav.metrics.navnf import *  # noqa: F401,F403

"""The street metric formulas, at their old address: see :mod:`lingonav.metrics.street` (moved below
the task layer, which computes per-episode metrics with them)."""

from lingonav.metrics.street import *  # noqa: F401,F403

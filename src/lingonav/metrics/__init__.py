"""Metric formulas: pure functions of trajectories, distances and per-episode values.

They sit below the task layer (tasks compute per-episode metrics with them) and import
nothing from lingonav. :mod:`lingonav.metrics.core` holds the navigation metrics (success,
SPL, nDTW, ...) and the interval statistics (Wilson, bootstrap, cluster bootstrap).
"""

from lingonav.metrics.core import *  # noqa: F401,F403
from lingonav.metrics.core import __all__  # noqa: F401

"""Metric formulas: pure functions of trajectories, distances and per-episode values.

They sit below the task layer (tasks compute per-episode metrics with them) and import
nothing above the world layer. :mod:`lingonav.metrics.core` holds the navigation metrics
(success, SPL, nDTW, ...) and the interval statistics (Wilson, bootstrap, cluster bootstrap);
:mod:`lingonav.metrics.navnf` the NAV-NF terms (Reach/Found SR, R&F SPL, coverage) and
:mod:`lingonav.metrics.street` the street-route metrics (success within 40 m, SPD, ...).
"""

from lingonav.metrics.core import *  # noqa: F401,F403
from lingonav.metrics.core import __all__  # noqa: F401

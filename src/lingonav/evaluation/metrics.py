"""The metric formulas, at their old address: see :mod:`lingonav.metrics.core` (they moved below
the task layer so that tasks may use them without importing the evaluation layer)."""

from lingonav.metrics.core import *  # noqa: F401,F403
from lingonav.metrics.core import __all__  # noqa: F401

"""lingonav: language-guided embodied navigation.

Procedural houses and cities, batched simulators, the standard tasks and metrics, baselines,
and loaders for the real datasets.
"""

import os as _os

# numba's parallel kernels and torch share one OpenMP runtime: with the default (active) wait
# policy their idle threads spin and starve each other (measured here: a torch LSTM step
# 1 ms -> 40 ms, a test 36 s -> 3.9 s). Passive waiting, unless the user chose otherwise; it
# must be set before either library starts its threads, hence here.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.2.0.dev0"

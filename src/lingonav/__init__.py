"""lingonav: language-guided embodied navigation.

Procedural houses and cities, batched simulators, the standard tasks and metrics, baselines,
and loaders for the real datasets.
"""

import os as _os

# numba's parallel kernels and torch share one OpenMP runtime: with the default (active) wait
# policy their idle threads spin and starve each other (measured here: a torch LSTM step
# 1 ms -> 40 ms, a test 36 s -> 3.9 s). Passive waiting, unless the user chose otherwise; it
# must be set before either library starts its threads, hence here. (numba no longer uses
# OpenMP by default, see below; this still serves torch, and numba when the user picks omp.)
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# A fork-safe numba threading layer unless the user chose one: TBB if installed, else
# workqueue. numba's GNU OpenMP layer kills a child forked after the parent ran a parallel
# kernel (Gymnasium's AsyncVectorEnv, SB3's SubprocVecEnv(start_method="fork")); see
# lingonav.jit, which also covers a process that imported numba before lingonav.
_NUMBA_LAYER_FROM_USER = "NUMBA_THREADING_LAYER" in _os.environ
_os.environ.setdefault("NUMBA_THREADING_LAYER", "forksafe")

__version__ = "0.2.0.dev0"

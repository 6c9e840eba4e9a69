"""Test-wide settings."""

import os

# Before torch or numba start OpenMP threads (see lingonav/__init__.py).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

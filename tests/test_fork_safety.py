"""Fork-started workers keep working after the parent rendered (issue #21, target 2).

numba's GNU OpenMP layer kills a forked child on its first parallel kernel once the parent
has run one ("Terminating: fork() called from a process already using GNU OpenMP"); lingonav
selects a fork-safe layer by default (``lingonav.jit``). Each test renders in this process
first, then forks workers that render too.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import lingonav
import lingonav.envs  # registers the ids
from lingonav import jit

ENV_ID = "lingonav/PointNav-v0"
SMALL = {"houses": 1, "episodes_per_house": 2, "rooms": (4, 5), "resolution": 16, "sensors": ("rgb",)}

FORK_SAFE = ("forksafe", "workqueue", "tbb", "safe")
pytestmark = pytest.mark.skipif(
    lingonav._NUMBA_LAYER_FROM_USER and os.environ.get("NUMBA_THREADING_LAYER", "").lower() not in FORK_SAFE,
    reason="NUMBA_THREADING_LAYER is set to a layer that is not fork-safe by the user: lingonav keeps it",
)


@pytest.fixture(scope="module")
def parent_rendered() -> np.ndarray:
    """A render in this process, so numba's threads (and layer) are started before any fork."""
    env = gym.make(ENV_ID, render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame is not None and frame.shape == (16, 16, 3) and frame.any()
    return frame


def reference_rgb(seed: int, action: int) -> np.ndarray:
    """What sub-env 0 of a vector env reset with ``seed`` sees after ``action`` (same process)."""
    env = gym.make(ENV_ID, **SMALL)
    env.reset(seed=seed)
    obs, *_ = env.step(action)
    env.close()
    return obs["rgb"]


def test_default_layer_is_fork_safe(parent_rendered: np.ndarray) -> None:
    policy = jit.threading_layer_policy()
    assert policy["requested"] in FORK_SAFE
    assert policy["active"] in ("tbb", "workqueue"), policy


def test_numba_imported_before_lingonav_still_gets_the_fork_safe_layer() -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    code = "import numba; import lingonav.jit; print(numba.config.THREADING_LAYER)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "forksafe"


@pytest.mark.parametrize("context", [None, "fork"])
def test_async_vector_env_after_the_parent_rendered(parent_rendered: np.ndarray, context: str | None) -> None:
    vec = gym.vector.AsyncVectorEnv([functools.partial(gym.make, ENV_ID, **SMALL)] * 2, context=context)
    try:
        vec.reset(seed=1)
        obs, rewards, *_ = vec.step(np.array([1, 2]))
    finally:
        vec.close()
    assert obs["rgb"].shape == (2, 16, 16, 3) and rewards.shape == (2,)
    # The workers rendered what this process renders for the same episode and action.
    np.testing.assert_array_equal(obs["rgb"][0], reference_rgb(1, 1))


def test_sb3_subproc_vec_env_fork_after_the_parent_rendered(parent_rendered: np.ndarray) -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([functools.partial(gym.make, ENV_ID, **SMALL)] * 2, start_method="fork")
    try:
        venv.seed(1)
        venv.reset()
        venv.step_async(np.array([1, 2]))
        obs, rewards, dones, _ = venv.step_wait()
    finally:
        venv.close()
    assert obs["rgb"].shape == (2, 16, 16, 3) and rewards.shape == (2,) and not dones.any()
    np.testing.assert_array_equal(obs["rgb"][0], reference_rgb(1, 1))


_TWO_THREADS = r"""
import threading, numpy as np
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.world.house import generate_house
scene = generate_house(3, rooms=(4, 5))
r = [Renderer(scene, RenderConfig(width=64, height=64, threads=2)) for _ in range(2)]
pts = np.array([[rm.center[0], rm.center[1]] for rm in scene.rooms] * 8, dtype=np.float64)
errors = []
def work(k):
    try:
        for i in range(8):
            out = r[k].render(pts, np.linspace(0, 6, len(pts)), pitches=np.full(len(pts), 0.3 * (i % 2)))
            assert out["rgb"].shape == (len(pts), 64, 64, 3)
    except Exception as e:
        errors.append(repr(e))
ts = [threading.Thread(target=work, args=(k,)) for k in range(2)]
[t.start() for t in ts]; [t.join() for t in ts]
assert not errors, errors
print("ok", r[0].last_threads, r[1].last_threads)
"""


def test_two_python_threads_render_in_parallel_under_workqueue() -> None:
    """numba's workqueue layer aborts the process when two Python threads launch parallel kernels
    at once; the renderer holds lingonav.jit.parallel_guard around its parallel launches, and its
    one-thread twins are really serial (they once shared the parallel kernels' cache entries)."""
    env = {**os.environ, "NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", _TWO_THREADS], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.startswith("ok"), (out.returncode, out.stdout[-500:], out.stderr[-2000:])

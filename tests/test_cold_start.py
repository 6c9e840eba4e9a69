"""Cold start (issue #21, target 3): kernels compiled once, cached on disk, only those the work
uses, with one notice on stderr when the cache is cold (``lingonav.jit``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numba
import numpy as np
import pytest
from numba.core import event

from lingonav import jit

ROOT = Path(__file__).resolve().parents[1]

# A first GridSim step, as a task's first step runs it (blind: no renderer).
_GRID_CHILD = """
import numpy as np
from lingonav.sim.grid_sim import GridSim
from lingonav.world.house import generate_house
scene = generate_house(0, rooms=(3, 4))
sim = GridSim(scene, 3)
rows, cols = np.nonzero(sim.traversable)
x, y = scene.cell_to_world(rows[:3], cols[:3])
sim.reset(np.c_[x, y], np.zeros(3))
sim.step(np.array([1, 2, 3]))
sim.step(np.array([1, 4, 5]))
print("ok", sim.path_length.sum() >= 0)
"""


def run_grid_child(cache: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != jit.NOTICE_ENV}
    env["NUMBA_CACHE_DIR"] = str(cache)
    return subprocess.run([sys.executable, "-c", _GRID_CHILD], capture_output=True, text=True, env=env, check=True, cwd=ROOT)


def cached_functions(cache: Path) -> dict[str, int]:
    """Function name -> number of compiled specialisations stored in numba's cache folder."""
    out: dict[str, int] = {}
    for index in cache.rglob("*.nbi"):
        name = index.name.split("-")[0]  # "grid_sim._step_kernel-446.py311.nbi"
        stem = index.name[: -len(".nbi")]
        out[name] = len(list(index.parent.glob(stem + ".*.nbc")))
    return out


def notices(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("lingonav: compiling kernels (first run only, ~")]


def test_cold_cache_compiles_only_the_step_kernel_once_and_says_so(tmp_path: Path) -> None:
    cache = tmp_path / "numba"
    first = run_grid_child(cache)
    assert first.stdout.strip() == "ok True"
    lines = notices(first.stderr)
    assert len(lines) == 1 and lines[0].endswith(" s)"), first.stderr
    # Only the kernel the work called, one specialisation; its helpers are compiled into it,
    # and nothing of the renderer or the graph simulator is compiled.
    assert cached_functions(cache) == {"grid_sim._step_kernel": 1}
    files = sorted(p.name for p in cache.rglob("*") if p.is_file())
    # Warm: loaded from the on-disk cache, no notice, nothing new written.
    second = run_grid_child(cache)
    assert second.stdout.strip() == "ok True" and notices(second.stderr) == [], second.stderr
    assert sorted(p.name for p in cache.rglob("*") if p.is_file()) == files


# A first step of a graph task env (the batched task step kernel and GraphSim's).
_GRAPH_CHILD = """
import gymnasium as gym, numpy as np
import lingonav.envs
env = gym.make_vec("lingonav/ObjectNav-v0", num_envs=2, seed=0, houses=1, episodes_per_house=2, rooms=(3, 4))
env.reset(seed=0)
env.step(np.array([1, 0]))
print("ok")
"""


def test_a_cold_compile_of_the_graph_task_step_warns_nothing(tmp_path: Path) -> None:
    # numba's IR inliner once warned here ("NumbaIRAssumptionWarning ... please report"), on
    # every fresh install's first ObjectNav / VLN step.
    env = {k: v for k, v in os.environ.items() if k != jit.NOTICE_ENV}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba")
    out = subprocess.run([sys.executable, "-W", "always", "-c", _GRAPH_CHILD], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
    assert "Warning" not in out.stderr, out.stderr[-2000:]


def _fake_event(module: str) -> types.SimpleNamespace:
    fn = types.SimpleNamespace(__module__=module, __qualname__="f")
    return types.SimpleNamespace(data={"dispatcher": types.SimpleNamespace(py_func=fn)})


def test_notice_once_per_process_for_lingonav_functions_only(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    notice = jit._ColdCompileNotice()
    notice.on_start(_fake_event("numpy.linalg"))  # someone else's compile: not ours to announce
    assert capsys.readouterr().err == "" and not notice.printed
    notice.estimate_s = 12.4
    notice.on_start(_fake_event("lingonav.sim.render"))
    notice.on_start(_fake_event("lingonav.sim.grid_sim"))
    assert capsys.readouterr().err == "lingonav: compiling kernels (first run only, ~12 s)\n"
    quiet = jit._ColdCompileNotice()
    monkeypatch.setenv(jit.NOTICE_ENV, "0")
    quiet.on_start(_fake_event("lingonav.sim.render"))
    assert capsys.readouterr().err == "" and quiet.printed


def test_expect_compile_keeps_the_largest_estimate(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(jit._NOTICE, "estimate_s", None)
    jit.expect_compile(3.0)
    jit.expect_compile(20.0)
    jit.expect_compile(5.0)
    assert jit._NOTICE.estimate_s == 20.0


def _count_compiles(names: set[str]) -> tuple[event.Listener, dict[str, int]]:
    counts: dict[str, int] = {}

    class Count(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            name = ev.data["dispatcher"].py_func.__name__
            if name in names:
                counts[name] = counts.get(name, 0) + 1

        def on_end(self, ev: event.Event) -> None:
            pass

    return Count(), counts


def test_a_helper_compiles_once_where_njit_compiles_per_literal_argument() -> None:
    def plain_helper(i, k):  # type: ignore[no-untyped-def]
        return i * 2 + k

    def jit_helper(i, k):  # type: ignore[no-untyped-def]
        return i * 2 + k

    njitted = numba.njit(plain_helper)
    helped = jit.helper(jit_helper)
    assert helped is jit_helper and helped(2, 1) == 5  # from Python: the plain function

    def caller_source(h):  # type: ignore[no-untyped-def]
        def caller(xs):  # type: ignore[no-untyped-def]
            total = h(xs[0], 0)  # a literal argument ...
            for x in xs:
                total += h(x, 1)  # ... and another literal, then plain int64 values
            k = 0
            for x in xs:
                k = x
            return total + h(k, k)
        return caller

    listener, counts = _count_compiles({"plain_helper", "jit_helper"})
    with event.install_listener("numba:compile", listener):
        a = jit.kernel(cache=False)(caller_source(njitted))(np.arange(4))
        b = jit.kernel(cache=False)(caller_source(helped))(np.arange(4))
    assert a == b == 0 + sum(2 * x + 1 for x in range(4)) + 9
    assert counts["jit_helper"] == 1
    assert counts["plain_helper"] >= 2  # Literal[int](0), Literal[int](1), int64: the waste jit.helper avoids


@pytest.mark.slow  # a cold and a warm interpreter of a tiny blind env: ~5 s idle, more on a loaded machine
def test_cold_start_bench_quick_writes_its_rows(tmp_path: Path) -> None:
    out = tmp_path / "cold.json"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "cold_start_bench.py"), "--quick", "--out", str(out)],
                   check=True, cwd=ROOT, capture_output=True)  # fmt: skip
    res = json.loads(out.read_text())
    assert res["size"] == "quick" and res["target_s"] == 15.0
    assert {"cpu_count", "load_before", "load_after", "loaded"} <= set(res["machine"])
    assert set(res["rows"]) == {"cold", "warm"}
    for row in res["rows"].values():
        assert {"best", "median", "trials"} <= set(row["wall_s"]) and row["cpu_s"]["best"] > 0
    assert res["rows"]["cold"]["notice_printed"] == [1] and res["rows"]["warm"]["notice_printed"] == [0]
    assert res["rows"]["cold"]["compiles"]["lingonav.sim.grid_sim._step_kernel"]["count"] == 1
    assert res["rows"]["warm"]["compiles"] == {}
    assert {"cold_over_warm_wall_median", "cold_over_warm_cpu_median"} <= set(res["ratios"])


def test_an_announced_group_gets_its_own_line_after_the_first_notice(capsys: pytest.CaptureFixture[str]) -> None:
    notice = jit._ColdCompileNotice()
    notice.groups[("lingonav.sim.render", "_render_tilted")] = ("the tilted-camera kernels", 30.0)
    notice.groups[("lingonav.sim.render", "_render_tilted_serial")] = ("the tilted-camera kernels", 30.0)
    notice.on_start(_fake_event("lingonav.sim.grid_sim"))  # the first step: the general notice
    tilted = _fake_event("lingonav.sim.render")
    tilted.data["dispatcher"].py_func.__qualname__ = "_render_tilted"
    notice.on_start(tilted)
    serial = _fake_event("lingonav.sim.render")
    serial.data["dispatcher"].py_func.__qualname__ = "_render_tilted_serial"
    notice.on_start(serial)  # the same group: already said
    notice.on_start(_fake_event("lingonav.sim.render"))  # an unannounced kernel after the first notice: quiet
    assert capsys.readouterr().err == (
        "lingonav: compiling kernels (first run only, ~10 s)\n"
        "lingonav: compiling the tilted-camera kernels (first use only, ~30 s)\n"
    )


def test_the_renderer_announces_its_tilted_kernels() -> None:
    from lingonav.sim import render

    for group in (("_render_spans", "_render_spans_serial"), ("_render_tilted", "_render_tilted_serial")):  # columns, exact
        what = {jit._NOTICE.groups[("lingonav.sim.render", n)][0] for n in group}
        assert len(what) == 1 and "tilted" in what.pop()
        for name in group:
            assert getattr(render, name).py_func.__qualname__ == name

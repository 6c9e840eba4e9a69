"""The renderer benchmark's --quick mode writes every section with its ratios and settings."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_render_bench_quick_writes_its_sections(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("render_bench", ROOT / "benchmarks" / "render_bench.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "render_bench.json"
    result = bench.main(["--quick", "--out", str(out)])
    data = json.loads(out.read_text())
    assert data["size"] == "quick" and data == json.loads(json.dumps(result))
    assert {"cpu_count", "load_avg_before", "load_avg_after", "loaded"} <= set(data["machine"])
    assert {r["config"] for r in data["tilted"]} == set(bench.CONFIGS)
    for r in data["tilted"]:
        assert {"best", "median"} <= set(r["tilted_over_level"]) and r["tilted_over_level"]["best"] > 0
        outputs = set(bench.CONFIGS[r["config"]]["outputs"])
        for key in ("exact_difference_vs_per_pixel", "difference_vs_snapped_rays"):  # both identical by design
            assert set(r[key]) == outputs
            assert all(d["fraction_differing"] == 0.0 and d["max_abs"] == 0.0 for d in r[key].values()), key
        assert set(r["difference_vs_exact"]) == outputs
        assert r["ray_shift_px"]["bound"] == 0.5 and 0.0 < r["ray_shift_px"]["max"] <= 0.5 + 1e-9  # (to rounding)
        assert {"best", "median"} <= set(r["exact_over_level"]) and r["speedup_vs_per_pixel"]["median"] > 0
        assert abs(sum(r["exact_pixels"][k] for k in ("from_samples", "partly_own_ray", "own_ray")) - 1.0) < 1e-9
    full = next(r for r in data["tilted"] if "semantic_object" in r["difference_vs_exact"])
    assert full["difference_vs_exact"]["semantic_object"]["label_within_1px_along_row"] > 0.99
    assert full["difference_vs_exact"]["depth"]["median_abs"] < 0.05
    assert [r["resolution"] for r in data["bound"]] == ["64x64 rgb", "128x128 rgb"]
    assert all(r["renderer_over_bound"]["median"] > 0 for r in data["bound"])
    views = {(r["config"], r["view"], r["batch"]) for r in data["threads"]}
    assert len(views) == len(bench.CONFIGS) * 2 * len(bench.SIZES["quick"][4])
    for r in data["threads"]:
        assert {"fps_1_thread", "fps_policy_2", "fps_forced_2", "policy_over_one", "forced_over_one"} <= set(r)
        if r["batch"] == 1:
            assert r["policy_threads_last_used"] == 1  # a one-frame job never wakes the pool
    assert set(data["best_fps"]) == set(data["targets_fps"]) and data["memory"]["tracemalloc_peak_mib"] > 0
    assert "baseline" not in data and data["settings"]["baseline_src"] is None


def test_render_bench_baseline_section_compares_two_renderers(tmp_path: Path) -> None:
    # The section --baseline-src adds, against this tree's own renderer (no second compile):
    # every ratio is there and the images agree.
    import numpy as np

    from lingonav.sim import render

    spec = importlib.util.spec_from_file_location("render_bench", ROOT / "benchmarks" / "render_bench.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    scenes = bench.make_scenes(1, 0)
    rows = bench.baseline_section(render, scenes, np.random.default_rng(0), 2, 2, 0.001)
    assert [r["config"] for r in rows] == list(bench.CONFIGS)
    for r in rows:
        assert r["images_equal"] and r["level_images_equal"] and r["tilted_images_equal"]
        for key in ("level_cost_over_baseline", "tilted_cost_over_baseline", "tilted_over_level", "baseline_tilted_over_level"):
            assert {"best", "median"} <= set(r[key]) and r[key]["median"] > 0
    missing = tmp_path / "nowhere"
    try:
        bench.load_baseline(str(missing))
    except FileNotFoundError:
        pass
    else:
        raise AssertionError("a folder without lingonav/sim/render.py must not load")

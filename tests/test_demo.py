"""The demo's drawing: Pillow top-down maps drawn from the arrays, the report plots (SVG,
fixed layout), the demo end to end at a tiny size, and ``benchmarks/demo_bench.py --quick``."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lingonav.world.house import generate_house
from lingonav.world.scene import FREE, WALL
from lingonav.world.topdown import (
    room_type_colors,
    save_topdown_image,
    scene_image,
    topdown_image,
    topdown_pixels,
)

ROOT = Path(__file__).resolve().parents[1]
AGENT = np.array([41, 128, 185])
REFERENCE = np.array([39, 174, 96])
GOAL = np.array([241, 196, 15])
DOOR = np.array([192, 57, 43])


@pytest.fixture(scope="module")
def house():
    return generate_house(5, rooms=(4, 5))


def _far_from_labels(scene, x: float, y: float, margin: float = 1.2) -> bool:
    return all(np.hypot(x - cx, y - cy) > margin for cx, cy in (r.center for r in scene.rooms))


def _open_cells(scene, k: int = 4) -> list[tuple[float, float]]:
    """World centres of free cells whose (2k+1)^2 neighbourhood is free and in one room, away from labels."""
    occ, rid = scene.occupancy, scene.room_ids
    out = []
    for r in range(k, occ.shape[0] - k, 3):
        for c in range(k, occ.shape[1] - k, 3):
            win = (slice(r - k, r + k + 1), slice(c - k, c + k + 1))
            if (occ[win] == FREE).all() and (rid[win] == rid[r, c]).all():
                x, y = scene.cell_to_world(r, c)
                if _far_from_labels(scene, float(x), float(y)):
                    out.append((float(x), float(y)))
    return out


def _to_segment(p, a, b) -> float:
    """Distance (m) from point ``p`` to segment ``a``-``b``."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    t = np.clip(np.dot(p - a, b - a) / max(float(np.dot(b - a, b - a)), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def _at(img: np.ndarray, scene, xy) -> np.ndarray:
    col, row = topdown_pixels(scene, [xy])[0]
    return img[round(row), round(col)].astype(int)


def test_room_palette_is_matplotlibs_colormaps() -> None:
    """The written-out palette is exactly Matplotlib's Pastel1 + Pastel2 + Set3 (what the maps used before)."""
    import matplotlib

    from lingonav.world.vocab import ROOM_TYPES

    palette = [c for n in ("Pastel1", "Pastel2", "Set3") for c in matplotlib.colormaps[n].colors]
    assert room_type_colors() == {t: tuple(palette[i % len(palette)][:3]) for i, t in enumerate(ROOM_TYPES)}


def test_topdown_image_puts_grid_paths_and_goal_where_they_are(house) -> None:
    cells = _open_cells(house)
    assert len(cells) >= 3
    a, b, g = cells[0], cells[len(cells) // 2], cells[-1]
    ref = [a, g]
    img = topdown_image(house, trajectory=[a, b], reference=ref, goal=g, show_graph=False, title="t")
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert 700 <= max(img.shape[:2]) <= 1000  # the grid's longer side ~820 px plus margins
    # Row 0 is north: a point further north is higher in the image.
    assert topdown_pixels(house, [[0.0, 1.0]])[0, 1] < topdown_pixels(house, [[0.0, 0.0]])[0, 1]
    # The agent's path (blue) through its midpoint, the goal star (yellow) at the goal.
    mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    assert np.abs(_at(img, house, mid) - AGENT).max() <= 12
    assert np.abs(_at(img, house, g) - GOAL).max() <= 12
    # Cells of the grid land on their pixels: walls dark, an open cell away from paths its room's colour.
    walls = np.argwhere(house.occupancy == WALL)
    door_free = [rc for rc in walls[:: max(1, len(walls) // 40)]
                 if all(min(np.hypot(*(np.subtract(house.cell_to_world(*rc), d.p0))), np.hypot(*(np.subtract(house.cell_to_world(*rc), d.p1)))) > 1.5
                        for d in house.doors)]
    assert door_free
    for r, c in door_free[:10]:
        x, y = house.cell_to_world(r, c)
        assert _at(img, house, (float(x), float(y))).max() <= 60, (r, c)
    colours = (np.clip(scene_image(house), 0, 1) * 255).astype(np.uint8)
    quiet = [p for p in cells if min(_to_segment(p, a, b), _to_segment(p, a, g)) > 0.8 and np.hypot(p[0] - g[0], p[1] - g[1]) > 1.0]
    assert quiet
    p = quiet[0]
    r, c = house.world_to_cell(p[0], p[1])
    assert np.abs(_at(img, house, p) - colours[int(r), int(c)].astype(int)).max() <= 2
    # Doors red at their midpoints.
    d = house.doors[0]
    assert np.abs(_at(img, house, ((d.p0[0] + d.p1[0]) / 2, (d.p0[1] + d.p1[1]) / 2)) - DOOR).max() <= 30
    # Without the paths, the midpoint shows the room, not the agent's colour.
    bare = topdown_image(house, show_graph=False, title="t")
    assert np.abs(_at(bare, house, mid) - AGENT).max() > 40


def test_topdown_image_caches_the_scene_and_draws_each_call_afresh(house, tmp_path) -> None:
    cells = _open_cells(house)
    one = topdown_image(house, trajectory=cells[:2], goal=cells[2])
    assert any(isinstance(k, tuple) and k[0] == "topdown_image" for k in house.cache)
    again = topdown_image(house, trajectory=cells[:2], goal=cells[2])
    other = topdown_image(house, trajectory=cells[1:3], goal=cells[0])
    assert np.array_equal(one, again) and not np.array_equal(one, other)
    p = save_topdown_image(house, tmp_path / "m" / "map.png", trajectory=cells[:2])
    with Image.open(p) as im:
        assert im.format == "PNG" and im.mode == "RGB"


def test_maps_need_no_matplotlib() -> None:
    code = ("import sys; from lingonav.world.house import generate_house; from lingonav.world.topdown import topdown_image;"
            "topdown_image(generate_house(1, rooms=(3, 3)), trajectory=[[1, 1], [2, 2]], goal=(2, 2));"
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def _svg(data_url: str):
    import xml.etree.ElementTree as ET

    head, b64 = data_url.split(",", 1)
    assert head == "data:image/svg+xml;base64"
    return ET.fromstring(base64.b64decode(b64))


def test_report_plots_are_svg_of_fixed_sizes_drawn_without_matplotlib() -> None:
    code = """
import sys
import numpy as np
from lingonav.report.plots import histograms, success_by_length
rng = np.random.default_rng(0)
success_by_length(rng.uniform(1, 10, 40), [rng.random(40) < 0.7], ["a"])
histograms({"spl": [rng.random(40)]}, ["a"])
assert not any(m.split(".")[0] == "matplotlib" for m in sys.modules), "matplotlib imported"
"""
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    from lingonav.report.plots import RUN_COLORS, histograms, success_by_length

    rng = np.random.default_rng(0)
    lengths = rng.uniform(1, 10, 40)
    url, table = success_by_length(lengths, [rng.random(40) < 0.7, rng.random(40) < 0.2], ["a", "b<&>"])
    root = _svg(url)
    ns = "{http://www.w3.org/2000/svg}"
    assert (root.get("width"), root.get("height")) == ("640", "360")
    assert table and {"run", "n", "mean", "ci_lo", "ci_hi"} <= set(table[0])
    texts = [t.text for t in root.iter(ns + "text")]
    assert "b<&>" in texts and "success rate" in texts  # labels escaped and parsed back
    # One marker per plotted (run, bin) at its mean: y = bottom - (mean + 0.05) / 1.1 * (bottom - top).
    circles = list(root.iter(ns + "circle"))
    assert len(circles) == len(table)
    top, bottom = 0.09 * 360, 0.86 * 360
    for c, row in zip(circles, table):
        assert float(c.get("cy")) == pytest.approx(bottom - (row["mean"] + 0.05) / 1.1 * (bottom - top), abs=0.01)
    assert {c.get("fill") for c in circles} == {RUN_COLORS[0], RUN_COLORS[1]}
    hist = _svg(histograms({m: [rng.random(40), rng.random(40)] for m in ("spl", "steps", "path_length")}, ["a", "b"]))
    assert (hist.get("width"), hist.get("height")) == ("960", "280")
    lines = [p for p in hist.iter(ns + "polyline") if p.get("stroke") == RUN_COLORS[0]]
    assert len(lines) == 3  # run a's outline in each panel
    # A step outline: 20 bins give 2 points per bin plus the two ends on the axis.
    assert all(len(p.get("points").split()) == 42 for p in lines)


@pytest.mark.slow  # ~8 s idle: dataset, six evaluations, 18 maps, three reports
def test_demo_tiny_end_to_end(tmp_path, capsys) -> None:
    from lingonav.demo import DEMO_AGENTS, DEMO_TASKS, run_demo

    out = tmp_path / "demo"
    summaries = run_demo(str(out), houses=3, episodes=2, maps=1)
    text = capsys.readouterr().out
    assert set(summaries) == {f"{t} / {a}" for t in DEMO_TASKS for a in DEMO_AGENTS}
    assert "\u2713 dataset: 3 houses" in text and "demo took" in text
    for t in DEMO_TASKS:
        assert (out / f"report_{t}.html").exists() and f"\u2713 report: {out}/report_{t}.html" in text
        for a in DEMO_AGENTS:
            maps = list((out / "runs" / f"{t}_{a}" / "maps").glob("*.png"))
            assert len(maps) == 1 and f"\u2713 {t} / {a}: 2 episodes" in text
            with Image.open(maps[0]) as im:
                assert im.mode == "RGB" and max(im.size) > 600
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summaries))


@pytest.mark.slow  # two tiny demos, ~16 s idle
def test_demo_with_workers_writes_the_same_bytes_and_lines(tmp_path, capsys) -> None:
    from lingonav.demo import run_demo

    texts = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        run_demo(str(out), houses=3, episodes=2, maps=1, workers=w)
        # The same lines in the same order; the timings and the folder differ.
        texts[w] = [re.sub(r"[0-9]+\.[0-9] s\)", "s)", ln).replace(str(out), "OUT")
                    for ln in capsys.readouterr().out.splitlines() if "\u2713" in ln or "demo took" in ln]
    files = {w: sorted(p.relative_to(tmp_path / f"w{w}") for p in (tmp_path / f"w{w}").rglob("*") if p.is_file()) for w in (1, 2)}
    assert files[1] == files[2] and len(files[1]) > 20
    for rel in files[1]:
        a, b = (tmp_path / "w1" / rel).read_bytes(), (tmp_path / "w2" / rel).read_bytes()
        if rel.suffix in (".html", ".json", ".js"):  # they name the output folder
            a, b = a.replace(str(tmp_path / "w1").encode(), b"OUT"), b.replace(str(tmp_path / "w2").encode(), b"OUT")
        assert a == b, rel
    assert texts[1] == texts[2] and len(texts[1]) == 11


@pytest.mark.slow  # ~10 s idle: a tiny demo's dataset and runs, then each stage once, new and baseline
def test_demo_bench_quick_writes_its_rows(tmp_path) -> None:
    out = tmp_path / "demo_bench.json"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "demo_bench.py"), "--quick", "--out", str(out)],
                   check=True, cwd=ROOT, capture_output=True)
    res = json.loads(out.read_text())
    assert res["size"] == "quick" and res["end_to_end"] is None
    assert {"cpu_count", "load_before", "load_after", "loaded"} <= set(res["machine"])
    for k in ("dataset", "evaluate", "maps", "maps_baseline", "plots", "plots_baseline", "reports", "reports_baseline"):
        assert {"best_s", "median_s", "trials_s"} <= set(res["stages"][k]) and res["stages"][k]["best_s"] > 0
    assert set(res["speedups"]) == {"maps", "plots", "reports"} and res["stages"]["maps"]["maps"] == 2

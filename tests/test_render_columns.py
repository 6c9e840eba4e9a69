"""Tilted views by columns (``RenderConfig(tilt="columns")``, the default) and their bound.

The bound the module docstring states ("Tilted cameras"): every pixel is the per-pixel image of
a ray through a point at most half a pixel from the pixel's centre, along its row. These tests
hold the renderer to both halves of that: the image equals, bit for bit, the per-pixel path cast
through the snapped points (:meth:`Renderer.snapped_x`), and no snapped point is more than half
a pixel from its centre. They also check that the pixels really share rays (so a regression to
one 2-D ray per pixel would show) and that the image stays close to the exact one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim import render as render_mod
from lingonav.sim.render import RenderConfig, Renderer, tilt_column_spans
from lingonav.world.house import generate_house


@pytest.fixture(scope="module")
def house():  # type: ignore[no-untyped-def]
    return generate_house(11, rooms=8)


def snapped(r: Renderer, pos: np.ndarray, hd: np.ndarray, pitch: float) -> dict[str, np.ndarray]:
    out = r.allocate(pos.shape[0])
    r._launch_snapped(pos, hd, pitch, out)
    return out


def assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert set(a) == set(b)
    for name, arr in a.items():
        np.testing.assert_array_equal(arr, b[name], err_msg=name)


def shift_px(r: Renderer, pitch: float) -> np.ndarray:
    """How far each pixel's ray meets the image plane from the pixel's centre, in pixels."""
    dx = (r._xn[-1] - r._xn[0]) / (r._xn.shape[0] - 1)
    return np.abs(r.snapped_x(pitch) - r._xn[None, :]) / dx


@pytest.mark.parametrize(
    "cfg",
    [
        dict(width=48, height=40),
        dict(width=37, height=29, hfov_deg=70.0, depth_mode="ray", camera_height=0.88),
        dict(width=20, height=64, hfov_deg=40.0, near=0.3, far=6.0),
    ],
)
def test_column_views_are_the_images_of_rays_within_half_a_pixel(house, cfg) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(**cfg))
    assert r.config.tilt == "columns"  # the default
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = house.extent
    n = 12
    pos = np.c_[rng.uniform(x0 - 0.5, x1 + 0.5, n), rng.uniform(y0 - 0.5, y1 + 0.5, n)]  # walls, objects, outside
    hd = rng.uniform(-math.pi, math.pi, n)
    # 30 degrees (LOOK_UP / LOOK_DOWN), small pitches, and steep ones whose top or bottom rows
    # turn past 80 degrees (those rows keep their own rays).
    for pitch in (math.radians(30), -math.radians(30), 0.05, -0.7, 1.3, -1.5):
        shift = shift_px(r, pitch)
        assert shift.max() <= 0.5 + 1e-9, (pitch, shift.max())
        assert_same(r.render(pos, hd, np.full(n, pitch)), snapped(r, pos, hd, pitch))


def test_the_columns_share_rays_and_stay_close_to_the_exact_image(house) -> None:  # type: ignore[no-untyped-def]
    cfg = dict(width=64, height=64, outputs=("depth", "semantic_object"))
    cols = Renderer(house, RenderConfig(**cfg))
    exact = Renderer(house, RenderConfig(**cfg, tilt="exact"))
    rng = np.random.default_rng(0)
    pos = np.asarray(house.navgraph.positions)[:, :2][:12]
    hd = rng.uniform(-math.pi, math.pi, pos.shape[0])
    for pitch in (math.radians(30), -math.radians(30)):
        spans, max_shift = tilt_column_spans(cols._xn, cols._yn, pitch, 1.25, house.wall_height, 15.0, cols._light_lut)
        n_buckets, n_entries = spans[0].shape[0], spans[3].shape[0]
        assert n_entries == 64 * 64 and spans[10].shape[0] == 0  # every pixel on a shared ray
        assert n_buckets < 3 * 64  # 147 2-D rays per frame, not 4096
        assert 0.45 < max_shift <= 0.5 + 1e-9  # (to rounding)
        # Shifts are spread, not all at the bound: a pixel's ray moves by about a quarter pixel.
        assert 0.15 < float(shift_px(cols, pitch).mean()) < 0.35
        pt = np.full(pos.shape[0], pitch)
        a, b = cols.render(pos, hd, pt), exact.render(pos, hd, pt)
        # Labels change where an edge falls within half a pixel of a pixel's centre: a pixel
        # whose exact neighbours along the row agree with it keeps its label (but for things
        # thinner than a pixel), and a changed label is a neighbour's.
        sa, sb = a["semantic_object"], b["semantic_object"]
        assert np.mean(sa != sb) < 0.01
        inner = (sb == np.roll(sb, 1, axis=2)) & (sb == np.roll(sb, -1, axis=2))
        assert np.mean(sa[inner] != sb[inner]) < 1e-3
        from_row = (sa == sb) | (sa == np.roll(sb, 1, axis=2)) | (sa == np.roll(sb, -1, axis=2))
        assert np.mean(from_row[:, :, 1:-1]) > 0.999
        assert float(np.median(np.abs(a["depth"] - b["depth"]))) < 0.01


def test_mixed_pitches_in_one_batch_equal_single_renders(house) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(width=40, height=30))
    pos = np.asarray(house.navgraph.positions)[:, :2][:5]
    hd = np.array([0.3, 2.0, -1.1, 0.8, 3.0])
    pt = np.array([0.5, 0.0, -0.5, 0.5, 0.2])
    out = r.render(pos, hd, pt)
    for i in range(pos.shape[0]):
        single = r.render(pos[i : i + 1], hd[i : i + 1], pt[i : i + 1])
        for name in out:
            np.testing.assert_array_equal(out[name][i], single[name][0], err_msg=f"{name} frame {i}")
    assert set(r._span_cache) == {0.5, -0.5, 0.2}


def test_span_cache_is_bounded_and_tilt_is_checked(house) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(width=8, height=8))
    pos = np.asarray(house.navgraph.positions)[:, :2][:1]
    for i in range(render_mod._SPAN_CACHE + 5):
        r.render(pos, np.zeros(1), np.full(1, 0.01 * (i + 1)))
    assert len(r._span_cache) == render_mod._SPAN_CACHE
    assert 0.01 not in r._span_cache  # the oldest went first
    with pytest.raises(OptionError, match="tilt"):
        RenderConfig(tilt="fast")  # type: ignore[arg-type]


def test_a_grid_task_passes_its_tilt_to_the_renderer(house) -> None:  # type: ignore[no-untyped-def]
    from lingonav.tasks.batch import VisualConfig
    from lingonav.tasks.pointnav import PointNavBatch

    for tilt in ("columns", "exact"):
        batch = PointNavBatch({house.id: house}, 1, visual=VisualConfig(sensors=("depth",), tilt=tilt), seed=0)
        assert batch._renderer(house.id).config.tilt == tilt
    assert VisualConfig().tilt == "columns"


@pytest.mark.parametrize("cfg", [dict(width=1, height=1), dict(width=1, height=30), dict(width=8, height=1), dict(width=33, height=17, hfov_deg=170.0)])
def test_tiny_wide_and_backward_views_equal_their_reference(house, cfg) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(**cfg))
    pos = np.asarray(house.navgraph.positions)[:, :2][:6]
    hd = np.linspace(-3.0, 3.0, pos.shape[0])
    for pitch in (0.5, -1.57, 3.0):  # 3.0: every row looks backwards (no bucket, own rays only)
        assert_same(r.render(pos, hd, np.full(pos.shape[0], pitch)), snapped(r, pos, hd, pitch))
    if cfg == dict(width=8, height=1):  # one row, an even width: its pixels keep their own rays
        np.testing.assert_allclose(r.snapped_x(0.5), r._xn[None, :], rtol=0, atol=1e-12)


def test_bad_pitches_and_tilts_are_refused(house) -> None:  # type: ignore[no-untyped-def]
    from lingonav.tasks.batch import VisualConfig

    r = Renderer(house, RenderConfig(width=8, height=8))
    with pytest.raises(OptionError, match="finite"):
        r.render(np.zeros((2, 2)), np.zeros(2), np.array([0.5, np.nan]))
    with pytest.raises(OptionError, match="tilt"):
        VisualConfig(tilt="fast")  # type: ignore[arg-type]


def test_large_frames_share_their_buckets_between_tasks(house) -> None:  # type: ignore[no-untyped-def]
    # 300 x 230 pixels: two blocks of buckets per frame (so one frame can use two threads).
    cfg = dict(width=300, height=230, outputs=("rgb", "depth", "semantic_object"))
    one = Renderer(house, RenderConfig(**cfg, threads=1))
    two = Renderer(house, RenderConfig(**cfg, threads=2))
    two._threads.force = True
    x0, y0, _, _ = house.extent
    pos = np.r_[np.asarray(house.navgraph.positions)[:, :2][:2], [[x0 - 1.0, y0 - 1.0]]]  # one camera off the grid
    hd = np.array([0.4, -2.0, 0.8])
    for pitch in (0.5, -1.4):  # -1.4: the top rows keep their own rays
        assert 300 * 230 // render_mod._TILT_BAND_PIXELS == 2
        a = one.render(pos, hd, np.full(3, pitch))
        assert_same(a, snapped(one, pos, hd, pitch))
        assert_same(a, two.render(pos, hd, np.full(3, pitch)))

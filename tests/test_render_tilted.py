"""Tilted views (shared sample rays) against the exact per-pixel path, and the thread policy.

The tilted path (``lingonav.sim.render``, "Tilted cameras") is designed to give the per-pixel
images exactly; these tests hold it to that, bit for bit, on generated houses at random poses
(cameras in walls, objects and outside included), and check that the shared rays are really
used (so a regression to per-pixel rays everywhere would show).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim import render as render_mod
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.world.house import generate_house


@pytest.fixture(scope="module")
def house():  # type: ignore[no-untyped-def]
    return generate_house(11, rooms=8)


def per_pixel(r: Renderer, pos: np.ndarray, hd: np.ndarray, pt: np.ndarray) -> dict[str, np.ndarray]:
    out = r.allocate(pos.shape[0])
    r._launch(pos, hd, pt, out, force_pixels=True)
    return out


def assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert set(a) == set(b)
    for name, arr in a.items():
        np.testing.assert_array_equal(arr, b[name], err_msg=name)


@pytest.mark.parametrize(
    "cfg",
    [
        dict(width=48, height=40),
        dict(width=37, height=29, hfov_deg=70.0, depth_mode="ray", camera_height=0.88),
    ],
)
def test_tilted_views_equal_the_per_pixel_path(house, cfg) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(**cfg))
    rng = np.random.default_rng(4)
    x0, y0, x1, y1 = house.extent
    n = 24
    pos = np.c_[rng.uniform(x0 - 0.5, x1 + 0.5, n), rng.uniform(y0 - 0.5, y1 + 0.5, n)]  # walls, objects, outside
    hd = rng.uniform(-math.pi, math.pi, n)
    pt = np.concatenate([np.full(8, math.radians(30)), np.full(8, -math.radians(30)), rng.uniform(-1.5, 1.5, 8)])
    assert_same(r.render(pos, hd, pt), per_pixel(r, pos, hd, pt))


def test_shared_rays_draw_most_pixels_at_30_degrees(house) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(width=64, height=64, outputs=("depth", "semantic_object")))
    rng = np.random.default_rng(0)
    pos = np.asarray(house.navgraph.positions)[:, :2][:12]
    hd = rng.uniform(-math.pi, math.pi, pos.shape[0])
    pt = np.where(np.arange(pos.shape[0]) % 2 == 0, math.radians(30), -math.radians(30))
    r._tilt_tally = np.zeros((64 * pos.shape[0], 4), np.int64)
    out = r.render(pos, hd, pt)
    shared, own, rays, partly = r._tilt_tally.sum(0)
    assert shared + own + partly == pos.shape[0] * 64 * 64
    assert shared / (shared + own + partly) > 0.9  # from the sample rays alone
    assert own / (shared + own + partly) < 0.02  # walked by their own ray from the camera
    assert rays / pos.shape[0] < 400  # sample rays per frame, against 4096 pixel rays
    assert_same(out, per_pixel(r, pos, hd, pt))


def test_mixed_batches_bands_and_single_frames_agree(house) -> None:  # type: ignore[no-untyped-def]
    # 260 x 140 pixels: more than one band of rows per frame; level frames in the same batch.
    r = Renderer(house, RenderConfig(width=260, height=140, outputs=("rgb", "depth")))
    pos = np.asarray(house.navgraph.positions)[:, :2][:3]
    hd = np.array([0.3, 2.0, -1.1])
    pt = np.array([0.5, 0.0, -0.4])
    out = r.render(pos, hd, pt)
    assert_same(out, per_pixel(r, pos, hd, pt))
    for i in range(3):
        single = r.render(pos[i : i + 1], hd[i : i + 1], pt[i : i + 1])
        for name in out:
            np.testing.assert_array_equal(out[name][i], single[name][0])
    level = r.render(pos[1:2], hd[1:2])  # the level frame went through the column kernel
    np.testing.assert_array_equal(out["depth"][1], level["depth"][0])


def test_images_do_not_depend_on_threads(house) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(2)
    pos = np.asarray(house.navgraph.positions)[:, :2][:16]
    hd = rng.uniform(-math.pi, math.pi, pos.shape[0])
    pt = rng.choice([-0.5, 0.0, 0.5], pos.shape[0])
    one = Renderer(house, RenderConfig(width=64, height=64, threads=1))
    two = Renderer(house, RenderConfig(width=64, height=64, threads=2))
    two._threads.force = True
    for pitches in (None, pt):
        a = one.render(pos, hd, pitches)
        b = two.render(pos, hd, pitches)
        assert one.last_threads == 1
        assert_same(a, b)


def test_threads_option_is_checked() -> None:
    for bad in (0, -1, 1.5, True):
        with pytest.raises(OptionError):
            RenderConfig(threads=bad)  # type: ignore[arg-type]
    assert RenderConfig(threads=2).threads == 2


def test_thread_policy_uses_one_thread_for_small_jobs_and_measures_large_ones() -> None:
    policy = render_mod._ThreadPolicy()
    policy._cores = 2
    big = 4 * render_mod._PIXELS_PER_THREAD
    assert policy.choose("level", render_mod._PIXELS_PER_THREAD, None, 2) == 1  # too small to share
    assert policy.choose("level", big, 1, 2) == 1  # threads=1 caps it
    assert policy.choose("level", big, None, 1) == 1  # numba has one thread
    first = policy.choose("level", big, None, 2)
    assert first == 2  # nothing measured yet: try two
    policy.record("level", big, 2, 2.0)  # two threads: slow (a loaded machine)
    assert policy.choose("level", big, None, 2) == 1  # then measure one
    policy.record("level", big, 1, 1.0)
    picks = [policy.choose("level", big, None, 2) for _ in range(render_mod._THREAD_PROBE)]
    assert picks.count(1) == render_mod._THREAD_PROBE - 1 and picks.count(2) == 1  # one, re-probing two now and then
    for _ in range(3):
        policy.record("level", big, 2, 0.1)  # two got fast again
    assert policy.choose("level", big, None, 2) == 2
    assert policy.choose("tilted", big, None, 2) == 2  # kernels are measured apart

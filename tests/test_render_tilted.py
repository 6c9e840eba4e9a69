"""Tilted views drawn exactly (``tilt="exact"``: shared sample rays) against the per-pixel
path, and the thread policy (``tilt="columns"``, the default: tests/test_render_columns.py).

The exact tilted path (``lingonav.sim.render``, "Tilted cameras") is designed to give the per-pixel
images exactly; these tests hold it to that, bit for bit, on generated houses at random poses
(cameras in walls, objects and outside included), check that the shared rays are really used
(so a regression to per-pixel rays everywhere would show), and that the wide-wedge certificate
covers a long wall but not a pillar hidden between its two rays.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim import render as render_mod
from lingonav.sim.render import RenderConfig, Renderer, scene_tables, tilt_tables
from lingonav.world.house import generate_house
from lingonav.world.scene import FREE, WALL, Room, Scene, SceneObject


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
    r = Renderer(house, RenderConfig(**cfg, tilt="exact"))
    rng = np.random.default_rng(4)
    x0, y0, x1, y1 = house.extent
    n = 24
    pos = np.c_[rng.uniform(x0 - 0.5, x1 + 0.5, n), rng.uniform(y0 - 0.5, y1 + 0.5, n)]  # walls, objects, outside
    hd = rng.uniform(-math.pi, math.pi, n)
    pt = np.concatenate([np.full(8, math.radians(30)), np.full(8, -math.radians(30)), rng.uniform(-1.5, 1.5, 8)])
    assert_same(r.render(pos, hd, pt), per_pixel(r, pos, hd, pt))


def test_shared_rays_draw_most_pixels_at_30_degrees(house) -> None:  # type: ignore[no-untyped-def]
    r = Renderer(house, RenderConfig(width=64, height=64, outputs=("depth", "semantic_object"), tilt="exact"))
    rng = np.random.default_rng(0)
    pos = np.asarray(house.navgraph.positions)[:, :2][:12]
    hd = rng.uniform(-math.pi, math.pi, pos.shape[0])
    pt = np.where(np.arange(pos.shape[0]) % 2 == 0, math.radians(30), -math.radians(30))
    r._tilt_tally = np.zeros((64 * pos.shape[0], 4), np.int64)
    out = r.render(pos, hd, pt)
    shared, own, rays, partly = r._tilt_tally.sum(0)
    assert shared + own + partly == pos.shape[0] * 64 * 64
    assert shared / (shared + own + partly) > 0.95  # from the sample rays alone (0.959 here with _TILT_MIN_PIXELS = 24; 0.97 with 12)
    assert own / (shared + own + partly) < 0.01  # walked by their own ray from the camera
    assert rays / pos.shape[0] < 200  # sample rays per frame, against 4096 pixel rays
    assert_same(out, per_pixel(r, pos, hd, pt))


def test_mixed_batches_bands_and_single_frames_agree(house) -> None:  # type: ignore[no-untyped-def]
    # 260 x 140 pixels: more than one band of rows per frame; level frames in the same batch.
    r = Renderer(house, RenderConfig(width=260, height=140, outputs=("rgb", "depth"), tilt="exact"))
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
    for tilt in ("columns", "exact"):
        one = Renderer(house, RenderConfig(width=64, height=64, threads=1, tilt=tilt))
        two = Renderer(house, RenderConfig(width=64, height=64, threads=2, tilt=tilt))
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


def _simulate(policy, seconds, calls: int, kind: str = "level") -> list[int]:  # type: ignore[no-untyped-def]
    """Drive the policy for ``calls`` renders of ``4 * _PIXELS_PER_THREAD`` pixels whose time is
    ``seconds(call_index, threads)``; the thread counts it picked."""
    big = 4 * render_mod._PIXELS_PER_THREAD
    picks = []
    for i in range(calls):
        use = policy.choose(kind, big, None, 2)
        policy.record(kind, big, use, seconds(i, use))
        picks.append(use)
    return picks


def test_thread_policy_uses_one_thread_for_small_jobs() -> None:
    policy = render_mod._ThreadPolicy()
    policy._cores = 2
    big = 4 * render_mod._PIXELS_PER_THREAD
    assert policy.choose("level", render_mod._PIXELS_PER_THREAD, None, 2) == 1  # too small to share
    # 64x64, batch 16: two threads only broke even there (render_bench), so probing them cost time
    assert policy.choose("level", 16 * 64 * 64, None, 2) == 1
    assert policy.choose("level", big, 1, 2) == 1  # threads=1 caps it
    assert policy.choose("level", big, None, 1) == 1  # numba has one thread
    assert policy.choose("level", big, None, 2) == 2  # nothing measured yet: try two
    policy.force = True
    assert policy.choose("level", 1, None, 2) == 2  # forced: always the cap


def test_thread_policy_keeps_the_faster_count_and_probes_rarely() -> None:
    # An idle machine: two threads 1.6x faster, but the very first render (tables built on
    # first use) and the first renders after a switch are slow.
    def idle(i: int, use: int) -> float:
        return 50.0 if i == 0 else (1.0 if use == 2 else 1.6)

    picks = _simulate(render_mod._ThreadPolicy(), idle, 1000)
    assert picks[:6] == [2] * 6 and picks[6:9] == [1] * 3  # the start: both counts timed
    assert picks[9:].count(2) >= 0.97 * len(picks[9:])  # the slow first render is forgotten
    # A loaded machine: two threads 2x slower than one; the probes cost little once they agree.
    picks = _simulate(render_mod._ThreadPolicy(), lambda i, use: 2.0 if use == 2 else 1.0, 1000)
    assert picks[9:].count(1) >= 0.95 * len(picks[9:])
    assert picks[-500:].count(2) <= 2 * render_mod._PROBE_CALLS[True]


def test_thread_policy_follows_a_change_of_load() -> None:
    # Idle for 300 renders, then loaded (two threads 2x slower), then idle again.
    def load(i: int, use: int) -> float:
        loaded = 300 <= i < 900
        return (2.0 if loaded else 1.0) if use == 2 else 1.6

    policy = render_mod._ThreadPolicy()
    picks = _simulate(policy, load, 1500)
    assert picks[20:300].count(2) >= 0.95 * 280
    assert picks[300 + 2 * render_mod._THREAD_PROBE_MAX:900].count(1) >= 0.95 * (600 - 2 * render_mod._THREAD_PROBE_MAX)
    assert picks[900 + 2 * render_mod._THREAD_PROBE_MAX:].count(2) >= 0.9 * (600 - 2 * render_mod._THREAD_PROBE_MAX)
    assert _simulate(policy, lambda i, use: 1.0, 5, kind="tilted") == [2] * 5  # kernels are measured apart


def open_room(pillar: tuple[int, int] | None = None, box: bool = False) -> Scene:
    """A 6 m x 6 m room of 0.1 m cells walled all round, optionally one wall cell (a pillar) at
    grid ``(column, row)`` and a 1 m x 0.4 m box."""
    n = 60
    occ = np.full((n, n), FREE, np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = WALL
    if pillar is not None:
        occ[pillar[1], pillar[0]] = WALL
    rid = np.where(occ == WALL, -1, 0).astype(np.int16)
    objects = [SceneObject(3, "table", "table", (1.0, 2.5, 0.4), (1.0, 0.4, 0.8), 0, (120, 90, 60))] if box else []
    return Scene("open", "house", 0.1, (0.0, 0.0), occ, rid, [Room(0, "living room", [[0.1, 0.1], [5.9, 0.1], [5.9, 5.9], [0.1, 5.9]])], [], objects)


def certify(scene: Scene, gx: float, gy: float, heading: float, half_angle: float) -> tuple[int, bool, float]:
    """The certificate of the two sample rays at ``heading -+ half_angle`` from grid ``(gx, gy)``."""
    t = scene_tables(scene)
    sat_solid, sat_wall, rect = tilt_tables(scene, t)
    evi = np.zeros((2 * render_mod._TILT_MAXEV, 6), np.int32)
    evf = np.zeros((2 * render_mod._TILT_MAXEV, 4))
    n_ev = np.zeros(2, np.int64)
    dirs = []
    for k, ang in enumerate((heading - half_angle, heading + half_angle)):
        dx, dy = math.sin(ang), math.cos(ang)
        n_ev[k] = render_mod._trace_sample(gx, gy, dx, dy, 200.0, t.code, t.obj, t.clear, evi, evf, k * render_mod._TILT_MAXEV)
        dirs += [dx, dy]
    return render_mod._pair_certificate(evi, evf, n_ev, 0, 1, 2 * half_angle, gx, gy, *dirs, sat_solid, sat_wall, rect, 1e9, True)


def test_wedge_certificate_covers_a_long_wall_but_not_a_pillar_between_the_rays() -> None:
    # Two rays 6 degrees apart from (10.5, 10.5) to the wall row y = 59, about 5 cells apart
    # there: too far apart for "less than a cell", but nothing stands between them.
    n, full, _ = certify(open_room(), 10.5, 10.5, 0.0, math.radians(3.0))
    assert full and n == 1
    # A wall cell between the two rays, 20 cells out, that neither ray touches: the rays still
    # see the same far wall, so only the triangle's count can tell; it must not certify beyond it.
    n, full, lim2 = certify(open_room(pillar=(10, 30)), 10.5, 10.5, 0.0, math.radians(3.0))
    assert not full and math.sqrt(max(lim2, 0.0)) < 19.5
    # A box both rays cross through the same faces: covered to the wall behind it.
    n, full, _ = certify(open_room(box=True), 10.5, 10.5, 0.0, math.radians(1.5))
    assert full and n == 2


def test_views_past_a_pillar_between_sample_rays_equal_the_per_pixel_path() -> None:
    scene = open_room(pillar=(10, 30), box=True)
    r = Renderer(scene, RenderConfig(width=96, height=72, outputs=("rgb", "depth", "semantic_object"), tilt="exact"))
    hd = np.radians(np.arange(-6.0, 6.5, 0.75))
    pos = np.tile([[1.05, 1.05]], (hd.shape[0], 1))
    for pitch in (0.5, -0.5):
        pt = np.full(hd.shape[0], pitch)
        assert_same(r.render(pos, hd, pt), per_pixel(r, pos, hd, pt))


def test_tilt_tables_mark_boxes_whose_cells_fill_a_rectangle() -> None:
    scene = open_room(box=True)
    t = scene_tables(scene)
    sat_solid, sat_wall, rect = tilt_tables(scene, t)
    c0, r0, c1, r1 = rect[0]
    assert (c1 - c0 + 1, r1 - r0 + 1) == (10, 4)
    assert np.all(t.obj[r0 : r1 + 1, c0 : c1 + 1] == 0) and (t.obj == 0).sum() == 40
    solid = (t.code == render_mod._WALL) | (t.code == render_mod._FRAME) | (t.obj >= 0)
    assert sat_solid[-1, -1] == solid.sum() and sat_wall[-1, -1] == (t.code == render_mod._WALL).sum()
    assert sat_solid[31, 11] - sat_solid[30, 11] - sat_solid[31, 10] + sat_solid[30, 10] == 0  # cell (10, 30)
    # A box partly hidden under another one is no rectangle: its runs are not certified by area.
    t.obj[r0, c0] = -1
    scene.cache.clear()
    scene.cache[("lingonav.render.tables", 0, True)] = t
    assert np.all(tilt_tables(scene, t)[2][0] == -1)


def test_textures_are_the_ones_the_compiled_bakers_made() -> None:
    # CRC32 of textures baked by the former numba kernels (_bake_wall / _bake_floor, before
    # they became numpy): every pattern, three frequencies and salts each.
    import zlib

    a = np.array([200.0, 180.5, 90.25])
    b = np.array([40.0, 60.75, 250.0])
    cw = cf = 0
    for pat in range(10):
        for f, salt in ((2.0, 12345), (3.0, 2147483000), (4.0, 7)):
            cw = zlib.crc32(render_mod._bake_wall(pat, f, salt, a, b, 2.5).tobytes(), cw)
    for pat in range(5):
        for f, salt in ((1.0, 12345), (2.0, 2147483000), (3.0, 7)):
            cf = zlib.crc32(render_mod._bake_floor(pat, f, salt, a, b).tobytes(), cf)
    assert (cw, cf) == (2924913533, 3597729603)

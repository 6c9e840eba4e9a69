"""Tests of the batched raycasting renderer, panoramas, visible objects and sensor suites.

The scenes are built by hand so every expected depth is known in closed form: room A
(``x, y`` in [0.1, 4.1]) and room B (``x`` in [4.2, 8.2]) at 0.1 m resolution, walls one
cell thick, a door gap in the shared wall at ``y`` in [1.8, 2.4].
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim.render import RenderConfig, Renderer, panorama_view_angles, visible_objects
from lingonav.sim.sensors import SensorSpec, SensorSuite, observe, vector_sensor
from lingonav.world.scene import FREE, OUTSIDE, WALL, Door, Room, Scene, SceneObject
from lingonav.world.vocab import ROOM_TYPE_INDEX

BED_ID = 7


def two_room_scene(
    type_a: str = "bedroom",
    type_b: str = "kitchen",
    *,
    seed: int = 0,
    door: bool = True,
    objects: list[SceneObject] | None = None,
    margin: int = 0,
) -> Scene:
    """Two 4 m x 4 m rooms side by side; ``margin`` cells of OUTSIDE around the house."""
    res = 0.1
    h, w = 42, 83
    occ = np.zeros((h, w), np.uint8)
    rid = np.full((h, w), -1, np.int16)
    occ[0, :] = occ[-1, :] = WALL
    occ[:, 0] = occ[:, 41] = occ[:, 82] = WALL
    rid[1:41, 1:41] = 0
    rid[1:41, 42:82] = 1
    doors = []
    if door:
        occ[18:24, 41] = FREE
        rid[18:24, 41] = 0
        doors = [Door(0, (0, 1), (4.15, 1.8), (4.15, 2.4))]
    origin = (0.0, 0.0)
    if margin:
        occ = np.pad(occ, margin, constant_values=OUTSIDE)
        rid = np.pad(rid, margin, constant_values=-1)
        origin = (-margin * res, -margin * res)
    rooms = [
        Room(0, type_a, [[0.1, 0.1], [4.1, 0.1], [4.1, 4.1], [0.1, 4.1]]),
        Room(1, type_b, [[4.2, 0.1], [8.2, 0.1], [8.2, 4.1], [4.2, 4.1]]),
    ]
    return Scene("test", "house", res, origin, occ, rid, rooms, doors, objects or [], meta={"seed": seed})


def bed() -> SceneObject:
    """A 1.0 x 0.6 x 0.5 m box in room A, front face at y = 2.2, top at z = 0.5."""
    return SceneObject(BED_ID, "bed", "bed", (2.1, 2.5, 0.25), (1.0, 0.6, 0.5), 0, (200, 30, 30))


def render_one(renderer: Renderer, x: float, y: float, heading: float, pitch: float | None = None) -> dict[str, np.ndarray]:
    out = renderer.render(np.array([[x, y]]), np.array([heading]), None if pitch is None else np.array([pitch]))
    return {k: v[0] for k, v in out.items()}


def pixel_coords(cfg: RenderConfig) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image-plane coordinates (right, up) of pixel centres, independently derived."""
    th = math.tan(math.radians(cfg.hfov_deg) / 2)
    xn = ((np.arange(cfg.width) + 0.5) / cfg.width * 2 - 1) * th
    yn = (1 - (np.arange(cfg.height) + 0.5) / cfg.height * 2) * th * cfg.height / cfg.width
    return xn, yn


NORTH, EAST, SOUTH, WEST = 0.0, math.pi / 2, math.pi, -math.pi / 2


@pytest.fixture(scope="module")
def scene() -> Scene:
    return two_room_scene(objects=[bed()])


@pytest.fixture(scope="module")
def renderer(scene: Scene) -> Renderer:
    return Renderer(scene, RenderConfig(width=64, height=64))


# --- geometry ----------------------------------------------------------------------------
def test_facing_wall_fills_image_at_its_z_depth() -> None:
    # From (2.1, 3.1) facing north the wall at y = 4.1 is 1 m away and fills the 90-degree
    # view (hit x in [1.1, 3.1], hit z in [0, 2.5]); z-depth is 1.0 at every pixel.
    r = Renderer(two_room_scene(), RenderConfig(width=64, height=64))
    out = render_one(r, 2.1, 3.1, NORTH)
    np.testing.assert_allclose(out["depth"], 1.0, atol=1e-5)
    assert (out["semantic_room"] == ROOM_TYPE_INDEX["bedroom"]).all()
    assert (out["semantic_object"] == -1).all()


def test_ray_depth_mode_is_euclidean_distance_along_the_pixel_ray() -> None:
    cfg = RenderConfig(width=48, height=32, hfov_deg=80.0, depth_mode="ray")
    out = render_one(Renderer(two_room_scene(), cfg), 2.1, 3.1, NORTH)
    xn, yn = pixel_coords(cfg)
    expected = 1.0 * np.sqrt(1 + xn[None, :] ** 2 + yn[:, None] ** 2)  # d / cos(angle to axis)
    np.testing.assert_allclose(out["depth"], expected, rtol=1e-5)
    z = render_one(Renderer(two_room_scene(), RenderConfig(width=48, height=32, hfov_deg=80.0)), 2.1, 3.1, NORTH)
    np.testing.assert_allclose(z["depth"], 1.0, atol=1e-5)  # same scene, z-depth convention


@pytest.mark.parametrize(("heading", "distance"), [(NORTH, 1.0), (EAST, 2.0), (SOUTH, 3.0), (WEST, 2.0)])
def test_centre_pixel_depth_on_all_four_headings(heading: float, distance: float) -> None:
    r = Renderer(two_room_scene(door=False), RenderConfig(width=64, height=64))
    out = render_one(r, 2.1, 3.1, heading)
    assert out["depth"][32, 32] == pytest.approx(distance, abs=1e-5)
    assert out["depth"][31, 31] == pytest.approx(distance, abs=1e-5)
    assert out["semantic_room"][32, 32] == ROOM_TYPE_INDEX["bedroom"]


def test_pitch_up_sees_ceiling_in_top_rows_and_down_sees_floor() -> None:
    # Camera at 1.0 m under a 2.5 m ceiling, so floor and ceiling hits differ.
    cfg = RenderConfig(width=32, height=32, camera_height=1.0)
    r = Renderer(two_room_scene(door=False), cfg)
    xn, yn = pixel_coords(cfg)
    p = 0.6
    up = render_one(r, 2.1, 3.1, SOUTH, p)
    down = render_one(r, 2.1, 3.1, SOUTH, -p)
    dz_top = math.sin(p) + yn[0] * math.cos(p)  # vertical component of the top-row ray
    assert up["depth"][0, 16] == pytest.approx(1.5 / dz_top, rel=1e-5)  # ceiling 1.5 m above
    dz_bottom = math.sin(-p) + yn[-1] * math.cos(-p)
    assert down["depth"][-1, 16] == pytest.approx(1.0 / -dz_bottom, rel=1e-5)  # floor 1 m below
    level = render_one(r, 2.1, 3.1, SOUTH)
    # Ceiling and floor are textured differently from the wall straight ahead.
    assert not np.array_equal(up["rgb"][0, 16], down["rgb"][-1, 16])
    assert (up["semantic_room"][0] == ROOM_TYPE_INDEX["bedroom"]).all()
    # Level, the bottom row sees the floor; pitched up it sees the wall 3 m ahead, at the
    # z-depth of a point 3 m out along a ray whose horizontal component is cos p - yn sin p.
    assert level["depth"][-1, 16] == pytest.approx(1.0 / -yn[-1], rel=1e-5)
    assert up["depth"][-1, 16] == pytest.approx(3.0 / (math.cos(p) - yn[-1] * math.sin(p)), rel=1e-5)


def test_pitched_path_matches_column_path_at_zero_pitch(scene: Scene) -> None:
    r = Renderer(scene, RenderConfig(width=40, height=30, hfov_deg=75.0))
    rng = np.random.default_rng(3)
    pos = np.c_[rng.uniform(0.3, 7.9, 12), rng.uniform(0.3, 3.9, 12)]
    hd = rng.uniform(-math.pi, math.pi, 12)
    cols = r.render(pos, hd)
    pixels = r.allocate(12)
    r._launch(pos, hd, None, pixels, force_pixels=True)
    for name in cols:
        np.testing.assert_array_equal(cols[name], pixels[name], err_msg=name)


# --- objects and doors -------------------------------------------------------------------
def test_box_object_pixels_carry_its_id_and_face_depths(renderer: Renderer) -> None:
    out = render_one(renderer, 2.1, 1.0, NORTH)
    # Row 57: yn = -0.797, meets the front face (y = 2.2, 1.2 m ahead) at z = 0.29.
    assert out["semantic_object"][57, 32] == BED_ID
    assert out["depth"][57, 32] == pytest.approx(1.2, abs=1e-5)
    assert out["semantic_room"][57, 32] == ROOM_TYPE_INDEX["bedroom"]
    # Row 47: yn = -0.484 passes over the front edge and lands on the top (z = 0.5).
    assert out["semantic_object"][47, 32] == BED_ID
    assert out["depth"][47, 32] == pytest.approx(0.75 / 0.484375, rel=1e-5)
    # Row 40: passes over the bed to the wall behind (y = 4.1): the short box shows the wall.
    assert out["semantic_object"][40, 32] == -1
    assert out["depth"][40, 32] == pytest.approx(3.1, abs=1e-5)
    # The box is red: its pixels are redder than the wall's.
    bed_px = out["rgb"][out["semantic_object"] == BED_ID].astype(float)
    assert (bed_px[:, 0] > bed_px[:, 1] + 40).all()


def test_door_opening_shows_the_next_room(renderer: Renderer) -> None:
    out = render_one(renderer, 2.1, 2.1, EAST)
    # Centre ray passes the gap (y in [1.8, 2.4]) to room B's far wall at x = 8.2.
    assert out["depth"][32, 32] == pytest.approx(6.1, abs=1e-5)
    assert out["semantic_room"][32, 32] == ROOM_TYPE_INDEX["kitchen"]
    # Columns to the side hit the shared wall 2 m away, seen from the bedroom side.
    assert out["depth"][32, 5] == pytest.approx(2.0, abs=1e-5)
    assert out["semantic_room"][32, 5] == ROOM_TYPE_INDEX["bedroom"]


def test_outside_cells_show_sky_and_off_grid_cameras_see_nothing() -> None:
    sc = two_room_scene(margin=5)
    r = Renderer(sc, RenderConfig(width=16, height=16, far=12.0))
    # Standing outside, south of the house, looking away from it: ground and sky only.
    out = render_one(r, 4.0, -0.3, SOUTH)
    assert (out["semantic_room"] == -1).all()
    assert (out["depth"][:8] == 12.0).all()  # sky: nothing within far
    far_off = render_one(r, 100.0, 100.0, NORTH)
    assert (far_off["depth"] == 12.0).all() and (far_off["semantic_object"] == -1).all()
    assert (far_off["rgb"] == 0).all()


# --- determinism, batching, panoramas ----------------------------------------------------
def test_identical_inputs_identical_frames_and_batch_equals_singles(scene: Scene) -> None:
    r = Renderer(scene, RenderConfig(width=32, height=24))
    rng = np.random.default_rng(0)
    pos = np.c_[rng.uniform(0.3, 7.9, 9), rng.uniform(0.3, 3.9, 9)]
    hd = rng.uniform(-math.pi, math.pi, 9)
    pt = rng.uniform(-0.5, 0.5, 9)
    for pitches in (None, pt):
        a = r.render(pos, hd, pitches)
        b = Renderer(scene, RenderConfig(width=32, height=24)).render(pos, hd, pitches)
        for i in range(9):
            single = r.render(pos[i : i + 1], hd[i : i + 1], None if pitches is None else pitches[i : i + 1])
            for name in a:
                np.testing.assert_array_equal(a[name][i], single[name][0])
        for name in a:
            np.testing.assert_array_equal(a[name], b[name])


def test_out_buffers_are_filled_in_place_and_checked(renderer: Renderer) -> None:
    buf = renderer.allocate(2)
    pos, hd = np.array([[2.1, 1.0], [6.0, 3.0]]), np.array([0.3, 2.0])
    res = renderer.render(pos, hd, out=buf)
    assert res["rgb"] is buf["rgb"]
    np.testing.assert_array_equal(buf["depth"], renderer.render(pos, hd)["depth"])
    with pytest.raises(OptionError):
        renderer.render(pos, hd, out=renderer.allocate(3))


def test_panorama_views_equal_single_renders(renderer: Renderer) -> None:
    pos = np.array([[2.1, 1.0], [6.0, 2.0]])
    hd = np.array([0.2, -1.0])
    for n, step in ((12, 30.0), (8, 45.0)):
        pano = renderer.render_panorama(pos, hd, n)
        assert pano["rgb"].shape == (2, n, 64, 64, 3)
        for k in (0, 1, n - 1):
            single = renderer.render(pos, hd + math.radians(k * step))
            for name in pano:
                np.testing.assert_array_equal(pano[name][:, k], single[name])
    three = renderer.render_panorama(pos, hd, 3)
    np.testing.assert_array_equal(three["depth"][:, 0], renderer.render(pos, hd - math.pi / 2)["depth"])
    np.testing.assert_array_equal(three["depth"][:, 2], renderer.render(pos, hd + math.pi / 2)["depth"])


def test_matterport_36_view_indexing(renderer: Renderer) -> None:
    pos, hd = np.array([[2.1, 1.0]]), np.array([0.0])
    pano = renderer.render_panorama(pos, hd, 36, outputs=("depth",))
    assert pano["depth"].shape == (1, 36, 64, 64)
    for view in (0, 5, 12, 19, 35):
        elev_idx, head_idx = divmod(view, 12)
        single = renderer.render(pos, np.radians([head_idx * 30.0]), np.radians([(elev_idx - 1) * 30.0]), outputs=("depth",))
        np.testing.assert_array_equal(pano["depth"][0, view], single["depth"][0])
    offs, pitches = panorama_view_angles(36)
    assert np.degrees(pitches[[0, 12, 24]]).round().tolist() == [-30, 0, 30]


# --- visible objects ---------------------------------------------------------------------
def test_visible_objects_on_hand_made_frames() -> None:
    sem = np.array([[[5, 5], [-1, 7]], [[-1, -1], [-1, -1]]])
    dep = np.array([[[1.0, 3.0], [2.0, 4.0]], [[1.0, 1.0], [1.0, 1.0]]])
    med = visible_objects(sem, dep)
    assert med == [{5: (0.5, 2.0), 7: (0.25, 4.0)}, {}]
    assert visible_objects(sem, dep, distance="min")[0][5] == (0.5, 1.0)
    assert visible_objects(sem, dep, min_pixels=2) == [{5: (0.5, 2.0)}, {}]


def test_visible_objects_finds_the_rendered_box(renderer: Renderer) -> None:
    out = renderer.render(np.array([[2.1, 1.0], [2.1, 3.5]]), np.array([NORTH, NORTH]))
    vis = renderer.visible_objects(out["semantic_object"], out["depth"])
    frac, dist = vis[0][BED_ID]
    assert frac == pytest.approx((out["semantic_object"][0] == BED_ID).mean())
    assert 0.02 < frac < 0.5
    assert 1.2 <= dist <= 1.8  # between the front face and the far edge of the top
    assert vis[1] == {}  # standing behind the bed, facing away from it


# --- appearance --------------------------------------------------------------------------
def wall_patch(room_type: str, seed: int) -> np.ndarray:
    r = Renderer(two_room_scene(room_type, "kitchen", seed=seed, door=False), RenderConfig(width=64, height=64))
    return render_one(r, 2.1, 3.1, NORTH)["rgb"].astype(float)  # the whole view is one wall


def test_same_room_type_looks_different_across_houses() -> None:
    # Materials come from the house's scheme, not the room type: a bedroom is not one colour.
    bedroom_means = np.array([wall_patch("bedroom", seed=s).reshape(-1, 3).mean(0) for s in range(6)])
    assert np.ptp(bedroom_means, axis=0).max() > 20
    # ...but the same house renders the same.
    np.testing.assert_array_equal(wall_patch("bedroom", 2), wall_patch("bedroom", 2))


def test_room_type_does_not_choose_the_colours() -> None:
    from lingonav.sim.render import scene_tables

    # The same house and room with another type: same paint and floor finish (only pattern odds differ).
    for seed in range(5):
        a = scene_tables(two_room_scene("bedroom", "kitchen", seed=seed))
        b = scene_tables(two_room_scene("office", "bathroom", seed=seed))
        np.testing.assert_array_equal(a.wall_a[:2], b.wall_a[:2])
        np.testing.assert_array_equal(a.floor_a[:2], b.floor_a[:2])
        np.testing.assert_array_equal(a.ceil[:2], b.ceil[:2])


def test_two_room_types_share_a_paint_within_a_house() -> None:
    from lingonav.sim.render import scene_tables
    from lingonav.world.house import generate_house

    shared = 0
    for k in range(4):
        house = generate_house(k, rooms=(6, 8))
        t = scene_tables(house)
        rooms = house.rooms
        for i in range(len(rooms)):
            for j in range(i + 1, len(rooms)):
                if rooms[i].type != rooms[j].type and np.array_equal(t.wall_a[i], t.wall_a[j]):
                    shared += 1
        # Every paint in the house comes from its scheme: at most 4 distinct wall colours.
        assert len({tuple(c) for c in t.wall_a[: len(rooms)]}) <= 4
    assert shared > 0


# --- configuration -----------------------------------------------------------------------
def test_any_size_fov_and_camera_height() -> None:
    cfg = RenderConfig(width=40, height=24, hfov_deg=60.0, camera_height=0.88, far=5.0)
    out = render_one(Renderer(two_room_scene(door=False), cfg), 2.1, 3.1, SOUTH)
    assert out["rgb"].shape == (24, 40, 3) and out["depth"].dtype == np.float32
    assert out["semantic_room"].dtype == np.int16 and out["semantic_object"].dtype == np.int32
    assert out["depth"][12, 20] == pytest.approx(3.0, abs=1e-5)
    assert out["depth"].max() <= 5.0
    assert cfg.vfov_deg == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(30)) * 24 / 40)))
    # far clips: the wall 3 m away is beyond far = 2.5 and reads as nothing.
    clipped = render_one(Renderer(two_room_scene(door=False), RenderConfig(width=8, height=8, far=2.5)), 2.1, 3.1, SOUTH)
    assert clipped["depth"][4, 4] == 2.5 and clipped["semantic_room"][4, 4] == -1


def test_bad_options_raise() -> None:
    with pytest.raises(OptionError):
        RenderConfig(hfov_deg=180.0)
    with pytest.raises(OptionError):
        RenderConfig(outputs=("rgb", "normals"))
    with pytest.raises(OptionError):
        RenderConfig(near=2.0, far=1.0)
    r = Renderer(two_room_scene(), RenderConfig(width=8, height=8, outputs=("depth",)))
    assert set(r.render(np.zeros((1, 2)), np.zeros(1))) == {"depth"}
    with pytest.raises(OptionError):
        r.render(np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(OptionError):
        panorama_view_angles(0)


# --- sensors -----------------------------------------------------------------------------
def test_sensor_suite_shapes_and_observe(renderer: Renderer) -> None:
    suite = SensorSuite.rgbd(64, 64)
    assert suite.shapes() == {"rgb": (64, 64, 3), "depth": (64, 64, 1)}
    pos, hd = np.array([[2.1, 1.0], [6.0, 2.0]]), np.array([0.0, 1.0])
    obs = observe(renderer, pos, hd, None, suite)
    frames = renderer.render(pos, hd)
    assert obs["rgb"].dtype == np.uint8 and obs["depth"].shape == (2, 64, 64, 1)
    np.testing.assert_array_equal(obs["rgb"], frames["rgb"])
    np.testing.assert_array_equal(obs["depth"][..., 0], frames["depth"])
    with pytest.raises(OptionError):
        observe(renderer, pos, hd, None, SensorSuite.rgbd(32, 32))
    pano = observe(renderer, pos, hd, None, SensorSuite.panorama(64, 64, 12, depth=True))
    assert pano["panorama_rgb"].shape == (2, 12, 64, 64, 3)
    assert pano["panorama_depth"].shape == (2, 12, 64, 64, 1)


def test_vector_sensors() -> None:
    suite = SensorSuite((vector_sensor("gps", "gps"), vector_sensor("compass", "compass"), vector_sensor("goal", "pointgoal")))
    obs = observe(
        None, np.array([[2.0, 1.0]]), np.array([math.pi / 2]), None, suite,
        start_positions=np.array([[1.0, 1.0]]), start_headings=np.array([math.pi / 2]), goals=np.array([[2.0, 0.0]]),
    )  # fmt: skip
    # Started at (1, 1) facing east, moved 1 m east: 1 m straight ahead in the start frame.
    np.testing.assert_allclose(obs["gps"], [[0.0, 1.0]], atol=1e-6)
    np.testing.assert_allclose(obs["compass"], [[0.0]], atol=1e-6)
    # Goal 1 m south while facing east: 90 degrees to the right (clockwise).
    np.testing.assert_allclose(obs["goal"], [[1.0, math.pi / 2]], atol=1e-6)
    with pytest.raises(OptionError):
        observe(None, np.zeros((1, 2)), np.zeros(1), None, suite)
    with pytest.raises(OptionError):
        SensorSuite((vector_sensor("x", "gps"), vector_sensor("x", "compass")))
    with pytest.raises(OptionError):
        SensorSpec("bad", "lidar", (3,), "float32", 0, 1)  # type: ignore[arg-type]


def test_gymnasium_space() -> None:
    gym = pytest.importorskip("gymnasium")
    space = SensorSuite.pointnav(32, 32).to_gymnasium_space()
    assert isinstance(space, gym.spaces.Dict)
    assert space["rgb"].shape == (32, 32, 3) and space["rgb"].dtype == np.uint8
    assert space["depth"].high.max() == pytest.approx(15.0)
    assert space["pointgoal"].shape == (2,)


# --- procedural houses -------------------------------------------------------------------
def test_generated_house_floor_under_every_viewpoint_names_its_room() -> None:
    house = pytest.importorskip("lingonav.world.house")
    scene = house.generate_house(5)
    # 33x33 so the centre pixel lies on the optical axis; looking straight down it meets the
    # floor under the camera at z-depth = camera height.
    r = Renderer(scene, RenderConfig(width=33, height=33))
    pos = np.asarray(scene.navgraph.positions)[:, :2]
    out = r.render(pos, np.zeros(len(pos)), np.full(len(pos), -math.pi / 2))
    # Some viewpoints stand on a rug: there the top of the rug is what the camera sees.
    tops = {o.id: o.position[2] + o.size[2] / 2 for o in scene.objects}
    seen = out["semantic_object"][:, 16, 16]
    floor_z = np.array([tops[int(i)] if i >= 0 else 0.0 for i in seen])
    assert (floor_z < 0.05).all()
    np.testing.assert_allclose(out["depth"][:, 16, 16], 1.25 - floor_z, atol=1e-5)
    types = {room.id: ROOM_TYPE_INDEX[room.type] for room in scene.rooms}
    expected = [types[scene.room_at(x, y)] for x, y in pos]
    assert out["semantic_room"][:, 16, 16].tolist() == expected
    # Level views from the viewpoints: every pixel is a surface of the house (no holes).
    level = r.render(pos, np.linspace(-math.pi, math.pi, len(pos)), outputs=("depth", "semantic_room"))
    assert (level["semantic_room"] >= 0).mean() > 0.99


def test_generated_house_column_and_pixel_kernels_agree() -> None:
    house = pytest.importorskip("lingonav.world.house")
    scene = house.generate_house(11, rooms=8)
    r = Renderer(scene, RenderConfig(width=48, height=36))
    rng = np.random.default_rng(1)
    x0, y0, x1, y1 = scene.extent
    pos = np.c_[rng.uniform(x0, x1, 24), rng.uniform(y0, y1, 24)]  # anywhere, walls included
    hd = rng.uniform(-math.pi, math.pi, 24)
    cols = r.render(pos, hd)
    pixels = r.allocate(24)
    r._launch(pos, hd, None, pixels, force_pixels=True)
    for name in cols:
        np.testing.assert_array_equal(cols[name], pixels[name], err_msg=name)

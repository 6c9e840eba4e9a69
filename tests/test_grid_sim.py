"""Tests of GridSim: collisions, turning, pitch, noise, batching, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim.grid_sim import GridAction, GridSim, GridSimConfig, StepResult
from lingonav.world.geodesic import traversable_mask
from lingonav.world.scene import FREE, OBJECT, WALL, Room, Scene

RES = 0.05
# Two rooms side by side, 5 m x 6 m each, separated by a closed wall (no door) whose cells are
# columns WALL_C0..WALL_C1; room B has an internal wall with a door. Outer walls 2 cells thick.
H, W = 120, 200
WALL_C0, WALL_C1 = 98, 101
WALL_X0, WALL_X1 = WALL_C0 * RES, (WALL_C1 + 1) * RES


def two_room_scene() -> Scene:
    """A hand-built 10 m x 6 m scene: rooms 0 and 1 with no door between them, an internal
    wall with a 1 m door in room 1, and a table (OBJECT cells) in room 0."""
    occ = np.full((H, W), FREE, dtype=np.uint8)
    occ[:2, :] = WALL
    occ[-2:, :] = WALL
    occ[:, :2] = WALL
    occ[:, -2:] = WALL
    occ[:, WALL_C0 : WALL_C1 + 1] = WALL  # the closed wall
    occ[60:62, WALL_C1 + 1 :] = WALL  # internal wall of room 1 ...
    occ[60:62, 140:160] = FREE  # ... with a 1 m door
    occ[30:50, 30:60] = OBJECT  # a table in room 0
    room_ids = np.full((H, W), -1, dtype=np.int16)
    room_ids[:, :WALL_C0] = 0
    room_ids[:, WALL_C1 + 1 :] = 1
    room_ids[occ == WALL] = -1
    rooms = [
        Room(0, "living room", [[0, 0], [WALL_X0, 0], [WALL_X0, 6], [0, 6]]),
        Room(1, "kitchen", [[WALL_X1, 0], [10, 0], [10, 6], [WALL_X1, 6]]),
    ]
    return Scene("two_rooms", "house", RES, (0.0, 0.0), occ, room_ids, rooms=rooms)


def thin_wall_scene() -> Scene:
    """A 4 m x 4 m box (1-cell outer walls) split by a one-cell-thick wall at column 40, plus
    two blocked cells touching only at a corner, for tunnelling tests with radius 0."""
    occ = np.full((80, 80), FREE, dtype=np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = WALL
    occ[:, 40] = WALL
    occ[20, 21] = WALL  # (row 20, col 21) and (row 21, col 20) meet at the corner (x, y) =
    occ[21, 20] = WALL  # (1.05, 1.05): a diagonal gap of zero width
    return Scene("thin_wall", "house", RES, (0.0, 0.0), occ, np.zeros((80, 80), dtype=np.int16))


def independent_traversable(scene: Scene, radius: float, xy: np.ndarray) -> np.ndarray:
    """Traversability looked up directly in the mask (not through GridSim)."""
    mask = traversable_mask(scene, radius)
    c = np.floor((xy[..., 0] - scene.origin[0]) / scene.resolution).astype(int)
    r = np.floor((xy[..., 1] - scene.origin[1]) / scene.resolution).astype(int)
    inside = (r >= 0) & (r < mask.shape[0]) & (c >= 0) & (c < mask.shape[1])
    out = np.zeros(xy.shape[:-1], dtype=bool)
    out[inside] = mask[r[inside], c[inside]]
    return out


def random_free_positions(scene: Scene, radius: float, n: int, rng: np.random.Generator) -> np.ndarray:
    mask = traversable_mask(scene, radius)
    rr, cc = np.nonzero(mask)
    k = rng.choice(len(rr), size=n, replace=False)
    x, y = scene.cell_to_world(rr[k], cc[k])
    return np.stack([x, y], axis=1)


def random_actions(rng: np.random.Generator, steps: int, b: int) -> np.ndarray:
    """Mostly FORWARD, some turns and looks; never STOP (so agents keep moving)."""
    return rng.choice(
        [GridAction.FORWARD, GridAction.TURN_LEFT, GridAction.TURN_RIGHT, GridAction.LOOK_UP, GridAction.LOOK_DOWN],
        p=[0.6, 0.15, 0.15, 0.05, 0.05],
        size=(steps, b),
    ).astype(np.int64)


@pytest.mark.parametrize("collision", ["slide", "stop"])
def test_random_walks_never_enter_or_cross_walls(collision: str) -> None:
    scene = two_room_scene()
    cfg = GridSimConfig(collision=collision, turn_angle_deg=30.0)
    rng = np.random.default_rng(1)
    b = 64
    sim = GridSim(scene, b, cfg)
    sim.reset(random_free_positions(scene, cfg.agent_radius, b, rng), rng.uniform(0, 2 * np.pi, b))
    side = sim.positions[:, 0] > WALL_X1  # True = room 1
    collisions = 0
    for actions in random_actions(rng, 400, b):
        before = sim.positions.copy()
        result = sim.step(actions)
        assert independent_traversable(scene, cfg.agent_radius, sim.positions).all()
        np.testing.assert_array_equal(sim.positions[:, 0] > WALL_X1, side)
        assert not np.any((sim.positions[:, 0] > WALL_X0) & (sim.positions[:, 0] < WALL_X1))
        if collision == "stop":
            # The straight segment walked is clear everywhere (dense independent samples).
            t = np.linspace(0.0, 1.0, 101)[None, :, None]
            seg = before[:, None, :] + t * (sim.positions - before)[:, None, :]
            assert independent_traversable(scene, cfg.agent_radius, seg).all()
            np.testing.assert_array_equal(sim.positions[result.collided], before[result.collided])
        collisions += int(result.collided.sum())
    assert collisions > 100  # the walk really did push against walls and the table


def test_long_steps_do_not_tunnel_through_a_one_cell_wall_or_a_diagonal_gap() -> None:
    scene = thin_wall_scene()
    cfg = GridSimConfig(agent_radius=0.0, forward_step=1.5, collision="slide")
    b = 72
    sim = GridSim(scene, b, cfg)
    start = np.tile([[1.6, 2.0]], (b, 1))  # 0.4 m west of the wall at x in [2.0, 2.05)
    sim.reset(start, np.linspace(0, 2 * np.pi, b, endpoint=False))
    for _ in range(20):
        sim.step(np.full(b, GridAction.FORWARD))
        assert (sim.positions[:, 0] < 2.0).all()
        assert sim.is_traversable(sim.positions).all()
    # Exactly through the corner where two blocked cells meet: blocked, in both modes.
    for mode in ("slide", "stop"):
        one = GridSim(scene, 1, GridSimConfig(agent_radius=0.0, forward_step=0.5, collision=mode))
        one.reset([[1.025, 1.025]], [np.pi / 4])  # centre of cell (20, 20), facing north-east
        result = one.step(np.array([GridAction.FORWARD]))
        assert result.collided[0]
        x, y = one.positions[0]
        assert not (x > 1.05 and y > 1.05), f"{mode}: squeezed through the diagonal gap to ({x}, {y})"


def test_full_turns_return_to_the_start_heading() -> None:
    scene = two_room_scene()
    for turn_deg, n in ((10.0, 36), (30.0, 12)):
        for action in (GridAction.TURN_LEFT, GridAction.TURN_RIGHT):
            sim = GridSim(scene, 3, GridSimConfig(turn_angle_deg=turn_deg))
            start = np.array([0.0, 1.0, 5.5])
            sim.reset(np.tile([[2.0, 5.0]], (3, 1)), start)
            seen = []
            for _ in range(n):
                sim.step(np.full(3, action))
                assert ((sim.headings >= 0) & (sim.headings < 2 * np.pi)).all()
                seen.append(sim.headings.copy())
            diff = np.abs((sim.headings - start + np.pi) % (2 * np.pi) - np.pi)
            assert diff.max() < 1e-9
            # Each single turn changed the heading by exactly the turn angle in the right sense.
            first = (seen[0] - start) % (2 * np.pi)
            expect = math.radians(turn_deg) if action == GridAction.TURN_RIGHT else 2 * np.pi - math.radians(turn_deg)
            np.testing.assert_allclose(first, expect, atol=1e-12)
            np.testing.assert_array_equal(sim.positions, np.tile([[2.0, 5.0]], (3, 1)))


def test_forward_in_free_space_moves_exactly_one_step_along_the_heading() -> None:
    scene = two_room_scene()
    headings = np.array([0.0, np.pi / 2, np.pi, 3 * np.pi / 2, 0.3, 2.0, 4.0, 5.9])
    sim = GridSim(scene, len(headings), GridSimConfig(forward_step=0.25))
    start = np.tile([[7.5, 1.5]], (len(headings), 1))  # room 1, south half: open floor
    sim.reset(start, headings)
    result = sim.step(np.full(len(headings), GridAction.FORWARD))
    assert not result.collided.any()
    np.testing.assert_allclose(result.moved, 0.25, atol=1e-12)
    expect = start + 0.25 * np.stack([np.sin(headings), np.cos(headings)], axis=1)
    np.testing.assert_allclose(sim.positions, expect, atol=1e-12)
    # Heading 0 is north (+y), pi/2 east (+x).
    np.testing.assert_allclose(sim.positions[0], [7.5, 1.75], atol=1e-12)
    np.testing.assert_allclose(sim.positions[1], [7.75, 1.5], atol=1e-12)


def north_limit(scene: Scene, radius: float, col: int) -> float:
    """Largest y (metres) an agent may reach in column ``col`` of room 0 going north."""
    mask = traversable_mask(scene, radius)
    rows = np.flatnonzero(mask[:, col])
    return (rows.max() + 1) * scene.resolution


def test_slide_versus_stop_at_a_wall() -> None:
    scene = two_room_scene()
    radius = 0.18
    x0 = 2.5
    limit = north_limit(scene, radius, int(x0 / RES))
    start = [[x0, limit - 0.1]]  # 0.1 m short of where the north wall stops the disc
    heading = math.radians(30.0)  # mostly north, into the wall

    stop = GridSim(scene, 1, GridSimConfig(collision="stop", agent_radius=radius))
    stop.reset(start, [heading])
    r = stop.step(np.array([GridAction.FORWARD]))
    assert r.collided[0] and stop.collided[0]
    assert r.moved[0] == 0.0
    np.testing.assert_array_equal(stop.positions[0], start[0])

    slide = GridSim(scene, 1, GridSimConfig(collision="slide", agent_radius=radius))
    slide.reset(start, [heading])
    r = slide.step(np.array([GridAction.FORWARD]))
    assert r.collided[0]
    x, y = slide.positions[0]
    assert limit - 1e-3 < y < limit  # went up to the wall, not into it
    # All of the eastward component, plus whatever of the northward part was left, went east.
    assert x > x0 + 0.25 * math.sin(heading) - 1e-9
    assert 0.1 < r.moved[0] < 0.25
    np.testing.assert_allclose(slide.path_length[0], r.moved[0])

    # Head-on into the wall: slide only advances up to it; a second step does not move.
    slide.reset(start, [0.0])
    r1 = slide.step(np.array([GridAction.FORWARD]))
    assert r1.collided[0] and 0.099 < r1.moved[0] <= 0.1
    r2 = slide.step(np.array([GridAction.FORWARD]))
    assert r2.collided[0] and r2.moved[0] == 0.0
    assert slide.positions[0, 0] == x0


def test_pitch_is_clipped() -> None:
    scene = two_room_scene()
    sim = GridSim(scene, 1, GridSimConfig(pitch_step_deg=30.0, max_pitch_deg=60.0))
    sim.reset([[2.0, 5.0]], [0.0])
    for _ in range(5):
        sim.step(np.array([GridAction.LOOK_UP]))
    assert sim.pitches[0] == pytest.approx(math.radians(60.0))
    sim.step(np.array([GridAction.LOOK_DOWN]))
    assert sim.pitches[0] == pytest.approx(math.radians(30.0))
    for _ in range(10):
        sim.step(np.array([GridAction.LOOK_DOWN]))
    assert sim.pitches[0] == pytest.approx(-math.radians(60.0))
    with pytest.raises(ValueError, match="agent 0: pitch"):
        sim.reset([[2.0, 5.0]], [0.0], pitches=[math.radians(80.0)])


def run_noisy(seed: int, steps: int = 60) -> tuple[np.ndarray, np.ndarray]:
    scene = two_room_scene()
    cfg = GridSimConfig(forward_noise_std=0.05, turn_noise_std_deg=3.0, seed=seed)
    b = 8
    sim = GridSim(scene, b, cfg)
    rng = np.random.default_rng(123)  # same start and actions for every seed
    sim.reset(random_free_positions(scene, cfg.agent_radius, b, rng), rng.uniform(0, 2 * np.pi, b))
    for actions in random_actions(rng, steps, b):
        sim.step(actions)
    return sim.positions.copy(), sim.headings.copy()


def test_actuation_noise_is_seeded() -> None:
    p1, h1 = run_noisy(seed=7)
    p2, h2 = run_noisy(seed=7)
    p3, h3 = run_noisy(seed=8)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(h1, h2)
    assert np.abs(p1 - p3).max() > 1e-3
    assert np.abs(h1 - h3).max() > 1e-3


def test_noise_changes_the_step_length_and_turn() -> None:
    scene = two_room_scene()
    sim = GridSim(scene, 50, GridSimConfig(forward_noise_std=0.05, turn_noise_std_deg=3.0, seed=3))
    sim.reset(np.tile([[7.5, 1.5]], (50, 1)), np.zeros(50))
    moved = sim.step(np.full(50, GridAction.FORWARD)).moved
    assert moved.std() > 0.02 and abs(moved.mean() - 0.25) < 0.03
    sim.step(np.full(50, GridAction.TURN_RIGHT))
    assert np.degrees(sim.headings).std() > 1.0


def test_batch_equals_single_runs() -> None:
    scene = two_room_scene()
    rng = np.random.default_rng(5)
    b = 6
    starts = random_free_positions(scene, 0.18, b, rng)
    heads = rng.uniform(0, 2 * np.pi, b)
    actions = random_actions(rng, 150, b)
    batch = GridSim(scene, b)
    batch.reset(starts, heads)
    for a in actions:
        batch.step(a)
    for i in range(b):
        one = GridSim(scene, 1)
        one.reset(starts[i : i + 1], heads[i : i + 1])
        for a in actions[:, i]:
            one.step(np.array([a]))
        np.testing.assert_array_equal(one.positions[0], batch.positions[i])
        np.testing.assert_array_equal(one.headings[0], batch.headings[i])
        np.testing.assert_array_equal(one.pitches[0], batch.pitches[i])
        np.testing.assert_array_equal(one.path_length[0], batch.path_length[i])


def test_invalid_actions_raise_naming_agent_and_action() -> None:
    scene = two_room_scene()
    sim = GridSim(scene, 3)
    sim.reset(np.tile([[2.0, 5.0]], (3, 1)), np.zeros(3))
    with pytest.raises(ValueError, match=r"agent 2: action 6"):
        sim.step(np.array([1, 1, 6]))
    with pytest.raises(ValueError, match=r"agent 1: action -1"):
        sim.step(np.array([1, -1, 0]))
    with pytest.raises(ValueError, match="dtype"):
        sim.step(np.array([1.0, 2.5, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.array([1, 1]))
    np.testing.assert_array_equal(sim.positions, np.tile([[2.0, 5.0]], (3, 1)))  # nothing moved
    with pytest.raises(OptionError, match="collision"):
        GridSim(scene, 1, GridSimConfig(collision="bounce"))  # type: ignore[arg-type]


def test_reset_rejects_untraversable_positions_naming_the_agent() -> None:
    scene = two_room_scene()
    sim = GridSim(scene, 3)
    with pytest.raises(ValueError, match=r"agent 1: position \(5\.000, 3\.000\) is not traversable"):
        sim.reset([[2.0, 5.0], [5.0, 3.0], [7.0, 2.0]], np.zeros(3))
    with pytest.raises(ValueError, match=r"agent 2: position"):
        sim.reset([[2.0, 0.1]], [0.0], agents=[2])
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.zeros(3, dtype=int))


def test_path_length_adds_up_and_stop_freezes_the_agent() -> None:
    scene = two_room_scene()
    rng = np.random.default_rng(9)
    b = 16
    sim = GridSim(scene, b)
    sim.reset(random_free_positions(scene, 0.18, b, rng), rng.uniform(0, 2 * np.pi, b))
    total = np.zeros(b)
    for a in random_actions(rng, 100, b):
        before = sim.positions.copy()
        r = sim.step(a)
        assert isinstance(r, StepResult)
        total += r.moved
        # Moved is at least the straight-line displacement (equal without a slide).
        assert (r.moved >= np.linalg.norm(sim.positions - before, axis=1) - 1e-9).all()
        np.testing.assert_allclose(r.moved[~r.collided & (a == GridAction.FORWARD)], 0.25)
        assert (r.moved[a != GridAction.FORWARD] == 0).all()
    np.testing.assert_allclose(sim.path_length, total)

    # STOP: agent 0 stops, later actions are no-ops for it until it is reset.
    a = np.full(b, GridAction.TURN_RIGHT)
    a[0] = GridAction.STOP
    r = sim.step(a)
    assert r.stopped[0] and not r.stopped[1:].any()
    pose = (sim.positions[0].copy(), sim.headings[0], sim.pitches[0], sim.path_length[0])
    for action in (GridAction.FORWARD, GridAction.TURN_LEFT, GridAction.LOOK_UP):
        r = sim.step(np.full(b, action))
        assert r.stopped[0] and r.moved[0] == 0.0
    np.testing.assert_array_equal(sim.positions[0], pose[0])
    assert (sim.headings[0], sim.pitches[0], sim.path_length[0]) == pose[1:]
    sim.reset([[7.5, 1.5]], [0.0], agents=[0])
    assert not sim.stopped[0] and sim.path_length[0] == 0.0
    assert sim.step(np.full(b, GridAction.FORWARD)).moved[0] == pytest.approx(0.25)


def test_is_traversable_matches_the_mask_and_rejects_outside_points() -> None:
    scene = two_room_scene()
    sim = GridSim(scene, 1)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1, -1], [11, 7], size=(2000, 2))
    np.testing.assert_array_equal(sim.is_traversable(pts), independent_traversable(scene, 0.18, pts))
    assert not sim.is_traversable(np.array([[np.nan, 1.0], [-0.01, 3.0], [10.0, 3.0]])).any()
    assert sim.is_traversable(np.array([[[2.0, 5.0]]])).shape == (1, 1)


def test_random_walks_on_a_generated_house_stay_on_traversable_cells() -> None:
    house = pytest.importorskip("lingonav.world.house")
    scene = house.generate_house(3)
    cfg = GridSimConfig(collision="stop", turn_angle_deg=30.0)
    rng = np.random.default_rng(11)
    b = 32
    sim = GridSim(scene, b, cfg)
    sim.reset(random_free_positions(scene, cfg.agent_radius, b, rng), rng.uniform(0, 2 * np.pi, b))
    t = np.linspace(0.0, 1.0, 41)[None, :, None]
    for actions in random_actions(rng, 200, b):
        before = sim.positions.copy()
        sim.step(actions)
        seg = before[:, None, :] + t * (sim.positions - before)[:, None, :]
        assert independent_traversable(scene, cfg.agent_radius, seg).all()
    assert sim.path_length.sum() > 0

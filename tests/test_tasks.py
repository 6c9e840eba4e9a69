"""Tasks, episodes, experts: the task layer on generated houses."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from lingonav.agents.baselines import ExpertAgent
from lingonav.datasets.episodes import read_episodes, read_episodes_counted, write_episodes
from lingonav.errors import FormatError
from lingonav.evaluation.runner import evaluate
from lingonav.tasks.episode import PointNavEpisode, RoomNavEpisode
from lingonav.tasks.pointnav import PointNavConfig, pointgoal_polar, sample_pointnav_episodes
from lingonav.tasks.roomnav import assign_difficulty, sample_roomnav_episodes
from lingonav.tasks.vln import sample_objectnav_episodes, sample_vln_episodes
from lingonav.world.geodesic import distance_field
from lingonav.world.house import generate_house
from lingonav.world.visibility import object_visibility


@pytest.fixture(scope="module")
def houses():
    return {s.id: s for s in (generate_house(seed, rooms=(5, 9)) for seed in range(100, 106))}


def test_pointnav_episodes_follow_habitat_rules(houses):
    cfg = PointNavConfig()
    for scene in houses.values():
        eps = sample_pointnav_episodes(scene, 5, seed=1, config=cfg)
        for e in eps:
            assert cfg.min_geodesic <= e.geodesic_distance <= cfg.max_geodesic
            assert e.geodesic_distance > cfg.min_geo_euclid_ratio * e.euclidean_distance
            f = distance_field(scene, e.goal_position, cfg.agent_radius)
            assert float(f.at(*e.start_position)) == pytest.approx(e.geodesic_distance)
        again = sample_pointnav_episodes(scene, 5, seed=1, config=cfg)
        assert [x.to_dict() for x in eps] == [x.to_dict() for x in again]
        assert [x.to_dict() for x in eps] != [x.to_dict() for x in sample_pointnav_episodes(scene, 5, seed=2, config=cfg)]


def test_pointgoal_polar_is_relative_to_the_agent():
    # Agent at origin facing north (+y); goal 2 m east: distance 2, bearing +90 degrees (right).
    rp = pointgoal_polar(np.array([[0.0, 0.0]]), np.array([0.0]), np.array([[2.0, 0.0]]))
    assert rp[0, 0] == pytest.approx(2.0) and rp[0, 1] == pytest.approx(np.pi / 2)
    # Facing east, the same goal is straight ahead.
    rp = pointgoal_polar(np.array([[0.0, 0.0]]), np.array([np.pi / 2]), np.array([[2.0, 0.0]]))
    assert rp[0, 1] == pytest.approx(0.0, abs=1e-12)


def test_roomnav_episodes_target_every_room_of_the_type(houses):
    all_eps = []
    for scene in houses.values():
        eps = sample_roomnav_episodes(scene, 6, seed=3)
        for e in eps:
            assert scene.room(e.start_room).type != e.target_room_type
            assert e.target_rooms == sorted(r.id for r in scene.rooms if r.type == e.target_room_type)
            assert e.geodesic_distance > 0 and e.rooms_passed >= 0
            assert e.instruction == f"go to the {e.target_room_type}"
        all_eps += eps
    lo, hi = assign_difficulty(all_eps)
    levels = [e.difficulty for e in all_eps]
    assert set(levels) == {"easy", "medium", "hard"}
    for e in all_eps:
        assert (e.difficulty == "easy") == (e.geodesic_distance <= lo)
        assert (e.difficulty == "hard") == (e.geodesic_distance > hi)
    # A house with several bedrooms keeps them all as targets of "go to the bedroom".
    multi = next(s for s in houses.values() if len(s.rooms_of_type("bedroom")) > 1)
    bedroom_eps = [e for e in sample_roomnav_episodes(multi, 40, seed=4) if e.target_room_type == "bedroom"]
    assert bedroom_eps and all(len(e.target_rooms) == len(multi.rooms_of_type("bedroom")) for e in bedroom_eps)


def test_graph_episodes_and_instructions(houses):
    for scene in houses.values():
        g = scene.navgraph
        for e in sample_vln_episodes(scene, 4, seed=5):
            assert e.path[0] == e.start_node and len(e.path) >= 4
            assert e.distance == pytest.approx(g.distance(e.start_node, e.goal_node))
            goal_room = scene.room(int(g.node_rooms[g.index(e.goal_node)]))
            assert e.instruction.endswith(".") and e.instruction[0].isupper()
            assert len(e.instruction.split()) >= 4, e.instruction
            del goal_room
        visible, dist = object_visibility(scene)
        for e in sample_objectnav_episodes(scene, 4, seed=6):
            k = next(i for i, o in enumerate(scene.objects) if o.id == e.target_object)
            for n in e.goal_nodes:
                assert visible[g.index(n), k] and dist[g.index(n), k] <= 3.0
            assert e.path[-1] in e.goal_nodes
            assert g.node_rooms[g.index(e.start_node)] != e.target_room


@pytest.mark.parametrize("task", ["pointnav", "roomnav"])
def test_grid_expert_reaches_the_goal(houses, task):
    from lingonav.datasets.generate import sample_episodes

    eps = []
    for scene in houses.values():
        eps += sample_episodes(task, scene, 12, seed=11, split="val_unseen")
    res = evaluate(ExpertAgent(), task, eps, houses, batch_size=24)
    sr = np.mean([r["metrics"]["success"] for r in res.results])
    spl = np.mean([r["metrics"]["spl"] for r in res.results])
    assert len(res.results) == len(eps)
    assert sr >= 0.99, sr
    assert spl >= 0.95, spl


@pytest.mark.parametrize("task", ["vln", "objectnav"])
def test_graph_expert_is_perfect(houses, task):
    from lingonav.datasets.generate import sample_episodes

    eps = []
    for scene in houses.values():
        eps += sample_episodes(task, scene, 5, seed=12, split="val_unseen")
    res = evaluate(ExpertAgent(), task, eps, houses, batch_size=8)
    assert all(r["metrics"]["success"] == 1.0 for r in res.results)
    assert all(r["metrics"]["spl"] == pytest.approx(1.0) for r in res.results)


@pytest.mark.parametrize("suffix", [".json", ".json.gz", ".jsonl", ".jsonl.gz"])
def test_episode_files_round_trip(tmp_path, houses, suffix):
    scene = next(iter(houses.values()))
    eps = sample_pointnav_episodes(scene, 3, seed=0) + sample_roomnav_episodes(scene, 3, seed=0)
    eps += sample_objectnav_episodes(scene, 2, seed=0)
    p = write_episodes(tmp_path / f"eps{suffix}", eps)
    back = read_episodes(p)
    assert [e.to_dict() for e in back] == [e.to_dict() for e in eps]
    assert type(back[0]) is PointNavEpisode and type(back[3]) is RoomNavEpisode
    assert p.read_bytes() == write_episodes(tmp_path / f"again{suffix}", eps).read_bytes()


def test_bad_episode_files_name_the_record_and_field(tmp_path, houses):
    scene = next(iter(houses.values()))
    good = [e.to_dict() for e in sample_pointnav_episodes(scene, 3, seed=0)]
    bad = [dict(good[0]), dict(good[1]), dict(good[2])]
    del bad[1]["scene_id"]
    p = tmp_path / "bad.jsonl"
    p.write_text("".join(json.dumps(d) + "\n" for d in bad))
    with pytest.raises(FormatError) as e:
        read_episodes(p)
    assert "bad.jsonl" in str(e.value) and "record 1" in str(e.value) and "scene_id" in str(e.value)
    eps, skipped = read_episodes_counted(p, skip_bad=True)
    assert len(eps) == 2 and skipped == 1
    bad[1] = dict(good[1], start_position=[1.0])
    p.write_text("".join(json.dumps(d) + "\n" for d in bad))
    with pytest.raises(FormatError, match="start_position"):
        read_episodes(p)
    q = tmp_path / "trunc.json.gz"
    q.write_bytes(gzip.compress(json.dumps({"episodes": good}).encode())[:-20])
    with pytest.raises(FormatError, match="trunc.json.gz"):
        read_episodes(q)
    r = tmp_path / "task.json"
    r.write_text(json.dumps([dict(good[0], task="teleport")]))
    with pytest.raises(FormatError, match="unknown task 'teleport'"):
        read_episodes(r)


# --- pointgoal conventions: lingonav's vs habitat-lab's --------------------------------------
# An independent reimplementation of habitat-lab's sensors (habitat/tasks/nav/nav.py), with
# quaternions (w, x, y, z) by hand. lingonav (x east, y north, heading h clockwise from north)
# maps to habitat as X = x, Y = 0 (up), Z = -y, and a yaw of -h about +Y (forward is -Z).
def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])  # fmt: skip


def _qinv(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _rotate(q, v):  # habitat.utils.geometry_utils.quaternion_rotate_vector
    return _qmul(_qmul(q, np.array([0.0, *v])), _qinv(q))[1:]


def _habitat_rotation(h):
    yaw = -h
    return np.array([np.cos(yaw / 2), 0.0, np.sin(yaw / 2), 0.0])


def _habitat_xyz(p):
    return np.array([p[0], 0.0, -p[1]])


def _habitat_pointgoal(pos, h, goal):
    """PointGoalSensor._compute_pointgoal, goal_format POLAR, dimensionality 2."""
    v = _rotate(_qinv(_habitat_rotation(h)), _habitat_xyz(goal) - _habitat_xyz(pos))
    x, y = -v[2], v[0]  # cartesian_to_polar(-direction_vector_agent[2], direction_vector_agent[0])
    rho, phi = np.sqrt(x**2 + y**2), np.arctan2(y, x)
    return np.array([rho, -phi])


def _habitat_gps(pos, start, h0):
    """EpisodicGPSSensor, dimensionality 2."""
    v = _rotate(_qinv(_habitat_rotation(h0)), _habitat_xyz(pos) - _habitat_xyz(start))
    return np.array([-v[2], v[0]])


def _habitat_compass(h, h0):
    """EpisodicCompassSensor: _quat_to_xy_heading(rotation_world_agent.inverse() * rotation_world_start)."""
    q = _qmul(_qinv(_habitat_rotation(h)), _habitat_rotation(h0))
    hv = _rotate(q, np.array([0.0, 0.0, -1.0]))
    return np.arctan2(hv[0], -hv[2])  # cartesian_to_polar(-heading_vector[2], heading_vector[0])[1]


def test_pointgoal_conventions_hand_computed():
    at, north, east = np.array([[1.0, 1.0]]), np.array([0.0]), np.array([np.pi / 2])
    # Facing north, goal 2 m west = to the agent's left: habitat +90 degrees, lingonav -90 degrees.
    west = np.array([[-1.0, 1.0]])
    np.testing.assert_allclose(pointgoal_polar(at, north, west, "habitat"), [[2.0, np.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(pointgoal_polar(at, north, west, "lingonav"), [[2.0, -np.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(pointgoal_polar(at, north, west), [[2.0, -np.pi / 2]], atol=1e-12)  # the default
    # Facing east, a goal 2 m north is to the left as well; ahead-left at 45 degrees.
    np.testing.assert_allclose(pointgoal_polar(at, east, [[1.0, 3.0]], "habitat"), [[2.0, np.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(pointgoal_polar(at, north, [[0.0, 2.0]], "habitat"), [[np.sqrt(2), np.pi / 4]], atol=1e-12)
    np.testing.assert_allclose(pointgoal_polar(at, north, [[0.0, 2.0]], "lingonav"), [[np.sqrt(2), -np.pi / 4]], atol=1e-12)
    # Straight ahead is 0 in both; on the goal the bearing is 0.
    assert pointgoal_polar(at, east, [[4.0, 1.0]], "habitat")[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert pointgoal_polar(at, east, at, "habitat")[0].tolist() == [0.0, 0.0]
    from lingonav.errors import OptionError

    with pytest.raises(OptionError, match="pointgoal_convention"):
        pointgoal_polar(at, north, west, "clockwise")  # type: ignore[arg-type]
    with pytest.raises(OptionError, match="pointgoal_convention"):
        PointNavConfig(pointgoal_convention="ccw")  # type: ignore[arg-type]


def test_pointgoal_habitat_convention_matches_habitat_lab_formula():
    rng = np.random.default_rng(5)
    pos = rng.uniform(-10, 10, (200, 2))
    goals = rng.uniform(-10, 10, (200, 2))
    hd = rng.uniform(-2 * np.pi, 2 * np.pi, 200)
    got = pointgoal_polar(pos, hd, goals, "habitat")
    want = np.array([_habitat_pointgoal(p, h, g) for p, h, g in zip(pos, hd, goals)])
    np.testing.assert_allclose(got, want, atol=1e-9)
    lingo = pointgoal_polar(pos, hd, goals, "lingonav")
    np.testing.assert_allclose(lingo[:, 1], -want[:, 1], atol=1e-9)  # only the sign differs (none is exactly behind)


def test_vector_sensors_habitat_convention_match_habitat_lab():
    from lingonav.sim.sensors import SensorSuite, observe, vector_sensor

    rng = np.random.default_rng(9)
    n = 50
    pos, start, goals = rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2))
    hd, h0 = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    suite = SensorSuite((vector_sensor("gps", "gps"), vector_sensor("compass", "compass"), vector_sensor("pointgoal", "pointgoal")))
    kw = dict(start_positions=start, start_headings=h0, goals=goals)
    hab = observe(None, pos, hd, None, suite, convention="habitat", **kw)
    np.testing.assert_allclose(hab["gps"], [_habitat_gps(p, s, a) for p, s, a in zip(pos, start, h0)], atol=1e-5)
    np.testing.assert_allclose(hab["compass"][:, 0], [_habitat_compass(h, a) for h, a in zip(hd, h0)], atol=1e-5)
    np.testing.assert_allclose(hab["pointgoal"], [_habitat_pointgoal(p, h, g) for p, h, g in zip(pos, hd, goals)], atol=1e-5)
    own = observe(None, pos, hd, None, suite, **kw)  # lingonav's: (right, ahead), clockwise
    np.testing.assert_allclose(own["gps"], hab["gps"][:, ::-1], atol=1e-5)
    np.testing.assert_allclose(np.cos(own["compass"]), np.cos(hab["compass"]), atol=1e-5)
    np.testing.assert_allclose(np.sin(own["compass"]), -np.sin(hab["compass"]), atol=1e-5)
    np.testing.assert_allclose(own["pointgoal"], pointgoal_polar(pos, hd, goals), atol=1e-5)


def test_env_pointgoal_convention_habitat_matches_habitat_lab():
    from lingonav.envs.nav_env import NavEnv, NavVectorEnv

    kw = dict(sensors=(), houses=1, episodes_per_house=3, seed=3)
    hab, own = NavEnv("pointnav", pointgoal_convention="habitat", **kw), NavEnv("pointnav", **kw)
    oh, _ = hab.reset(seed=0)
    ol, _ = own.reset(seed=0)
    for action in (None, 2, 1, 1, 3, 3, 3, 1, 2):  # turns and moves: the bearing changes sign along the way
        if action is not None:
            oh, *_ = hab.step(action)
            ol, *_ = own.step(action)
        pos, hd, _ = hab.batch.poses()
        want = _habitat_pointgoal(pos[0], hd[0], hab.batch.goals[0])
        np.testing.assert_allclose(oh["pointgoal"], want, atol=1e-5)
        np.testing.assert_allclose(ol["pointgoal"], [want[0], -want[1]], atol=1e-5)  # default: lingonav, opposite sign
        assert hab.observation_space.contains(oh)
    vec = NavVectorEnv("pointnav", num_envs=2, pointgoal_convention="habitat", **kw)
    ov, _ = vec.reset(seed=0)
    pos, hd, _ = vec.batch.poses()
    np.testing.assert_allclose(ov["pointgoal"], [_habitat_pointgoal(p, h, g) for p, h, g in zip(pos, hd, vec.batch.goals)], atol=1e-5)

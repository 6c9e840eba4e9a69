"""Tests of GraphSim on real Matterport3D connectivity graphs and a hand-built street grid."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lingonav.datasets.formats.mp3d import load_connectivity
from lingonav.sim.graph_sim import Candidate, GraphSim, graph_tables
from lingonav.world.navgraph import NavGraph
from shared_data import MP3D

DATA = MP3D
CONNECTIVITY = DATA / "connectivity"
SCANS = ["17DRP5sb8fy", "1LXtFkjw3qL", "2azQ1b91cZZ", "5q7pvUzZiYa", "yqstnuAEVhm"]

pytestmark = pytest.mark.skipif(not CONNECTIVITY.is_dir(), reason="shared MP3D test data not available")


@pytest.fixture(scope="module")
def graphs() -> dict[str, NavGraph]:
    return {s: load_connectivity(CONNECTIVITY / f"{s}_connectivity.json") for s in SCANS}


def wrap(angle: float) -> float:
    """Wrap to (-pi, pi], written independently of the module's helper."""
    a = math.fmod(angle + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def test_candidates_are_the_graph_neighbours_with_independent_geometry(graphs: dict[str, NavGraph]) -> None:
    rng = np.random.default_rng(0)
    for g in graphs.values():
        n = len(g)
        sim = GraphSim(g, n)
        headings = rng.uniform(0, 2 * np.pi, n)
        sim.reset(g.node_ids, headings)  # every node, by id
        for agent in range(n):
            cands = sim.candidates(agent)
            assert all(isinstance(c, Candidate) for c in cands)
            assert sorted(c.node_id for c in cands) == sorted(g.neighbors(g.node_ids[agent]))
            p = g.positions[agent]
            for c in cands:
                q = g.positions[g.index(c.node_id)]
                dx, dy, dz = q - p
                assert c.index == g.index(c.node_id)
                # Equal as angles (directly behind is reported as +pi, never as -pi).
                assert abs(wrap(c.rel_heading - (math.atan2(dx, dy) - headings[agent]))) < 1e-9
                assert -math.pi < c.rel_heading <= math.pi
                assert c.heading == pytest.approx(math.atan2(dx, dy) % (2 * math.pi), abs=1e-9)
                assert c.distance == pytest.approx(math.sqrt(dx * dx + dy * dy + dz * dz), rel=1e-12)
                assert c.rel_elevation == pytest.approx(math.atan2(dz, math.hypot(dx, dy)), abs=1e-12)
            keys = [(c.rel_heading, c.node_id) for c in cands]
            assert keys == sorted(keys)  # documented order: rel heading, then node id


def test_candidate_arrays_match_candidates(graphs: dict[str, NavGraph]) -> None:
    rng = np.random.default_rng(1)
    g = graphs["2azQ1b91cZZ"]
    b = 40
    sim = GraphSim(g, b)
    sim.reset(rng.integers(0, len(g), b), rng.uniform(-10, 10, b))
    idx, rel, dist, mask = sim.candidate_arrays()
    k = max(len(g.neighbor_indices(i)) for i in range(len(g)))
    assert idx.shape == rel.shape == dist.shape == mask.shape == (b, k)
    for agent in range(b):
        cands = sim.candidates(agent)
        m = len(cands)
        assert mask[agent].sum() == m and mask[agent, :m].all()
        np.testing.assert_array_equal(idx[agent, :m], [c.index for c in cands])
        np.testing.assert_array_equal(rel[agent, :m], [c.rel_heading for c in cands])
        np.testing.assert_array_equal(dist[agent, :m], [c.distance for c in cands])
        assert (idx[agent, m:] == -1).all()
    np.testing.assert_array_equal(sim.num_candidates, mask.sum(axis=1))


def follow(sim: GraphSim, paths: list[list[int]]) -> None:
    """Walk each agent along its path of node indices by candidate index, then STOP."""
    longest = max(len(p) for p in paths)
    for t in range(1, longest + 1):
        idx, _, _, _ = sim.candidate_arrays()
        actions = np.full(sim.num_agents, GraphSim.STOP)
        for agent, path in enumerate(paths):
            if t < len(path):
                (hit,) = np.flatnonzero(idx[agent] == path[t])
                actions[agent] = hit
        sim.step(actions)


def test_following_shortest_paths_reaches_the_goal_with_the_geodesic_length(graphs: dict[str, NavGraph]) -> None:
    rng = np.random.default_rng(2)
    for g in graphs.values():
        b = 32
        starts = rng.integers(0, len(g), b)
        goals = rng.integers(0, len(g), b)
        reachable = np.isfinite(g.distances[starts, goals])
        starts, goals = starts[reachable], goals[reachable]
        sim = GraphSim(g, len(starts))
        sim.reset(starts, rng.uniform(0, 2 * np.pi, len(starts)))
        paths = [g.shortest_path_indices(int(s), int(e)) for s, e in zip(starts, goals)]
        follow(sim, paths)
        np.testing.assert_array_equal(sim.nodes, goals)
        np.testing.assert_allclose(sim.path_length, g.distances[starts, goals], rtol=1e-12, atol=1e-12)
        assert sim.done.all() and (sim.outcome == GraphSim.STOPPED).all()
        np.testing.assert_array_equal(sim.steps, [len(p) for p in paths])  # moves + the STOP
        # R2R semantics: after a move the agent faces the direction it travelled, so the
        # viewpoint it came from is directly behind: the last candidate, at +pi.
        for agent, path in enumerate(paths):
            if len(path) > 1:
                dx, dy, _ = g.positions[path[-1]] - g.positions[path[-2]]
                assert sim.headings[agent] == pytest.approx(math.atan2(dx, dy) % (2 * math.pi), abs=1e-12)
                last = sim.candidates(agent)[-1]
                assert last.index == path[-2] and last.rel_heading == math.pi


def test_r2r_paths_have_their_recorded_length() -> None:
    paths = json.loads((DATA / "sample_room_paths.json").read_text())
    chosen = [p for p in paths.values() if p["scan"] in SCANS][:40]
    assert chosen
    for p in chosen:
        g = load_connectivity(CONNECTIVITY / f"{p['scan']}_connectivity.json")
        sim = GraphSim(g, 1)
        sim.reset([p["path"][0]])
        follow(sim, [[g.index(v) for v in p["path"]]])
        assert sim.node_ids == [p["path"][-1]]
        assert sim.path_length[0] == pytest.approx(p["distance"], rel=1e-9)


def test_batch_equals_single_runs(graphs: dict[str, NavGraph]) -> None:
    g = graphs["5q7pvUzZiYa"]
    rng = np.random.default_rng(3)
    b, steps = 12, 40
    starts = rng.integers(0, len(g), b)
    heads = rng.uniform(0, 2 * np.pi, b)
    draws = rng.integers(0, 1 << 30, (steps, b))
    batch = GraphSim(g, b)
    batch.reset(starts, heads)
    for t in range(steps):
        a = draws[t] % batch.num_candidates
        a[draws[t] % 17 == 0] = GraphSim.STOP  # some agents stop early
        batch.step(a)
    for i in range(b):
        one = GraphSim(g, 1)
        one.reset(starts[i : i + 1], heads[i : i + 1])
        for t in range(steps):
            a = draws[t, i : i + 1] % one.num_candidates
            if draws[t, i] % 17 == 0:
                a[:] = GraphSim.STOP
            one.step(a)
        assert one.nodes[0] == batch.nodes[i]
        assert one.headings[0] == batch.headings[i]
        assert one.path_length[0] == batch.path_length[i]
        assert (one.steps[0], one.done[0], one.outcome[0]) == (batch.steps[i], batch.done[i], batch.outcome[i])


def test_invalid_actions_raise_and_change_nothing(graphs: dict[str, NavGraph]) -> None:
    g = graphs["17DRP5sb8fy"]
    sim = GraphSim(g, 3)
    sim.reset(np.array([0, 1, 2]), np.zeros(3))
    deg = sim.num_candidates.copy()
    before = sim.nodes.copy()
    with pytest.raises(ValueError, match=rf"agent 1: candidate k={deg[1]} out of range"):
        sim.step(np.array([0, deg[1], 0]))
    with pytest.raises(ValueError, match="agent 0: candidate k=-3"):
        sim.step(np.array([-3, 0, 0]))
    with pytest.raises(ValueError, match="agent 2: NOT_FOUND.*allow_not_found=True"):
        sim.step(np.array([0, 0, GraphSim.NOT_FOUND]))
    with pytest.raises(ValueError, match="integers"):
        sim.step(np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.array([0, 0]))
    np.testing.assert_array_equal(sim.nodes, before)
    assert (sim.steps == 0).all() and not sim.done.any()
    with pytest.raises(KeyError, match="agent 1: viewpoint 'nope' is not in 17DRP5sb8fy"):
        sim.reset([g.node_ids[0], "nope", g.node_ids[2]])
    with pytest.raises(ValueError, match="node index 999"):
        sim.reset(np.array([0, 999, 1]))


def test_not_found_when_allowed_ends_the_episode(graphs: dict[str, NavGraph]) -> None:
    g = graphs["17DRP5sb8fy"]
    sim = GraphSim(g, 3, allow_not_found=True)
    sim.reset(np.array([0, 1, 2]))
    sim.step(np.array([GraphSim.NOT_FOUND, GraphSim.STOP, 0]))
    np.testing.assert_array_equal(sim.outcome, [GraphSim.FOUND_NOTHING, GraphSim.STOPPED, GraphSim.RUNNING])
    np.testing.assert_array_equal(sim.done, [True, True, False])
    moved_to = sim.nodes[2]
    # Actions of finished agents are ignored, even ones that would be invalid.
    sim.step(np.array([99, 0, GraphSim.NOT_FOUND]))
    assert sim.nodes[0] == 0 and sim.nodes[1] == 1 and sim.nodes[2] == moved_to
    np.testing.assert_array_equal(sim.steps, [1, 1, 2])
    np.testing.assert_array_equal(sim.outcome, [2, 1, 2])
    sim.reset(np.array([5]), agents=[0])
    assert not sim.done[0] and sim.outcome[0] == GraphSim.RUNNING and sim.steps[0] == 0


def test_tables_are_cached_per_graph(graphs: dict[str, NavGraph]) -> None:
    g = graphs["17DRP5sb8fy"]
    assert graph_tables(g) is graph_tables(g)
    assert GraphSim(g, 2).tables is GraphSim(g, 5).tables


# --- heading mode on a street-like grid ----------------------------------------------------
def street_grid(n: int = 3, spacing: float = 20.0) -> NavGraph:
    """An n x n grid of intersections ``spacing`` metres apart, ids ``"r{row}c{col}"``, rows
    going north; two-way streets between 4-neighbours, plus a dead-end spur."""
    ids, pos, edges = [], [], []
    for r in range(n):
        for c in range(n):
            ids.append(f"r{r}c{c}")
            pos.append([c * spacing, r * spacing, 0.0])
    for r in range(n):
        for c in range(n):
            i = r * n + c
            if c + 1 < n:
                edges.append((i, i + 1))
            if r + 1 < n:
                edges.append((i, i + n))
    # A spur to the south-east of the south-east corner: 135 degrees from north.
    ids.append("spur")
    pos.append([(n - 1) * spacing + 10.0, -10.0, 0.0])
    edges.append((n - 1, len(ids) - 1))
    return NavGraph(ids, np.asarray(pos), edges, symmetric=True)


def test_heading_mode_forward_and_turns() -> None:
    g = street_grid()
    sim = GraphSim(g, 1, action_mode="heading")
    F, L, R, S = GraphSim.H_FORWARD, GraphSim.H_TURN_LEFT, GraphSim.H_TURN_RIGHT, GraphSim.H_STOP

    sim.reset(["r1c1"], np.array([math.radians(20.0)]))  # centre, roughly north
    sim.step(np.array([F]))
    assert sim.node_ids == ["r2c1"] and sim.headings[0] == 0.0  # faces the street's direction
    assert sim.path_length[0] == pytest.approx(20.0)
    sim.step(np.array([F]))  # north edge of the grid: no street ahead
    assert sim.node_ids == ["r2c1"] and sim.forward_blocked[0]
    sim.step(np.array([R]))  # clockwise: next street heading is east
    assert sim.headings[0] == pytest.approx(math.pi / 2) and not sim.forward_blocked[0]
    sim.step(np.array([R]))  # then south
    assert sim.headings[0] == pytest.approx(math.pi)
    sim.step(np.array([R]))  # then west (no street north at the top row)
    assert sim.headings[0] == pytest.approx(3 * math.pi / 2)
    sim.step(np.array([L]))  # counter-clockwise back to south
    assert sim.headings[0] == pytest.approx(math.pi)
    sim.step(np.array([F]))
    assert sim.node_ids == ["r1c1"]

    # Tolerance: 40 degrees off the street moves, 50 degrees off does not (the south-west
    # corner has streets north and east only).
    sim.reset(["r0c0"], np.array([math.radians(-40.0)]))
    sim.step(np.array([F]))
    assert sim.node_ids == ["r1c0"]
    sim.reset(["r0c0"], np.array([math.radians(-50.0)]))
    sim.step(np.array([F]))
    assert sim.node_ids == ["r0c0"] and sim.forward_blocked[0]

    # Snapping from between streets; a dead end turns back the way it came.
    sim.reset(["r0c2"], np.array([math.radians(100.0)]))  # streets: north (0), spur (135), west (270)
    sim.step(np.array([R]))
    assert sim.headings[0] == pytest.approx(math.radians(135.0))
    sim.step(np.array([F]))
    assert sim.node_ids == ["spur"] and sim.path_length[0] == pytest.approx(math.sqrt(200.0))
    sim.step(np.array([L]))  # only one street: turning snaps onto it, pointing back
    assert sim.headings[0] == pytest.approx(math.radians(315.0))
    sim.step(np.array([S]))
    assert sim.done[0] and sim.outcome[0] == GraphSim.STOPPED and sim.steps[0] == 4
    with pytest.raises(ValueError, match="heading-mode action"):
        sim.reset(["r0c0"])
        sim.step(np.array([4]))


def test_heading_mode_batch_equals_single() -> None:
    g = street_grid(5)
    rng = np.random.default_rng(4)
    b, steps = 10, 50
    starts = rng.integers(0, len(g), b)
    heads = rng.uniform(0, 2 * np.pi, b)
    actions = rng.integers(0, 3, (steps, b))  # forward / left / right
    batch = GraphSim(g, b, action_mode="heading")
    batch.reset(starts, heads)
    for a in actions:
        batch.step(a)
    for i in range(b):
        one = GraphSim(g, 1, action_mode="heading")
        one.reset(starts[i : i + 1], heads[i : i + 1])
        for a in actions[:, i]:
            one.step(np.array([a]))
        assert (one.nodes[0], one.headings[0], one.path_length[0]) == (
            batch.nodes[i],
            batch.headings[i],
            batch.path_length[i],
        )


def test_ties_and_directly_behind_candidates_are_ordered_by_node_id() -> None:
    # Around "c" (at the origin): two viewpoints due north (a tie), west, east, and two
    # within 1e-10 rad of due south on either side, whose ids run against their headings.
    ids = ["c", "n_far", "n_near", "west", "east", "s_left", "s_right"]
    pos = np.array(
        [[0, 0, 0], [0, 2, 0], [0, 1, 0], [-1, 0, 0], [1, 0, 0], [-1e-10, -1, 0], [1e-10, -1, 0]], dtype=float
    )
    g = NavGraph(ids, pos, [(0, j) for j in range(1, len(ids))], symmetric=True)
    sim = GraphSim(g, 1)
    sim.reset(["c"], np.array([0.0]))  # facing north
    cands = sim.candidates(0)
    assert [c.node_id for c in cands] == ["west", "n_far", "n_near", "east", "s_left", "s_right"]
    assert [c.rel_heading for c in cands][-2:] == [math.pi, math.pi]
    idx, rel, _, _ = sim.candidate_arrays()
    assert [g.node_ids[i] for i in idx[0, : len(cands)]] == [c.node_id for c in cands]
    sim.step(np.array([4]))
    assert sim.node_ids == ["s_left"]
    # Facing east the order rotates: south pair first (relative heading just above -pi/2).
    sim.reset(["c"], np.array([math.pi / 2]))
    assert [c.node_id for c in sim.candidates(0)] == ["n_far", "n_near", "east", "s_right", "s_left", "west"]
    sim.step(np.array([5]))
    assert sim.node_ids == ["west"]


def test_candidate_arrays_into_buffers_equal_fresh_arrays(graphs: dict[str, NavGraph]) -> None:
    rng = np.random.default_rng(4)
    g = graphs["17DRP5sb8fy"]
    b = 16
    sim = GraphSim(g, b)
    sim.reset(rng.integers(0, len(g), b), rng.uniform(0, 7, b))
    buffers = sim.candidate_buffers()
    typed = tuple(np.empty_like(x, dtype=d) for x, d in zip(buffers, (np.int64, np.float32, np.float32, np.int8)))  # the envs' dtypes
    for _ in range(5):
        fresh = sim.candidate_arrays()
        again = sim.candidate_arrays()
        assert not any(np.shares_memory(x, y) for x, y in zip(fresh, again))  # no out: new arrays every call
        got = sim.candidate_arrays(out=buffers)
        assert all(x is y for x, y in zip(got, buffers))  # written in place and returned
        for x, y in zip(fresh, got):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
        sim.candidate_arrays(out=typed)
        for x, y in zip(fresh, typed):
            np.testing.assert_array_equal(x.astype(y.dtype), y)
        sim.step(rng.integers(0, 1 << 20, b) % sim.num_candidates)
    with pytest.raises(ValueError, match="four arrays of shape"):
        sim.candidate_arrays(out=(buffers[0], buffers[1], buffers[2], np.empty((b, 1), dtype=bool)))


def test_graphsim_bench_quick_writes_its_rows(tmp_path, monkeypatch) -> None:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import graphsim_bench
    finally:
        sys.path.pop(0)
    out = tmp_path / "graphsim_bench.json"
    monkeypatch.setattr(graphsim_bench, "CONNECTIVITY", MP3D / "connectivity")  # where the tests found the data
    graphsim_bench.main(["--quick", "--out", str(out)])
    doc = json.loads(out.read_text())
    assert doc["size"] == "quick" and doc["settings"]["trials"] >= 2
    assert {"load_avg_before", "load_avg_after", "cpu_count", "loaded"} <= set(doc["machine"])
    rows = doc["graphsim"]["rows"]
    assert [r["batch"] for r in rows] == [1, 64, 1024]
    for r in rows:
        assert r["same_end_nodes"] and r["same_observations"]
        for key in ("speedup_vs_table_loop", "step_obs_speedup_vs_table_loop", "speedup_vs_networkx_loop"):
            assert r[key] > 0
        assert set(r["rates"]) == {"graphsim_step", "table_step", "networkx_step", "graphsim_obs", "table_obs"}
        assert all(set(v) == {"best", "median"} for v in r["rates"].values())
    assert [r["batch"] for r in doc["gridsim"]["rows"]] == [1, 64, 1024]


def test_pickled_graphsim_keeps_its_state_rows_bound(graphs: dict[str, NavGraph]) -> None:
    """The state arrays are rows of packed arrays that compiled callers read: a pickled copy
    (or deepcopy) must bind them again, not carry detached copies."""
    import copy
    import pickle

    g = graphs["17DRP5sb8fy"]
    sim = GraphSim(g, 4)
    sim.reset(np.arange(4), np.zeros(4))
    for clone in (pickle.loads(pickle.dumps(sim)), copy.deepcopy(sim)):
        assert np.shares_memory(clone.nodes, clone._ints) and np.shares_memory(clone.done, clone._flags)
        t = clone.tables
        assert np.shares_memory(t.neighbors, t.packed_int) and np.shares_memory(t.distances, t.packed_float)
        a = np.zeros(4, dtype=np.int64)
        clone.step(a)
        sim_copy = copy.deepcopy(sim)
        sim_copy.step(a)
        np.testing.assert_array_equal(clone._ints, sim_copy._ints)
        np.testing.assert_array_equal(clone.nodes, clone._ints[0])

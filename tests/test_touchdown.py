"""Touchdown street graphs: GraphSim's ``touchdown`` heading rule against an independent
re-implementation of Touchdown's ``base_navigator.py`` rules, and manh50-style route files
without ``start_heading``.

The fixture is shaped like the real ``graph/nodes.txt`` / ``graph/links.txt`` of the Touchdown
release (22-character panorama ids, integer yaw and link headings, Manhattan's grid rotated 29
degrees, avenues near 29/209 and streets near 119/299, positions jittered so the link headings
are not the bearings between the positions, some links off by more than 45 degrees, dead ends,
one-way links, a Broadway-like diagonal with a bend sharper than 45 degrees, a link heading
equidistant from two others, and a repeated heading that a later line overrides).
"""

from __future__ import annotations

import json
import math
import random
import string

import numpy as np
import pytest

from lingonav.datasets.formats.touchdown import EARTH_RADIUS_M, load_touchdown_graph, load_touchdown_routes
from lingonav.errors import FormatError
from lingonav.sim.graph_sim import GraphSim

F, L, R = GraphSim.H_FORWARD, GraphSim.H_TURN_LEFT, GraphSim.H_TURN_RIGHT
LAT0, LNG0 = 40.7484, -73.9857


def _panoid(rng: random.Random) -> str:
    return "".join(rng.choice(string.ascii_letters + string.digits + "-_") for _ in range(22))


def _write_fixture(tmp_path, seed: int = 3):
    """Write nodes.txt / links.txt; returns (nodes_path, links_path, facts)."""
    rng = random.Random(seed)
    pos: dict[str, tuple[float, float]] = {}  # metres east, north
    yaw: dict[str, int] = {}
    links: list[tuple[str, int, str]] = []

    def node(x: float, y: float, jitter: float = 3.0) -> str:
        p = _panoid(rng)
        pos[p] = (x + rng.uniform(-jitter, jitter), y + rng.uniform(-jitter, jitter))
        yaw[p] = rng.randrange(360)
        return p

    def heading(a: str, b: str, noise: int = 3) -> int:
        dx, dy = pos[b][0] - pos[a][0], pos[b][1] - pos[a][1]
        return int(round(math.degrees(math.atan2(dx, dy)) + rng.randint(-noise, noise))) % 360

    # A 7 x 5 grid, rotated 29 degrees: avenue steps of 12 m along 29 deg, street steps of 20 m along 119 deg.
    ux = (math.sin(math.radians(29)), math.cos(math.radians(29)))
    uy = (math.sin(math.radians(119)), math.cos(math.radians(119)))
    grid = {(i, j): node(12 * i * ux[0] + 20 * j * uy[0], 12 * i * ux[1] + 20 * j * uy[1]) for i in range(7) for j in range(5)}
    far_off = []
    for (i, j), a in grid.items():
        for di, dj in ((1, 0), (0, 1)):
            b = grid.get((i + di, j + dj))
            if b is None or (i, j, di, dj) in {(2, 1, 1, 0), (4, 3, 0, 1)}:  # two missing segments
                continue
            h_ab, h_ba = heading(a, b), heading(b, a)
            if rng.random() < 0.15:  # a link heading far from the bearing, as on the real graph
                h_ab = (h_ab + rng.choice([-1, 1]) * rng.randint(50, 70)) % 360
                far_off.append((a, b))
            links.append((a, h_ab, b))
            if (i, j, di, dj) not in {(5, 2, 0, 1), (1, 4, 1, 0)}:  # two one-way links
                links.append((b, h_ba, a))
    # A Broadway-like diagonal from grid (6, 4): five nodes along 340 deg, then a bend of 75 deg to 55 deg.
    start = grid[(6, 4)]
    chain = [start]
    x, y = pos[start]
    for k in range(8):
        d = 340 if k < 5 else 55
        x, y = x + 15 * math.sin(math.radians(d)), y + 15 * math.cos(math.radians(d))
        chain.append(node(x, y, 0.3))
    for a, b in zip(chain[:-1], chain[1:]):
        links.append((a, heading(a, b, 1), b))
        links.append((b, heading(b, a, 1), a))
    bend = chain[5]
    # Dead ends: a spur of one node off the grid (a node with one link), and the diagonal's end.
    spur = node(pos[grid[(0, 0)]][0] - 15, pos[grid[(0, 0)]][1])
    links += [(grid[(0, 0)], 270, spur), (spur, 90, grid[(0, 0)])]
    # A tie: arriving at t1 along 100 deg, its links at 120 and 80 are equally close; 120 is listed first.
    g04 = grid[(0, 4)]
    t0 = node(pos[g04][0] - 20, pos[g04][1] + 20)
    t1 = node(pos[t0][0] - 15, pos[t0][1] - 3)
    t2, t3 = node(pos[t1][0] - 15, pos[t1][1] + 5), node(pos[t1][0] - 15, pos[t1][1] - 8)
    links += [(g04, 315, t0), (t0, 135, g04), (t0, 100, t1), (t1, 120, t3), (t1, 80, t2), (t1, 280, t0)]
    links += [(t2, 260, t1), (t2, 90, t1), (t3, 300, t1), (t3, 45, t1)]
    tie = (t0, t1, t3)
    # A repeated heading: a later line with the same start and heading names another panorama.
    rep_node = grid[(1, 1)]
    rep_h = next(h for a, h, b in links if a == rep_node)
    links.append((rep_node, rep_h, grid[(0, 0)]))

    ids = list(pos)
    rng.shuffle(ids)
    lat = {p: LAT0 + math.degrees(pos[p][1] / EARTH_RADIUS_M) for p in ids}
    lng = {p: LNG0 + math.degrees(pos[p][0] / (EARTH_RADIUS_M * math.cos(math.radians(LAT0)))) for p in ids}
    nodes_path, links_path = tmp_path / "nodes.txt", tmp_path / "links.txt"
    nodes_path.write_text("".join(f"{p},{yaw[p]},{lat[p]:.12f},{lng[p]:.12f}\n" for p in ids))
    links_path.write_text("".join(f"{a},{h},{b}\n" for a, h, b in links))
    facts = {"chain": chain, "bend": bend, "far_off": far_off, "spur": spur, "grid": grid, "tie": tie, "rep": (rep_node, rep_h)}
    return nodes_path, links_path, facts


# --- the independent reference: Touchdown's rules, straight from the two files -----------------
class TouchdownReference:
    """A plain re-implementation of ``base_navigator.py``'s state update, on the raw files."""

    def __init__(self, links_path) -> None:
        self.neighbors: dict[str, dict[int, str]] = {}
        for line in links_path.read_text().splitlines():
            a, h, b = line.split(",")
            self.neighbors.setdefault(a, {})
            self.neighbors.setdefault(b, {})
            self.neighbors[a][int(h)] = b

    def step(self, state: tuple[str, int], action: str) -> tuple[str, int]:
        pano, heading = state
        if action == "forward":
            nxt = self.neighbors[pano].get(heading, pano)  # not facing a link: stay put
            candidates = list(self.neighbors[nxt])
            best, best_diff = None, math.inf
            for h in candidates:
                diff = 180 - abs(abs(h - heading) - 180)
                if diff < best_diff:
                    best, best_diff = h, diff
        else:
            nxt = pano
            best, best_diff = None, math.inf
            for h in self.neighbors[pano]:
                if h == heading:
                    continue
                diff = (heading - h) % 360 if action == "left" else (h - heading) % 360
                if diff < best_diff:
                    best, best_diff = h, diff
        new_heading = heading if best is None else best
        if len(self.neighbors[nxt]) < 2:
            return state  # the border of the graph: nothing happens
        return nxt, new_heading


ACTION_NAMES = {F: "forward", L: "left", R: "right"}


@pytest.fixture()
def fixture(tmp_path):
    nodes, links, facts = _write_fixture(tmp_path)
    return load_touchdown_graph(nodes, links), links, facts


def _bearing(g, a: str, b: str) -> float:
    d = g.positions[g.index(b)] - g.positions[g.index(a)]
    return math.degrees(math.atan2(d[0], d[1])) % 360


def _angle(a: float, b: float) -> float:
    return abs((a - b + 180) % 360 - 180)


def test_fixture_is_shaped_like_the_real_graph(fixture) -> None:
    g, links, facts = fixture
    rows = [line.split(",") for line in links.read_text().splitlines()]
    assert all(len(r[0]) == 22 and r[1].isdigit() for r in rows)
    off = [_angle(float(h), _bearing(g, a, b)) for a, h, b in rows]
    assert max(off) > 45 and sum(o > 45 for o in off) >= 5  # link headings are not the position bearings
    assert all(_angle(float(h), _bearing(g, a, b)) > 45 for a, b in facts["far_off"] for x, h, y in rows if (x, y) == (a, b))
    chain, k = facts["chain"], 5
    h_in = next(int(h) for a, h, b in rows if (a, b) == (chain[k - 1], chain[k]))
    h_out = next(int(h) for a, h, b in rows if (a, b) == (chain[k], chain[k + 1]))
    assert _angle(h_in, h_out) > 45  # the bend
    lt = g.link_headings()
    assert lt is not None and len(lt.of(g.index(facts["spur"]))[0]) == 1  # a dead end


@pytest.mark.parametrize("batch", [1, 64])
def test_touchdown_rule_agrees_with_the_reference_step_by_step(fixture, batch) -> None:
    g, links, _ = fixture
    ref = TouchdownReference(links)
    sim = GraphSim(g, batch, action_mode="heading")
    assert sim.heading_rule == "touchdown"  # the default on graphs read from Touchdown files
    rng = np.random.default_rng(batch)
    panos = sorted(ref.neighbors)
    sequences = 320 // batch * batch
    agree_steps = 0
    for s0 in range(0, sequences, batch):
        states = []
        for b in range(batch):
            p = panos[int(rng.integers(len(panos)))]
            hs = sorted(ref.neighbors[p])
            # Mostly a link heading (as Touchdown routes start); sometimes any integer (the "stay put" case).
            h = hs[int(rng.integers(len(hs)))] if hs and rng.random() < 0.85 else int(rng.integers(360))
            states.append((p, h))
        sim.reset([p for p, _ in states], np.radians([h for _, h in states]))
        for step in range(30):
            actions = rng.choice([F, F, L, R], size=batch)
            before_len = sim.path_length.copy()
            sim.step(actions)
            new = [ref.step(st, ACTION_NAMES[int(a)]) for st, a in zip(states, actions)]
            for b in range(batch):
                got = (sim.node_ids[b], math.degrees(sim.headings[b]))
                want = new[b]
                assert got[0] == want[0] and _angle(got[1], want[1]) < 1e-6, (
                    f"sequence {s0 + b}, step {step}: {ACTION_NAMES[int(actions[b])]} from {states[b]} gave {got}, "
                    f"Touchdown gives {want}"
                )
                moved = want[0] != states[b][0]
                walked = g.path_length([states[b][0], want[0]]) if moved else 0.0
                assert sim.path_length[b] - before_len[b] == pytest.approx(walked)
                assert bool(sim.forward_blocked[b]) == (actions[b] == F and not moved)
                agree_steps += 1
            states = new
    assert agree_steps == sequences * 30


def test_touchdown_rule_follows_a_bend_the_bearing_rule_cannot(fixture) -> None:
    g, links, facts = fixture
    chain = facts["chain"]
    lt = g.link_headings()
    heads, targets = lt.of(g.index(chain[0]))
    h0 = float(heads[list(targets).index(g.index(chain[1]))])
    td = GraphSim(g, 1, action_mode="heading")
    old = GraphSim(g, 1, action_mode="heading", heading_rule="bearing")
    for sim in (td, old):
        sim.reset([chain[0]], np.array([math.radians(h0)]))
        for _ in range(len(chain) - 1):
            sim.step(np.array([F]))
    # Along the whole diagonal, round the 75-degree bend, up to the node before its dead end
    # (a FORWARD onto a node with one link is refused).
    assert td.node_ids == [chain[-2]] and td.forward_blocked[0]
    assert old.node_ids == [chain[5]] and old.forward_blocked[0]  # stuck at the bend
    with pytest.raises(ValueError, match="heading_rule"):
        GraphSim(g, 1, action_mode="heading", heading_rule="nearest")  # type: ignore[arg-type]


def test_touchdown_rule_details(fixture) -> None:
    g, links, facts = fixture
    sim = GraphSim(g, 1, action_mode="heading")
    lt = g.link_headings()
    # The repeated heading leads to the panorama of the later line.
    rep_node, rep_h = facts["rep"]
    heads, targets = lt.of(g.index(rep_node))
    assert g.node_ids[int(targets[list(heads).index(rep_h)])] == facts["grid"][(0, 0)]
    # On a dead end (fewer than 2 links) turns do nothing; FORWARD may leave it but not enter it.
    spur, corner = facts["spur"], facts["grid"][(0, 0)]
    sim.reset([spur], np.radians([90.0]))
    for a in (L, R):
        sim.step(np.array([a]))
        assert sim.node_ids == [spur] and math.degrees(sim.headings[0]) == pytest.approx(90.0)
    sim.step(np.array([F]))
    assert sim.node_ids == [corner] and not sim.forward_blocked[0]
    sim.reset([corner], np.radians([270.0]))
    sim.step(np.array([F]))
    assert sim.node_ids == [corner] and sim.forward_blocked[0] and sim.path_length[0] == 0.0
    # Ties go to the link listed first (120 before 80 when arriving along 100 degrees).
    t0, t1, t3 = facts["tie"]
    sim.reset([t0], np.radians([100.0]))
    sim.step(np.array([F]))
    assert sim.node_ids == [t1] and math.degrees(sim.headings[0]) == pytest.approx(120.0)
    assert TouchdownReference(links).step((t0, 100), "forward") == (t1, 120)
    # Graphs without link headings keep the bearing rule by default.
    from lingonav.world.navgraph import NavGraph

    plain = NavGraph(g.node_ids, g.positions, g.edge_list())
    assert GraphSim(plain, 1, action_mode="heading").heading_rule == "bearing"
    assert GraphSim(plain, 1, action_mode="heading", heading_rule="touchdown").heading_rule == "touchdown"


# --- manh50-style route files (no start_heading) --------------------------------------------------
def test_routes_without_start_heading_face_the_first_link(fixture, tmp_path) -> None:
    g, links, facts = fixture
    rows = [line.split(",") for line in links.read_text().splitlines()]
    a, b = facts["far_off"][0]  # a first link whose heading is far from the position bearing
    nxt = next(y for x, h, y in rows if x == b and y != a)
    routes = [
        {"route_panoids": [a, b, nxt], "navigation_text": "Head up the avenue and stop.", "start_pano": a, "end_pano": nxt},
        {"route_panoids": facts["chain"][:7], "navigation_text": "Follow the diagonal round the bend.",
         "start_pano": facts["chain"][0], "end_pano": facts["chain"][6]},
    ]  # fmt: skip
    f = tmp_path / "manh50_dev.json"
    f.write_text("".join(json.dumps(r) + "\n" for r in routes))
    eps = load_touchdown_routes(f, g)
    want = int(next(h for x, h, y in rows if (x, y) == (a, b)))
    assert math.degrees(eps[0].start_heading) == pytest.approx(want)
    assert _angle(want, _bearing(g, a, b)) > 45  # not the bearing between the positions
    # Starting there, Touchdown's rules walk the route with FORWARD alone where it runs straight on.
    sim = GraphSim(g, 1, action_mode="heading")
    ep = eps[1]
    sim.reset([ep.start_node], np.array([ep.start_heading]))
    for target in ep.path[1:]:
        sim.step(np.array([F]))
        assert sim.node_ids == [target]
    # Errors name the file, the record and the field.
    with pytest.raises(FormatError, match=r"manh50_dev.json, record 1, field 'start_heading'.*pass the graph"):
        load_touchdown_routes(f)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**routes[0], "start_pano": b}) + "\n")
    with pytest.raises(FormatError, match=r"bad.json, record 1, field 'start_pano'"):
        load_touchdown_routes(bad, g)
    bad.write_text(json.dumps({"route_panoids": [a], "navigation_text": "Stay."}) + "\n")
    with pytest.raises(FormatError, match=r"record 1, field 'start_heading'.*one panorama"):
        load_touchdown_routes(bad, g)
    # An explicit start_heading still wins.
    bad.write_text(json.dumps({**routes[0], "start_heading": 17}) + "\n")
    assert math.degrees(load_touchdown_routes(bad, g)[0].start_heading) == pytest.approx(17)

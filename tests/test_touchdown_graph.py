"""The street agents on real Touchdown topology (issue 18 item 6), on a committed excerpt of the
real graph (tests/data/touchdown_graph: 261 panoramas of lil-lab/touchdown's graph/, CC BY 4.0,
see its README): the loader on the real files' lines and its errors, candidate headings from the
links file, route sampling, directions without street names, Touchdown's own actions along the
routes, the agents through run_episodes, and the benchmark part.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from lingonav.agents.street_agents import (
    DirectionsProgramAgent,
    GoStraightAgent,
    RandomWalkAgent,
)
from lingonav.datasets.formats.touchdown import (
    TOUCHDOWN_ACTIONS,
    graph_summary,
    load_touchdown_graph,
    sample_touchdown_routes,
    touchdown_actions,
)
from lingonav.errors import FormatError, OptionError
from lingonav.language.route_instructions import (
    _sentences,
    describe_unnamed_route,
    format_distance,
    parse_directions,
    parse_distance,
    resolve_turn,
    sentence_pattern,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.loop import describe_agent, run_episodes
from lingonav.tasks.street import StreetScene, StreetTaskBatch
from lingonav.world.navgraph import NavGraph

DATA = Path(__file__).parent / "data" / "touchdown_graph"


@pytest.fixture(scope="module")
def graph() -> NavGraph:
    return load_touchdown_graph(DATA / "nodes.txt", DATA / "links.txt")


def _raw_links() -> list[tuple[str, int, str]]:
    return [(a, int(h), b) for a, h, b in (line.split(",") for line in (DATA / "links.txt").read_text().splitlines())]


# --- the loader on the real files ----------------------------------------------------------
def test_the_excerpt_loads_with_the_real_graphs_quirks(graph) -> None:
    s = graph_summary(graph)
    assert (s["nodes"], s["links"], s["strong_components"]) == (261, 534, 1)
    assert s["links_per_node"] == {"1": 19, "2": 224, "3": 5, "4": 13} and s["dead_ends"] == 19
    assert s["links_under_0_5m"] == 20  # panoramas at one spot
    assert 9.0 < s["link_length_m"]["median"] < 11.0
    raw = _raw_links()
    heading = {(a, b): h for a, h, b in raw}
    assert all((heading[(b, a)] - h) % 360 == 180 for (a, b), h in heading.items())  # a link and its reverse: exactly opposite
    first = (DATA / "nodes.txt").read_text().splitlines()[0].split(",")
    assert graph.meta["yaw"][0] == float(first[1]) and graph.node_ids[0] == first[0]


def _corrupt(tmp_path: Path, name: str, line: int, text: str) -> tuple[Path, Path]:
    for f in ("nodes.txt", "links.txt"):
        shutil.copy(DATA / f, tmp_path / f)
    rows = (tmp_path / name).read_text().splitlines()
    rows[line - 1] = text
    (tmp_path / name).write_text("\n".join(rows) + "\n")
    return tmp_path / "nodes.txt", tmp_path / "links.txt"


def test_loader_errors_name_file_line_and_field(tmp_path) -> None:
    node = (DATA / "nodes.txt").read_text().splitlines()[16].split(",")
    link = (DATA / "links.txt").read_text().splitlines()[4].split(",")
    cases = [
        ("nodes.txt", 17, f"{node[0]},{node[1]},north,{node[3]}", r"nodes\.txt, record 17, field 'lat': not a number: 'north'"),
        ("nodes.txt", 17, f"{node[0]},{node[1]},95.2,{node[3]}", r"nodes\.txt, record 17, field 'lat': '95\.2' is not a finite number"),
        ("nodes.txt", 17, f"{node[0]},nan,{node[2]},{node[3]}", r"record 17, field 'pano_yaw_angle'"),
        ("nodes.txt", 17, f"{node[0]},{node[1]},{node[2]}", r"nodes\.txt, record 17: expected 4 columns"),
        ("nodes.txt", 17, f",{node[1]},{node[2]},{node[3]}", r"record 17, field 'panoid': empty panorama id"),
        ("nodes.txt", 17, ",".join((DATA / "nodes.txt").read_text().splitlines()[3].split(",")), r"record 17, field 'panoid': duplicate"),
        ("links.txt", 5, f"{link[0]},east,{link[2]}", r"links\.txt, record 5, field 'heading': not a number: 'east'"),
        ("links.txt", 5, f"{link[0]},{link[1]},NoSuchPanoramaXXXXXXX", r"links\.txt, record 5, field 'end_panoid': unknown panorama"),
        ("links.txt", 5, f"{link[0]},{link[1]}", r"links\.txt, record 5: expected 3 columns"),
    ]
    for name, line, text, pattern in cases:
        with pytest.raises(FormatError, match=pattern):
            load_touchdown_graph(*_corrupt(tmp_path, name, line, text))
    # Spaces around the columns and a byte-order mark are not part of the values.
    n, lk = _corrupt(tmp_path, "links.txt", 5, f"{link[0]} , {link[1]} , {link[2]}")
    n.write_bytes(b"\xef\xbb\xbf" + n.read_bytes())
    g = load_touchdown_graph(n, lk)
    assert len(g) == 261 and g.num_edges == 534 and g.node_ids[0] == (DATA / "nodes.txt").read_text().split(",")[0]


# --- candidate headings: the links file's on Touchdown graphs --------------------------------------
def test_candidate_mode_takes_the_link_headings(graph) -> None:
    raw = _raw_links()
    pos = {p: graph.positions[graph.index(p), :2] for p in graph.node_ids}
    a, h, b = next((a, h, b) for a, h, b in raw if np.linalg.norm(pos[a] - pos[b]) < 1e-6 and len(graph.neighbors(b)) == 2)
    sim = GraphSim(graph, 1)
    sim.reset([a], np.array([math.radians(h)]))
    cand = {c.node_id: c for c in sim.candidates(0)}
    assert math.degrees(cand[b].heading) == pytest.approx(h) and cand[b].rel_heading == pytest.approx(0.0, abs=1e-12)
    sim.step(np.array([[c.node_id for c in sim.candidates(0)].index(b)]))
    after = sim.candidates(0)
    # Along a zero-length link the heading is the link's, so the panorama just left is directly behind (last).
    assert math.degrees(sim.headings[0]) == pytest.approx(h) and after[-1].node_id == a and after[-1].rel_heading == math.pi
    ahead = after[0]
    assert abs(math.degrees(ahead.rel_heading)) < 30.0  # the street goes on ahead
    # The position bearings on request: a zero-length link's bearing is meaningless (atan2(0, 0) = north).
    old = GraphSim(graph, 1, candidate_headings="bearings")
    old.reset([a], np.array([math.radians(h)]))
    assert {c.node_id: c.heading for c in old.candidates(0)}[b] == 0.0
    with pytest.raises(OptionError, match="candidate_headings"):
        GraphSim(graph, 1, candidate_headings="compass")  # type: ignore[arg-type]


# --- routes ----------------------------------------------------------------------------------
def test_routes_sample_deterministically_and_touchdowns_rules_walk_them(graph) -> None:
    eps = sample_touchdown_routes(graph, 20, 5, min_moves=12, max_moves=30)
    again = sample_touchdown_routes(graph, 20, 5, min_moves=12, max_moves=30)
    assert [(e.episode_id, e.path, e.start_heading, e.instruction) for e in eps] == [
        (e.episode_id, e.path, e.start_heading, e.instruction) for e in again
    ]
    other = sample_touchdown_routes(graph, 20, 6, min_moves=12, max_moves=30)
    assert [e.path for e in other] != [e.path for e in eps]
    links = graph.link_headings()
    raw = {(a, b): h for a, h, b in _raw_links()}
    counts = {p: 0 for p in graph.node_ids}
    for a, _, _ in _raw_links():
        counts[a] += 1
    sim = GraphSim(graph, 1, action_mode="heading")
    assert sim.heading_rule == "touchdown" and links is not None
    for e in eps:
        assert 12 <= len(e.path) - 1 <= 30 and all(counts[p] >= 2 for p in e.path)
        assert e.distance == pytest.approx(graph.path_length(e.path)) and e.path == graph.shortest_path(e.path[0], e.path[-1])
        assert math.degrees(e.start_heading) == pytest.approx(raw[(e.path[0], e.path[1])])  # facing along the first link
        acts = touchdown_actions(graph, e.path, e.start_heading)
        assert acts[-1] == "stop" and acts.count("forward") == len(e.path) - 1
        sim.reset([e.start_node], np.array([e.start_heading]))
        walked = [e.start_node]
        for a in acts:
            sim.step(np.array([TOUCHDOWN_ACTIONS[a]]))
            if sim.node_ids[0] != walked[-1]:
                walked.append(sim.node_ids[0])
        assert walked == e.path and bool(sim.done[0])
    # A region of the graph: start, goal and every step inside it.
    west = graph.positions[:, 0] < np.median(graph.positions[:, 0])
    for e in sample_touchdown_routes(graph, 5, 1, min_moves=8, max_moves=20, within=west):
        assert all(west[graph.index(p)] for p in e.path)
    with pytest.raises(OptionError, match="too few routes"):
        sample_touchdown_routes(graph, 3, 0, min_moves=400, max_moves=500)
    with pytest.raises(ValueError, match="not a link heading"):
        touchdown_actions(graph, eps[0].path, eps[0].start_heading + 0.3)


# --- directions without street names ---------------------------------------------------------
def _plus_graph() -> NavGraph:
    """A 4-way junction C at the origin with 20 m arms; the west arm goes on to W2 and W3, and a
    second junction J on it (a side street north from W2)."""
    pts = {"S": (0, -20), "C": (0, 0), "N": (0, 20), "E": (20, 0), "W": (-20, 0), "W2": (-40, 0), "J": (-40, 20), "W3": (-60, 0)}
    ids = list(pts)
    pos = np.array([[*pts[k], 0.0] for k in ids], dtype=float)
    pairs = [("S", "C"), ("C", "N"), ("C", "E"), ("C", "W"), ("W", "W2"), ("W2", "J"), ("W2", "W3")]
    e = [(ids.index(a), ids.index(b)) for a, b in pairs]
    return NavGraph(ids, pos, e, symmetric=True)


def test_unnamed_directions_by_hand() -> None:
    g = _plus_graph()
    ix = [g.index(n) for n in ("S", "C", "W", "W2", "W3")]
    seen = set()
    for seed in range(30):
        ins = describe_unnamed_route(g, ix, seed=seed, units="metric")
        assert ins.orientation == "Head north."
        assert ins.goal in ("Destination will be on the left.", "Destination will be on the right.")
        seen.add(ins.route)
        assert ins.text == " ".join((ins.orientation, ins.route, ins.goal))
    # Left at the first junction, then straight through W2 (a junction, straight on is the default), 60 m on.
    assert seen == {"In 20 m, turn left. In 60 m, arrive at the destination.",
                    "In 20 m, turn left at the 1st intersection. In 60 m, arrive at the destination."}  # fmt: skip
    # Straight through the junction C (no maneuver), then right at W2, the 2nd intersection, 60 m on.
    ix = [g.index(n) for n in ("E", "C", "W", "W2", "J")]
    routes = {describe_unnamed_route(g, ix, seed=s, units="metric") for s in range(40)}
    assert {r.orientation for r in routes} == {"Head west."}
    assert {r.route for r in routes} == {
        "In 60 m, turn right. In 20 m, arrive at the destination.",
        "In 60 m, turn right at the 2nd intersection. In 20 m, arrive at the destination.",
        "Continue through 1 intersection, then turn right. In 20 m, arrive at the destination.",
    }
    assert describe_unnamed_route(g, ix, seed=0, units="imperial").route.startswith(("In 200 ft,", "Continue"))
    prog = parse_directions("Head east. Continue through 1 intersection, then turn right. In 20 m, arrive at the destination.")
    assert [(m.kind, m.nth, m.angle) for m in prog] == [("head", None, 0.0), ("turn", 2, 90.0), ("arrive", None, 0.0)]
    assert prog[0].compass == "east" and prog[2].distance == pytest.approx(20.0)
    with pytest.raises(ValueError, match="not an edge"):
        describe_unnamed_route(g, [g.index("S"), g.index("E")])


def test_turn_phrases_read_back_by_class_then_nearest() -> None:
    ways = [-97.0, -71.0, 21.0]
    assert resolve_turn(-90.0, None, ways) == 0  # both lefts are turns: the one nearest -90
    assert resolve_turn(-135.0, None, ways) == 0  # sharp left: nearest -135 in the turn class
    assert resolve_turn(-40.0, None, ways) == 1  # no slight left: the left nearest -40, within 60 of it
    assert resolve_turn(40.0, None, ways) == 2  # 21 is a slight right
    assert resolve_turn(90.0, None, ways) is None  # no right turn, and 21 is 69 from 90
    assert resolve_turn(180.0, None, ways) is None
    assert resolve_turn(-20.0, "left", [-12.0, 15.0, 95.0]) == 0 and resolve_turn(20.0, "right", [-12.0, 15.0, 95.0]) == 1
    assert resolve_turn(-20.0, "left", [-12.0, 95.0]) is None  # a fork needs two ways ahead


def test_distances_read_back_as_the_range_they_stand_for() -> None:
    assert parse_distance("0.1 mi") == pytest.approx((197.14, 44.26), abs=0.01)  # 0.095-0.15 mi: shorter ones are in feet
    assert parse_distance("100 m") == pytest.approx((110.0, 15.0)) and parse_distance("10 m") == pytest.approx((7.5, 7.5))
    for d in np.linspace(0.0, 2500.0, 5001):
        for units in ("metric", "imperial"):
            c, tol = parse_distance(format_distance(float(d), units))
            assert abs(c - d) <= tol + 1e-9, (d, units)


def test_directions_on_the_real_excerpt_name_no_streets(graph) -> None:
    eps = sample_touchdown_routes(graph, 30, 2, min_moves=12, max_moves=30)
    patterns = [sentence_pattern(x) for e in eps for x in _sentences(e.instruction)]
    assert "other" not in patterns and patterns.count("head_bearing") == 30 and patterns.count("arrive") == 30
    assert {"unnamed_turn", "unnamed_turn_nth_intersection"} & set(patterns)
    for e in eps:
        assert " onto " not in e.instruction and " toward " not in e.instruction
        prog = parse_directions(e.instruction)
        assert prog[0].kind == "head" and prog[-1].kind == "arrive" and all(m.kind == "turn" for m in prog[1:-1])
        # The stated distances add up to the route's length within their rounding.
        known = [m for m in prog if m.distance is not None]
        if len(known) == len(prog) - 1:
            assert abs(sum(m.distance for m in known) - e.distance) <= sum(m.tolerance for m in known) + 1e-6
        assert e.text(("route",)) == e.route_text and e.text() == e.instruction


# --- the agents on it, through run_episodes ------------------------------------------------
def test_directions_agent_beats_the_baselines_on_the_excerpt(graph) -> None:
    eps = sample_touchdown_routes(graph, 40, 3, min_moves=12, max_moves=30)
    moves = int(round(np.mean([len(e.path) - 1 for e in eps])))
    success = {}
    for agent in (DirectionsProgramAgent(), GoStraightAgent(moves), RandomWalkAgent(0, 1.0 / moves)):
        assert describe_agent(agent)["privileged"] is False
        batch = StreetTaskBatch({"touchdown": StreetScene("touchdown", graph)}, 16)
        results = [r for _, _, r in run_episodes(batch, agent, eps)]
        assert len(results) == 40 and all(r is not None and r["scene_id"] == "touchdown" for r in results)
        success[agent.name] = float(np.mean([r["metrics"]["success"] for r in results]))
    assert success["directions_program"] >= 0.7
    assert success["directions_program"] - success["random_walk"] >= 0.5
    assert success["directions_program"] - success["go_straight"] >= 0.5


# --- the benchmark part ------------------------------------------------------------------------
def test_bench_touchdown_part_on_the_excerpt(tmp_path) -> None:
    from lingonav.bench import street as bench

    parser = argparse.ArgumentParser()
    bench.configure(parser)
    args = parser.parse_args(["--touchdown-only", "--touchdown-graph", str(DATA), "--touchdown-routes", "12",
                              "--touchdown-train-routes", "16", "--epochs", "2", "--batch-size", "8",
                              "--touchdown-commit", "2ad8ef2", "--out", str(tmp_path)])  # fmt: skip
    assert args.func(args) == 0
    res = json.loads((tmp_path / "street_touchdown.json").read_text())
    assert res["size"] == "custom" and res["graph"]["nodes"] == 261 and res["graph"]["links"] == 534
    assert res["graph"]["commit"] == "2ad8ef2" and len(res["graph"]["files"]["links.txt"]["sha256"]) == 64
    assert res["routes"]["touchdown_replay_reached_goal"] == 12 == res["routes"]["test_routes"]
    assert set(res["results"]) == set(bench.TOUCHDOWN_AGENT_ORDER)
    assert res["results"]["expert (privileged)"]["agent"]["privileged"] is True
    assert res["results"]["expert (privileged)"]["success"]["mean"] == 1.0
    assert all(res["results"][k]["observations"] for k in res["results"])
    assert res["findings"]["program_success_goal_50"]["verdict"] in ("holds", "undecided", "does not hold")
    # The seq2seq without views, trained on other routes of the graph, and its instruction-blind twin.
    s2s = res["seq2seq"]
    assert s2s["run"] is True and s2s["train_routes"] == 16 and set(s2s["training"]) == {"seq2seq (no views)", "instruction-blind seq2seq (no views)"}
    assert all(1 <= v["epochs_run"] <= 2 and "dev_success" in v["log"][0] for v in s2s["training"].values())
    for label in ("seq2seq (no views)", "instruction-blind seq2seq (no views)", "go straight, stop at mean length"):
        assert 0.0 <= res["results"][label]["action_accuracy"]["mean"] <= 1.0
    assert res["results"]["seq2seq (no views)"]["agent"]["privileged"] is False
    assert res["findings"]["seq2seq_vs_instruction_blind"]["success_verdict"] in ("holds", "undecided", "reversed")
    assert "Size **custom**" in (tmp_path / "street_touchdown.md").read_text()
    with pytest.raises(OptionError, match="--touchdown-graph"):
        bench.run(parser.parse_args(["--touchdown-only", "--touchdown-graph", str(tmp_path)]))
    with pytest.raises(OptionError, match="needs --touchdown-graph"):
        bench.run(parser.parse_args(["--touchdown-only"]))


def test_a_procedural_region_without_its_street_names() -> None:
    from lingonav.language.route_instructions import describe_route
    from lingonav.tasks.street import sample_routes
    from lingonav.world.city import CityStyle, generate_region

    r = generate_region(CityStyle("tiny", block_x=90.0, block_y=80.0, jitter=8.0, diagonals=1, courts=2, size=400.0), 1, 0)
    names = {r.street(int(a), int(b)) for a, b in r.graph.edge_list()}
    for e in sample_routes(r, 8, seed=1, min_length=150, max_length=500):
        path = [r.graph.index(n) for n in e.path]
        ins = describe_route(r, path, style="google", seed=3, street_names=False)
        assert ins == describe_unnamed_route(r.graph, path, seed=3)
        assert not any(n in ins.text for n in names if n) and all(sentence_pattern(x) != "other" for x in _sentences(ins.text))

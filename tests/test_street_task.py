"""The street task batch (success radius, truncation, lazy graphs, one-way streets), the
Google-style directions and their parser, and the observation-only street agents."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.agents.street_agents import (
    DirectionsProgramAgent,
    GoStraightAgent,
    RandomWalkAgent,
)
from lingonav.evaluation import street_metrics as SM
from lingonav.language.route_instructions import (
    PARTS,
    Maneuver,
    describe_route,
    format_distance,
    parse_directions,
    parse_distance,
    sentence_pattern,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.loop import run_episodes
from lingonav.tasks.registry import get_task, make_batch
from lingonav.tasks.street import (
    STREET_SENSORS,
    StreetConfig,
    StreetEpisode,
    StreetTaskBatch,
    reversed_graph,
    sample_routes,
)
from lingonav.world.city import CityStyle, generate_region
from lingonav.world.navgraph import NavGraph

STOP = GraphSim.STOP
TINY = CityStyle("tiny", block_x=90.0, block_y=80.0, jitter=8.0, diagonals=1, courts=2, size=400.0, one_way_fraction=0.3)


def _line(ys: list[float], lazy: bool = False) -> NavGraph:
    """A north-south street with nodes at ``ys`` metres."""
    pos = np.zeros((len(ys), 3))
    pos[:, 1] = ys
    g = NavGraph([f"p{i}" for i in range(len(ys))], pos, [(i, i + 1) for i in range(len(ys) - 1)], symmetric=True)
    if lazy:
        g.lazy_threshold = 2  # answer per source, as a Touchdown-size graph does
    return g


def _walk(batch: StreetTaskBatch, episode: StreetEpisode, moves: int) -> dict:
    """Walk ``moves`` steps straight north along the line, then STOP; the finished record."""
    batch.load(0, episode)
    for _ in range(moves):
        obs = batch.observe()
        assert obs["candidate_heading"][0, 0] == pytest.approx(0.0)  # straight ahead comes first (behind is last)
        batch.step(np.array([0]))
    _, ended, _ = batch.step(np.array([STOP]))
    assert ended[0]
    return batch.result(0)


@pytest.mark.parametrize("lazy", [False, True])
def test_success_is_strictly_within_40_m_of_the_goal(lazy: bool) -> None:
    # Goal at 100 m; nodes at 59 m (41 m short) and 61 m (39 m short).
    g = _line([0.0, 20.0, 40.0, 59.0, 61.0, 100.0], lazy=lazy)
    ep = StreetEpisode(episode_id="e", scene_id="line", start_node="p0", start_heading=0.0, path=g.node_ids, distance=100.0)
    batch = StreetTaskBatch({"line": g}, 1)
    short = _walk(batch, ep, 3)["metrics"]  # stops at 59 m
    assert short["success"] == 0.0 and short["error_distance"] == pytest.approx(41.0) and short["oracle_success"] == 0.0
    assert short["moves"] == 3 and short["steps"] == 4 and short["path_length"] == pytest.approx(59.0)
    near = _walk(batch, ep, 4)["metrics"]  # stops at 61 m
    assert near["success"] == 1.0 and near["error_distance"] == pytest.approx(39.0) and near["distance_to_goal"] == pytest.approx(39.0)
    assert near["spl"] == pytest.approx(1.0) and near["spd"] == 1.0 and near["tc"] == 1.0
    # Overshoot and come back: oracle success without success.
    batch.load(0, ep)
    for _ in range(8):  # candidate 0 is straight on, or the only way (back, at the end of the street)
        batch.step(np.array([0]))
    batch.step(np.array([STOP]))
    back = batch.result(0)["metrics"]
    assert back["oracle_success"] == 1.0 and back["success"] == 0.0
    assert batch.result(0)["trajectory"] == ["p0", "p1", "p2", "p3", "p4", "p5", "p4", "p3", "p2"]


def test_truncated_episodes_are_scored_where_they_stand() -> None:
    g = _line([0.0, 20.0, 40.0, 61.0, 100.0])
    ep = StreetEpisode(episode_id="e", scene_id="line", start_node="p0", start_heading=0.0, path=g.node_ids, distance=100.0)
    for score, want in ((True, 1.0), (False, 0.0)):
        batch = StreetTaskBatch({"line": g}, 1, config=StreetConfig(max_steps=3, score_truncated=score))
        batch.load(0, ep)
        for t in range(3):
            _, ended, success = batch.step(np.array([0]))
        assert ended[0] and bool(success[0]) == bool(want)  # cut off at 61 m, 39 m from the goal
        assert batch.result(0)["metrics"]["success"] == want


def test_success_only_results_skip_the_path_metrics() -> None:
    g = _line([0.0, 20.0, 40.0, 61.0, 100.0])
    ep = StreetEpisode(episode_id="e", scene_id="line", start_node="p0", start_heading=0.0, path=g.node_ids, distance=100.0)
    full = _walk(StreetTaskBatch({"line": g}, 1), ep, 3)["metrics"]
    light = _walk(StreetTaskBatch({"line": g}, 1, metrics="success"), ep, 3)["metrics"]
    assert set(light) == {"success", "oracle_success", "distance_to_goal", "steps", "moves"}
    assert all(light[k] == full[k] for k in light) and light["success"] == 1.0 and "ndtw" in full
    with pytest.raises(Exception, match="metrics"):
        StreetTaskBatch({"line": g}, 1, metrics="some")


def test_one_way_goal_distances_use_the_reversed_graph() -> None:
    # A one-way loop a -> b -> c -> a: from b the goal a is 2 edges away, not 1.
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 30.0, 0.0], [30.0, 30.0, 0.0]])
    g = NavGraph(["a", "b", "c"], pos, [(0, 1), (1, 2), (2, 0)])
    rg = reversed_graph(g)
    assert rg is not g and reversed_graph(g) is rg
    np.testing.assert_allclose(rg.distances_from(0), g.distances[:, 0])
    sym = _line([0.0, 20.0])
    assert reversed_graph(sym) is sym
    ep = StreetEpisode(episode_id="e", scene_id="loop", start_node="b", start_heading=0.0, path=["b", "c", "a"], distance=30 + 30 * math.sqrt(2))
    batch = StreetTaskBatch({"loop": g}, 1)
    batch.load(0, ep)
    assert batch._goal_dist[0, 1] == pytest.approx(g.distances[1, 0])
    out = next(r for _, _, r in run_episodes(batch, _Expert(), [ep]))
    assert out["trajectory"] == ["b", "c", "a"] and out["metrics"]["success"] == 1.0


class _Expert:
    name = "expert"
    privileged = ("expert_actions",)

    def reset(self, mask, episode_ids) -> None:
        pass

    def act(self, observations, batch):
        return batch.expert_actions()


def test_metrics_on_a_lazy_graph_equal_the_all_pairs_ones() -> None:
    r = generate_region(TINY, 5, 0)
    eps = sample_routes(r, 4, seed=2, min_length=150, max_length=500)
    eager = r.graph
    lazy = NavGraph.from_dict(eager.to_dict())
    lazy.lazy_threshold = 10
    assert lazy.is_lazy
    rng = np.random.default_rng(0)
    for e in eps:
        ref = [eager.index(n) for n in e.path]
        pred = ref[: len(ref) // 2] + [int(x) for x in eager.neighbor_indices(ref[len(ref) // 2 - 1])[:1]]
        for units in ("metres", "hops"):
            a = SM.street_episode_metrics(pred, ref, eager, units=units)
            b = SM.street_episode_metrics(pred, ref, lazy, units=units)
            assert a == pytest.approx(b)
    nodes = rng.choice(len(eager), 5, replace=False)
    np.testing.assert_allclose(SM.distance_matrix(lazy, "metres", nodes), eager.distances[np.ix_(nodes, nodes)])
    # The batch runs on the lazy graph without building an all-pairs table.
    batch = StreetTaskBatch({r.id: lazy}, 2)
    res = [m for _, _, m in run_episodes(batch, _Expert(), [e for e in eps])]
    assert all(m["metrics"]["success"] == 1.0 for m in res) and lazy.is_lazy


def test_registry_batch_and_observations_hold_no_graph_oracle() -> None:
    r = generate_region(TINY, 2, 0)
    eps = sample_routes(r, 3, seed=0, min_length=150, max_length=500)
    spec = get_task("street")
    assert spec.env_id == "lingonav/Street-v0" and spec.sensors == STREET_SENSORS
    batch = make_batch("street", {r.id: r}, 3)
    assert isinstance(batch, StreetTaskBatch)
    for s, e in enumerate(eps):
        batch.load(s, e)
    obs = batch.observe()
    assert set(obs) == set(STREET_SENSORS)  # no candidate node ids, no goal
    assert obs["panorama"].shape == (3, 8, 104) and obs["candidate_features"].shape == (3, batch.k, 104)
    assert obs["instruction_text"][1] == eps[1].text(PARTS)
    # The first candidate's features are those of the view nearest its direction.
    k = int(np.argmin(np.abs(np.where(obs["candidate_mask"][0], obs["candidate_heading"][0], 9.0))))
    view = int(round(((obs["compass"][0] + obs["candidate_heading"][0, k]) % (2 * math.pi)) / (math.pi / 4))) % 8
    from lingonav.tasks.street import view_features

    np.testing.assert_array_equal(obs["candidate_features"][0, k], view_features(r).vectors[r.graph.index(eps[0].start_node), view])
    pts, goal = spec.reference_route(r.scene, eps[0])
    assert pts.shape == (len(eps[0].path), 2) and goal == tuple(pts[-1])


# --- directions ----------------------------------------------------------------------------
def test_distance_formats_round_trip_within_their_tolerance() -> None:
    for d in (12.0, 87.0, 140.0, 333.0, 720.0, 1260.0):
        for units in ("metric", "imperial"):
            text = format_distance(d, units)
            value, tol = parse_distance(text)
            assert abs(value - d) <= tol + 1e-6, (d, units, text)
    assert format_distance(87.0) == "90 m" and format_distance(333.0) == "350 m" and format_distance(1260.0) == "1.3 km"
    assert format_distance(140.0, "imperial") == "450 ft" and format_distance(480.0, "imperial") == "0.3 mi"
    with pytest.raises(ValueError):
        parse_distance("three blocks")


def test_google_style_patterns_parts_and_program() -> None:
    r = generate_region(TINY, 1, 0)
    eps = sample_routes(r, 60, seed=3, min_length=150, max_length=600, style="google")
    patterns = {sentence_pattern(s) for e in eps for s in e.instruction.replace(". ", ".|").split("|")}
    assert {"head_toward", "turn", "arrive", "destination_side"} <= patterns and "other" not in patterns
    e = eps[0]
    assert e.text(("route",)) == e.route_text and e.route_text.startswith("In ") and e.orientation.startswith("Head ")
    path = [r.graph.index(n) for n in e.path]
    assert describe_route(r, path, style="google", seed=7, units="metric").text == describe_route(r, path, style="google", seed=7, units="metric").text
    prog = parse_directions(e.instruction)
    assert prog[0].kind == "head" and prog[-1].kind == "arrive" and all(m.kind == "turn" for m in prog[1:-1])
    text = ("Head east on 6th St toward 4th Ave. In 300 ft, turn right at the 2nd cross street onto 4th Ave. "
            "In 1.2 km, 4th Ave turns left and becomes Elm St. In 0.3 mi, keep left onto Broadway. "
            "In 50 m, arrive at the destination. Destination will be on the left, past the hardware store.")  # fmt: skip
    head, turn, bend, keep, arrive = parse_directions(text)
    assert head == Maneuver("head", compass="east", street="6th St")
    assert turn.angle == 90.0 and turn.nth == 2 and turn.distance == pytest.approx(91.44) and turn.street == "4th Ave"
    assert bend.no_choice and bend.angle == -90.0 and bend.distance == 1200.0
    assert keep.fork == "left" and keep.tolerance == pytest.approx(0.05 * 1609.344)
    assert arrive.distance == 50.0 and (arrive.side, arrive.relation, arrive.place) == ("left", "past", "hardware store")
    classic = parse_directions("Head north on Elm St. Continue for 180 m. Turn left onto 3rd Ave. Continue for 200 m.")
    assert [(m.kind, m.distance, m.angle) for m in classic] == [("head", None, 0.0), ("turn", 180.0, -90.0), ("arrive", 200.0, 0.0)]


# --- agents ----------------------------------------------------------------------------------
class _NoBatch:
    def __getattr__(self, name: str):
        raise AssertionError(f"a non-privileged agent read batch.{name}")


@pytest.mark.parametrize("style", ["classic", "google"])
def test_directions_program_follows_generated_routes_from_observations(style: str) -> None:
    r = generate_region(TINY, 4, 0)
    eps = sample_routes(r, 40, seed=5, min_length=150, max_length=600, style=style)
    batch = StreetTaskBatch({r.id: r}, 8)
    agent = DirectionsProgramAgent()
    res = [m["metrics"] for _, _, m in run_episodes(batch, agent, eps)]
    sr = float(np.mean([m["success"] for m in res]))
    assert sr >= (0.9 if style == "classic" else 0.7), sr
    # Without the orientation sentence it does not know which way to start: much worse.
    blind = StreetTaskBatch({r.id: r}, 8, config=StreetConfig(parts=("route",)))
    sr_route = float(np.mean([m["metrics"]["success"] for _, _, m in run_episodes(blind, DirectionsProgramAgent(), eps)]))
    assert sr_route < sr - 0.15
    # It reads observations only.
    from lingonav.tasks.loop import agent_actions

    batch.load(0, eps[0])
    agent.reset(np.ones(8, bool), [eps[0].episode_id] * 8)
    assert agent_actions(agent, batch.observe(), _NoBatch()).shape == (8,)


def test_trivial_baselines() -> None:
    r = generate_region(TINY, 4, 0)
    eps = sample_routes(r, 6, seed=5, min_length=150, max_length=600)
    res = {ep.episode_id: m for _, ep, m in run_episodes(StreetTaskBatch({r.id: r}, 3), GoStraightAgent(5), eps)}
    assert all(m["metrics"]["steps"] == 6 and m["metrics"]["moves"] <= 5 for m in res.values())
    walk = [m for _, _, m in run_episodes(StreetTaskBatch({r.id: r}, 3), RandomWalkAgent(0, 1.0), eps)]
    assert all(m["metrics"]["moves"] == 0 for m in walk)  # stop probability 1: stops at once

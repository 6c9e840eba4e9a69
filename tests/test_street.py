"""Street route following: instructions, the rule-following agent, the metrics, the Touchdown
loader and a tiny seq2seq training run (the task batch, env and agents: test_street_task.py)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from lingonav.errors import FormatError
from lingonav.evaluation import street_metrics as SM
from lingonav.language.route_instructions import (
    PARTS,
    RouteFollower,
    compass,
    describe_route,
    turn_phrase,
)
from lingonav.tasks.episode import episode_from_dict
from lingonav.tasks.street import (
    MAX_CANDIDATES,
    StreetEpisode,
    StreetTaskBatch,
    sample_routes,
    teacher_steps,
)
from lingonav.world.city import CITY_STYLES, CityStyle, generate_region
from lingonav.world.navgraph import NavGraph

TINY = CityStyle("tiny", block_x=90.0, block_y=80.0, jitter=8.0, diagonals=1, courts=2, size=400.0, one_way_fraction=0.3)


@pytest.fixture(scope="module", params=sorted(CITY_STYLES))
def region_and_routes(request: pytest.FixtureRequest):
    r = generate_region(replace(CITY_STYLES[request.param], size=700.0), seed=11, index=1)  # ten styles: keep each brisk
    return r, sample_routes(r, 60, seed=0)


def test_rule_follower_reaches_the_goal_on_every_route(region_and_routes) -> None:
    region, routes = region_and_routes
    follower = RouteFollower(region)
    g = region.graph
    for e in routes:
        path = [g.index(n) for n in e.path]
        assert follower.follow(e.instruction, path[0]) == path, e.instruction
        assert e.instruction == e.text(PARTS)


def test_routes_respect_the_sampling_rules(region_and_routes) -> None:
    region, routes = region_and_routes
    g = region.graph
    for e in routes:
        a, b = g.index(e.path[0]), g.index(e.path[-1])
        assert np.linalg.norm(g.positions[a, :2] - g.positions[b, :2]) >= 100.0
        assert math.isclose(e.distance, g.distances[a, b])
        assert math.isclose(g.path_length(e.path), g.distances[a, b])  # the shortest route
    assert routes == sample_routes(region, 60, seed=0)  # deterministic
    steps = np.mean([len(e.path) - 1 for e in routes])
    assert 20 <= steps <= 60


def test_instruction_parts_are_switchable() -> None:
    r = generate_region(TINY, 1, 0)
    e = sample_routes(r, 1, seed=3, min_length=150, max_length=600)[0]
    path = [r.graph.index(n) for n in e.path]
    full = describe_route(r, path)
    assert full.text == " ".join([full.orientation, full.route, full.goal])
    assert full.orientation.startswith("Head ") and full.goal.startswith("The destination")
    assert describe_route(r, path, ("route",)).text == full.route == e.text(("route",))
    assert e.text(("goal", "orientation")) == f"{full.orientation} {full.goal}"
    # Without the orientation the follower does not know which way to go and stays put.
    assert RouteFollower(r).follow(e.text(("route",)), path[0]) == [path[0]]


def test_compass_and_turns() -> None:
    assert compass(0.0) == "north" and compass(math.pi / 2) == "east" and compass(-math.pi / 4) == "northwest"
    assert turn_phrase(0.0, math.pi / 2) == "Turn right onto"
    assert turn_phrase(0.0, -math.pi / 2) == "Turn left onto"
    assert turn_phrase(0.0, math.radians(35)) == "Bear right onto"
    assert turn_phrase(0.0, math.radians(5)) == "Continue straight onto"


def test_expert_replay_and_random_walk() -> None:
    from lingonav.agents.baselines import ExpertAgent
    from lingonav.agents.street_agents import RandomWalkAgent
    from lingonav.tasks.loop import run_episodes

    r = generate_region(TINY, 2, 0)
    eps = sample_routes(r, 12, seed=1, min_length=150, max_length=600)
    recs = [teacher_steps(r, e) for e in eps]
    assert all(rec.action[-1] == MAX_CANDIDATES for rec in recs)
    # The privileged expert replays every reference route through the batch, with perfect scores.
    out = {ep.episode_id: res for _, ep, res in run_episodes(StreetTaskBatch({r.id: r}, 5), ExpertAgent(), eps)}
    for e in eps:
        m = out[e.episode_id]["metrics"]
        assert out[e.episode_id]["trajectory"] == e.path
        assert m["success"] == m["ndtw"] == m["sed"] == 1.0 and m["spd"] == 0.0 and m["moves"] == len(e.path) - 1
        assert m["spl"] == pytest.approx(1.0)
    # The random walk is seeded per episode: batching does not change a walk.
    def walks(order, width):
        got = run_episodes(StreetTaskBatch({r.id: r}, width), RandomWalkAgent(0, 0.05), order)
        return {ep.episode_id: res["trajectory"] for _, ep, res in got}

    a, b = walks(eps, 4), walks(eps[::-1], 7)
    assert a == b and all(len(t) <= 81 for t in a.values())
    assert len({tuple(t) for t in a.values()}) > 1


def test_street_episode_json_roundtrip() -> None:
    r = generate_region(TINY, 2, 0)
    e = sample_routes(r, 1, seed=5, min_length=150, max_length=600)[0]
    back = episode_from_dict(json.loads(json.dumps(e.to_dict())))
    assert isinstance(back, StreetEpisode) and back == e


# --- metrics ------------------------------------------------------------------------------
def _line(n: int = 6, spacing: float = 20.0) -> NavGraph:
    pos = np.zeros((n, 3))
    pos[:, 1] = np.arange(n) * spacing
    return NavGraph([f"p{i}" for i in range(n)], pos, [(i, i + 1) for i in range(n - 1)], symmetric=True)


def test_touchdown_metrics_edge_cases() -> None:
    g = _line()
    ref = [0, 1, 2, 3, 4]
    exact = SM.street_episode_metrics(ref, ref, g)
    assert exact["success"] == exact["tc"] == exact["sed"] == exact["ndtw"] == 1.0 and exact["spd"] == 0
    # Stop one node (20 m) short: success within 40 m, TC (adjacent panorama), SED penalised.
    short = SM.street_episode_metrics([0, 1, 2, 3], ref, g)
    assert short["success"] == 1.0 and short["tc"] == 1.0 and short["spd"] == 1.0
    assert short["sed"] == pytest.approx(1 - 1 / 5)
    assert short["error_distance"] == pytest.approx(20.0)
    # Two nodes (40 m) short: strict 40 m success fails, TC fails, so SED = 0.
    two = SM.street_episode_metrics([0, 1, 2], ref, g)
    assert two["success"] == 0.0 and two["tc"] == 0.0 and two["sed"] == 0.0 and two["spd"] == 2.0
    # Overshoot then come back: oracle success without success; repeats collapse in SED.
    back = SM.street_episode_metrics([0, 1, 2, 3, 4, 5, 5, 4, 3, 2, 1], ref, g)
    assert back["oracle_success"] == 1.0 and back["success"] == 0.0
    assert back["steps"] == 9 and back["path_length"] == pytest.approx(180.0)
    # Agent never moves.
    stay = SM.street_episode_metrics([0], ref, g)
    assert stay["success"] == 0.0 and stay["error_distance"] == pytest.approx(80.0) and stay["steps"] == 0
    # Hops convention: success means the goal or an adjacent node.
    hop = SM.street_episode_metrics([0, 1, 2, 3], ref, g, units="hops")
    assert hop["success"] == 1.0 and SM.street_episode_metrics([0, 1, 2], ref, g, units="hops")["success"] == 0.0
    assert SM.street_episode_metrics([0, 1, 2], ref, g, units="metres", success_distance=40.5)["success"] == 1.0
    with pytest.raises(ValueError, match="units"):
        SM.distance_matrix(g, "furlongs")  # type: ignore[arg-type]


def test_edit_distance_and_sed() -> None:
    assert SM.edit_distance([], []) == 0
    assert SM.edit_distance([1, 2, 3], [1, 2, 3]) == 0
    assert SM.edit_distance([1, 2, 3], [1, 3]) == 1
    assert SM.edit_distance([1, 2, 3], [4, 5]) == 3
    assert SM.sed([1, 1, 2, 2, 3], [1, 2, 3], 1.0) == 1.0  # turning in place is not an edit
    assert SM.sed([1, 4, 3], [1, 2, 3], 1.0) == pytest.approx(2 / 3)
    assert SM.sed([1, 2, 3], [1, 2, 3], 0.0) == 0.0
    assert SM.task_completion(np.array([0.0, 1.0, 2.0])).tolist() == [1.0, 1.0, 0.0]


# --- Touchdown format ------------------------------------------------------------------------
def _write_graph(tmp_path):
    # Four panoramas on a north-south street near 40.75 N, 0.0002 deg latitude apart (22.2 m),
    # and one 0.0002 deg of longitude east of the second (16.8 m at this latitude).
    nodes = [("A", 0, 40.7500, -73.9900), ("B", 0, 40.7502, -73.9900), ("C", 0, 40.7504, -73.9900), ("D", 90, 40.7502, -73.9898)]
    (tmp_path / "nodes.txt").write_text("".join(f"{p},{y},{a},{b}\n" for p, y, a, b in nodes))
    links = [("A", 0, "B"), ("B", 180, "A"), ("B", 0, "C"), ("C", 180, "B"), ("B", 90, "D"), ("D", 270, "B")]
    (tmp_path / "links.txt").write_text("".join(f"{a},{h},{b}\n" for a, h, b in links))
    return tmp_path / "nodes.txt", tmp_path / "links.txt"


def test_touchdown_graph_loader(tmp_path) -> None:
    from lingonav.datasets.formats.touchdown import (
        EARTH_RADIUS_M,
        load_touchdown_graph,
        write_touchdown_graph,
    )
    from lingonav.sim.graph_sim import GraphSim

    g = load_touchdown_graph(*_write_graph(tmp_path))
    assert len(g) == 4 and g.num_edges == 6 and g.is_connected()
    lat_m = EARTH_RADIUS_M * math.radians(0.0002)
    assert g.distance("A", "B") == pytest.approx(lat_m, rel=1e-9)
    assert g.distance("A", "C") == pytest.approx(2 * lat_m, rel=1e-9)
    assert g.distance("B", "D") == pytest.approx(lat_m * math.cos(math.radians(g.meta["lat0"])), rel=1e-6)
    assert g.positions[g.index("D"), 0] > g.positions[g.index("B"), 0]  # east is +x
    assert g.meta["yaw"] == [0.0, 0.0, 0.0, 90.0]
    sim = GraphSim(g, 1)
    sim.reset(["B"], np.array([0.0]))
    # Facing north at B: straight ahead (C), then east (D), then behind (A) last.
    assert [c.node_id for c in sim.candidates(0)] == ["C", "D", "A"]
    # Round trip through the writer.
    n2, l2 = write_touchdown_graph(g, tmp_path / "out")
    g2 = load_touchdown_graph(n2, l2)
    assert sorted(map(tuple, g2.edge_list().tolist())) == sorted(map(tuple, g.edge_list().tolist()))
    assert g2.distance("A", "C") == pytest.approx(g.distance("A", "C"), rel=1e-4)


def test_touchdown_routes_loader_and_errors(tmp_path) -> None:
    from lingonav.datasets.formats.touchdown import (
        load_touchdown_graph,
        load_touchdown_routes,
    )

    g = load_touchdown_graph(*_write_graph(tmp_path))
    rows = [
        {"route_id": 7, "city": "new york", "route_panoids": ["A", "B", "D"], "navigation_text": "Go north, turn right.", "start_heading": 10, "end_heading": 90},
        {"route_id": 8, "route_panoids": ["C", "B"], "navigation_text": "Go south.", "start_heading": 180},
    ]  # fmt: skip
    f = tmp_path / "dev.json"
    f.write_text("".join(json.dumps(r) + "\n" for r in rows))
    eps = load_touchdown_routes(f, g)
    assert [e.episode_id for e in eps] == ["7", "8"] and eps[0].split == "dev"
    assert eps[0].start_heading == pytest.approx(math.radians(10)) and eps[1].path == ["C", "B"]
    assert eps[0].distance == pytest.approx(g.path_length(["A", "B", "D"]))
    # Same GraphSim task: replaying the route reaches the goal.
    from lingonav.sim.graph_sim import GraphSim

    sim = GraphSim(g, 1)
    sim.reset([eps[0].start_node], np.array([eps[0].start_heading]))
    for nxt in eps[0].path[1:]:
        k = [c.node_id for c in sim.candidates(0)].index(nxt)
        sim.step(np.array([k]))
    assert sim.node_ids == ["D"]
    # Errors name the file, the record and the field.
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"route_panoids": ["A", "C"], "navigation_text": "x", "start_heading": 0}) + "\n")
    with pytest.raises(FormatError, match=r"bad.json, record 1, field 'route_panoids'.*not a link"):
        load_touchdown_routes(bad, g)
    bad.write_text(json.dumps({"route_panoids": ["A"], "start_heading": 0}) + "\n")
    with pytest.raises(FormatError, match="field 'navigation_text'"):
        load_touchdown_routes(bad, g)
    (tmp_path / "links.txt").write_text("A,0,Z\n")
    with pytest.raises(FormatError, match=r"links.txt, record 1, field 'end_panoid'"):
        load_touchdown_graph(tmp_path / "nodes.txt", tmp_path / "links.txt")


# --- seq2seq -----------------------------------------------------------------------------------
def test_seq2seq_trains_end_to_end_and_is_deterministic() -> None:
    import torch

    from lingonav.tasks.street import FeatureTable
    from lingonav.training.street_trainer import (
        StreetTrainConfig,
        _batch_tensors,
        _teacher_forced,
        evaluate_street_agent,
        teacher_forced_accuracy,
        train_street_agent,
    )

    r = generate_region(replace(TINY, one_way_fraction=0.0), 3, 0)
    eps = sample_routes(r, 12, seed=0, min_length=120, max_length=300)
    table = FeatureTable([r])
    cfg = StreetTrainConfig(epochs=3, batch_size=6, learning_rate=0.01, momentum=0.9, hidden=16, word_dim=8, select_on_dev=False)
    a = train_street_agent([r], eps, table, cfg)
    b = train_street_agent([r], eps, table, cfg)
    assert [row["loss"] for row in a.log] == [row["loss"] for row in b.log]
    assert a.log[-1]["loss"] < a.log[0]["loss"]  # it learns the training routes
    acc = teacher_forced_accuracy(a.policy(), [r], eps)
    assert acc.shape == (12,) and 0.0 <= acc.min() and acc.max() <= 1.0
    # The policy on the batch's observations scores exactly what training computes on recorded steps.
    with torch.no_grad():
        logits, acts = _teacher_forced(a.model, a.vocab, [e.text(cfg.parts) for e in eps],
                                       _batch_tensors(table.vectors, [teacher_steps(r, e) for e in eps]), 160)  # fmt: skip
    valid = acts >= 0
    np.testing.assert_allclose(acc, (((logits.argmax(-1) == acts) & valid).sum(1) / valid.sum(1)).numpy())
    metrics = evaluate_street_agent(a.policy(), [r], eps)
    assert len(metrics) == 12 and all(m["steps"] <= 80 for m in metrics)
    assert {"success", "oracle_success", "error_distance", "tc", "sed", "spd", "ndtw"} <= set(metrics[0])
    # Model selection on dev routes keeps the best epoch; the blind model reads no instruction.
    sel = train_street_agent([r], eps[:4], table, replace(cfg, epochs=2, select_on_dev=True), dev_episodes=eps[4:6])
    assert 1 <= sel.best_epoch <= 2 and "dev_success" in sel.log[0]
    blind = train_street_agent([r], eps[:4], table, replace(cfg, epochs=1, blind=True)).policy()
    obs = StreetTaskBatch({r.id: r}, 2)
    obs.load(0, eps[0])
    obs.load(1, eps[1])
    o = obs.observe()
    blind.reset(np.ones(2, bool), ["x", "y"])
    first = blind.act(o)
    o2 = dict(o, instruction_text=np.array(["", "something else entirely"], dtype=object))
    blind.reset(np.ones(2, bool), ["x", "y"])
    np.testing.assert_array_equal(blind.act(o2), first)


def test_unpacked_encoder_equals_the_packed_lstm() -> None:
    """The encoder runs without packing (linear backward) and gives nn.LSTM's packed numbers."""
    import torch
    from torch import nn

    from lingonav.agents.seq2seq_street import Seq2SeqConfig, Seq2SeqStreetAgent

    torch.manual_seed(0)
    m = Seq2SeqStreetAgent(Seq2SeqConfig(vocab_size=40, direction_dim=12, word_dim=8, hidden=6)).eval()
    lengths = torch.tensor([9, 3, 1, 6])
    mask = torch.arange(9)[None, :] < lengths[:, None]
    tokens = torch.randint(2, 40, (4, 9)).masked_fill(~mask, 0)
    out, last = m.encode(tokens, mask)
    packed = nn.utils.rnn.pack_padded_sequence(m.embed(tokens), lengths, batch_first=True, enforce_sorted=False)
    ref, (h_n, _) = m.encoder(packed)
    ref, _ = nn.utils.rnn.pad_packed_sequence(ref, batch_first=True, total_length=9)
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(last, torch.cat([h_n[-2], h_n[-1]], dim=1))
    # Gradients reach every encoder weight of both directions and both layers.
    m.train()
    m.encode(tokens, mask)[0].sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for n, p in m.encoder.named_parameters() if "weight" in n)


def test_teacher_steps_of_many_routes_equal_one_at_a_time() -> None:
    from lingonav.tasks.street import StepRecords, teacher_steps_many

    r = generate_region(TINY, 4, 0)
    eps = sample_routes(r, 9, seed=1, min_length=120, max_length=300)
    assert len({len(e.path) for e in eps}) > 1  # routes of different lengths walk side by side
    many = teacher_steps_many(r, eps, offset=5)
    for e, rec in zip(eps, many):
        one = teacher_steps(r, e, 5)
        for f in StepRecords.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(rec, f), getattr(one, f))
        assert rec.action[-1] == MAX_CANDIDATES and len(rec) == len(e.path)
    assert teacher_steps_many(r, [], 0) == []


def test_fast_teacher_forced_accuracy_early_stopping_and_chunked_encoding() -> None:
    import torch

    from lingonav.agents.seq2seq_street import Seq2SeqStreetPolicy
    from lingonav.tasks.street import FeatureTable
    from lingonav.training.street_trainer import (
        StreetTrainConfig,
        evaluate_street_agent,
        seq2seq_teacher_forced_accuracy,
        teacher_forced_accuracy,
        train_street_agent,
    )

    r = generate_region(replace(TINY, one_way_fraction=0.0), 3, 0)
    eps = sample_routes(r, 10, seed=0, min_length=120, max_length=300)
    table = FeatureTable([r])
    cfg = StreetTrainConfig(epochs=2, batch_size=4, learning_rate=0.05, hidden=16, word_dim=8, select_on_dev=False)
    a = train_street_agent([r], eps, table, cfg)
    # The one batched pass gives the episode loop's per-route accuracy, for any instruction parts.
    for parts in (PARTS, ("route",)):
        loop = teacher_forced_accuracy(a.policy(), [r], eps, replace(a.task_config(), parts=parts))
        np.testing.assert_allclose(seq2seq_teacher_forced_accuracy(a, [r], eps, table, parts=parts), loop)
    # Encoding new instructions in chunks of one changes no action.
    whole = evaluate_street_agent(a.policy(), [r], eps, batch_size=10)
    one = a.policy()
    one.ENCODE_CHUNK = 1
    assert [m["steps"] for m in evaluate_street_agent(one, [r], eps, batch_size=10)] == [m["steps"] for m in whole]
    assert isinstance(one, Seq2SeqStreetPolicy)
    # Early stopping: with a zero learning rate nothing improves after the first epoch, so
    # patience 2 stops after 3 epochs of 20; the chosen epoch is the first.
    frozen = train_street_agent([r], eps[:6], table, replace(cfg, epochs=20, learning_rate=0.0, patience=2, select_on_dev=True),
                                dev_episodes=eps[6:])  # fmt: skip
    assert len(frozen.log) == 3 and frozen.best_epoch == 1 and {"dev_loss", "train_cpu_seconds"} <= set(frozen.log[0])
    # Without patience every epoch runs; Adam is the other optimizer.
    adam = train_street_agent([r], eps[:6], table, replace(cfg, epochs=3, optimizer="adam"), dev_episodes=eps[6:])
    assert len(adam.log) == 3
    with pytest.raises(ValueError, match="optimizer"):
        train_street_agent([r], eps[:2], table, replace(cfg, epochs=1, optimizer="rmsprop"))
    with pytest.raises(ValueError, match="feature table"):
        seq2seq_teacher_forced_accuracy(a, [r], eps, FeatureTable([r], replace(table.config, ocr_dim=8)))
    assert torch.get_num_threads() >= 1


def test_place_searches_equal_a_plain_loop() -> None:
    """The array-based nearest-place searches of the directions pick what a loop over the places picks."""
    from lingonav.language import route_instructions as RI

    r = generate_region(replace(CITY_STYLES["gridport"], size=500.0), 2, 3)
    g = r.graph
    places = r.named_places()
    rng = np.random.default_rng(0)
    for node in rng.integers(len(g), size=40).tolist():
        h = float(rng.uniform(0, 2 * math.pi))
        pos = g.positions[node, :2]
        fwd, right = np.array([math.sin(h), math.cos(h)]), np.array([math.cos(h), -math.sin(h)])
        best, best_d = None, math.inf
        for b in places:
            c = np.asarray(b.center) - pos
            along, lateral = float(c @ fwd), float(c @ right)
            if -45.0 <= along <= -5.0 and abs(lateral) <= 35.0 and abs(along) < best_d:
                best, best_d = (b, lateral), abs(along)
        want = None if best is None else ("the park" if best[0].kind == "park" else f"the {best[0].category}",
                                          "right" if best[1] > 0 else "left")  # fmt: skip
        assert RI._after_place(r, node, h) == want
        nb = int(g.neighbor_indices(node)[0])
        d = [math.hypot(min(max(g.positions[nb, 0], b.footprint[0]), b.footprint[2]) - g.positions[nb, 0],
                        min(max(g.positions[nb, 1], b.footprint[1]), b.footprint[3]) - g.positions[nb, 1]) for b in places]  # fmt: skip
        got = RI._goal_place(r, [node, nb])
        assert (got is None) == (min(d) >= RI.GOAL_RADIUS)
        if got is not None:
            b = places[int(np.argmin(d))]
            assert got[2] == ("the park" if b.kind == "park" else f"the {b.category}")
    path = g.shortest_path_indices(0, len(g) - 1)
    assert RI._walk_length(g, path) == pytest.approx(g.path_length([g.node_ids[i] for i in path]))

"""R2R evaluation on the real Matterport3D graphs, against an independent networkx reference."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import networkx as nx
import numpy as np
import pytest

import argparse
import sys

from lingonav.evaluation import cli as eval_cli
from lingonav.datasets.formats.mp3d import load_connectivity_dir
from lingonav.datasets.formats.r2r import (
    R2REpisode,
    R2RResult,
    collapse_viewpoints,
    episodes_from_trajectories,
    load_r2r_episodes,
    load_r2r_results,
    parse_instr_id,
    write_r2r_episodes,
    write_r2r_results,
)
from lingonav.errors import FormatError, LingonavError, OptionError
from lingonav.evaluation import metrics as M
from lingonav.evaluation.r2r import R2REvalConfig, evaluate_r2r
from lingonav.world.navgraph import NavGraph
from shared_data import MP3D

DATA = MP3D
CONN = DATA / "connectivity"
SHORTEST = DATA / "val_unseen_shortest_agent.json"
needs_data = pytest.mark.skipif(not SHORTEST.exists(), reason="shared Matterport3D test data not present")


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    graphs = load_connectivity_dir(CONN)
    results = load_r2r_results(SHORTEST)
    episodes = episodes_from_trajectories(results, graphs)
    d = tmp_path_factory.mktemp("r2r")
    write_r2r_episodes(episodes, d / "R2R_val_unseen.json")
    return SimpleNamespace(graphs=graphs, results=results, episodes=episodes, dir=d)


def main(argv: list[str]) -> int:
    """``lingonav eval ...`` as ``lingonav.cli.main`` runs it: the same group wiring and error handling.

    Built here so these tests do not depend on every other command group importing cleanly.
    """
    parser = argparse.ArgumentParser(prog="lingonav")
    groups = parser.add_subparsers(dest="group")
    eval_cli.add_cli(groups.add_parser("eval").add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LingonavError as e:
        print(f"lingonav: error: {e}", file=sys.stderr)
        return 1


def run(tmp: Path, episodes: Path, results: Path, *extra: str) -> tuple[int, dict]:
    out = tmp / "metrics.json"
    rc = main(["eval", "r2r", "--episodes", str(episodes), "--connectivity", str(CONN), "--results", str(results),
               "--out", str(out), "--n-boot", "200", *extra])
    return rc, json.loads(out.read_text())


# --- an independent reference: networkx on the raw connectivity JSON, formulas as published ----
def nx_graph(scan: str) -> nx.Graph:
    data = json.loads((CONN / f"{scan}_connectivity.json").read_text())
    g = nx.Graph()
    for i, a in enumerate(data):
        if not a["included"]:
            continue
        for j, ok in enumerate(a["unobstructed"]):
            b = data[j]
            if ok and b["included"]:
                pa = np.array([a["pose"][3], a["pose"][7], a["pose"][11]])
                pb = np.array([b["pose"][3], b["pose"][7], b["pose"][11]])
                g.add_edge(a["image_id"], b["image_id"], weight=float(np.linalg.norm(pa - pb)))
    return g


def reference_scores(g: nx.Graph, ref: list[str], traj: list[str], th: float = 3.0) -> dict[str, float]:
    """R2R eval.py (NE, OE, TL, SR, OSR, SPL), dtw.py (nDTW, SDTW) and cls.py (CLS), written out."""
    d = {r: nx.single_source_dijkstra_path_length(g, r) for r in set(ref)}
    start, goal = ref[0], ref[-1]
    ne = d[goal][traj[-1]]
    oe = min(d[goal][v] for v in traj)
    tl = sum(g[a][b]["weight"] for a, b in zip(traj, traj[1:]) if a != b)
    sp = d[goal][start]
    sr = float(ne < th)
    table = np.full((len(traj) + 1, len(ref) + 1), np.inf)
    table[0, 0] = 0
    for i in range(1, len(traj) + 1):
        for j in range(1, len(ref) + 1):
            table[i, j] = d[ref[j - 1]][traj[i - 1]] + min(table[i - 1, j], table[i, j - 1], table[i - 1, j - 1])
    ndtw = math.exp(-table[-1, -1] / (th * len(ref)))
    coverage = np.mean([math.exp(-min(d[r][q] for q in traj) / th) for r in ref])
    ref_len = sum(g[a][b]["weight"] for a, b in zip(ref, ref[1:]))
    expected = coverage * ref_len
    ls = expected / (expected + abs(expected - tl))
    return {"NE": ne, "OE": oe, "TL": tl, "steps": len(traj) - 1, "SR": sr, "OSR": float(oe < th),
            "SPL": sr * sp / max(tl, sp), "nDTW": ndtw, "SDTW": ndtw * (ne <= th), "CLS": coverage * ls}


# --- the shortest-path agent -------------------------------------------------------------------------
@needs_data
def test_shortest_agent_scores_perfectly_through_the_cli(world, tmp_path):
    rc, out = run(tmp_path, world.dir / "R2R_val_unseen.json", SHORTEST)
    assert rc == 0
    assert out["num_scored"] == 2349 and not out["rejected"] and not out["missing"] and not out["unknown"]
    s = out["summary"]
    for key in ("SR", "OSR", "nDTW", "SDTW"):
        # 2349 of 2349: the bootstrap gives [1, 1], a Wilson interval (binary rates) a lower end just below 1
        assert s[key]["mean"] == 1.0 and s[key]["hi"] == 1.0 and 0.99 < s[key]["lo"] <= 1.0, key
    assert s["SPL"]["mean"] == pytest.approx(1.0, abs=1e-12)
    assert s["CLS"]["mean"] == pytest.approx(1.0, abs=1e-12)
    assert s["NE"]["mean"] == 0.0
    # Per episode: TL is the episode's distance, and the CI brackets the mean.
    by_pid = {e.path_id: e for e in world.episodes}
    for iid, row in out["episodes"].items():
        assert row["TL"] == pytest.approx(by_pid[parse_instr_id(iid)[0]].distance, rel=1e-9)
    assert s["TL"]["lo"] < s["TL"]["mean"] < s["TL"]["hi"]


@needs_data
def test_built_episodes_are_the_collapsed_shortest_paths(world):
    assert len(world.episodes) == 783 and len({e.scan for e in world.episodes}) == 11
    ep = world.episodes[0]
    g = world.graphs[ep.scan]
    assert ep.path == g.shortest_path(ep.path[0], ep.path[-1]) or math.isclose(
        g.path_length(ep.path), g.distance(ep.path[0], ep.path[-1]))
    assert all(a != b for a, b in zip(ep.path, ep.path[1:]))
    assert len(ep.instructions) == 3 and ep.instr_ids == [f"{ep.path_id}_{k}" for k in range(3)]
    with pytest.raises(FormatError, match="no graph"):
        episodes_from_trajectories([R2RResult("1_0", [("nowhere", 0.0, 0.0)])], world.graphs)


# --- perturbed trajectories ----------------------------------------------------------------------------
def perturbations(ep: R2REpisode, g: NavGraph, rng: np.random.Generator) -> list[list[str]]:
    """Truncated, random walk (with turns in place), overshoot."""
    ref = ep.path
    truncated = ref[: max(1, len(ref) // 2)]
    walk = [ref[0]]
    for _ in range(int(rng.integers(1, 12))):
        if rng.random() < 0.25:
            walk.append(walk[-1])  # turn in place
        else:
            walk.append(str(rng.choice(g.neighbors(walk[-1]))))
    over = list(ref)
    for _ in range(int(rng.integers(1, 4))):
        over.append(str(rng.choice(g.neighbors(over[-1]))))
    return [truncated, walk, over]


@needs_data
def test_perturbed_trajectories_match_the_networkx_reference(world, tmp_path):
    rng = np.random.default_rng(2024)
    chosen = world.episodes[::20]
    results, expected = [], {}
    nx_graphs: dict[str, nx.Graph] = {}
    for ep in chosen:
        g = nx_graphs.setdefault(ep.scan, nx_graph(ep.scan))
        for k, traj in enumerate(perturbations(ep, world.graphs[ep.scan], rng)):
            iid = f"{ep.path_id}_{k}"
            results.append(R2RResult(iid, [(v, 0.5 * t, 0.0) for t, v in enumerate(traj)]))
            expected[iid] = reference_scores(g, ep.path, traj)
    write_r2r_episodes(chosen, tmp_path / "eps.json")
    write_r2r_results(results, tmp_path / "res.json")
    rc, out = run(tmp_path, tmp_path / "eps.json", tmp_path / "res.json")
    assert rc == 0 and out["num_scored"] == len(results)
    for iid, want in expected.items():
        got = out["episodes"][iid]
        for key, value in want.items():
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (iid, key)
    # The summary is the mean of the per-episode values.
    for key in ("SR", "SPL", "nDTW", "CLS", "NE"):
        assert out["summary"][key]["mean"] == pytest.approx(np.mean([w[key] for w in expected.values()]))
    # Sanity of the perturbations themselves: overshoots stay off the goal, truncations fail SR often.
    assert out["summary"]["SR"]["mean"] < 1.0 and out["summary"]["SPL"]["mean"] <= out["summary"]["SR"]["mean"]


# --- rejected and missing trajectories -----------------------------------------------------------------
@needs_data
def test_bad_trajectories_are_rejected_with_their_instr_id_and_missing_ones_listed(world, tmp_path):
    eps = world.episodes[:4]
    write_r2r_episodes(eps, tmp_path / "eps.json")
    good = [r for r in world.results if parse_instr_id(r.instr_id)[0] in {e.path_id for e in eps}]
    by_id = {r.instr_id: r for r in good}
    e0, e1, e2 = eps[0], eps[1], eps[2]
    far = next(v for v in world.graphs[e0.scan].node_ids
               if v not in world.graphs[e0.scan].neighbors(e0.path[0]) and v != e0.path[0])
    bad = {
        f"{e0.path_id}_0": R2RResult(f"{e0.path_id}_0", [(e0.path[0], 0.0, 0.0), (far, 0.0, 0.0)]),  # jump
        f"{e1.path_id}_1": R2RResult(f"{e1.path_id}_1", [(e1.path[1], 0.0, 0.0)]),  # wrong start
        f"{e2.path_id}_2": R2RResult(f"{e2.path_id}_2", [(e2.path[0], 0.0, 0.0), ("not-a-viewpoint", 0.0, 0.0)]),
    }
    dropped = f"{eps[3].path_id}_1"
    submitted = [bad.get(iid, r) for iid, r in by_id.items() if iid != dropped]
    submitted.append(R2RResult("999999_0", [(e0.path[0], 0.0, 0.0)]))
    write_r2r_results(submitted, tmp_path / "res.json")
    rc, out = run(tmp_path, tmp_path / "eps.json", tmp_path / "res.json")
    assert rc == 1
    reasons = {r["instr_id"]: r["reason"] for r in out["rejected"]}
    assert set(reasons) == set(bad)
    assert "not adjacent" in reasons[f"{e0.path_id}_0"] and far in reasons[f"{e0.path_id}_0"]
    assert "start" in reasons[f"{e1.path_id}_1"]
    assert "not-a-viewpoint" in reasons[f"{e2.path_id}_2"]
    assert out["missing"] == [dropped]
    assert out["unknown"] == ["999999_0"]
    assert out["num_scored"] == 12 - 3 - 1 and out["summary"]["SR"]["mean"] == 1.0


# --- conventions on a hand-built graph --------------------------------------------------------------------
def toy() -> tuple[dict[str, NavGraph], R2REpisode]:
    """a(0,0) - b(1.5,0) - c(3,0) - e(6,0) on a line, and a detour a - f(1.5,2) - c.

    Shortest a->e = 6 m; the reference path a f c e is 2.5 + 2.5 + 3 = 8 m long.
    """
    pos = np.array([[0, 0, 0], [1.5, 0, 0], [3, 0, 0], [6, 0, 0], [1.5, 2, 0]], dtype=float)
    ids = ["a", "b", "c", "e", "f"]
    g = NavGraph(ids, pos, [(0, 1), (1, 2), (2, 3), (0, 4), (4, 2)], symmetric=True, meta={"scan": "toy"})
    return {"toy": g}, R2REpisode(7, "toy", ["a", "f", "c", "e"], 0.0, 8.0, ["go"])


def score(traj: list[str], **cfg) -> dict[str, float]:
    graphs, ep = toy()
    ev = evaluate_r2r([ep], [R2RResult("7_0", [(v, 0.0, 0.0) for v in traj])], graphs, R2REvalConfig(n_boot=10, **cfg))
    assert ev.complete, ev.rejected
    return {k: float(v[0]) for k, v in ev.per_episode.items()}


def test_success_threshold_convention_at_exactly_three_metres():
    strict = score(["a", "b", "c"])  # stops at c, exactly 3 m from e
    assert strict["NE"] == 3.0 and strict["SR"] == 0.0 and strict["OSR"] == 0.0 and strict["SPL"] == 0.0
    assert strict["SDTW"] == strict["nDTW"] > 0  # dtw.py counts d <= 3 as success
    inclusive = score(["a", "b", "c"], success_inclusive=True)
    assert inclusive["SR"] == 1.0 and inclusive["OSR"] == 1.0 and inclusive["SPL"] == 1.0  # 6 / max(3, 6)
    assert score(["a", "b", "c"], sdtw_inclusive=False)["SDTW"] == 0.0


def test_spl_length_shortest_or_reference():
    walked_reference = ["a", "f", "c", "e"]
    assert score(walked_reference)["SPL"] == pytest.approx(6 / 8)  # eval.py: shortest distance 6 m
    assert score(walked_reference, spl_length="reference")["SPL"] == 1.0  # reference path 8 m
    assert score(["a", "b", "c", "e"])["SPL"] == 1.0
    assert score(["a", "b", "c", "e"], spl_length="reference")["SPL"] == 1.0  # 8 / max(6, 8)


def test_repeated_viewpoints_kept_or_collapsed_for_dtw():
    graphs, ep = toy()
    g = graphs["toy"]
    traj = ["a", "b", "b", "b", "c", "e"]
    q = [g.index(v) for v in traj]
    r = [g.index(v) for v in ep.path]
    kept, collapsed = score(traj), score(traj, collapse_repeats=True)
    assert kept["nDTW"] == pytest.approx(M.ndtw_on_graph(q, r, g.distances))
    assert collapsed["nDTW"] == pytest.approx(M.ndtw_on_graph(q, r, g.distances, collapse=True))
    assert collapsed["nDTW"] > kept["nDTW"]
    assert kept["CLS"] == collapsed["CLS"] and kept["TL"] == collapsed["TL"] == 6.0
    assert kept["steps"] == 5.0


def test_hop_units():
    hops = score(["a", "b"], units="hops")
    assert hops["NE"] == 2.0 and hops["TL"] == 1.0 and hops["SR"] == 1.0  # b -> c -> e, threshold 3 hops
    assert hops["SPL"] == 1.0  # l = 2 hops (a b c e has 3, a f c e too: shortest a->e is 3 hops)
    metres = score(["a", "b"])
    assert metres["NE"] == 4.5 and metres["SR"] == 0.0


def test_degenerate_episodes():
    graphs, _ = toy()
    one_node = R2REpisode(1, "toy", ["c"], 0.0, 0.0, ["stay"])
    ev = evaluate_r2r([one_node], [R2RResult("1_0", [("c", 0.0, 0.0), ("c", 1.0, 0.0)])], graphs, R2REvalConfig(n_boot=10))
    row = {k: float(v[0]) for k, v in ev.per_episode.items()}
    assert row == {"TL": 0.0, "steps": 1.0, "NE": 0.0, "OE": 0.0, "OSR": 1.0, "SR": 1.0, "SPL": 1.0,
                   "nDTW": 1.0, "SDTW": 1.0, "CLS": 1.0}
    # Start is the goal but the agent wanders off and comes back: success, yet SPL = 0 / 3 = 0.
    ev = evaluate_r2r([one_node], [R2RResult("1_0", [("c", 0, 0), ("b", 0, 0), ("c", 0, 0)])], graphs, R2REvalConfig(n_boot=10))
    assert ev.per_episode["SR"][0] == 1.0 and ev.per_episode["SPL"][0] == 0.0 and ev.per_episode["CLS"][0] == 0.0
    # An unreachable goal (a graph in two pieces) has no reference path: the episode is refused.
    pos = np.array([[0, 0, 0], [1, 0, 0], [9, 0, 0]], dtype=float)
    split = {"s": NavGraph(["x", "y", "z"], pos, [(0, 1)], symmetric=True)}
    with pytest.raises(FormatError, match="step 1 jumps from 'x' to 'z', which are not adjacent"):
        evaluate_r2r([R2REpisode(2, "s", ["x", "z"], 0.0, 0.0, ["go"])], [R2RResult("2_0", [("x", 0, 0)])], split)
    # A goal the agent cannot reach from where it stopped (one-way edges): NE is inf, no NaN.
    oneway = {"s": NavGraph(["x", "y", "z"], pos, [(0, 1), (0, 2)], symmetric=False)}
    ep = R2REpisode(2, "s", ["x", "z"], 0.0, 0.0, ["go"])
    ev = evaluate_r2r([ep], [R2RResult("2_0", [("x", 0, 0), ("y", 0, 0)])], oneway, R2REvalConfig(n_boot=10))
    row = {k: float(v[0]) for k, v in ev.per_episode.items()}
    assert row["NE"] == math.inf and row["SR"] == row["SPL"] == row["SDTW"] == 0.0
    assert not any(math.isnan(v) for v in row.values())
    assert ev.to_dict()["episodes"]["2_0"]["NE"] is None  # JSON has no inf
    # Nothing valid at all: no summary, no crash.
    ev = evaluate_r2r([ep], [R2RResult("2_0", [("y", 0, 0)])], oneway)
    assert ev.summary == {} and ev.rejected and not ev.complete


def test_config_validation_and_unknown_scan():
    with pytest.raises(OptionError):
        R2REvalConfig(threshold=0)
    with pytest.raises(OptionError):
        R2REvalConfig(spl_length="euclid")  # type: ignore[arg-type]
    graphs, ep = toy()
    with pytest.raises(FormatError, match="no connectivity graph"):
        evaluate_r2r([R2REpisode(1, "elsewhere", ["a"], 0, 0, ["x"])], [], graphs)
    with pytest.raises(FormatError, match="field 'path'"):
        evaluate_r2r([R2REpisode(1, "toy", ["a", "zz"], 0, 0, ["x"])], [], graphs)


# --- the file formats -----------------------------------------------------------------------------------
def write(tmp: Path, name: str, data) -> Path:
    p = tmp / name
    p.write_text(json.dumps(data))
    return p


GOOD_EP = {"distance": 1.0, "scan": "s", "path_id": 3, "path": ["a", "b"], "heading": 0.5, "instructions": ["x", "y"]}


def test_episode_reader_validates_with_file_record_and_field(tmp_path):
    eps = load_r2r_episodes(write(tmp_path, "ok.json", [GOOD_EP]))
    assert eps[0].instr_ids == ["3_0", "3_1"] and eps[0].heading == 0.5
    cases = [
        ({k: v for k, v in GOOD_EP.items() if k != "scan"}, "field 'scan'"),
        ({**GOOD_EP, "path": []}, "field 'path'"),
        ({**GOOD_EP, "path_id": "3"}, "field 'path_id'"),
        ({**GOOD_EP, "heading": "north"}, "field 'heading'"),
        ({**GOOD_EP, "instructions": [1]}, "field 'instructions'"),
    ]
    for record, where in cases:
        p = write(tmp_path, "bad.json", [GOOD_EP | {"path_id": 9}, record])
        with pytest.raises(FormatError) as err:
            load_r2r_episodes(p)
        assert str(p) in str(err.value) and "record 1" in str(err.value) and where in str(err.value)
    with pytest.raises(FormatError, match="duplicate path_id"):
        load_r2r_episodes(write(tmp_path, "dup.json", [GOOD_EP, GOOD_EP]))
    (tmp_path / "broken.json").write_text("[{")
    with pytest.raises(FormatError, match="not valid JSON"):
        load_r2r_episodes(tmp_path / "broken.json")
    with pytest.raises(FormatError, match="not found"):
        load_r2r_episodes(tmp_path / "absent.json")


def test_results_reader_validates_with_file_record_and_field(tmp_path):
    ok = {"instr_id": "3_0", "trajectory": [["a", 0.0, 0.0], ["b", 1.5, -0.1]]}
    assert load_r2r_results(write(tmp_path, "ok.json", [ok]))[0].viewpoints == ["a", "b"]
    cases = [
        ({"instr_id": "3_1", "trajectory": [["a", 0.0, 0.0], ["b", 0.0]]}, "field 'trajectory[1]'"),
        ({"instr_id": "3_1", "trajectory": [["a", "x", 0.0]]}, "field 'trajectory[0]'"),
        ({"instr_id": "3_1", "trajectory": []}, "field 'trajectory'"),
        ({"instr_id": "three", "trajectory": [["a", 0, 0]]}, "field 'instr_id'"),
        ({"trajectory": [["a", 0, 0]]}, "field 'instr_id'"),
        ({"instr_id": "3_0", "trajectory": [["a", 0, 0]]}, "duplicate instr_id"),
    ]
    for record, where in cases:
        p = write(tmp_path, "bad.json", [ok, record])
        with pytest.raises(FormatError) as err:
            load_r2r_results(p)
        assert str(p) in str(err.value) and "record 1" in str(err.value) and where in str(err.value)


def test_writers_round_trip_deterministically(tmp_path):
    eps = [R2REpisode(3, "s", ["a", "b"], 0.5, 1.0, ["x"], {"start_region": 4})]
    res = [R2RResult("3_0", [("a", 0.0, 0.0), ("b", 1.0, 0.0)])]
    for suffix in (".json", ".json.gz"):
        write_r2r_episodes(eps, tmp_path / f"e{suffix}")
        write_r2r_results(res, tmp_path / f"r{suffix}")
        assert load_r2r_episodes(tmp_path / f"e{suffix}") == eps
        assert load_r2r_results(tmp_path / f"r{suffix}") == res
        first = (tmp_path / f"e{suffix}").read_bytes()
        write_r2r_episodes(eps, tmp_path / f"e{suffix}")
        assert (tmp_path / f"e{suffix}").read_bytes() == first
    assert collapse_viewpoints(["a", "a", "b", "a"]) == ["a", "b", "a"]
    assert parse_instr_id("4332_2") == (4332, 2)
    with pytest.raises(ValueError):
        parse_instr_id("4332")


@needs_data
def test_cli_reports_format_errors_and_missing_scans(tmp_path, capsys):
    eps = write(tmp_path, "eps.json", [GOOD_EP | {"scan": "NOSUCHSCAN"}])
    res = write(tmp_path, "res.json", [{"instr_id": "3_0", "trajectory": [["a", 0, 0]]}])
    rc = main(["eval", "r2r", "--episodes", str(eps), "--connectivity", str(CONN), "--results", str(res)])
    assert rc == 1 and "NOSUCHSCAN_connectivity.json" in capsys.readouterr().err
    bad = write(tmp_path, "bad.json", [{"instr_id": "3_0"}])
    rc = main(["eval", "r2r", "--episodes", str(eps), "--connectivity", str(CONN), "--results", str(bad)])
    assert rc == 1 and "field 'trajectory'" in capsys.readouterr().err


@needs_data
def test_lingonav_main_runs_eval_r2r(world, tmp_path):
    from lingonav.cli import main as lingonav_main

    out = tmp_path / "m.json"
    rc = lingonav_main(["eval", "r2r", "--episodes", str(world.dir / "R2R_val_unseen.json"), "--connectivity", str(CONN),
                        "--results", str(SHORTEST), "--out", str(out), "--n-boot", "50"])
    assert rc == 0 and json.loads(out.read_text())["summary"]["SR"]["mean"] == 1.0


# --- the light path: arrays instead of graphs, columns instead of objects (issue 21) ---------------------
@needs_data
def test_numpy_all_pairs_are_the_navgraph_distances_to_the_last_bit(world):
    from lingonav.datasets.formats.mp3d import load_connectivity_arrays_dir
    from lingonav.evaluation.r2r import _all_pairs_shortest

    scans = sorted({e.scan for e in world.episodes})
    arrays = load_connectivity_arrays_dir(CONN, scans=scans)
    for scan in scans:
        a, g = arrays[scan], world.graphs[scan]
        assert a.node_ids == g.node_ids and np.array_equal(a.edges, g.edge_list())
        assert np.array_equal(a.edge_lengths(), g.adjacency.tocoo().data)
        assert np.array_equal(_all_pairs_shortest(len(a), a.edges, a.edge_lengths()), g.distances), scan
        assert np.array_equal(_all_pairs_shortest(len(a), a.edges, np.ones(len(a.edges))), g.hop_distances), scan
    # Unreachable pairs stay infinite; a graph without edges is the identity's zeros.
    two_parts = np.array([[0, 1], [1, 0], [2, 3], [3, 2]])
    d = _all_pairs_shortest(4, two_parts, np.array([1.0, 1.0, 2.0, 2.0]))
    assert d[0, 1] == 1.0 and d[2, 3] == 2.0 and np.isinf(d[0, 2]) and np.isinf(d[3, 1]) and np.all(np.diag(d) == 0)
    assert np.array_equal(_all_pairs_shortest(2, np.zeros((0, 2), dtype=np.int64), np.zeros(0)), [[0, np.inf], [np.inf, 0]])


@needs_data
def test_arrays_and_columns_score_exactly_as_graphs_and_objects(world, tmp_path):
    """evaluate_r2r_files (connectivity arrays, result columns) = evaluate_r2r on NavGraphs and R2RResult objects."""
    from lingonav.evaluation.r2r import evaluate_r2r_files

    rng = np.random.default_rng(7)
    chosen = world.episodes[::15]
    results = []
    for ep in chosen:
        for k, traj in enumerate(perturbations(ep, world.graphs[ep.scan], rng)):
            results.append(R2RResult(f"{ep.path_id}_{k}", [(v, 0.25 * t, -0.1) for t, v in enumerate(traj)]))
    results = [results[i] for i in rng.permutation(len(results))]
    write_r2r_episodes(chosen, tmp_path / "eps.json")
    write_r2r_results(results, tmp_path / "res.json")
    for cfg in (R2REvalConfig(n_boot=300), R2REvalConfig(n_boot=300, units="hops", collapse_repeats=True, seed=3)):
        from_files = evaluate_r2r_files(tmp_path / "eps.json", CONN, tmp_path / "res.json", cfg)
        from_objects = evaluate_r2r(chosen, results, world.graphs, cfg)
        assert from_files.to_dict() == from_objects.to_dict()
        assert from_files.complete and len(from_files.instr_ids) == len(results)
        assert from_files.means()["SR"] < 1.0


def test_result_columns_read_what_the_record_parser_reads(tmp_path):
    from lingonav.datasets.formats.r2r import (
        _parse_r2r_results_records,
        load_r2r_result_columns,
        parse_r2r_result_columns,
        parse_r2r_results,
    )

    data = [{"instr_id": "3_0", "trajectory": [["a", 0, 0.5], ["b", 1.5, -0.1], ["a", 2.0, 0.0]]},
            {"instr_id": "-4_2", "trajectory": [["c", 1e300, 0]]},
            {"instr_id": "5_\u0663", "trajectory": [["a", 0.0, 0.0]]}]  # Arabic-Indic 3: str.isdigit() says yes
    cols = parse_r2r_result_columns(data)
    assert cols.instr_ids == ["3_0", "-4_2", "5_\u0663"] and cols.lengths.tolist() == [3, 1, 1]
    assert cols.vocabulary == ["a", "b", "c"] and cols.codes.tolist() == [0, 1, 0, 2, 0]
    assert cols.viewpoints == ["a", "b", "a", "c", "a"] and cols.headings.tolist() == [0.0, 1.5, 2.0, 1e300, 0.0]
    assert cols.to_results() == _parse_r2r_results_records(data, source="x") == parse_r2r_results(data)
    assert cols.result(1) == R2RResult("-4_2", [("c", 1e300, 0.0)])
    assert len(parse_r2r_result_columns([])) == 0
    # Anything the record parser rejects, the columns reader rejects with the same message.
    bad_records = [
        {"instr_id": "3_1", "trajectory": [["a", True, 0.0]]},  # true is no angle
        {"instr_id": "3_1", "trajectory": [["a", "1.0", 0.0]]},
        {"instr_id": "3_1", "trajectory": [["a", 0.0, float("nan")]]},
        {"instr_id": "3_1", "trajectory": [["a", 0.0]]},
        {"instr_id": "3_1", "trajectory": [[["a"], 0.0, 0.0]]},
        {"instr_id": "3_1", "trajectory": ["abc"]},
        {"instr_id": "3_1", "trajectory": []},
        {"instr_id": "--3_1", "trajectory": [["a", 0, 0]]},
        {"instr_id": 31, "trajectory": [["a", 0, 0]]},
        {"instr_id": "3_0", "trajectory": [["a", 0, 0]]},
        {"trajectory": [["a", 0, 0]]},
        ["3_1"],
    ]
    for bad in bad_records:
        with pytest.raises(FormatError) as want:
            _parse_r2r_results_records(data + [bad], source="r.json")
        with pytest.raises(FormatError) as got:
            parse_r2r_result_columns(data + [bad], source="r.json")
        assert str(got.value) == str(want.value) and "record 3" in str(got.value), bad
    assert load_r2r_result_columns(write(tmp_path, "r.json", data)).to_results() == parse_r2r_results(data)


def test_episode_reader_checks_a_whole_file_as_the_record_parser_does(tmp_path):
    from lingonav.datasets.formats.r2r import parse_r2r_episodes
    from lingonav.datasets.formats.records import Skipped

    good = [GOOD_EP, GOOD_EP | {"path_id": 4, "heading": 1, "start_region": [1, 2]},
            {k: v for k, v in GOOD_EP.items() if k not in ("heading", "distance")} | {"path_id": 5}]
    eps = parse_r2r_episodes(good)
    assert [e.path_id for e in eps] == [3, 4, 5] and eps[1].heading == 1.0 and type(eps[1].heading) is float
    assert eps[1].extra == {"start_region": [1, 2]} and eps[0].extra == {} and eps[2].distance == 0.0
    assert eps[0].path is not GOOD_EP["path"]  # copies, as the record parser makes
    assert load_r2r_episodes(write(tmp_path, "e.json", good)) == eps
    skipped = Skipped()
    kept = parse_r2r_episodes(good + [GOOD_EP | {"path_id": 6, "heading": True}], skip_bad=True, skipped=skipped)
    assert [e.path_id for e in kept] == [3, 4, 5] and skipped.by_field() == {"heading": 1}


@needs_data
def test_eval_r2r_process_imports_no_graph_or_plotting_library(world):
    """The whole `lingonav eval r2r` run, in a fresh interpreter: NumPy and Rich, never numba, SciPy, torch, ..."""
    import subprocess

    code = (
        "import sys\n"
        "from lingonav.cli import main\n"
        f"rc = main(['eval', 'r2r', '--episodes', {str(world.dir / 'R2R_val_unseen.json')!r}, '--connectivity', {str(CONN)!r},"
        f" '--results', {str(SHORTEST)!r}, '--n-boot', '20'])\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'scipy', 'torch', 'matplotlib', 'networkx', 'llvmlite'})\n"
        "ours = sorted(m for m in sys.modules if m in ('lingonav.world.navgraph', 'lingonav.evaluation.reverie_eval',"
        " 'lingonav.report', 'lingonav.tasks', 'numpy.ma'))\n"
        "print('RESULT', rc, heavy, ours)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120)
    line = [x for x in out.stdout.splitlines() if x.startswith("RESULT")]
    assert line == ["RESULT 0 [] []"], out.stdout[-2000:] + out.stderr[-2000:]


def test_command_lookup_finds_modules_without_importing_their_packages():
    import subprocess

    code = ("import sys\nfrom lingonav.cli import ENTRIES, _available\n"
            "found = [_available(m) for _, _, m, _ in ENTRIES]\n"
            "print('RESULT', all(found), _available('lingonav.nope.cli'), _available('lingonav.report.nope'),"
            " _available('nope_pkg.cli'), 'lingonav.report' in sys.modules, 'lingonav.world' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert "RESULT True False False False False False" in out.stdout, out.stdout + out.stderr


@needs_data
def test_a_reference_path_that_jumps_between_viewpoints_is_a_format_error(world, tmp_path, capsys):
    ep = next(e for e in world.episodes if len(e.path) >= 4)
    jumped = [e if e is not ep else R2REpisode(e.path_id, e.scan, [e.path[0], *e.path[2:]], e.heading, e.distance,
                                                 e.instructions) for e in world.episodes]
    eps_file = tmp_path / "R2R_jumped.json"
    write_r2r_episodes(jumped, eps_file)
    res = tmp_path / "res.json"
    write_r2r_results(world.results, res)
    rc = main(["eval", "r2r", "--episodes", str(eps_file), "--connectivity", str(CONN), "--results", str(res)])
    err = capsys.readouterr().err
    assert rc == 1 and "R2R_jumped.json" in err and f"record {ep.path_id}" in err and "field 'path'" in err
    assert f"jumps from {ep.path[0]!r} to {ep.path[2]!r}" in err and "not adjacent" in err
    # Staying at a viewpoint (a repeated id) is not a jump; the file as published still scores.
    stay = [e if e is not ep else R2REpisode(e.path_id, e.scan, [e.path[0], *e.path], e.heading, e.distance,
                                              e.instructions) for e in world.episodes]
    out = evaluate_r2r(stay, world.results, world.graphs)
    assert out.summary["SR"].mean == 1.0

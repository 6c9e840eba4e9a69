"""`lingonav eval r2r` / `eval reverie` on real-shaped files: interleaved scans, official REVERIE ids, BBox files.

The fixtures use the real Matterport3D connectivity graphs of three val_unseen scans and are
checked against independent references: networkx on the raw connectivity JSON, R2R's
``eval.py`` formulas (``reference_scores`` of test_r2r_eval) and REVERIE's ``eval_release.py``
rules written out below (box files read as ``loadObjProposals`` reads them).
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import networkx as nx
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lingonav.cli import main as lingonav_main
from lingonav.datasets.formats.check import check_file
from lingonav.datasets.formats.mp3d import load_connectivity_dir
from lingonav.datasets.formats.r2r import R2REpisode, R2RResult, write_r2r_episodes, write_r2r_results
from lingonav.datasets.formats.reverie import (
    ReverieEpisode,
    ReverieResult,
    load_bboxes,
    load_reverie_results,
    parse_reverie_instr_id,
    parse_reverie_results,
    write_reverie_episodes,
    write_reverie_results,
)
from lingonav.errors import FormatError
from lingonav.evaluation.r2r import R2REvalConfig, evaluate_r2r
from lingonav.evaluation.reverie_eval import ReverieEvalConfig, evaluate_reverie_results
from shared_data import MP3D
from test_r2r_eval import nx_graph, reference_scores

CONN = MP3D / "connectivity"
#: Sorted, the bank is 2azQ (215 nodes), 8194 (20), zsNo (53): zsNo is the bank's last scan.
SCANS = ["2azQ1b91cZZ", "8194nk5LbLH", "zsNo4HB9uLZ"]
LAST = "zsNo4HB9uLZ"
pytestmark = pytest.mark.skipif(not all((CONN / f"{s}_connectivity.json").exists() for s in SCANS),
                                reason="shared Matterport3D connectivity graphs not present")


def traj(vps: list[str]) -> list[tuple[str, float, float]]:
    return [(v, 0.5 * t, 0.0) for t, v in enumerate(vps)]


@pytest.fixture(scope="module")
def graphs():
    return load_connectivity_dir(CONN, scans=SCANS)


@pytest.fixture(scope="module")
def nxg():
    return {s: nx_graph(s) for s in SCANS}


def _path(g, rng, *, start_from: int = 0, end: str | None = None, min_len: int = 3) -> list[str]:
    while True:
        a = g.node_ids[int(rng.integers(start_from, len(g)))]
        b = end or g.node_ids[int(rng.integers(0, len(g)))]
        if a != b and np.isfinite(g.distance(a, b)):
            p = g.shortest_path(a, b)
            if len(p) >= min_len:
                return p


def _walk(g, start: str, rng, n: int) -> list[str]:
    w = [start]
    for _ in range(n):
        w.append(w[-1] if rng.random() < 0.2 else str(rng.choice(g.neighbors(w[-1]))))
    return w


# --- R2R: trajectories interleaving three scans, running to the last node of the bank's last scan ---------
@pytest.fixture(scope="module")
def r2r_case(graphs, tmp_path_factory):
    """Episodes in file order zsNo, 2azQ, 8194, zsNo, ...; every zsNo path ends at zsNo's last node and
    the next trajectory (2azQ) starts at a node index >= len(zsNo): the layout that crashed."""
    rng = np.random.default_rng(15)
    last = graphs[LAST]
    episodes, results = [], []
    for rnd in range(4):
        for scan in (LAST, "2azQ1b91cZZ", "8194nk5LbLH"):
            g = graphs[scan]
            if scan == LAST:
                path = _path(g, rng, end=last.node_ids[-1])
            elif scan == "2azQ1b91cZZ":
                path = _path(g, rng, start_from=len(last))
            else:
                path = _path(g, rng)
            pid = 100 * rnd + len(episodes)
            ep = R2REpisode(pid, scan, path, 0.0, g.path_length(path), ["a", "b"])
            episodes.append(ep)
            results.append(R2RResult(f"{pid}_0", traj(path)))  # the ground truth
            # second instruction: a turn in place then the path (still ends at the last node) or a random walk
            other = [path[0], *path] if scan == LAST else _walk(g, path[0], rng, int(rng.integers(1, 8)))
            results.append(R2RResult(f"{pid}_1", traj(other)))
    d = tmp_path_factory.mktemp("r2r_interleaved")
    write_r2r_episodes(episodes, d / "R2R_val_unseen.json")
    write_r2r_results(results, d / "results.json")
    return SimpleNamespace(episodes=episodes, results=results, dir=d)


def test_fixture_has_the_layout_that_crashed(graphs, r2r_case):
    by_pid = {e.path_id: e for e in r2r_case.episodes}
    scans = [by_pid[int(r.instr_id.split("_")[0])].scan for r in r2r_case.results]
    assert len(set(scans)) == 3 and sum(a != b for a, b in zip(scans, scans[1:])) >= 6
    sizes = {s: len(graphs[s]) for s in SCANS}
    base = {s: sum(sizes[t] ** 2 for t in SCANS[: SCANS.index(s)]) for s in SCANS}
    bank_size = sum(n**2 for n in sizes.values())
    crossing = 0
    for (r, s), (r_next, s_next) in zip(zip(r2r_case.results, scans), zip(r2r_case.results[1:], scans[1:])):
        if s == LAST and r.viewpoints[-1] == graphs[LAST].node_ids[-1] and s_next != LAST:
            # the index the old code formed across the boundary, before its mask
            old_index = base[LAST] + graphs[LAST].index(r.viewpoints[-1]) * sizes[LAST] + graphs[s_next].index(r_next.viewpoints[0])
            crossing += old_index >= bank_size
    assert crossing >= 3


def test_eval_r2r_cli_scores_interleaved_scans_like_the_reference(r2r_case, nxg, tmp_path):
    out = tmp_path / "m.json"
    rc = lingonav_main(["eval", "r2r", "--episodes", str(r2r_case.dir / "R2R_val_unseen.json"), "--connectivity", str(CONN),
                        "--results", str(r2r_case.dir / "results.json"), "--out", str(out), "--n-boot", "100"])
    data = json.loads(out.read_text())
    assert rc == 0 and data["num_scored"] == len(r2r_case.results) and not data["rejected"]
    by_pid = {e.path_id: e for e in r2r_case.episodes}
    for r in r2r_case.results:
        ep = by_pid[int(r.instr_id.split("_")[0])]
        want = reference_scores(nxg[ep.scan], ep.path, r.viewpoints)
        got = data["episodes"][r.instr_id]
        for key, value in want.items():
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (r.instr_id, key)
    for r in r2r_case.results[::2]:  # the ground-truth paths score perfectly
        row = data["episodes"][r.instr_id]
        assert row["SR"] == 1.0 and row["NE"] == 0.0 and row["nDTW"] == 1.0
    # scored in the episode file's order
    assert list(data["episodes"]) == [r.instr_id for r in r2r_case.results]


def test_duplicate_instr_id_is_a_format_error_naming_file_and_id(r2r_case, graphs, tmp_path, capsys):
    dup = [*r2r_case.results, R2RResult(r2r_case.results[3].instr_id, r2r_case.results[3].trajectory)]
    p = tmp_path / "dup.json"
    p.write_text(json.dumps([r.to_dict() for r in dup]))
    rc = lingonav_main(["eval", "r2r", "--episodes", str(r2r_case.dir / "R2R_val_unseen.json"), "--connectivity", str(CONN),
                        "--results", str(p)])
    err = capsys.readouterr().err
    assert rc == 2 and str(p) in err and "duplicate instr_id" in err and repr(r2r_case.results[3].instr_id) in err
    with pytest.raises(FormatError) as e:
        evaluate_r2r(r2r_case.episodes, dup, graphs, results_source="mine.json")
    assert e.value.path == "mine.json" and e.value.field == "instr_id" and r2r_case.results[3].instr_id in str(e.value)


@pytest.fixture(scope="module")
def r2r_mixed(r2r_case, graphs):
    """The interleaved results plus a jump (rejected), an unknown id and a missing one."""
    res = list(r2r_case.results[:-1])  # the last one goes missing
    ep = r2r_case.episodes[1]
    g = graphs[ep.scan]
    far = next(v for v in g.node_ids if v != ep.path[0] and v not in g.neighbors(ep.path[0]))
    res[3] = R2RResult(res[3].instr_id, traj([ep.path[0], far]))
    res.append(R2RResult("999999_0", traj([ep.path[0]])))
    base = evaluate_r2r(r2r_case.episodes, res, graphs, R2REvalConfig(n_boot=50)).to_dict()
    assert base["rejected"] and base["missing"] and base["unknown"] and base["summary"]
    return res, base


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_r2r_metrics_do_not_depend_on_the_order_of_the_results(r2r_case, graphs, r2r_mixed, data):
    res, base = r2r_mixed
    order = data.draw(st.permutations(range(len(res))))
    shuffled = [res[i] for i in order]
    assert evaluate_r2r(r2r_case.episodes, shuffled, graphs, R2REvalConfig(n_boot=50)).to_dict() == base


# --- REVERIE: official instr_ids, BBox files with an empty visible_pos -------------------------------------
def _box(name: str, views: list[int]) -> dict:
    return {"name": name, "visible_pos": views, "bbox2d": [[10 * v, 20, 30, 40] for v in views]}


@pytest.fixture(scope="module")
def reverie_case(graphs, tmp_path_factory):
    """Two episodes per scan, interleaved; the target is seen (non-empty visible_pos) from the path's end and
    listed with ``visible_pos: []`` at the viewpoint before it. Path 7 has two targets (objId 70, 71)."""
    rng = np.random.default_rng(7)
    d = tmp_path_factory.mktemp("reverie")
    boxes: dict[tuple[str, str], dict[str, dict]] = {}
    episodes, results = [], []
    specs = [(7, LAST, 70), (7, LAST, 71)] + [(10 + k, s, 200 + k) for k, s in enumerate(["2azQ1b91cZZ", "8194nk5LbLH", LAST, "2azQ1b91cZZ", "8194nk5LbLH"])]
    path7 = _path(graphs[LAST], rng, end=graphs[LAST].node_ids[-1])
    for pid, scan, obj in specs:
        g = graphs[scan]
        path = path7 if pid == 7 else _path(g, rng)
        ep = ReverieEpisode(f"{pid}_{obj}", pid, obj, scan, path, 0.0, g.path_length(path), ["find it", "go get it", "the thing"])
        episodes.append(ep)
        boxes.setdefault((scan, path[-1]), {})[str(obj)] = _box("coffee#table", [3, 4])
        boxes.setdefault((scan, path[-2]), {})[str(obj)] = _box("coffee#table", [])  # listed, not visible
        boxes.setdefault((scan, path[0]), {})["9999"] = _box("lamp", [1])  # a distractor
        tries = [
            (path, obj),  # ground truth, right object
            (path[:-1], obj),  # stops where the target has an empty visible_pos: no success, yet RGS
            ([*path, path[-2]], 9999),  # passes the goal, comes back: oracle success only, wrong object
        ]
        for k, (vps, pred) in enumerate(tries):
            results.append(ReverieResult(f"{ep.id}_{k}", traj(vps), pred))
    bboxes = d / "BBoxes"
    bboxes.mkdir()
    for (scan, vp), objs in boxes.items():
        (bboxes / f"{scan}_{vp}.json").write_text(json.dumps({vp: objs}))
    for scan in SCANS:  # viewpoints that see nothing have a file too
        vp = next(v for v in graphs[scan].node_ids if (scan, v) not in boxes)
        (bboxes / f"{scan}_{vp}.json").write_text(json.dumps({vp: {}}))
    write_reverie_episodes(episodes, d / "REVERIE_val_unseen.json")
    write_reverie_results(results, d / "results.json")
    return SimpleNamespace(episodes=episodes, results=results, dir=d, bboxes=bboxes)


def official_reverie(nxg: dict[str, nx.Graph], episodes_file: Path, bbox_dir: Path, results: list[dict]) -> dict[str, dict]:
    """REVERIE's eval_release.py written out (+ RGS/RGSPL and steps as DUET scores them), on raw files."""
    proposals: dict[str, set[str]] = {}
    for f in bbox_dir.glob("*.json"):
        for _vp, objs in json.loads(f.read_text()).items():
            for oid, info in objs.items():
                if info["visible_pos"]:
                    proposals.setdefault(f.name[:-5], set()).add(oid)
    gt = {f"{e['path_id']}_{e['objId']}": e for e in json.loads(episodes_file.read_text())}
    dist = {s: dict(nx.all_pairs_dijkstra_path_length(g)) for s, g in nxg.items()}
    out = {}
    for item in results:
        pid, obj, _k = item["instr_id"].split("_")
        e = gt[f"{pid}_{obj}"]
        d, scan = dist[e["scan"]], e["scan"]
        path = [s[0] for s in item["trajectory"]]
        start, goal = e["path"][0], e["path"][-1]
        tl = sum(d[a][b] for a, b in zip(path, path[1:]))
        sp = d[start][goal]
        sr = float(obj in proposals.get(f"{scan}_{path[-1]}", ()))
        rgs = float(str(item.get("predObjId")) == obj)
        out[item["instr_id"]] = {
            "SR": sr, "OSR": float(any(obj in proposals.get(f"{scan}_{v}", ()) for v in path)),
            "NE": d[path[-1]][goal], "TL": tl, "steps": len(path) - 1,
            "SPL": sr * sp / max(tl, sp), "RGS": rgs, "RGSPL": rgs * sp / max(tl, sp),
        }
    return out


def run_reverie(case, results: Path, out: Path, *extra: str) -> int:
    return lingonav_main(["eval", "reverie", "--episodes", str(case.dir / "REVERIE_val_unseen.json"), "--bboxes", str(case.bboxes),
                          "--connectivity", str(CONN), "--results", str(results), "--out", str(out), "--n-boot", "100", *extra])


def test_eval_reverie_cli_matches_the_official_rules(reverie_case, nxg, tmp_path):
    out = tmp_path / "m.json"
    assert run_reverie(reverie_case, reverie_case.dir / "results.json", out) == 0
    data = json.loads(out.read_text())
    raw = json.loads((reverie_case.dir / "results.json").read_text())
    assert all(len(r["instr_id"].split("_")) == 3 for r in raw)  # official ids
    want = official_reverie(nxg, reverie_case.dir / "REVERIE_val_unseen.json", reverie_case.bboxes, raw)
    assert data["num_scored"] == len(raw) == 21 and not data["rejected"] and not data["missing"]
    assert set(data["episodes"]) == set(want)
    for iid, row in want.items():
        for key, value in row.items():
            assert data["episodes"][iid][key] == pytest.approx(value, rel=1e-9, abs=1e-12), (iid, key)
    for ep in reverie_case.episodes:
        gt, short, back = (data["episodes"][f"{ep.id}_{k}"] for k in range(3))
        assert gt["SR"] == gt["RGS"] == 1.0 and gt["SPL"] == pytest.approx(1.0) and gt["NE"] == 0.0
        # the final viewpoint lists the target with visible_pos [] : not a success, and never visited a seeing one
        assert short["SR"] == short["OSR"] == short["SPL"] == 0.0 and short["RGS"] == 1.0 and short["RGSPL"] > 0
        assert back["SR"] == 0.0 and back["OSR"] == 1.0 and back["RGS"] == back["RGSPL"] == 0.0
    s = data["summary"]
    assert s["SR"]["mean"] == pytest.approx(1 / 3) and s["OSR"]["mean"] == pytest.approx(2 / 3)
    assert s["RGS"]["mean"] == pytest.approx(2 / 3)
    for key in ("SR", "SPL", "RGS", "RGSPL", "TL", "NE", "steps", "OSR"):
        assert s[key]["lo"] <= s[key]["mean"] <= s[key]["hi"], key
    assert s["TL"]["lo"] < s["TL"]["hi"]
    cfg = data["config"]
    assert cfg["spl_length"] == "shortest" and "visible_pos" in cfg["success"] and cfg["n_boot"] == 100
    assert data["unseen_targets"] == []


def test_empty_visible_pos_in_the_box_loader_is_not_seen(reverie_case):
    ep = reverie_case.episodes[0]
    f = reverie_case.bboxes / f"{ep.scan}_{ep.path[-2]}.json"
    assert json.loads(f.read_text())[ep.path[-2]][str(ep.obj_id)]["visible_pos"] == []
    objs = load_bboxes(reverie_case.bboxes)
    assert ep.obj_id in objs.objects_at(ep.scan, ep.path[-2]) and not objs.sees(ep.scan, ep.path[-2], ep.obj_id)
    assert objs.seen_from(ep.scan)[ep.obj_id] == [ep.path[-1]]


def test_short_instr_ids_where_unambiguous_and_an_error_where_not(reverie_case, tmp_path, capsys):
    full = tmp_path / "full.json"
    assert run_reverie(reverie_case, reverie_case.dir / "results.json", full) == 0
    # Short ids for every path with one target: the same numbers, under the official ids.
    single = [r for r in reverie_case.results if not r.instr_id.startswith("7_")]
    short = [ReverieResult("_".join(r.instr_id.split("_")[::2]), r.trajectory, r.pred_obj_id) for r in single]
    mixed = [r for r in reverie_case.results if r.instr_id.startswith("7_")] + short
    write_reverie_results(mixed, tmp_path / "short.json")
    out = tmp_path / "short_m.json"
    assert run_reverie(reverie_case, tmp_path / "short.json", out) == 0
    assert json.loads(out.read_text())["episodes"] == json.loads(full.read_text())["episodes"]
    # Path 7 has objId 70 and 71: "7_0" cannot be placed.
    write_reverie_results([ReverieResult("7_0", reverie_case.results[0].trajectory, 70)], tmp_path / "amb.json")
    assert run_reverie(reverie_case, tmp_path / "amb.json", tmp_path / "x.json") == 2
    err = capsys.readouterr().err
    assert "amb.json" in err and "'7_0' is ambiguous" in err and "70, 71" in err and "7_70_0" in err
    # A short and an official id naming the same instruction are a duplicate.
    both = [single[0], short[0]]
    with pytest.raises(FormatError, match="duplicate instr_id"):
        evaluate_reverie_results(reverie_case.episodes, both, {}, load_bboxes(reverie_case.bboxes))


def test_reverie_results_reader_accepts_official_ids_and_rejects_bad_ones(reverie_case, tmp_path):
    rs = load_reverie_results(reverie_case.dir / "results.json")
    assert rs[0].instr_id == "7_70_0" and rs[0].pred_obj_id == 70
    assert parse_reverie_instr_id("1357_66_0") == (1357, 66, 0) and parse_reverie_instr_id("1357_2") == (1357, None, 2)
    ok = {"instr_id": "1_2_0", "trajectory": [["a", 0, 0]]}
    for record, where in [
        ({"instr_id": "1_x_0", "trajectory": [["a", 0, 0]]}, "field 'instr_id'"),
        ({"instr_id": "1_2_0_1", "trajectory": [["a", 0, 0]]}, "field 'instr_id'"),
        ({"instr_id": "1_2_0", "trajectory": [["a", 0, 0]]}, "duplicate instr_id '1_2_0'"),
        ({"instr_id": "1_2_1", "trajectory": [["a", 0]]}, "field 'trajectory[0]'"),
        ({"instr_id": "1_2_1", "trajectory": [["a", 0, 0]], "predObjId": "x"}, "field 'predObjId'"),
    ]:
        with pytest.raises(FormatError) as e:
            parse_reverie_results([ok, record], source="res.json")
        assert "res.json" in str(e.value) and "record 1" in str(e.value) and where in str(e.value)


def test_eval_reverie_duplicates_missing_and_wrong_box_dir(reverie_case, tmp_path, capsys):
    res = json.loads((reverie_case.dir / "results.json").read_text())
    (tmp_path / "dup.json").write_text(json.dumps([*res, res[4]]))
    assert run_reverie(reverie_case, tmp_path / "dup.json", tmp_path / "x.json") == 2
    err = capsys.readouterr().err
    assert "dup.json" in err and f"duplicate instr_id {res[4]['instr_id']!r}" in err
    (tmp_path / "missing.json").write_text(json.dumps(res[1:]))
    out = tmp_path / "m.json"
    assert run_reverie(reverie_case, tmp_path / "missing.json", out) == 1
    assert json.loads(out.read_text())["missing"] == [res[0]["instr_id"]]
    empty = tmp_path / "nobox"
    empty.mkdir()
    rc = lingonav_main(["eval", "reverie", "--episodes", str(reverie_case.dir / "REVERIE_val_unseen.json"), "--bboxes", str(empty),
                        "--connectivity", str(CONN), "--results", str(reverie_case.dir / "results.json")])
    assert rc == 2 and "no box file for scan" in capsys.readouterr().err


def test_eval_reverie_reference_spl_length(reverie_case, tmp_path):
    out = tmp_path / "m.json"
    assert run_reverie(reverie_case, reverie_case.dir / "results.json", out, "--spl-length", "reference") == 0
    data = json.loads(out.read_text())
    assert data["config"]["spl_length"] == "reference"
    # shortest paths: the reference length is the shortest distance, so SPL is unchanged
    assert data["episodes"]["7_70_0"]["SPL"] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def reverie_mixed(reverie_case, graphs):
    objs = load_bboxes(reverie_case.bboxes)
    res = list(reverie_case.results[:-1])
    ep = reverie_case.episodes[2]
    res[6] = ReverieResult(res[6].instr_id, traj([ep.path[1]]), None)  # wrong start: rejected
    res.append(ReverieResult("999_1_0", traj(["x"]), 1))  # unknown
    base = evaluate_reverie_results(reverie_case.episodes, res, graphs, objs, ReverieEvalConfig(n_boot=50)).to_dict()
    assert base["rejected"] and base["missing"] and base["unknown"] and base["summary"]
    return res, objs, base


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_reverie_metrics_do_not_depend_on_the_order_of_the_results(reverie_case, graphs, reverie_mixed, data):
    res, objs, base = reverie_mixed
    order = data.draw(st.permutations(range(len(res))))
    got = evaluate_reverie_results(reverie_case.episodes, [res[i] for i in order], graphs, objs, ReverieEvalConfig(n_boot=50))
    assert got.to_dict() == base


def test_data_check_reads_official_reverie_results(reverie_case, tmp_path, capsys):
    p = reverie_case.dir / "results.json"
    assert lingonav_main(["data", "check", str(p)]) == 0
    assert "reverie_results" in capsys.readouterr().out
    r = check_file(p)
    assert r.kind == "reverie_results" and r.summary["trajectories"] == 21
    assert r.summary["official instr_ids (<path_id>_<objId>_<k>)"] == 21 and r.summary["with predObjId"] == 21
    # navigation-only REVERIE results (no predObjId) with official ids are REVERIE results, not R2R ones
    nav = tmp_path / "nav.json"
    nav.write_text(json.dumps([{"instr_id": r["instr_id"], "trajectory": r["trajectory"]} for r in json.loads(p.read_text())]))
    assert lingonav_main(["data", "check", str(nav)]) == 0
    r = check_file(nav)
    assert r.kind == "reverie_results" and r.summary["with predObjId"] == 0
    short = tmp_path / "short.json"
    short.write_text(json.dumps([{"instr_id": "10_0", "trajectory": [["a", 0, 0]], "predObjId": 3}]))
    r = check_file(short)
    assert r.kind == "reverie_results" and r.summary["short instr_ids (<path_id>_<k>)"] == 1


def test_per_instruction_episode_records_keep_their_own_instr_ids(reverie_case, graphs):
    objs = load_bboxes(reverie_case.bboxes)
    split = [ReverieEpisode(e.id, e.path_id, e.obj_id, e.scan, e.path, e.heading, e.distance, [text], {"instr_id": f"{e.id}_{k}"})
             for e in reverie_case.episodes for k, text in enumerate(e.instructions)]
    assert split[1].instr_ids == [f"{split[1].id}_1"]
    whole = evaluate_reverie_results(reverie_case.episodes, reverie_case.results, graphs, objs, ReverieEvalConfig(n_boot=20))
    per = evaluate_reverie_results(split, reverie_case.results, graphs, objs, ReverieEvalConfig(n_boot=20))
    assert per.complete and per.to_dict()["episodes"] == whole.to_dict()["episodes"]

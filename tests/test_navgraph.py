"""Tests of NavGraph on the 90 real Matterport3D connectivity graphs, and of the loader's errors."""

from __future__ import annotations

import heapq
import json
from pathlib import Path

import numpy as np
import pytest

from lingonav.datasets.formats.mp3d import load_connectivity, load_connectivity_dir
from lingonav.errors import FormatError
from lingonav.world.navgraph import NavGraph
from shared_data import MP3D

CONN = MP3D / "connectivity"
pytestmark = pytest.mark.skipif(not CONN.is_dir(), reason="Matterport3D connectivity test data not present")


@pytest.fixture(scope="module")
def graphs() -> dict[str, NavGraph]:
    return load_connectivity_dir(CONN)


@pytest.fixture(scope="module")
def raw() -> dict[str, list[dict]]:
    return {f.name.removesuffix("_connectivity.json"): json.loads(f.read_text()) for f in sorted(CONN.glob("*_connectivity.json"))}


def _raw_adjacency(data: list[dict]) -> tuple[list[str], dict[str, dict[str, float]]]:
    """Adjacency straight from the file, as the R2R tools build it (included + unobstructed,
    Euclidean weights of the pose translations)."""
    ids = [d["image_id"] for d in data]
    pos = {d["image_id"]: np.array([d["pose"][3], d["pose"][7], d["pose"][11]]) for d in data}
    adj: dict[str, dict[str, float]] = {}
    for i, d in enumerate(data):
        if not d["included"]:
            continue
        adj[ids[i]] = {
            ids[j]: float(np.linalg.norm(pos[ids[i]] - pos[ids[j]]))
            for j, ok in enumerate(d["unobstructed"])
            if ok and data[j]["included"] and j != i
        }
    return [i for i, d in zip(ids, data) if d["included"]], adj


def _dijkstra(adj: dict[str, dict[str, float]], source: str) -> dict[str, float]:
    """A plain heapq Dijkstra, independent of SciPy."""
    dist = {source: 0.0}
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for v, w in adj[u].items():
            nd = d + w
            if nd < dist.get(v, np.inf):
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    return dist


def test_all_90_graphs_load(graphs):
    scans = (CONN / "scans.txt").read_text().split()
    assert len(scans) == 90 and sorted(graphs) == sorted(scans)
    for scan, g in graphs.items():
        assert len(g) >= 2 and g.num_edges >= len(g) and g.meta["scan"] == scan
        assert np.isfinite(g.positions).all()


def test_neighbors_match_the_raw_file(graphs, raw):
    for scan, g in graphs.items():
        ids, adj = _raw_adjacency(raw[scan])
        assert g.node_ids == ids
        for nid in ids:
            assert sorted(g.neighbors(nid)) == sorted(adj[nid])


def test_distances_and_paths_match_independent_dijkstra(graphs, raw):
    rng = np.random.default_rng(0)
    checked = 0
    for scan, g in graphs.items():
        ids, adj = _raw_adjacency(raw[scan])
        for src in rng.choice(ids, size=2, replace=False):
            ref = _dijkstra(adj, str(src))
            targets = rng.choice(ids, size=min(10, len(ids)), replace=False)
            for dst in targets:
                d = g.distance(str(src), str(dst))
                if str(dst) not in ref:
                    assert np.isinf(d)
                    continue
                assert d == pytest.approx(ref[str(dst)], rel=1e-9, abs=1e-9)
                path = g.shortest_path(str(src), str(dst))
                assert path[0] == src and path[-1] == dst
                for a, b in zip(path[:-1], path[1:]):
                    assert b in adj[a]
                assert g.path_length(path) == pytest.approx(d, rel=1e-9, abs=1e-9)
                checked += 1
    assert checked > 1500


def test_all_pairs_match_networkx_on_some_graphs(graphs):
    nx = pytest.importorskip("networkx")
    for scan in sorted(graphs)[:5]:
        g = graphs[scan]
        ref = dict(nx.all_pairs_dijkstra_path_length(g.to_networkx()))
        d = g.distances
        for i, a in enumerate(g.node_ids):
            for j, b in enumerate(g.node_ids):
                assert d[i, j] == pytest.approx(ref[a].get(b, np.inf), rel=1e-9, abs=1e-12)


def test_hop_distances_and_dict_round_trip(graphs):
    g = graphs[sorted(graphs)[0]]
    hops = g.hop_distances
    a, b = g.node_ids[0], g.node_ids[-1]
    assert hops[0, len(g) - 1] <= len(g.shortest_path(a, b)) - 1
    back = NavGraph.from_dict(json.loads(json.dumps(g.to_dict())))
    assert back.node_ids == g.node_ids
    assert np.array_equal(back.edge_list(), g.edge_list())
    assert np.allclose(back.distances, g.distances)


def _write(tmp_path: Path, data, name: str = "scanX_connectivity.json") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


@pytest.fixture()
def sample(raw) -> list[dict]:
    return json.loads(json.dumps(raw["17DRP5sb8fy"]))


def test_truncated_json_names_the_file(tmp_path):
    text = (CONN / "17DRP5sb8fy_connectivity.json").read_text()
    p = _write(tmp_path, text[: len(text) // 2])
    with pytest.raises(FormatError) as err:
        load_connectivity(p)
    assert err.value.path == str(p) and str(p) in str(err.value)


def test_missing_field_names_record_and_field(tmp_path, sample):
    del sample[3]["pose"]
    p = _write(tmp_path, sample)
    with pytest.raises(FormatError) as err:
        load_connectivity(p)
    assert (err.value.path, err.value.record, err.value.field) == (str(p), 3, "pose")


def test_wrong_pose_length_names_record_and_field(tmp_path, sample):
    sample[5]["pose"] = sample[5]["pose"][:12]
    p = _write(tmp_path, sample)
    with pytest.raises(FormatError) as err:
        load_connectivity(p)
    assert (err.value.record, err.value.field) == (5, "pose")


def test_asymmetric_unobstructed_is_rejected(tmp_path, sample):
    inc = [k for k, d in enumerate(sample) if d["included"]]
    i, j = next((a, b) for a in inc for b in inc if a != b and sample[a]["unobstructed"][b])
    sample[i]["unobstructed"][j] = False
    p = _write(tmp_path, sample)
    with pytest.raises(FormatError) as err:
        load_connectivity(p)
    assert err.value.field == "unobstructed" and err.value.record in (i, j) and err.value.path == str(p)


def test_wrong_row_length_and_empty_file(tmp_path, sample):
    sample[0]["unobstructed"] = sample[0]["unobstructed"][:-1]
    with pytest.raises(FormatError) as err:
        load_connectivity(_write(tmp_path, sample))
    assert (err.value.record, err.value.field) == (0, "unobstructed")
    with pytest.raises(FormatError):
        load_connectivity(_write(tmp_path, [], "empty_connectivity.json"))
    with pytest.raises(FormatError):
        load_connectivity(tmp_path / "missing_connectivity.json")

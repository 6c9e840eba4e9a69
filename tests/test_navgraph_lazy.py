"""City-scale NavGraphs: above ``lazy_threshold`` shortest paths are answered per source (a
cached single-source Dijkstra) with the same results as the all-pairs tables, and the all-pairs
properties refuse instead of allocating N^2 tables."""

from __future__ import annotations

import heapq

import numpy as np
import pytest

from lingonav.world.navgraph import GraphTooLargeError, NavGraph


def street_lattice(nx: int, ny: int, seed: int, *, spacing: float = 20.0) -> NavGraph:
    """A jittered street lattice with random deletions, one-way edges and a detached block."""
    rng = np.random.default_rng(seed)
    ids = [f"p{i}_{j}" for i in range(nx) for j in range(ny)]
    pos = np.zeros((nx * ny, 3))
    pos[:, 0] = np.repeat(np.arange(nx), ny) * spacing + rng.uniform(-4, 4, nx * ny)
    pos[:, 1] = np.tile(np.arange(ny), nx) * spacing + rng.uniform(-4, 4, nx * ny)
    edges = []
    for i in range(nx):
        for j in range(ny):
            a = i * ny + j
            for di, dj in ((1, 0), (0, 1)):
                if i + di >= nx or j + dj >= ny or rng.random() < 0.12:
                    continue
                if i + di == nx - 2:  # the last two columns are detached
                    continue
                b = (i + di) * ny + (j + dj)
                edges.append((a, b))
                if rng.random() > 0.1:  # a tenth of the streets are one-way
                    edges.append((b, a))
    return NavGraph(ids, pos, edges, meta={"source": f"lattice{seed}"})


def _heapq_dijkstra(g: NavGraph, s: int) -> np.ndarray:
    adj = g.adjacency
    dist = np.full(len(g), np.inf)
    dist[s] = 0.0
    heap = [(0.0, s)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for k in range(adj.indptr[u], adj.indptr[u + 1]):
            v, nd = int(adj.indices[k]), d + float(adj.data[k])
            if nd < dist[v]:
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    return dist


@pytest.fixture(scope="module")
def pair() -> tuple[NavGraph, NavGraph]:
    eager = street_lattice(24, 20, seed=5)
    coo = eager.adjacency.tocoo()
    lazy = NavGraph(eager.node_ids, eager.positions, np.stack([coo.row, coo.col], 1), coo.data, meta=eager.meta,
                     lazy_threshold=100, lazy_cache_size=16)
    return eager, lazy


def test_lazy_answers_equal_the_all_pairs_tables(pair) -> None:
    eager, lazy = pair
    assert not eager.is_lazy and lazy.is_lazy and len(lazy) == 480
    dist, pred, hops = eager.distances, eager.predecessors, eager.hop_distances
    assert np.isinf(dist).any()  # the detached block and one-way streets make unreachable pairs
    for i in range(len(lazy)):
        assert np.array_equal(lazy.distances_from(i), dist[i])  # bit for bit, inf included
        assert np.array_equal(lazy.predecessors_from(i), pred[i])
    for i in range(0, len(lazy), 37):
        assert np.array_equal(lazy.hops_from(i), hops[i])
        assert np.allclose(lazy.distances_from(i), _heapq_dijkstra(lazy, i))  # and right
    rng = np.random.default_rng(0)
    for a, b in rng.integers(len(lazy), size=(200, 2)).tolist():
        ida, idb = lazy.node_ids[a], lazy.node_ids[b]
        assert lazy.distance(ida, idb) == eager.distance(ida, idb)
        if np.isfinite(dist[a, b]):
            path = lazy.shortest_path(ida, idb)
            assert path == eager.shortest_path(ida, idb)
            assert lazy.path_length(path) == pytest.approx(dist[a, b])
        else:
            with pytest.raises(ValueError, match="no path"):
                lazy.shortest_path(ida, idb)
    src, tgt = [3, 50, 3], [0, 7, 400]
    assert np.array_equal(lazy.distance_matrix(src, tgt), dist[np.ix_(src, tgt)])
    assert np.array_equal(lazy.distance_matrix(src), dist[src])


def test_lazy_graph_refuses_all_pairs_and_bounds_its_cache(pair) -> None:
    _, lazy = pair
    for name in ("distances", "predecessors", "hop_distances"):
        with pytest.raises(GraphTooLargeError, match=r"lattice5 has 480 nodes, above lazy_threshold=100.*distances_from"):
            getattr(lazy, name)
    for i in range(40):
        lazy.distances_from(i)
    assert len(lazy._rows) == 16 and list(lazy._rows)[-1] == 39  # least recently used evicted first
    lazy.distances_from(30)
    assert list(lazy._rows)[-1] == 30
    row = lazy.distances_from(5)
    with pytest.raises(ValueError):
        row[0] = 1.0  # cached rows are read-only
    with pytest.raises(IndexError):
        lazy.distances_from(len(lazy))


def test_compute_all_pairs_on_purpose_and_threshold_is_configurable() -> None:
    g = street_lattice(6, 5, seed=2)
    ref = g.distances.copy()
    h = NavGraph(g.node_ids, g.positions, g.edge_list(), g.edge_weights(), lazy_threshold=10)
    assert h.is_lazy
    assert np.array_equal(h.distances_from(4), ref[4])
    assert np.array_equal(h.compute_all_pairs(), ref) and not h.is_lazy
    assert np.array_equal(h.distances, ref)  # allowed once built
    h2 = NavGraph(g.node_ids, g.positions, g.edge_list(), g.edge_weights())
    h2.lazy_threshold = 5
    assert h2.is_lazy


def test_street_route_sampling_uses_the_per_source_api() -> None:
    from lingonav.tasks.street import sample_routes
    from lingonav.world.city import CITY_STYLES, generate_region

    small = generate_region(CITY_STYLES[sorted(CITY_STYLES)[0]], seed=11, index=1)
    big = generate_region(CITY_STYLES[sorted(CITY_STYLES)[0]], seed=11, index=1)
    big.graph.lazy_threshold = 10  # make the same region a "city-scale" graph
    want = sample_routes(small, 20, seed=3)
    got = sample_routes(big, 20, seed=3)
    assert [e.to_dict() for e in got] == [e.to_dict() for e in want]
    assert big.graph.is_lazy and big.graph._dist is None  # no all-pairs table was built

"""Navigation graphs: viewpoints joined by navigable edges.

One type serves procedural houses, procedural cities and the real Matterport3D
connectivity graphs. All-pairs shortest paths come from SciPy's sparse-graph Dijkstra and
are computed once per graph, on first use, then cached (distances in metres, hop counts and
predecessors for path reconstruction).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numba
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path


@numba.njit(cache=True, nogil=True)
def _all_pairs_dijkstra(indptr, indices, weights, n):  # pragma: no cover - compiled
    """Dijkstra from every source with a binary heap; returns ``(dist, pred)`` like SciPy's
    ``shortest_path(method="D", return_predecessors=True)`` (``-9999`` = no predecessor)."""
    dist = np.full((n, n), np.inf)
    pred = np.full((n, n), -9999, dtype=np.int32)
    cap = indices.size + n
    heap_d = np.empty(cap)
    heap_v = np.empty(cap, dtype=np.int64)
    for s in range(n):
        d = dist[s]
        d[s] = 0.0
        size = 1
        heap_d[0] = 0.0
        heap_v[0] = s
        while size > 0:
            du = heap_d[0]
            u = heap_v[0]
            size -= 1
            if size > 0:  # sift the last entry down from the root
                xd = heap_d[size]
                xv = heap_v[size]
                i = 0
                while True:
                    c = 2 * i + 1
                    if c >= size:
                        break
                    if c + 1 < size and heap_d[c + 1] < heap_d[c]:
                        c += 1
                    if heap_d[c] < xd:
                        heap_d[i] = heap_d[c]
                        heap_v[i] = heap_v[c]
                        i = c
                    else:
                        break
                heap_d[i] = xd
                heap_v[i] = xv
            if du > d[u]:
                continue  # a stale entry
            for k in range(indptr[u], indptr[u + 1]):
                v = indices[k]
                nd = du + weights[k]
                if nd < d[v]:
                    d[v] = nd
                    pred[s, v] = u
                    i = size  # push, sifting up
                    size += 1
                    while i > 0:
                        p = (i - 1) // 2
                        if heap_d[p] > nd:
                            heap_d[i] = heap_d[p]
                            heap_v[i] = heap_v[p]
                            i = p
                        else:
                            break
                    heap_d[i] = nd
                    heap_v[i] = v
    return dist, pred


class NavGraph:
    """A weighted graph of viewpoints.

    Args:
        node_ids: one string id per viewpoint.
        positions: ``(N, 3)`` array of viewpoint positions in metres (z-up).
        edges: iterable of ``(i, j)`` index pairs (directed; pass both directions, or set
            ``symmetric=True``).
        weights: edge lengths in metres; defaults to the Euclidean distance of the positions.
        symmetric: add the reverse of every edge.
        node_rooms: optional room id per node (``-1`` where unknown).
        meta: free-form information (source file, scan id, ...).
    """

    def __init__(
        self,
        node_ids: Sequence[str],
        positions: np.ndarray,
        edges: Iterable[tuple[int, int]],
        weights: Sequence[float] | None = None,
        *,
        symmetric: bool = False,
        node_rooms: Sequence[int] | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.node_ids: list[str] = [str(n) for n in node_ids]
        self.positions: np.ndarray = np.asarray(positions, dtype=np.float64).reshape(len(self.node_ids), 3)
        n = len(self.node_ids)
        if len(set(self.node_ids)) != n:
            raise ValueError("NavGraph node ids must be unique")
        e = np.asarray(list(edges), dtype=np.int64).reshape(-1, 2)
        if e.size and (e.min() < 0 or e.max() >= n):
            raise ValueError(f"NavGraph edge index out of range 0..{n - 1}")
        if weights is None:
            w = np.linalg.norm(self.positions[e[:, 0]] - self.positions[e[:, 1]], axis=1)
        else:
            w = np.asarray(weights, dtype=np.float64).reshape(-1)
            if len(w) != len(e):
                raise ValueError("NavGraph needs one weight per edge")
        if symmetric:
            e = np.concatenate([e, e[:, ::-1]])
            w = np.concatenate([w, w])
        keep = e[:, 0] != e[:, 1]
        e, w = e[keep], w[keep]
        # Duplicate edges: keep one (sorted, unique by pair) so CSR does not sum weights.
        if len(e):
            order = np.lexsort((w, e[:, 1], e[:, 0]))
            e, w = e[order], w[order]
            first = np.ones(len(e), dtype=bool)
            first[1:] = np.any(e[1:] != e[:-1], axis=1)
            e, w = e[first], w[first]
        # Zero-length edges would vanish from a sparse matrix: give them a tiny length.
        w = np.maximum(w, 1e-9)
        self._adj = csr_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n))
        self._adj.sort_indices()
        self._index = {nid: i for i, nid in enumerate(self.node_ids)}
        self.node_rooms: np.ndarray = (
            np.full(n, -1, dtype=np.int64) if node_rooms is None else np.asarray(node_rooms, dtype=np.int64)
        )
        self.meta: dict[str, Any] = dict(meta or {})
        self._dist: np.ndarray | None = None
        self._pred: np.ndarray | None = None
        self._hops: np.ndarray | None = None

    # --- basic structure ------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.node_ids)

    def __contains__(self, node_id: object) -> bool:
        return node_id in self._index

    def __repr__(self) -> str:
        return f"NavGraph({len(self)} nodes, {self.num_edges} directed edges)"

    @property
    def num_edges(self) -> int:
        return int(self._adj.nnz)

    @property
    def adjacency(self) -> csr_matrix:
        """The weighted ``(N, N)`` CSR adjacency matrix (metres)."""
        return self._adj

    def index(self, node_id: str) -> int:
        """Integer index of ``node_id``; ``KeyError`` naming the graph when unknown."""
        try:
            return self._index[node_id]
        except KeyError:
            where = self.meta.get("scan") or self.meta.get("source") or "this graph"
            raise KeyError(f"viewpoint {node_id!r} is not in {where}") from None

    def neighbor_indices(self, i: int) -> np.ndarray:
        """Indices of the nodes reachable in one step from node index ``i`` (sorted)."""
        return self._adj.indices[self._adj.indptr[i] : self._adj.indptr[i + 1]]

    def neighbors(self, node_id: str) -> list[str]:
        """Ids of the viewpoints navigable in one step from ``node_id``."""
        return [self.node_ids[j] for j in self.neighbor_indices(self.index(node_id))]

    def edge_list(self) -> np.ndarray:
        """``(E, 2)`` array of directed edges as index pairs."""
        coo = self._adj.tocoo()
        return np.stack([coo.row, coo.col], axis=1).astype(np.int64)

    def edge_weights(self) -> np.ndarray:
        return self._adj.tocoo().data.copy()

    def is_connected(self) -> bool:
        if len(self) == 0:
            return False
        n, _ = connected_components(self._adj, directed=True, connection="strong")
        return n == 1

    # --- shortest paths --------------------------------------------------------------
    def _ensure_paths(self) -> None:
        if self._dist is None:
            # Dijkstra from every source. A compiled binary-heap version: on the 90 MP3D graphs it
            # measured 1.2x faster than SciPy's (Fibonacci-heap) Dijkstra, which the all-pairs
            # target of benchmarks/world_bench.py needs; SciPy's Johnson and Floyd-Warshall were
            # no faster. tests/test_navgraph.py checks it against an independent Dijkstra.
            a = self._adj
            self._dist, self._pred = _all_pairs_dijkstra(a.indptr, a.indices, a.data, a.shape[0])

    @property
    def distances(self) -> np.ndarray:
        """All-pairs shortest-path distances in metres, ``(N, N)``; ``inf`` when unreachable."""
        self._ensure_paths()
        assert self._dist is not None
        return self._dist

    @property
    def predecessors(self) -> np.ndarray:
        """SciPy predecessor matrix matching :attr:`distances` (``-9999`` = none)."""
        self._ensure_paths()
        assert self._pred is not None
        return self._pred

    @property
    def hop_distances(self) -> np.ndarray:
        """All-pairs shortest-path lengths in edges (hops), ``(N, N)``."""
        if self._hops is None:
            self._hops = shortest_path(self._adj, method="D", directed=True, unweighted=True)
        return self._hops

    def distance(self, a: str, b: str) -> float:
        """Shortest-path distance in metres from viewpoint ``a`` to ``b`` (``inf`` if unreachable)."""
        return float(self.distances[self.index(a), self.index(b)])

    def shortest_path_indices(self, i: int, j: int) -> list[int]:
        """Node indices of a shortest path from ``i`` to ``j``, both included."""
        if i == j:
            return [i]
        pred = self.predecessors
        if pred[i, j] < 0:
            raise ValueError(f"no path from {self.node_ids[i]!r} to {self.node_ids[j]!r}")
        path = [j]
        k = j
        while k != i:
            k = int(pred[i, k])
            path.append(k)
        return path[::-1]

    def shortest_path(self, a: str, b: str) -> list[str]:
        """Viewpoint ids of a shortest path from ``a`` to ``b``, both included."""
        return [self.node_ids[k] for k in self.shortest_path_indices(self.index(a), self.index(b))]

    def path_length(self, path: Sequence[str]) -> float:
        """Length in metres of a walk given as viewpoint ids (consecutive nodes must be adjacent)."""
        total = 0.0
        for a, b in zip(path[:-1], path[1:]):
            if a == b:
                continue
            w = self._adj[self.index(a), self.index(b)]
            if w == 0:
                raise ValueError(f"{a!r} -> {b!r} is not an edge")
            total += float(w)
        return total

    # --- serialisation --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        e = self.edge_list()
        return {
            "node_ids": list(self.node_ids),
            "positions": self.positions.tolist(),
            "edges": e.tolist(),
            "weights": self.edge_weights().tolist(),
            "node_rooms": self.node_rooms.tolist(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NavGraph:
        return cls(
            d["node_ids"],
            np.asarray(d["positions"], dtype=float).reshape(-1, 3),
            [tuple(x) for x in d["edges"]],
            d.get("weights"),
            node_rooms=d.get("node_rooms"),
            meta=d.get("meta"),
        )

    def to_networkx(self) -> Any:
        """The same graph as a ``networkx.DiGraph`` (edge attribute ``weight``), for interop."""
        import networkx as nx

        g = nx.DiGraph()
        g.add_nodes_from(self.node_ids)
        coo = self._adj.tocoo()
        g.add_weighted_edges_from(
            (self.node_ids[i], self.node_ids[j], float(w)) for i, j, w in zip(coo.row, coo.col, coo.data)
        )
        return g

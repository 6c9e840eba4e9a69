"""Navigation graphs: viewpoints joined by navigable edges.

One type serves procedural houses, procedural cities, the real Matterport3D connectivity
graphs and Touchdown street graphs.

Shortest paths, two regimes (same answers, bit for bit: both run the same compiled
binary-heap Dijkstra from one source at a time):

* **small graphs** (``len(graph) <= graph.lazy_threshold``, default
  :data:`DEFAULT_LAZY_THRESHOLD` = 5,000 nodes): the all-pairs tables (distances in metres,
  predecessors, hop counts) are computed once, on first use, and cached. A 90-scan
  Matterport3D set or a procedural city region is a few hundred to a few thousand nodes.
* **large graphs** (a 29,641-node Touchdown Manhattan graph would need 29,641^2 x 12 bytes =
  9.8 GiB for the tables): :meth:`NavGraph.distance`, :meth:`NavGraph.shortest_path`,
  :meth:`NavGraph.distances_from`, :meth:`NavGraph.predecessors_from`,
  :meth:`NavGraph.hops_from` and :meth:`NavGraph.distance_matrix` run one single-source
  Dijkstra per query source and keep the last ``lazy_cache_size`` source rows in an LRU cache
  (default :data:`DEFAULT_LAZY_CACHE_SIZE`; about 12 bytes x N per row). The all-pairs
  properties :attr:`NavGraph.distances`, :attr:`NavGraph.predecessors` and
  :attr:`NavGraph.hop_distances` raise :class:`GraphTooLargeError` there instead of quietly
  allocating the table; :meth:`NavGraph.compute_all_pairs` builds it on purpose.

Code that needs distances on graphs of any size uses the per-source API; the all-pairs
properties are for small graphs (house and Matterport3D tasks, their metrics).

Touchdown graphs also carry each link's own heading from ``links.txt`` (``meta
["link_headings"]``, see :meth:`NavGraph.link_headings`), which street simulators use instead
of the bearings implied by the positions.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from lingonav.errors import LingonavError
from lingonav.jit import helper, kernel

#: Graphs with more nodes than this answer shortest paths per source (lazily) by default.
DEFAULT_LAZY_THRESHOLD = 5_000
#: Source rows kept by a lazy graph's LRU cache by default.
DEFAULT_LAZY_CACHE_SIZE = 128


class GraphTooLargeError(LingonavError, RuntimeError):
    """An all-pairs table was asked of a graph above its ``lazy_threshold``."""


@dataclass(frozen=True)
class LinkHeadings:
    """Per-node link headings as a street graph's own links file gives them (CSR layout).

    Node ``i``'s links are ``target[indptr[i]:indptr[i+1]]`` with headings (degrees,
    clockwise from north, as written in the file) ``heading[indptr[i]:indptr[i+1]]``. Like the
    heading-to-panorama map that Touchdown's ``graph_loader`` builds per node, each distinct
    heading appears once, in the order of its first line, and leads to the target of its
    *last* line (a later line with the same start and heading overrides the target).
    """

    indptr: np.ndarray  # (N + 1,) int64
    target: np.ndarray  # (L,) int64
    heading: np.ndarray  # (L,) float64, degrees

    def of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(headings, targets)`` of node index ``i``."""
        a, b = int(self.indptr[i]), int(self.indptr[i + 1])
        return self.heading[a:b], self.target[a:b]


@helper
def _dijkstra_into(indptr, indices, weights, s, d, pred, heap_d, heap_v):  # pragma: no cover - compiled
    """Dijkstra from source ``s`` with a binary heap, writing distances into ``d`` (all ``inf``
    on entry) and predecessors into ``pred`` (all ``-9999`` on entry); ``heap_d``/``heap_v`` are
    scratch of at least ``E + N`` entries."""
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
                pred[v] = u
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


@kernel(nogil=True)
def _all_pairs_dijkstra(indptr, indices, weights, n):  # pragma: no cover - compiled
    """Dijkstra from every source; returns ``(dist, pred)`` like SciPy's
    ``shortest_path(method="D", return_predecessors=True)`` (``-9999`` = no predecessor)."""
    dist = np.full((n, n), np.inf)
    pred = np.full((n, n), -9999, dtype=np.int32)
    cap = indices.size + n
    heap_d = np.empty(cap)
    heap_v = np.empty(cap, dtype=np.int64)
    for s in range(n):
        _dijkstra_into(indptr, indices, weights, s, dist[s], pred[s], heap_d, heap_v)
    return dist, pred


@kernel(nogil=True)
def _single_source_dijkstra(indptr, indices, weights, n, s):  # pragma: no cover - compiled
    """One row of :func:`_all_pairs_dijkstra` (the same code, so the same numbers)."""
    dist = np.full(n, np.inf)
    pred = np.full(n, -9999, dtype=np.int32)
    cap = indices.size + n
    heap_d = np.empty(cap)
    heap_v = np.empty(cap, dtype=np.int64)
    _dijkstra_into(indptr, indices, weights, s, dist, pred, heap_d, heap_v)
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
        meta: free-form information (source file, scan id, ...). ``meta["link_headings"]``,
            when present, is a list of ``[start_id, end_id, heading_degrees]`` in links-file
            order (Touchdown graphs; see :meth:`link_headings`).
        lazy_threshold: above this many nodes, shortest paths are answered per source with an
            LRU cache and the all-pairs properties raise (see the module docstring); default
            :data:`DEFAULT_LAZY_THRESHOLD`. A plain attribute, so it may be changed later.
        lazy_cache_size: source rows the lazy cache keeps (default
            :data:`DEFAULT_LAZY_CACHE_SIZE`).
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
        lazy_threshold: int | None = None,
        lazy_cache_size: int | None = None,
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
        #: Graphs with more nodes than this answer shortest paths per source (see the module docstring).
        self.lazy_threshold: int = DEFAULT_LAZY_THRESHOLD if lazy_threshold is None else int(lazy_threshold)
        #: Source rows the lazy LRU cache keeps.
        self.lazy_cache_size: int = DEFAULT_LAZY_CACHE_SIZE if lazy_cache_size is None else max(1, int(lazy_cache_size))
        self._rows: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._hop_rows: OrderedDict[int, np.ndarray] = OrderedDict()
        self._link_headings: LinkHeadings | None = None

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
    @property
    def is_lazy(self) -> bool:
        """True when shortest paths are answered per source: the graph has more than
        :attr:`lazy_threshold` nodes and no all-pairs table was built on purpose."""
        return self._dist is None and len(self) > self.lazy_threshold

    def _ensure_paths(self) -> None:
        if self._dist is None:
            if len(self) > self.lazy_threshold:
                n = len(self)
                where = self.meta.get("scan") or self.meta.get("source") or "this graph"
                size = n * n * 12
                size_text = f"{size / 2**30:.1f} GiB" if size >= 2**30 else f"{size / 2**20:.0f} MiB"
                raise GraphTooLargeError(
                    f"{where} has {n} nodes, above lazy_threshold={self.lazy_threshold}: the all-pairs tables would "
                    f"take {size_text}; use distance(), shortest_path(), distances_from() or "
                    "distance_matrix() (per source, cached), or call compute_all_pairs() to build them anyway"
                )
            self.compute_all_pairs()

    def compute_all_pairs(self) -> np.ndarray:
        """Build (once) and return the all-pairs distance table, whatever the graph's size
        (``12 N^2`` bytes with the predecessors); afterwards the graph is no longer lazy."""
        if self._dist is None:
            # Dijkstra from every source. A compiled binary-heap version: on the 90 MP3D graphs it
            # measured 1.2x faster than SciPy's (Fibonacci-heap) Dijkstra, which the all-pairs
            # target of benchmarks/world_bench.py needs; SciPy's Johnson and Floyd-Warshall were
            # no faster. tests/test_navgraph.py checks it against an independent Dijkstra.
            a = self._adj
            self._dist, self._pred = _all_pairs_dijkstra(a.indptr, a.indices, a.data, a.shape[0])
            self._rows.clear()
        return self._dist

    @property
    def distances(self) -> np.ndarray:
        """All-pairs shortest-path distances in metres, ``(N, N)``; ``inf`` when unreachable.
        Small graphs only: raises :class:`GraphTooLargeError` on a lazy graph (:attr:`is_lazy`)."""
        self._ensure_paths()
        assert self._dist is not None
        return self._dist

    @property
    def predecessors(self) -> np.ndarray:
        """SciPy predecessor matrix matching :attr:`distances` (``-9999`` = none). Small graphs
        only, like :attr:`distances`."""
        self._ensure_paths()
        assert self._pred is not None
        return self._pred

    @property
    def hop_distances(self) -> np.ndarray:
        """All-pairs shortest-path lengths in edges (hops), ``(N, N)``. Small graphs only:
        raises :class:`GraphTooLargeError` on a lazy graph (use :meth:`hops_from`)."""
        if self._hops is None:
            if self.is_lazy:
                self._ensure_paths()  # raises
            self._hops = shortest_path(self._adj, method="D", directed=True, unweighted=True)
        return self._hops

    def _check_source(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < len(self):
            raise IndexError(f"node index {i} out of range 0..{len(self) - 1}")
        return i

    def _source_row(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(distances, predecessors)`` from node index ``i``: rows of the all-pairs tables on a
        small graph, a cached single-source Dijkstra on a lazy one (rows are read-only)."""
        i = self._check_source(i)
        if not self.is_lazy:
            self._ensure_paths()
            assert self._dist is not None and self._pred is not None
            return self._dist[i], self._pred[i]
        row = self._rows.get(i)
        if row is not None:
            try:
                self._rows.move_to_end(i)
            except KeyError:  # evicted meanwhile by another thread
                pass
            return row
        a = self._adj
        d, p = _single_source_dijkstra(a.indptr, a.indices, a.data, a.shape[0], i)
        d.setflags(write=False)
        p.setflags(write=False)
        self._rows[i] = (d, p)
        while len(self._rows) > self.lazy_cache_size:
            self._rows.popitem(last=False)
        return d, p

    def distances_from(self, i: int) -> np.ndarray:
        """``(N,)`` shortest-path distances in metres from node index ``i`` (``inf`` when
        unreachable). Any graph size; the row must not be modified."""
        return self._source_row(i)[0]

    def predecessors_from(self, i: int) -> np.ndarray:
        """``(N,)`` predecessors on shortest paths from node index ``i`` (``-9999`` = none)."""
        return self._source_row(i)[1]

    def hops_from(self, i: int) -> np.ndarray:
        """``(N,)`` shortest-path lengths in edges from node index ``i`` (``inf`` when
        unreachable). Any graph size."""
        i = self._check_source(i)
        if not self.is_lazy:
            return self.hop_distances[i]
        row = self._hop_rows.get(i)
        if row is None:
            row = np.asarray(shortest_path(self._adj, method="D", directed=True, unweighted=True, indices=i), dtype=np.float64).reshape(-1)
            row.setflags(write=False)
            self._hop_rows[i] = row
            while len(self._hop_rows) > self.lazy_cache_size:
                self._hop_rows.popitem(last=False)
        return row

    def distance_matrix(self, sources: Sequence[int] | np.ndarray, targets: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """``(S, N)`` distances in metres from node indices ``sources`` (or ``(S, T)`` to
        ``targets``). Any graph size: one cached single-source row per distinct source."""
        src = np.asarray(sources, dtype=np.int64).reshape(-1)
        cols = None if targets is None else np.asarray(targets, dtype=np.int64).reshape(-1)
        out = np.empty((len(src), len(self) if cols is None else len(cols)))
        for k, i in enumerate(src.tolist()):
            row = self.distances_from(i)
            out[k] = row if cols is None else row[cols]
        return out

    def distance(self, a: str, b: str) -> float:
        """Shortest-path distance in metres from viewpoint ``a`` to ``b`` (``inf`` if unreachable)."""
        return float(self.distances_from(self.index(a))[self.index(b)])

    def shortest_path_indices(self, i: int, j: int) -> list[int]:
        """Node indices of a shortest path from ``i`` to ``j``, both included."""
        if i == j:
            return [i]
        pred = self.predecessors_from(i)
        if pred[j] < 0:
            raise ValueError(f"no path from {self.node_ids[i]!r} to {self.node_ids[j]!r}")
        path = [j]
        k = j
        while k != i:
            k = int(pred[k])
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

    # --- link headings (street graphs) ------------------------------------------------
    def link_headings(self) -> LinkHeadings | None:
        """The links file's own headings per node (see :class:`LinkHeadings`), from
        ``meta["link_headings"]``, or ``None`` when the graph has none (procedural and
        Matterport3D graphs). Built once and cached.

        Raises:
            ValueError: a ``meta["link_headings"]`` entry naming a node the graph lacks.
        """
        if self._link_headings is not None:
            return self._link_headings
        rows = self.meta.get("link_headings")
        if not rows:
            return None
        per_node: list[dict[float, int]] = [{} for _ in range(len(self))]
        for k, (a, b, h) in enumerate(rows):
            if a not in self._index or b not in self._index:
                raise ValueError(f"meta['link_headings'][{k}]: link {a!r} -> {b!r} names a node this graph lacks")
            per_node[self._index[a]][float(h)] = self._index[b]  # a repeated heading keeps its place, takes the new target
        counts = np.fromiter((len(m) for m in per_node), dtype=np.int64, count=len(self))
        indptr = np.zeros(len(self) + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        heading = np.fromiter((h for m in per_node for h in m), dtype=np.float64, count=int(indptr[-1]))
        target = np.fromiter((t for m in per_node for t in m.values()), dtype=np.int64, count=int(indptr[-1]))
        self._link_headings = LinkHeadings(indptr, target, heading)
        return self._link_headings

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

"""Viewpoint graphs for grid scenes (the procedural counterpart of Matterport3D's connectivity).

:func:`build_navgraph` puts viewpoints on a lattice in every room (about ``spacing`` metres
apart, one at least in the smallest closet) and one in every door opening, and joins two
viewpoints when the straight segment between them is *navigable*: every point of it lies in
a cell an agent disc of ``agent_radius`` can stand in (:func:`lingonav.world.geodesic.traversable_mask`).
So walls and all furniture standing on the floor, low ones included, block an edge, as
Matterport3D's ``unobstructed`` flag means "an agent can walk straight there"; hung, ceiling
and flat objects do not. Edges are at most ``max_edge`` long.

Viewpoints sit at ``z = camera_height`` (1.5 m by default: the floor is ``z = 0`` and, as in
Matterport3D connectivity files, a viewpoint's position is the camera's). If the lattice
graph falls apart (a sofa across a narrow room), extra viewpoints are added along the
grid-shortest path between the pieces, so the graph returned is always connected.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

from lingonav.world.geodesic import grid_graph, traversable_mask
from lingonav.world.navgraph import NavGraph
from lingonav.world.scene import FREE, Scene

#: Camera height of a viewpoint above the floor (metres).
CAMERA_HEIGHT = 1.5


def segments_clear(
    mask: np.ndarray, origin: tuple[float, float], resolution: float, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """Whether each segment ``a[k] -> b[k]`` (world ``(x, y)``, shape ``(P, 2)``) stays in ``mask``.

    Exact grid traversal, vectorised: the parameters where a segment crosses the grid lines
    split it into pieces that each lie in one cell; the cell of every piece's midpoint (and
    of both end points) must be ``True``. A segment through a cell corner also tests the cells
    meeting there that it only touches, so the answer does not depend on the direction of the
    segment. Cells outside the grid count as blocked.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    o = np.asarray(origin, dtype=float)
    pa = (a - o) / resolution  # cell units
    pb = (b - o) / resolution
    d = pb - pa
    ts = [np.zeros((len(a), 1)), np.ones((len(a), 1))]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis in (0, 1):
            lo = np.floor(np.minimum(pa[:, axis], pb[:, axis]))
            n = int(np.ceil(np.abs(d[:, axis]).max())) + 1
            lines = lo[:, None] + 1.0 + np.arange(n)[None, :]
            t = (lines - pa[:, axis, None]) / d[:, axis, None]
            ts.append(np.where((t > 0) & (t < 1), t, 1.0))
    t_all = np.sort(np.concatenate(ts, axis=1), axis=1)
    mids = np.concatenate([np.zeros((len(a), 1)), (t_all[:, :-1] + t_all[:, 1:]) / 2, np.ones((len(a), 1))], axis=1)
    px = pa[:, 0, None] + d[:, 0, None] * mids
    py = pa[:, 1, None] + d[:, 1, None] * mids
    c = np.floor(px).astype(np.int64)
    r = np.floor(py).astype(np.int64)
    h, w = mask.shape
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    ok = np.zeros(r.shape, dtype=bool)
    ok[inside] = mask[r[inside], c[inside]]
    return ok.all(axis=1)


def _lattice(scene: Scene, mask: np.ndarray, spacing: float) -> tuple[list[tuple[float, float]], list[int]]:
    """Lattice viewpoints of every room, snapped into the room's standable cells.

    A room ``w`` by ``d`` metres gets ``max(1, round(w / spacing))`` by
    ``max(1, round(d / spacing))`` points at the centres of an even grid over its outline; a
    point on furniture moves to the nearest standable cell of the same room (or, when the
    room has none at this radius, its nearest free cell); two points in one cell are one.
    """
    h, w = mask.shape
    gxs, gys, rids, boxes = [], [], [], {}
    for room in scene.rooms:
        x0, y0, x1, y1 = room.bbox
        nx = max(1, int(round((x1 - x0) / spacing)))
        ny = max(1, int(round((y1 - y0) / spacing)))
        xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
        gxs.append(np.tile(xs, ny))
        gys.append(np.repeat(ys, nx))
        rids.append(np.full(nx * ny, room.id))
        boxes[room.id] = (x0, y0, x1, y1)
    if not gxs:
        return [], []
    gx, gy, rid = np.concatenate(gxs), np.concatenate(gys), np.concatenate(rids)
    r, c = scene.world_to_cell(gx, gy)
    inb = scene.in_bounds(r, c)
    rc, cc = np.clip(r, 0, h - 1), np.clip(c, 0, w - 1)
    ok = inb & mask[rc, cc] & (scene.room_ids[rc, cc] == rid)
    px, py = gx.copy(), gy.copy()
    keep = np.ones(len(gx), dtype=bool)
    cache: dict[int, tuple[np.ndarray, np.ndarray] | None] = {}
    for k in np.flatnonzero(~ok):
        room_id = int(rid[k])
        if room_id not in cache:
            x0, y0, x1, y1 = boxes[room_id]
            rr0, cc0 = (int(v) for v in scene.world_to_cell(x0, y0))
            rr1, cc1 = (int(v) for v in scene.world_to_cell(x1, y1))
            rr0, cc0 = max(0, rr0), max(0, cc0)
            win = (slice(rr0, rr1 + 1), slice(cc0, cc1 + 1))
            in_room = scene.room_ids[win] == room_id
            cand = mask[win] & in_room
            if not cand.any():
                # Nothing standable at this radius (a closet full of shelves): free cells.
                cand = (scene.occupancy[win] == FREE) & in_room
            nz = np.nonzero(cand)
            cache[room_id] = (nz[0] + rr0, nz[1] + cc0) if len(nz[0]) else None
        found = cache[room_id]
        if found is None:
            keep[k] = False
            continue
        j = int(np.argmin((found[0] - r[k]) ** 2 + (found[1] - c[k]) ** 2))
        r[k], c[k] = found[0][j], found[1][j]
        wx, wy = scene.cell_to_world(r[k], c[k])
        px[k], py[k] = float(wx), float(wy)
    idx = np.flatnonzero(keep)
    # One viewpoint per cell: the first that landed there.
    _, first = np.unique(r[idx] * w + c[idx], return_index=True)
    idx = idx[np.sort(first)]
    return list(zip(px[idx].tolist(), py[idx].tolist())), rid[idx].tolist()


def _door_points(scene: Scene, mask: np.ndarray) -> list[tuple[float, float] | None]:
    """One viewpoint per door opening: its centre, or the nearest standable cell within 0.5 m."""
    out: list[tuple[float, float] | None] = []
    reach = max(1, int(round(0.5 / scene.resolution)))
    h, w = mask.shape
    for d in scene.doors:
        cx, cy = d.center
        r, c = scene.world_to_cell(cx, cy)
        r, c = int(r), int(c)
        if 0 <= r < h and 0 <= c < w and mask[r, c]:
            out.append((float(cx), float(cy)))
            continue
        r0, c0 = max(0, r - reach), max(0, c - reach)
        rr, cc = np.nonzero(mask[r0 : r + reach + 1, c0 : c + reach + 1])
        if len(rr) == 0:
            out.append(None)
            continue
        j = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
        x, y = scene.cell_to_world(int(rr[j]) + r0, int(cc[j]) + c0)
        out.append((float(x), float(y)))
    return out


def _edges(scene: Scene, mask: np.ndarray, xy: np.ndarray, max_edge: float) -> np.ndarray:
    """``(E, 2)`` index pairs ``i < j`` within ``max_edge`` whose segment is navigable."""
    diff = xy[:, None, :] - xy[None, :, :]
    dist = np.sqrt((diff**2).sum(-1))
    i, j = np.nonzero(np.triu(dist <= max_edge, k=1))
    clear = segments_clear(mask, scene.origin, scene.resolution, xy[i], xy[j])
    return np.stack([i[clear], j[clear]], axis=1)


def _labels(n: int, edges: np.ndarray) -> np.ndarray:
    """Connected-component label of every node (the smallest node index in its component)."""
    lab = np.arange(n)
    if len(edges) == 0:
        return lab
    i, j = edges[:, 0], edges[:, 1]
    while True:
        m = np.minimum(lab[i], lab[j])
        new = lab.copy()
        np.minimum.at(new, i, m)
        np.minimum.at(new, j, m)
        new = new[new]  # pointer jumping: a label is itself a node of the same component
        if np.array_equal(new, lab):
            return lab
        lab = new


def _bridge(
    scene: Scene, mask: np.ndarray, xy: np.ndarray, labels: np.ndarray, spacing: float
) -> tuple[list[tuple[float, float]], int | None]:
    """Viewpoints along the grid-shortest path from the largest piece to the nearest other
    piece; or ``([], label)`` of a piece no grid path reaches."""
    res = scene.resolution
    h, w = mask.shape
    comp, size = np.unique(labels, return_counts=True)
    main = int(comp[int(np.argmax(size))])
    r, c = scene.world_to_cell(xy[:, 0], xy[:, 1])
    cell = r * w + c
    graph = grid_graph(mask, res)
    dist, pred, _src = dijkstra(graph, directed=False, indices=np.unique(cell[labels == main]), min_only=True,
                                return_predecessors=True)
    others = np.flatnonzero(labels != main)
    k = int(others[np.argmin(dist[cell[others]])])
    if not np.isfinite(dist[cell[k]]):
        return [], int(labels[k])
    path = [int(cell[k])]
    while pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    pr, pc = np.divmod(np.asarray(path), w)
    px, py = scene.cell_to_world(pr, pc)
    pxy = np.stack([px, py], axis=1)
    added: list[tuple[float, float]] = []
    cur = xy[k]
    idx = 0
    while idx < len(pxy) - 1:
        ahead = pxy[idx + 1 :]
        ok = segments_clear(mask, scene.origin, res, np.repeat(cur[None], len(ahead), 0), ahead)
        ok &= np.linalg.norm(ahead - cur, axis=1) <= spacing
        # The farthest path cell still in sight and within spacing (the next one always is:
        # the grid path never cuts a corner).
        far = int(np.flatnonzero(ok).max()) if ok.any() else 0
        idx = idx + 1 + far
        cur = pxy[idx]
        added.append((float(cur[0]), float(cur[1])))
    return added, None


def build_navgraph(
    scene: Scene,
    *,
    spacing: float = 1.5,
    max_edge: float = 3.0,
    agent_radius: float = 0.1,
    camera_height: float = CAMERA_HEIGHT,
) -> NavGraph:
    """The viewpoint graph of a grid scene (see the module docstring).

    Args:
        scene: a scene with rooms (viewpoints are placed per room and per door).
        spacing: target distance between neighbouring lattice viewpoints of a room (metres);
            a room of width ``w`` gets ``max(1, round(w / spacing))`` columns of them.
        max_edge: longest edge (metres).
        agent_radius: clearance an edge needs from walls and furniture (metres).
        camera_height: ``z`` of every viewpoint.

    Returns:
        A connected, symmetric :class:`NavGraph` with node ids ``"<scene id>_vp<k>"`` and
        ``node_rooms`` set; ``meta["door_viewpoints"]`` gives the node id in each door.

    Raises:
        ValueError: when the scene has no room with a standable cell.
    """
    if spacing <= 0 or max_edge <= 0 or agent_radius < 0:
        raise ValueError("spacing and max_edge must be positive and agent_radius non-negative")
    mask = traversable_mask(scene, agent_radius)
    pts, _ = _lattice(scene, mask, spacing)
    doors = _door_points(scene, mask)
    door_index: list[int | None] = []
    for p in doors:
        door_index.append(None if p is None else len(pts))
        if p is not None:
            pts.append(p)
    if not pts:
        raise ValueError(f"scene {scene.id!r} has no standable cell in any room for radius {agent_radius}")
    xy = np.asarray(pts, dtype=float)
    is_door = np.zeros(len(xy), dtype=bool)
    is_door[[k for k in door_index if k is not None]] = True
    r, c = scene.world_to_cell(xy[:, 0], xy[:, 1])
    rooms = scene.room_ids[r, c].astype(np.int64)
    bridged = dropped = 0
    unreachable: list[int] = []
    edges = _edges(scene, mask, xy, max_edge)
    for _ in range(10 * len(scene.rooms) + 10):
        labels = _labels(len(xy), edges)
        comp, size = np.unique(labels, return_counts=True)
        if len(comp) == 1:
            break
        main = comp[int(np.argmax(size))]
        in_main = labels == main
        covered = set(rooms[in_main].tolist())
        # Viewpoints stranded in a pocket (between a bed and the wall) whose rooms the main
        # piece already covers are dropped; a piece holding a door or a room of its own is joined.
        drop = np.zeros(len(xy), dtype=bool)
        for cmp in comp[comp != main]:
            members = labels == cmp
            if not is_door[members].any() and set(rooms[members].tolist()) <= covered:
                drop |= members
        if drop.any():
            keep = ~drop
            remap = np.cumsum(keep) - 1
            door_index = [None if k is None or drop[k] else int(remap[k]) for k in door_index]
            xy, is_door, rooms = xy[keep], is_door[keep], rooms[keep]
            e_keep = keep[edges[:, 0]] & keep[edges[:, 1]]
            edges = remap[edges[e_keep]]
            dropped += int(drop.sum())
            continue
        extra, stranded = _bridge(scene, mask, xy, labels, min(spacing, max_edge))
        if stranded is not None:
            # No path at all: that piece is cut off from the rest (a sealed room); leave it out.
            members = labels == stranded
            unreachable.extend(sorted(set(rooms[members].tolist()) - covered))
            keep = ~members
            remap = np.cumsum(keep) - 1
            door_index = [None if k is None or members[k] else int(remap[k]) for k in door_index]
            xy, is_door, rooms = xy[keep], is_door[keep], rooms[keep]
            e_keep = keep[edges[:, 0]] & keep[edges[:, 1]]
            edges = remap[edges[e_keep]]
            dropped += int(members.sum())
            continue
        bridged += len(extra)
        ex = np.asarray(extra, dtype=float).reshape(-1, 2)
        er, ec = scene.world_to_cell(ex[:, 0], ex[:, 1])
        xy = np.concatenate([xy, ex])
        is_door = np.concatenate([is_door, np.zeros(len(ex), dtype=bool)])
        rooms = np.concatenate([rooms, scene.room_ids[er, ec].astype(np.int64)])
        edges = _edges(scene, mask, xy, max_edge)
    node_rooms = rooms
    ids = [f"{scene.id}_vp{k}" for k in range(len(xy))]
    pos = np.column_stack([xy, np.full(len(xy), float(camera_height))])
    meta = {
        "source": "lingonav.world.viewpoints",
        "scan": scene.id,
        "spacing": float(spacing),
        "max_edge": float(max_edge),
        "agent_radius": float(agent_radius),
        "camera_height": float(camera_height),
        "door_viewpoints": [None if k is None else ids[k] for k in door_index],
        "bridge_viewpoints": bridged,
        "dropped_viewpoints": dropped,
        "unreachable_rooms": unreachable,
    }
    return NavGraph(ids, pos, edges, symmetric=True, node_rooms=node_rooms, meta=meta)

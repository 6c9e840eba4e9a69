"""Do learned room-type embeddings reflect a house's layout?

For the room types present in one house:

* **layout**: each type's position is the mean centre of its rooms; its distance to another
  type is the shortest walkable distance between their rooms' representative points (the
  standable cell nearest each room centre), minimised over the rooms of the two types;
* **2-D embedding**: the embedding vectors of those types, reduced to two dimensions by PCA
  (SVD of the centred vectors) and aligned to the layout by an orthogonal Procrustes fit with
  uniform scaling (rotation or reflection, scale, translation; Schoenemann 1966, with the
  scale of Gower 1975), which changes no distance ratio between embedded points;
* **correlation**: Pearson's r and Spearman's rho between the pairwise Euclidean distances of
  the full embedding vectors and the pairwise walkable distances of the types.

:func:`plot_embeddings` draws the house's top-down map beside one aligned 2-D embedding per
model state (e.g. before and after self-supervised imitation).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
from scipy.linalg import orthogonal_procrustes
from scipy.stats import pearsonr, spearmanr

from lingonav.world.geodesic import distance_field, snap_to_traversable
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX


@dataclass
class RoomLayout:
    """Room types of one house with their positions and walkable distances."""

    types: list[str]
    positions: np.ndarray  # (K, 2) mean room centre per type, metres
    distances: np.ndarray  # (K, K) shortest walkable distance between types, metres


def room_layout(scene: Scene, agent_radius: float = 0.18) -> RoomLayout:
    """The :class:`RoomLayout` of ``scene`` (types in vocabulary order)."""
    types = sorted({r.type for r in scene.rooms}, key=lambda t: ROOM_TYPE_INDEX.get(t, len(ROOM_TYPE_INDEX)))
    rooms = {t: [r for r in scene.rooms if r.type == t] for t in types}
    positions = np.array([np.mean([r.center for r in rooms[t]], axis=0) for t in types])
    reps = {r.id: snap_to_traversable(scene, *r.center, radius=agent_radius) for r in scene.rooms}
    fields = {rid: distance_field(scene, scene.cell_to_world(*cell), agent_radius).distance for rid, cell in reps.items()}
    k = len(types)
    dist = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1, k):
            d = min(float(fields[a.id][reps[b.id]]) for a in rooms[types[i]] for b in rooms[types[j]])
            dist[i, j] = dist[j, i] = d
    return RoomLayout(types, positions, dist)


def type_vectors(embedding: np.ndarray, types: list[str]) -> np.ndarray:
    """Rows of an ``(NUM_ROOM_TYPES, E)`` embedding table for ``types``."""
    return np.asarray(embedding, dtype=float)[[ROOM_TYPE_INDEX[t] for t in types]]


@dataclass
class Alignment:
    """A 2-D embedding aligned to the layout."""

    points: np.ndarray  # (K, 2) in layout coordinates
    disparity: float  # residual sum of squares / total sum of squares of the centred layout
    explained_variance: float  # fraction of the embedding variance kept by the 2-D PCA


def align_to_layout(vectors: np.ndarray, layout_positions: np.ndarray) -> Alignment:
    """PCA of ``vectors`` ``(K, E)`` to 2-D, then orthogonal Procrustes with scaling onto ``layout_positions``."""
    x = np.asarray(vectors, dtype=float)
    y = np.asarray(layout_positions, dtype=float)
    xc = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    p = xc @ vt[:2].T
    if p.shape[1] < 2:
        p = np.pad(p, ((0, 0), (0, 2 - p.shape[1])))
    explained = float((s[:2] ** 2).sum() / max((s**2).sum(), 1e-12))
    yc = y - y.mean(axis=0)
    r, sv = orthogonal_procrustes(p, yc)
    scale = float(sv / max((p**2).sum(), 1e-12))
    aligned = scale * p @ r + y.mean(axis=0)
    disparity = float(((aligned - y) ** 2).sum() / max((yc**2).sum(), 1e-12))
    return Alignment(aligned, disparity, explained)


def embedding_correlation(vectors: np.ndarray, distances: np.ndarray) -> dict[str, float]:
    """Pearson r and Spearman rho between pairwise embedding distances and room distances."""
    v = np.asarray(vectors, dtype=float)
    iu = np.triu_indices(len(v), k=1)
    emb = np.linalg.norm(v[:, None] - v[None], axis=-1)[iu]
    room = np.asarray(distances, dtype=float)[iu]
    ok = np.isfinite(room)
    if ok.sum() < 3 or np.ptp(emb[ok]) == 0 or np.ptp(room[ok]) == 0:
        return {"pearson": float("nan"), "spearman": float("nan"), "pairs": int(ok.sum())}
    return {
        "pearson": float(pearsonr(emb[ok], room[ok])[0]),
        "spearman": float(spearmanr(emb[ok], room[ok])[0]),
        "pairs": int(ok.sum()),
    }


def embedding_report(scene: Scene, embeddings: Mapping[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per named embedding table: correlation with the house's room distances and the alignment fit."""
    layout = room_layout(scene)
    out = {}
    for name, table in embeddings.items():
        v = type_vectors(table, layout.types)
        al = align_to_layout(v, layout.positions)
        out[name] = embedding_correlation(v, layout.distances) | {
            "procrustes_disparity": al.disparity, "pca_explained_variance": al.explained_variance,
        }  # fmt: skip
    return out


def plot_embeddings(scene: Scene, embeddings: Mapping[str, np.ndarray], path: str | PathLike[str], title: str | None = None) -> Path:
    """Top-down map of ``scene`` beside each named embedding, PCA + Procrustes aligned to it (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from lingonav.world.topdown import plot_topdown, room_type_colors

    layout = room_layout(scene)
    report = embedding_report(scene, embeddings)
    colors = room_type_colors()
    x0, y0, x1, y1 = scene.extent
    n = 1 + len(embeddings)
    aspect = (y1 - y0) / max(x1 - x0, 1e-6)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.6 * max(aspect, 0.5) + 0.9), dpi=110, squeeze=False)
    plot_topdown(scene, axes[0, 0], show_graph=False, show_objects=False, title=f"{scene.id}: layout")
    for ax, (name, table) in zip(axes[0, 1:], embeddings.items()):
        al = align_to_layout(type_vectors(table, layout.types), layout.positions)
        ax.scatter(layout.positions[:, 0], layout.positions[:, 1], marker="s", s=40, facecolors="none", edgecolors="0.6", label="room centre")
        for t, p, q in zip(layout.types, al.points, layout.positions):
            ax.plot([p[0], q[0]], [p[1], q[1]], color="0.75", lw=0.8, zorder=1)
            ax.scatter([p[0]], [p[1]], s=70, color=colors.get(t, (0.8, 0.8, 0.8)), edgecolors="black", zorder=3)
            ax.annotate(t, p, textcoords="offset points", xytext=(4, 4), fontsize=7)
        r = report[name]
        ax.set_title(f"{name}\nSpearman {r['spearman']:.2f}, Pearson {r['pearson']:.2f}, disparity {r['procrustes_disparity']:.2f}", fontsize=8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.legend(loc="lower right", fontsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p

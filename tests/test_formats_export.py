"""lingonav -> MP3D connectivity / R2R / REVERIE / Habitat / features -> lingonav gives equal objects."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lingonav.datasets.formats import features as F
from lingonav.datasets.formats.export import RENDER_FEATURE_DIM, export_dataset, export_scan_id, line_of_sight
from lingonav.datasets.formats.habitat import load_habitat_pointnav, pointnav_from_habitat
from lingonav.datasets.formats.mp3d import load_connectivity
from lingonav.datasets.formats.r2r import load_r2r_episodes, vln_episodes_from_r2r
from lingonav.datasets.formats.reverie import load_bboxes, load_reverie_episodes, objectnav_episodes_from_reverie
from lingonav.datasets.formats.views import NUM_VIEWS
from lingonav.errors import OptionError
from lingonav.tasks.pointnav import sample_pointnav_episodes
from lingonav.tasks.vln import sample_objectnav_episodes, sample_vln_episodes
from lingonav.world.house import generate_house


@pytest.fixture(scope="module")
def house():
    return generate_house(7, rooms=(5, 6))


@pytest.fixture(scope="module")
def exported(house, tmp_path_factory):
    eps = (
        sample_vln_episodes(house, 4, seed=0, split="train")
        + sample_vln_episodes(house, 2, seed=1, split="val_unseen")
        + sample_objectnav_episodes(house, 4, seed=2, split="train")
        + list(sample_pointnav_episodes(house, 4, seed=3, split="train"))
    )
    out = tmp_path_factory.mktemp("export")
    manifest = export_dataset({house.id: house}, eps, out, feature_dim=64)
    return out, eps, manifest


def test_connectivity_round_trip_equals_the_source_graph(house, exported):
    out, _, manifest = exported
    scan = export_scan_id(house.id)
    assert manifest["scan_of"] == {house.id: scan} and "_" not in scan
    g = load_connectivity(out / "connectivity" / f"{scan}_connectivity.json")
    src = house.navgraph
    assert g.node_ids == src.node_ids
    np.testing.assert_allclose(g.positions, src.positions)
    np.testing.assert_array_equal(g.edge_list(), src.edge_list())
    np.testing.assert_allclose(g.edge_weights(), src.edge_weights())
    raw = json.loads((out / "connectivity" / f"{scan}_connectivity.json").read_text())
    vis = np.array([r["visible"] for r in raw])
    unob = np.array([r["unobstructed"] for r in raw])
    assert (vis == vis.T).all() and np.diag(vis).all()
    # Every navigable edge is a clear line of sight; some visible pairs are not edges.
    assert not (unob & ~vis).any() and (vis & ~unob & ~np.eye(len(raw), dtype=bool)).any()
    assert all(r["pose"][3:12:4] == list(p) for r, p in zip(raw, src.positions.tolist()))
    assert all(math.isclose(r["height"], p[2]) for r, p in zip(raw, src.positions.tolist()))


def test_r2r_round_trip_equals_the_source_episodes(exported):
    out, eps, _ = exported
    for split in ("train", "val_unseen"):
        back = vln_episodes_from_r2r(load_r2r_episodes(out / f"R2R_{split}.json"))
        assert back == [e for e in eps if e.task == "vln" and e.split == split]
    recs = json.loads((out / "R2R_train.json").read_text()) + json.loads((out / "R2R_val_unseen.json").read_text())
    # The R2R fields an R2R codebase reads; path ids unique across splits.
    assert {"distance", "scan", "path_id", "path", "heading", "instructions"} <= set(recs[0])
    assert len({r["path_id"] for r in recs}) == len(recs)


def test_reverie_round_trip_and_goal_viewpoints_from_the_boxes(house, exported):
    out, eps, _ = exported
    src = [e for e in eps if e.task == "objectnav"]
    objects = load_bboxes(out / "BBoxes")
    rev = load_reverie_episodes(out / "REVERIE_train.json")
    assert objectnav_episodes_from_reverie(rev, objects) == src
    assert all(r.id == f"{r.path_id}_{r.obj_id}" for r in rev)
    # Without lingonav's own key, the goals come from the box files by REVERIE's rule
    # (viewpoints that list the object), and they are the source episode's goal viewpoints.
    for r in rev:
        r.extra.clear()
    plain = objectnav_episodes_from_reverie(rev, objects)
    for p, e in zip(plain, src):
        assert sorted(p.goal_nodes) == sorted(e.goal_nodes)
        assert p.object_name == e.object_name and p.target_object == e.target_object
    box = next(iter(objects.objects_at(export_scan_id(house.id), src[0].goal_nodes[0]).values()))
    assert all(0 <= v < NUM_VIEWS for v in box.visible_pos) and len(box.bbox2d) == len(box.visible_pos)
    assert all(0 <= x and 0 <= y and x + w <= 640 and y + h <= 480 for x, y, w, h in box.bbox2d)


def test_habitat_round_trip_equals_the_source_episodes(exported):
    out, eps, _ = exported
    src = [e for e in eps if e.task == "pointnav"]
    hab = load_habitat_pointnav(out / "habitat/pointnav/train/train.json.gz")
    back = pointnav_from_habitat(hab, split="train")
    assert len(back) == len(src)
    for b, e in zip(back, src):
        assert (b.episode_id, b.scene_id) == (e.episode_id, e.scene_id)
        np.testing.assert_allclose(b.start_position, e.start_position, atol=1e-12)
        np.testing.assert_allclose(b.goal_position, e.goal_position, atol=1e-12)
        assert math.isclose(math.cos(b.start_heading - e.start_heading), 1.0, abs_tol=1e-12)
        assert b.geodesic_distance == e.geodesic_distance
        assert b.euclidean_distance == pytest.approx(e.euclidean_distance)


def test_feature_file_has_every_viewpoint_padded_and_renders_differ(house, exported):
    out, _, manifest = exported
    assert manifest["features"]["dim"] == 64
    with F.open_features(out / manifest["features"]["file"]) as store:
        assert store.dim == 64 and store.num_views == NUM_VIEWS and len(store) == len(house.navgraph)
        a = store.get(export_scan_id(house.id), house.navgraph.node_ids[0])
        assert a.shape == (NUM_VIEWS, 64) and a.dtype == np.float32
        assert not a[:, RENDER_FEATURE_DIM:].any()  # padding
        assert np.all((a[:, :RENDER_FEATURE_DIM] >= 0) & (a[:, :RENDER_FEATURE_DIM] <= 1))
        # Different directions see different things: the 36 rendered views are not all equal.
        assert np.ptp(a[:, :RENDER_FEATURE_DIM], axis=0).max() > 0.05


def test_export_options_and_line_of_sight(house, tmp_path):
    vis = line_of_sight(house, house.navgraph)
    assert vis.shape == (len(house.navgraph),) * 2
    arr = {house.id: np.arange(len(house.navgraph) * NUM_VIEWS * 3, dtype=np.float32).reshape(-1, NUM_VIEWS, 3)}
    m = export_dataset({house.id: house}, [], tmp_path / "a", features=arr, feature_format="hdf5")
    with F.open_features(tmp_path / "a" / m["features"]["file"]) as store:
        vp = house.navgraph.node_ids[5]
        np.testing.assert_array_equal(store.get(export_scan_id(house.id), vp), arr[house.id][5])
    with pytest.raises(OptionError, match="feature_dim"):
        export_dataset({house.id: house}, [], tmp_path / "b", features=arr, feature_dim=2)
    with pytest.raises(OptionError, match="features"):
        export_dataset({house.id: house}, [], tmp_path / "c", features=lambda s, g: np.zeros((3, 3)))

"""lingonav -> MP3D connectivity / R2R / REVERIE / Habitat / features -> lingonav gives equal objects."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lingonav.datasets.formats import features as F
from lingonav.datasets.formats.export import (
    RENDER_FEATURE_DIM,
    export_dataset,
    export_scan_id,
    export_viewpoint_id,
    line_of_sight,
    restore_node_ids,
)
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
    assert g.node_ids == [n.replace("_", "") for n in src.node_ids] and not any("_" in n for n in g.node_ids)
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


def test_r2r_round_trip_equals_the_source_episodes(house, exported):
    out, eps, _ = exported
    for split in ("train", "val_unseen"):
        back = vln_episodes_from_r2r(load_r2r_episodes(out / f"R2R_{split}.json"))
        assert not any("_" in vp for e in back for vp in e.path)  # exported viewpoint ids
        assert restore_node_ids(back, {house.id: house}) == [e for e in eps if e.task == "vln" and e.split == split]
    recs = json.loads((out / "R2R_train.json").read_text()) + json.loads((out / "R2R_val_unseen.json").read_text())
    # The R2R fields an R2R codebase reads; path ids unique across splits.
    assert {"distance", "scan", "path_id", "path", "heading", "instructions"} <= set(recs[0])
    assert len({r["path_id"] for r in recs}) == len(recs)


def test_reverie_round_trip_and_goal_viewpoints_from_the_boxes(house, exported):
    out, eps, _ = exported
    src = [e for e in eps if e.task == "objectnav"]
    objects = load_bboxes(out / "BBoxes")
    rev = load_reverie_episodes(out / "REVERIE_train.json")
    assert restore_node_ids(objectnav_episodes_from_reverie(rev, objects), {house.id: house}) == src
    assert all(r.id == f"{r.path_id}_{r.obj_id}" for r in rev)
    # Without lingonav's own key, the goals come from the box files by REVERIE's rule
    # (viewpoints that list the object), and they are the source episode's goal viewpoints.
    for r in rev:
        r.extra.clear()
    plain = restore_node_ids(objectnav_episodes_from_reverie(rev, objects), {house.id: house})
    for p, e in zip(plain, src):
        assert sorted(p.goal_nodes) == sorted(e.goal_nodes)
        assert p.object_name == e.object_name and p.target_object == e.target_object
    box = next(iter(objects.objects_at(export_scan_id(house.id), export_viewpoint_id(src[0].goal_nodes[0])).values()))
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
        a = store.get(export_scan_id(house.id), export_viewpoint_id(house.navgraph.node_ids[0]))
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
        np.testing.assert_array_equal(store.get(export_scan_id(house.id), export_viewpoint_id(vp)), arr[house.id][5])
    with pytest.raises(OptionError, match="feature_dim"):
        export_dataset({house.id: house}, [], tmp_path / "b", features=arr, feature_dim=2)
    with pytest.raises(OptionError, match="features"):
        export_dataset({house.id: house}, [], tmp_path / "c", features=lambda s, g: np.zeros((3, 3)))


# --- consumers: what DUET / habitat-lab run on these files, reimplemented line for line ----------
# DUET (cshizhe/VLN-DUET, map_nav_src): utils/data.py load_nav_graphs and ImageFeaturesDB,
# r2r/data_utils.py and reverie/data_utils.py construct_instrs (tokenizer 'bert'), reverie/
# data_utils.py load_obj2vps, reverie/env.py end_vps lookup and evaluation. habitat-lab:
# PointNavDatasetV1.__init__ / from_json and the attrs classes Episode, NavigationEpisode,
# NavigationGoal, ShortestPathPoint.
def duet_load_nav_graphs(connectivity_dir, scans):
    import networkx as nx

    graphs = {}
    for scan in scans:
        data = json.loads((connectivity_dir / f"{scan}_connectivity.json").read_text())
        G = nx.Graph()
        for i, item in enumerate(data):
            if item["included"]:
                for j, conn in enumerate(item["unobstructed"]):
                    if conn and data[j]["included"]:
                        assert data[j]["unobstructed"][i], "Graph should be undirected"
                        a, b = item["pose"], data[j]["pose"]
                        w = ((a[3] - b[3]) ** 2 + (a[7] - b[7]) ** 2 + (a[11] - b[11]) ** 2) ** 0.5
                        G.add_edge(item["image_id"], data[j]["image_id"], weight=w)
        graphs[scan] = G
    return graphs


def duet_r2r_construct_instrs(anno_dir, splits):
    data = []
    for split in splits:
        for item in json.loads((anno_dir / f"R2R_{split}_enc.json").read_text()):
            for j, instr in enumerate(item["instructions"]):
                new_item = dict(item)
                new_item["instr_id"] = "%s_%d" % (item["path_id"], j)
                new_item["instruction"] = instr
                new_item["instr_encoding"] = item["instr_encodings"][j][:512]
                del new_item["instructions"]
                del new_item["instr_encodings"]
                data.append(new_item)
    return data


def duet_reverie_construct_instrs(anno_dir, splits):
    data = []
    for split in splits:
        for item in json.loads((anno_dir / f"REVERIE_{split}_enc.json").read_text()):
            for j, instr in enumerate(item["instructions"]):
                new_item = dict(item)
                if "objId" in item:
                    new_item["instr_id"] = "%s_%s_%d" % (str(item["path_id"]), str(item["objId"]), j)
                else:
                    new_item["path_id"] = item["id"]
                    new_item["instr_id"] = "%s_%d" % (item["id"], j)
                    new_item["objId"] = None
                new_item["instruction"] = instr
                new_item["instr_encoding"] = item["instr_encodings"][j][:512]
                del new_item["instructions"]
                del new_item["instr_encodings"]
                data.append(new_item)
    return data


def duet_load_obj2vps(bbox_file):
    obj2vps = {}
    for scanvp, value in json.loads(bbox_file.read_text()).items():
        scan, vp = scanvp.split("_")
        for objid, objinfo in value.items():
            if objinfo["visible_pos"]:
                obj2vps.setdefault(scan + "_" + objid, [])
                obj2vps[scan + "_" + objid].append(vp)
    return obj2vps


def duet_image_feature(h5_file, scan, viewpoint, image_feat_size):
    import h5py

    with h5py.File(h5_file, "r") as f:
        return f["%s_%s" % (scan, viewpoint)][...][:, :image_feat_size].astype(np.float32)


_EPISODE_FIELDS = {"episode_id", "scene_id", "scene_dataset_config", "additional_obj_config_paths", "start_position",
                   "start_rotation", "info"}  # habitat.core.dataset.BaseEpisode + Episode (init fields)
_NAVIGATION_EPISODE_FIELDS = _EPISODE_FIELDS | {"goals", "start_room", "shortest_paths"}
_NOT_NONE = ("episode_id", "scene_id", "start_position", "start_rotation", "goals")


def habitat_attrs_init(fields, not_none, kwargs):
    """An attrs ``__init__``: unknown keywords are a TypeError, not_none_validator a ValueError."""
    unknown = set(kwargs) - fields
    if unknown:
        raise TypeError(f"__init__() got an unexpected keyword argument {sorted(unknown)[0]!r}")
    for k in not_none:
        if kwargs.get(k) is None:
            raise ValueError(f"Argument '{k}' must be set")
    return dict(kwargs)


def habitat_pointnav_dataset(data_path, split):
    import gzip
    import os

    datasetfile_path = data_path.format(split=split)
    dataset_dir = os.path.dirname(datasetfile_path)
    assert not os.path.exists(os.path.join(dataset_dir, "content"))  # else it would read content/ only
    with gzip.open(datasetfile_path, "rt") as f:
        deserialized = json.loads(f.read())
    episodes = []
    for episode in deserialized["episodes"]:
        ep = habitat_attrs_init(_NAVIGATION_EPISODE_FIELDS, _NOT_NONE, episode)
        ep["goals"] = [habitat_attrs_init({"position", "radius"}, ("position",), g) for g in ep["goals"]]
        if ep.get("shortest_paths") is not None:
            for path in ep["shortest_paths"]:
                for p_index, point in enumerate(path):
                    path[p_index] = habitat_attrs_init({"position", "rotation", "action"}, ("position", "rotation"), point)
        episodes.append(ep)
    return episodes


def _toy_encoder(text):
    return [101] + [sum(map(ord, w)) % 30000 for w in text.lower().split()] + [102]


@pytest.fixture(scope="module")
def consumer_export(tmp_path_factory):
    from lingonav.datasets.formats.export import sample_export_episodes

    houses = [generate_house(31 + k, rooms=(3, 4)) for k in range(2)]
    eps = sample_export_episodes(houses, 3, seed=31)
    out = tmp_path_factory.mktemp("consumers")
    export_dataset({h.id: h for h in houses}, eps, out, features="zeros", feature_dim=16, feature_format="hdf5",
                   instruction_encoder=_toy_encoder)
    return out, houses, eps


def test_export_splits_follow_the_documented_rule(consumer_export):
    from lingonav.datasets.formats.export import export_house_splits, sample_export_episodes

    assert export_house_splits(1) == {"train": [0], "val_seen": [0], "val_unseen": []}
    assert export_house_splits(2) == {"train": [0], "val_seen": [0], "val_unseen": [1]}
    assert export_house_splits(10)["val_unseen"] == [8, 9] and export_house_splits(10)["train"] == list(range(8))
    _, houses, eps = consumer_export
    scenes = {s: {e.scene_id for e in eps if e.split == s} for s in ("train", "val_seen", "val_unseen")}
    assert scenes == {"train": {houses[0].id}, "val_seen": {houses[0].id}, "val_unseen": {houses[1].id}}
    for task in ("vln", "objectnav", "pointnav"):
        counts = {s: sum(e.task == task and e.split == s for e in eps) for s in scenes}
        assert counts == {"train": 3, "val_seen": 1, "val_unseen": 3}
    assert len({e.episode_id for e in eps}) == len(eps)
    assert sample_export_episodes(houses, 3, seed=31) == eps  # deterministic
    # val_seen episodes are new episodes in the train house, not copies of train ones.
    vs = [e for e in eps if e.task == "vln" and e.split == "val_seen"]
    assert all((v.path, v.instruction) != (t.path, t.instruction) for v in vs for t in eps if t.task == "vln" and t.split == "train")


def test_duet_r2r_loader_reads_every_split(consumer_export):
    out, _, eps = consumer_export
    scans = (out / "connectivity" / "scans.txt").read_text().split()
    graphs = duet_load_nav_graphs(out / "connectivity", scans)
    for split in ("train", "val_seen", "val_unseen"):
        data = duet_r2r_construct_instrs(out, [split])
        src = [e for e in eps if e.task == "vln" and e.split == split]
        assert len(data) == len(src) > 0
        assert len({d["instr_id"] for d in data}) == len(data)
        for d, e in zip(data, src):
            G = graphs[d["scan"]]
            assert all(vp in G for vp in d["path"]) and all(G.has_edge(a, b) for a, b in zip(d["path"][:-1], d["path"][1:]))
            assert d["instruction"] == e.instruction and d["instr_encoding"] == _toy_encoder(e.instruction)
            assert isinstance(d["heading"], float) and d["distance"] == pytest.approx(e.distance)
            length = sum(G[a][b]["weight"] for a, b in zip(d["path"][:-1], d["path"][1:]))
            assert length == pytest.approx(e.distance)
    # val_unseen scans are not train scans (DUET's seen / unseen evaluation).
    train_scans = {d["scan"] for d in duet_r2r_construct_instrs(out, ["train"])}
    assert train_scans.isdisjoint({d["scan"] for d in duet_r2r_construct_instrs(out, ["val_unseen"])})


def test_duet_reverie_loader_finds_every_target_in_bboxes_json(consumer_export):
    import networkx as nx

    out, _, eps = consumer_export
    obj2vps = duet_load_obj2vps(out / "BBoxes.json")
    graphs = duet_load_nav_graphs(out / "connectivity", (out / "connectivity" / "scans.txt").read_text().split())
    # BBoxes.json holds exactly the per-viewpoint files' content, keyed "<scan>_<vp>".
    merged = json.loads((out / "BBoxes.json").read_text())
    per_vp = {f.name.removesuffix(".json"): next(iter(json.loads(f.read_text()).values())) for f in (out / "BBoxes").glob("*.json")}
    assert merged == per_vp
    for split in ("train", "val_seen", "val_unseen"):
        data = duet_reverie_construct_instrs(out, [split])
        src = [e for e in eps if e.task == "objectnav" and e.split == split]
        assert len(data) == len(src) > 0
        for d, e in zip(data, src):
            end_vps = obj2vps["%s_%s" % (d["scan"], d["objId"])]  # reverie/env.py: KeyError if never visible
            assert len(end_vps) > 0 and d["path"][-1] in end_vps
            assert sorted(end_vps) == sorted(export_viewpoint_id(n) for n in e.goal_nodes)
            assert d["instr_id"] == f"{d['path_id']}_{d['objId']}_0" and d["instr_encoding"] == _toy_encoder(e.instruction)
            dist = dict(nx.all_pairs_dijkstra_path_length(graphs[d["scan"]]))
            gt_len = sum(dist[a][b] for a, b in zip(d["path"][:-1], d["path"][1:]))
            assert gt_len == pytest.approx(e.distance)


def test_duet_feature_keys_and_old_ids_would_break_duet(consumer_export, tmp_path):
    out, houses, _ = consumer_export
    scan = export_scan_id(houses[0].id)
    vp = export_viewpoint_id(houses[0].navgraph.node_ids[3])
    ft = duet_image_feature(out / "img_features" / "lingonav-views.hdf5", scan, vp, 16)
    assert ft.shape == (NUM_VIEWS, 16)
    # The splitting line DUET runs would fail on lingonav's own ids: the reason they are renamed.
    bad = tmp_path / "BBoxes.json"
    bad.write_text(json.dumps({f"{scan}_{houses[0].navgraph.node_ids[3]}": {}}))
    with pytest.raises(ValueError, match="too many values"):
        duet_load_obj2vps(bad)


def test_habitat_lab_pointnav_loader_reads_every_split(consumer_export):
    out, _, eps = consumer_export
    data_path = str(out / "habitat" / "pointnav" / "{split}" / "{split}.json.gz")
    for split in ("train", "val_seen", "val_unseen"):
        loaded = habitat_pointnav_dataset(data_path, split)
        src = [e for e in eps if e.task == "pointnav" and e.split == split]
        assert len(loaded) == len(src) > 0
        for ep, e in zip(loaded, src):
            assert isinstance(ep["episode_id"], str) and ep["episode_id"] == e.episode_id
            assert ep["scene_id"] == e.scene_id  # no asset: the lingonav scene id (see the export docstring)
            assert len(ep["start_position"]) == 3 and len(ep["start_rotation"]) == 4
            assert math.isclose(sum(q * q for q in ep["start_rotation"]), 1.0)
            assert ep["start_position"][1] == 0.0 and ep["goals"][0]["position"][1] == 0.0  # y-up, floor at 0
            assert ep["info"]["geodesic_distance"] == e.geodesic_distance
    # Unknown keys would make habitat-lab's attrs classes raise: the reimplementation does too.
    with pytest.raises(TypeError, match="lingonav"):
        habitat_attrs_init(_NAVIGATION_EPISODE_FIELDS, _NOT_NONE, {"lingonav": {}})


def test_cli_exports_a_generated_dataset(tmp_path, capsys):
    from lingonav.cli import main
    from lingonav.datasets.generate import Dataset

    ds_dir, out = tmp_path / "ds", tmp_path / "out"
    assert main(["dataset", "generate", "--houses", "3", "--episodes", "2", "--rooms", "3-4", "--task", "vln,objectnav,pointnav,roomnav",
                 "--backend", "inprocess", "--out", str(ds_dir)]) == 0
    assert main(["data", "export", "--dataset", str(ds_dir), "--out", str(out), "--features", "none"]) == 0
    text = capsys.readouterr().out
    assert "R2R_val_unseen.json" in text and "BBoxes.json" in text and "no scene asset" in text
    ds = Dataset(ds_dir)
    scenes = ds.scenes_for([e for t in ds.tasks for s in ("train", "val_seen", "val_unseen", "test") for e in ds.episodes(t, s)])
    for split in ("train", "val_seen", "val_unseen", "test"):
        back = restore_node_ids(vln_episodes_from_r2r(load_r2r_episodes(out / f"R2R_{split}.json")), scenes)
        assert back == ds.episodes("vln", split)
        assert len(load_habitat_pointnav(out / f"habitat/pointnav/{split}/{split}.json.gz")) == len(ds.episodes("pointnav", split))
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["not_exported"]["roomnav/train"] == len(ds.episodes("roomnav", "train"))
    assert main(["data", "export", "--houses", "2", "--episodes", "1", "--rooms", "3-4", "--features", "none",
                 "--out", str(tmp_path / "h")]) == 0
    assert len(json.loads((tmp_path / "h" / "R2R_val_unseen.json").read_text())) == 1


def test_a_smaller_export_replaces_a_bigger_one_and_a_foreign_folder_is_refused(tmp_path, capsys):
    from lingonav.cli import main
    from lingonav.errors import OutputError

    out = tmp_path / "out"
    big = ["data", "export", "--houses", "3", "--episodes", "1", "--rooms", "3-4", "--features", "zeros", "--out", str(out)]
    assert main(big) == 0
    scans_big = sorted((out / "connectivity").glob("*_connectivity.json"))
    assert len(scans_big) == 3 and (out / "img_features").is_dir()
    (out / "R2R_test.json").write_text("[]")  # a split a smaller export does not write
    assert main(["data", "export", "--houses", "1", "--episodes", "1", "--rooms", "3-4", "--features", "none",
                 "--seed", "5", "--out", str(out)]) == 0
    assert "replaced the earlier export" in capsys.readouterr().out
    scans = sorted((out / "connectivity").glob("*_connectivity.json"))
    assert len(scans) == 1 and scans[0] not in scans_big
    assert not (out / "img_features").exists() and not (out / "R2R_test.json").exists()
    assert (out / "connectivity" / "scans.txt").read_text().split() == [scans[0].name.removesuffix("_connectivity.json")]
    scan_ids = {s.name.split("_")[0] for s in scans}
    assert {r["scan"] for f in out.glob("R2R_*.json") for r in json.loads(f.read_text())} <= scan_ids
    assert {f.name.split("_")[0] for f in (out / "BBoxes").glob("*.json")} == scan_ids

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    house = generate_house(3, rooms=(3, 4))
    with pytest.raises(OutputError, match="notes.txt"):
        export_dataset({house.id: house}, [], foreign, features=None)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    assert main(["data", "export", "--houses", "1", "--episodes", "1", "--rooms", "3-4", "--features", "none",
                 "--out", str(foreign)]) == 2
    m = export_dataset({house.id: house}, [], foreign, features=None, force=True)
    assert m["replaced"] == [] and (foreign / "notes.txt").read_text() == "mine" and (foreign / "export.json").is_file()

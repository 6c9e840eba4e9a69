"""Views, Habitat axes, feature files, REVERIE parsing and scoring, `lingonav data check`, fuzzing."""

from __future__ import annotations

import argparse
import base64
import json
import math
import string

import numpy as np
import pytest

from lingonav.tasks.registry import make_batch
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.datasets.formats import cli as data_cli
from lingonav.datasets.formats import features as F
from lingonav.datasets.formats import habitat as H
from lingonav.datasets.formats import reverie as R
from lingonav.datasets.formats.check import Skipped, check_file, detect_kind
from lingonav.datasets.formats.mp3d import parse_connectivity
from lingonav.datasets.formats.r2r import parse_r2r_episodes
from lingonav.datasets.formats.views import angle_features, view_angles, view_elevation, view_heading, view_index
from lingonav.errors import FormatError, LingonavError
from lingonav.sim.render import panorama_view_angles
from lingonav.tasks.episode import PointNavEpisode
from lingonav.world.navgraph import NavGraph


# --- views ---------------------------------------------------------------------------------
def test_36_views_match_the_simulator_order_and_the_renderer():
    h, e = view_angles()
    assert view_heading(13) == pytest.approx(math.radians(30)) and view_elevation(13) == 0.0
    assert view_elevation(0) == pytest.approx(-math.pi / 6) and view_elevation(35) == pytest.approx(math.pi / 6)
    offs, pitch = panorama_view_angles(36)
    np.testing.assert_allclose(h, offs)
    np.testing.assert_allclose(e, pitch)
    np.testing.assert_array_equal(view_index(h, e), np.arange(36))
    assert view_index(math.radians(-14), 0.0) == 12 and view_index(math.radians(346), 1.0) == 24
    assert angle_features(0.0, 0.0, repeat=32).shape == (128,)


# --- habitat -------------------------------------------------------------------------------
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(0, 2 * math.pi, exclude_max=True))
def test_habitat_axes_and_quaternions_round_trip(x, y, h):
    hx, hy, hz = H.to_habitat_position(x, y, 1.5)
    assert (hx, hy, hz) == (x, 1.5, -y + 0.0)
    assert H.from_habitat_position([hx, hy, hz]) == (x, y + 0.0, 1.5)
    q = H.heading_to_quaternion(h)
    assert math.cos(H.quaternion_to_heading(q) - h) == pytest.approx(1.0, abs=1e-9)


def test_habitat_heading_convention_by_hand():
    # Identity faces -Z = north; +90 degrees about +Y (counter-clockwise from above) faces
    # -X = west, which is heading 270 degrees in lingonav.
    assert H.quaternion_to_heading([0, 0, 0, 1]) == 0.0
    s = math.sqrt(0.5)
    assert H.quaternion_to_heading([0, s, 0, s]) == pytest.approx(1.5 * math.pi)
    assert H.heading_to_quaternion(math.pi / 2) == pytest.approx([0, -s, 0, s])


def test_habitat_file_round_trip_and_errors(tmp_path):
    eps = [PointNavEpisode("e0", "house_000001", "train", (1.0, 2.0), 0.5, (3.0, -1.0), 4.2, 3.6)]
    hab = H.habitat_from_pointnav(eps, scene_path="data/scene_datasets/lingonav/{scene_id}.glb")
    p = H.write_habitat_pointnav(hab, tmp_path / "train.json.gz")
    assert p.read_bytes() == H.write_habitat_pointnav(hab, tmp_path / "again.json.gz").read_bytes()
    back = H.load_habitat_pointnav(p)
    assert back == hab and back[0].scan == "house_000001"
    assert H.pointnav_from_habitat(back)[0].start_position == pytest.approx((1.0, 2.0))
    data = {"episodes": [hab[0].to_dict(), {**hab[0].to_dict(), "start_rotation": [0, 0, 0]}, {"scene_id": "x"}]}
    with pytest.raises(FormatError) as err:
        H.parse_habitat_pointnav(data, source="f.json.gz")
    assert (err.value.path, err.value.record, err.value.field) == ("f.json.gz", 1, "start_rotation")
    sk = Skipped()
    assert len(H.parse_habitat_pointnav(data, skip_bad=True, skipped=sk)) == 1
    assert sk.by_field() == {"start_rotation": 1, "episode_id": 1}


# --- features ------------------------------------------------------------------------------
def _rows(n=3, d=8, seed=0):
    rng = np.random.default_rng(seed)
    return [("scanA", f"vp{k}", rng.normal(size=(36, d)).astype(np.float32)) for k in range(n)]


def test_tsv_and_hdf5_read_back_exactly_and_feed_a_batch(tmp_path):
    rows = _rows()
    F.write_tsv(tmp_path / "f.tsv", rows)
    F.write_hdf5(tmp_path / "f.hdf5", rows)
    line = (tmp_path / "f.tsv").read_text().splitlines()[0].split("\t")
    assert line[:5] == ["scanA", "vp0", "640", "480", "60"]
    decoded = np.frombuffer(base64.b64decode(line[5]), dtype=np.float32).reshape(36, 8)
    np.testing.assert_array_equal(decoded, rows[0][2])
    for path in ("f.tsv", "f.hdf5"):
        with F.open_features(tmp_path / path) as store:
            assert (store.dim, store.num_views, len(store)) == (8, 36, 3)
            for scan, vp, a in rows:
                np.testing.assert_array_equal(store.get(scan, vp), a)
            got = F.gather(store, [("scanA", "vp2"), None])
            np.testing.assert_array_equal(got[0], rows[2][2])
            assert not got[1].any()
            with pytest.raises(KeyError):
                store.get("scanA", "nope")


def test_batch_view_features_follow_the_agents(tmp_path):
    from lingonav.datasets.formats.mp3d import scene_from_graph
    from lingonav.tasks.episode import VLNEpisode

    g = NavGraph(["vp0", "vp1", "vp2"], np.array([[0, 0, 1.5], [1, 0, 1.5], [2, 0, 1.5]]), [(0, 1), (1, 2)], symmetric=True)
    store = F.ArrayFeatures({(s, v): a for s, v, a in _rows()})
    batch = make_batch("vln", {"scanA": scene_from_graph(g, "scanA")}, 2)
    batch.load(0, VLNEpisode("e", "scanA", start_node="vp0", path=["vp0", "vp1", "vp2"], distance=2.0))
    obs = F.batch_view_features(batch, store)
    np.testing.assert_array_equal(obs[0], store.get("scanA", "vp0"))
    batch.step(batch.expert_actions(), mask=np.array([True, False]))
    np.testing.assert_array_equal(F.batch_view_features(batch, store)[0], store.get("scanA", "vp1"))


def test_feature_errors_name_file_row_and_field(tmp_path):
    rows = _rows()
    F.write_tsv(tmp_path / "ok.tsv", rows)
    F.write_tsv(tmp_path / "other.tsv", [("scanA", "vp9", np.zeros((36, 4), np.float32))])
    bad = tmp_path / "bad.tsv"
    bad.write_bytes((tmp_path / "ok.tsv").read_bytes() + (tmp_path / "other.tsv").read_bytes() + b"scanA\tvp1\t640\n")
    with pytest.raises(FormatError) as err:
        F.TsvFeatures(bad)
    assert (err.value.record, err.value.field) == (3, "features") and "wrong feature dimension" in str(err.value)
    with pytest.raises(FormatError, match="wrong feature dimension"):
        F.TsvFeatures(tmp_path / "ok.tsv", dim=2048)
    sk = Skipped()
    store = F.TsvFeatures(bad, skip_bad=True, skipped=sk)
    assert len(store) == 3 and sk.count == 2
    store.close()
    import h5py

    with h5py.File(tmp_path / "bad.h5", "w") as h5:
        h5["scanA_vp0"] = np.zeros((36, 8), np.float32)
        h5["scanA_vp1"] = np.zeros((36, 9), np.float32)
    with pytest.raises(FormatError) as err:
        F.Hdf5Features(tmp_path / "bad.h5")
    assert err.value.record == "scanA_vp1" and "wrong feature dimension" in str(err.value)


# --- REVERIE -------------------------------------------------------------------------------
OFFICIAL = {
    "distance": 11.65, "ix": 208, "scan": "qoiz87JEwZ2", "heading": 4.59, "path_id": 1357, "objId": 66,
    "id": "1357_66", "instructions": ["Go to the entryway and clean the coffee table", "Go to the foyer"],
    "path": ["a", "b", "c"], "instructions_l": ["Walk into the dining room"],
}


def test_reverie_episode_fields_v1_and_v2():
    (e,) = R.parse_reverie_episodes([OFFICIAL])
    assert (e.id, e.path_id, e.obj_id, e.scan) == ("1357_66", 1357, 66, "qoiz87JEwZ2")
    assert e.instr_ids == ["1357_66_0", "1357_66_1"] and e.extra == {"ix": 208, "instructions_l": ["Walk into the dining room"]}
    assert e.to_dict() == OFFICIAL
    v2 = {k: v for k, v in OFFICIAL.items() if k not in ("instructions", "path_id")}
    (e2,) = R.parse_reverie_episodes([{**v2, "instruction": "Go to the foyer", "objId": "66", "end_vps": ["c"]}])
    assert (e2.path_id, e2.obj_id, e2.instructions, e2.extra["end_vps"]) == (1357, 66, ["Go to the foyer"], ["c"])
    with pytest.raises(FormatError) as err:
        R.parse_reverie_episodes([OFFICIAL, {**OFFICIAL, "objId": None}], source="REVERIE_val.json")
    assert (err.value.record, err.value.field) == (1, "objId")


def test_bbox_files_and_reverie_scoring_by_hand(tmp_path):
    box = {"a3": {"827": {"name": "toilet", "visible_pos": [6, 7], "bbox2d": [[585, 382, 55, 98], [1, 2, 3, 4]]}}}
    (tmp_path / "scanX_a3.json").write_text(json.dumps(box))
    (tmp_path / "scanX_a2.json").write_text(json.dumps({"a2": {}}))
    objs = R.load_bboxes(tmp_path)
    assert objs.sees("scanX", "a3", 827) and not objs.sees("scanX", "a2", 827)
    assert objs.viewpoints_seeing("scanX", 827) == ["a3"] and objs.name_of("scanX", 827) == "toilet"
    (tmp_path / "scanX_a4.json").write_text(json.dumps({"a4": {"5": {"name": "x", "visible_pos": [40], "bbox2d": [[0, 0, 1, 1]]}}}))
    with pytest.raises(FormatError) as err:
        R.load_bboxes(tmp_path)
    assert err.value.field == "visible_pos" and "scanX_a4.json" in str(err.value)
    # Line graph a0 - a1 - a2 - a3, 1 m edges, a branch a1 - b (1 m). Episode: a0 -> a2, object seen from a3.
    pos = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [1, 1, 0]], float)
    g = NavGraph(["a0", "a1", "a2", "a3", "b"], pos, [(0, 1), (1, 2), (2, 3), (1, 4)], symmetric=True)
    ep = R.ReverieEpisode("7_827", 7, 827, "scanX", ["a0", "a1", "a2"], instructions=["x", "y"])
    res = [
        # a0 a1 b a1 a2 a3: length 5, shortest 2 -> success, SPL 2/5, right object.
        R.ReverieResult("7_827_0", [(v, 0.0, 0.0) for v in ["a0", "a1", "b", "a1", "a2", "a3"]], 827),
        # passes a3 and comes back to a2: fails, oracle success, wrong object.
        R.ReverieResult("7_827_1", [(v, 0.0, 0.0) for v in ["a0", "a1", "a2", "a3", "a2"]], 5),
    ]
    ev = R.evaluate_reverie([ep], res, {"scanX": g}, _objs(box))
    p0, p1 = ev.per_episode["7_827_0"], ev.per_episode["7_827_1"]
    assert (p0["success"], p0["spl"], p0["rgs"], p0["rgspl"], p0["length"]) == (1.0, pytest.approx(0.4), 1.0, pytest.approx(0.4), 5.0)
    assert (p1["success"], p1["oracle_success"], p1["spl"], p1["rgs"]) == (0.0, 1.0, 0.0, 0.0)
    assert ev.means["rgspl"] == pytest.approx(0.2)
    with pytest.raises(FormatError, match="no result"):
        R.evaluate_reverie([ep], res[:1], {"scanX": g}, _objs(box))


def _objs(box):
    return R.ReverieObjects({"scanX": R.parse_bbox_file(box)})


# --- check and the CLI ---------------------------------------------------------------------
def _cli(argv):
    parser = argparse.ArgumentParser(prog="lingonav")
    data_cli.add_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LingonavError as e:
        print(f"lingonav: error: {e}")
        return 1


def test_data_check_detects_every_kind(tmp_path, capsys):
    files = {
        "R2R_x.json": [{"scan": "s", "path_id": 1, "path": ["a"], "instructions": ["go"]}],
        "REVERIE_x.json": [OFFICIAL],
        "conn.json": [{"image_id": "a", "pose": [0] * 16, "included": True, "unobstructed": [False], "visible": [True], "height": 1.5}],
        "res.json": [{"instr_id": "1_0", "trajectory": [["a", 0, 0]]}],
        "rres.json": [{"instr_id": "1_2_0", "trajectory": [["a", 0, 0]], "predObjId": 3}],
        "s_a.json": {"a": {}},
    }
    for name, data in files.items():
        (tmp_path / name).write_text(json.dumps(data))
    F.write_tsv(tmp_path / "f.tsv", _rows())
    H.write_habitat_pointnav(H.habitat_from_pointnav([PointNavEpisode("e", "s")]), tmp_path / "h.json.gz")
    kinds = {n: detect_kind(tmp_path / n) for n in [*files, "f.tsv", "h.json.gz"]}
    assert kinds == {"R2R_x.json": "r2r", "REVERIE_x.json": "reverie", "conn.json": "connectivity", "res.json": "r2r_results",
                     "rres.json": "reverie_results", "s_a.json": "reverie_bboxes", "f.tsv": "features", "h.json.gz": "habitat_pointnav"}
    assert check_file(tmp_path / "f.tsv").summary["dim"] == 8
    assert _cli(["check", str(tmp_path / "REVERIE_x.json")]) == 0
    assert "target objects" in capsys.readouterr().out
    (tmp_path / "broken.json").write_text(json.dumps([OFFICIAL, {**OFFICIAL, "id": "9_1", "scan": 5}]))
    assert _cli(["check", str(tmp_path / "broken.json")]) == 1
    assert "record 1, field 'scan'" in capsys.readouterr().out
    assert _cli(["check", str(tmp_path / "broken.json"), "--skip-bad"]) == 0
    assert "skipped records" in capsys.readouterr().out


def test_data_export_cli(tmp_path, capsys):
    assert _cli(["export", "--houses", "1", "--episodes", "2", "--rooms", "4-5", "--features", "zeros", "--out", str(tmp_path)]) == 0
    assert "R2R_train.json" in capsys.readouterr().out
    assert detect_kind(tmp_path / "img_features" / "lingonav-views.tsv") == "features"
    assert _cli(["export", "--out", str(tmp_path)]) == 1


# --- fuzzing: a loader raises FormatError or succeeds ------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True, allow_infinity=True) | st.text("ab_0", max_size=4),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text("ab_0", max_size=3), inner, max_size=3),
    max_leaves=12,
)
VALID = {
    "r2r": {"scan": "s", "path_id": 1, "path": ["a", "b"], "instructions": ["go"], "heading": 0.5, "distance": 2.0},
    "reverie": OFFICIAL,
    "habitat": H.habitat_from_pointnav([PointNavEpisode("e", "s")])[0].to_dict(),
    "bbox": {"a": {"1": {"name": "t", "visible_pos": [1], "bbox2d": [[0, 0, 1, 1]]}}},
    "conn": {"image_id": "a", "pose": [0.0] * 16, "included": True, "unobstructed": [False], "visible": [True], "height": 1.0},
}
PARSERS = {
    "r2r": lambda recs: parse_r2r_episodes(recs),
    "reverie": lambda recs: R.parse_reverie_episodes(recs),
    "habitat": lambda recs: H.pointnav_from_habitat(H.parse_habitat_pointnav({"episodes": recs})),
    "bbox": lambda recs: [R.parse_bbox_file(r) for r in (recs if isinstance(recs, list) else [recs])],
    "conn": lambda recs: parse_connectivity(recs),
}


def _mutate(record, keys, values):
    out = json.loads(json.dumps(record))
    for k, v in zip(keys, values):
        target = out
        if isinstance(target, dict) and len(target) == 1 and isinstance(next(iter(target.values())), dict):
            target = next(iter(target.values()))  # one level into box files
        if v is None and k in target:
            del target[k]
        else:
            target[k] = v
    return out


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(PARSERS)), st.lists(st.sampled_from(
    ["scan", "path_id", "path", "instructions", "heading", "distance", "objId", "id", "instruction", "episode_id",
     "scene_id", "start_position", "start_rotation", "goals", "info", "1", "name", "visible_pos", "bbox2d", "image_id",
     "pose", "included", "unobstructed"]), max_size=3), st.lists(json_values, min_size=3, max_size=3), json_values)
def test_fuzzed_records_raise_format_error_or_parse(kind, keys, values, junk):
    for recs in ([_mutate(VALID[kind], keys, values)], junk, [junk], [VALID[kind], junk]):
        try:
            PARSERS[kind](recs)
        except FormatError:
            pass


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.text(string.ascii_letters + string.digits + "=+/\r -.", max_size=12), min_size=1, max_size=7), max_size=4))
def test_fuzzed_tsv_raises_format_error_or_reads(tmp_path_factory, rows):
    p = tmp_path_factory.mktemp("fz") / "f.tsv"
    p.write_text("\n".join("\t".join(r) for r in rows))
    try:
        with F.TsvFeatures(p, num_views=1) as store:
            F.validate_all(store)
    except FormatError:
        pass

"""Formats people have: VLN-CE (R2R-CE, RxR-CE), Habitat ObjectNav, RxR guides; detected, read, or refused by name.

Every fixture is built here in the real files' shape (field names and nesting from the
released files and their loaders: VLN-CE's VLNCEDatasetV1 / RxRVLNCEDatasetV1, habitat-lab's
ObjectNavDatasetV1, the RxR README's guide schema).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.datasets.formats import cli as data_cli
from lingonav.datasets.formats import habitat as H
from lingonav.datasets.formats.check import check_file, detect_kind
from lingonav.datasets.formats.duet import load_bboxes_json, parse_bboxes_json
from lingonav.datasets.formats.r2r import R2REpisode
from lingonav.datasets.formats.rxr import load_rxr_guide, parse_rxr_guide, vln_episodes_from_rxr
from lingonav.datasets.formats.vlnce import load_vlnce_episodes, parse_vlnce_episodes, pointnav_from_vlnce, vln_episodes_from_vlnce
from lingonav.errors import FormatError, LingonavError
from lingonav.tasks.episode import PointNavEpisode
from lingonav.world.navgraph import NavGraph

SCAN = "7y3sRwLe3Va"
Q_LEFT = [0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)]  # 90 degrees about +Y: facing west


def _gz(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path


def r2r_ce(n=2):
    eps = [{
        "episode_id": 1 + k, "trajectory_id": 4 + k, "scene_id": f"mp3d/{SCAN}/{SCAN}.glb",
        "start_position": [1.0, 0.17, -2.0], "start_rotation": Q_LEFT,
        "info": {"geodesic_distance": 9.89},
        "goals": [{"position": [4.0, 0.17, -6.0], "radius": 3.0}],
        "instruction": {"instruction_text": f"walk past the couch and stop {k}", "instruction_tokens": [5, 9, 2, 0, 0]},
        "reference_path": [[1.0, 0.17, -2.0], [2.5, 0.17, -4.0], [4.0, 0.17, -6.0]],
    } for k in range(n)]  # fmt: skip
    vocab = {"word_list": ["<PAD>", "<UNK>", "stop", "the", "and", "walk", "past", "couch", "1", "0"],
             "word2idx_dict": {}, "itos": [], "stoi": {}, "num_vocab": 10, "UNK_INDEX": 1, "PAD_INDEX": 0}
    return {"episodes": eps, "instruction_vocab": vocab}


def rxr_ce():
    ep = r2r_ce(1)["episodes"][0]
    ep["instruction"] = {"instruction_id": "26", "instruction_text": "Okay, now you are in a room", "language": "hi-IN",
                         "annotator_id": "19", "edit_distance": 0.11,
                         "timed_instruction": [{"word": "Okay,", "start_time": 0.4, "end_time": 1.0}]}
    return {"episodes": [ep]}


def _goal(oid, cat, x):
    return {"position": [x, 0.5, -1.0], "radius": None, "object_id": oid, "object_name": f"{cat}_{oid}", "object_category": cat,
            "room_id": None, "room_name": None,
            "view_points": [{"agent_state": {"position": [x, 0.17, -0.5], "rotation": [0, 0, 0, 1]}, "iou": 0.3}]}


CATS = {"chair": 0, "table": 1, "bed": 5}


def objectnav_content():
    eps = [{
        "episode_id": str(k), "scene_id": f"mp3d/{SCAN}/{SCAN}.glb", "start_position": [0.0, 0.17, 0.0],
        "start_rotation": [0, 0, 0, 1], "info": {"geodesic_distance": 3.5 + k, "euclidean_distance": 3.0, "closest_goal_object_id": 12},
        "goals": [], "start_room": None, "shortest_paths": [[1, 1, 2, 0]], "object_category": cat,
    } for k, cat in enumerate(["chair", "table"])]  # fmt: skip
    gbc = {f"{SCAN}.glb_chair": [_goal(12, "chair", 2.0), _goal(13, "chair", 3.0)], f"{SCAN}.glb_table": [_goal(20, "table", 4.0)]}
    return {"episodes": eps, "goals_by_category": gbc, "category_to_task_category_id": CATS, "category_to_mp3d_category_id": {"chair": 3, "table": 5, "bed": 11}}


def rxr_guide_records():
    return [
        {"path_id": 11, "split": "val_seen", "scan": "scanA", "heading": 3.105, "path": ["a", "b", "c"], "instruction_id": 26,
         "annotator_id": 19, "language": "en-IN", "instruction": "Okay, now you are in a room facing two bathtubs.",
         "timed_instruction": [{"start_time": 0.4, "word": "Okay,", "end_time": 1.0}, {"word": "now"}], "edit_distance": 0.111},
        {"path_id": 11, "split": "val_seen", "scan": "scanA", "heading": 3.105, "path": ["a", "b", "c"], "instruction_id": 27,
         "annotator_id": 20, "language": "te-IN", "instruction": "ముందుకు నడవండి", "timed_instruction": [], "edit_distance": 0.2},
    ]


def _jsonl_gz(path, records):
    path.write_bytes(gzip.compress("".join(json.dumps(r, ensure_ascii=False) + "\n" for r in records).encode()))
    return path


def _cli(argv):
    parser = argparse.ArgumentParser(prog="lingonav")
    data_cli.add_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LingonavError as e:
        print(f"lingonav: error: {e}")
        return 1


# --- VLN-CE ------------------------------------------------------------------------------------
def test_vlnce_is_detected_read_and_not_taken_for_pointnav(tmp_path, capsys):
    p = _gz(tmp_path / "R2R_VLNCE_v1-3_preprocessed" / "val_seen" / "val_seen.json.gz", r2r_ce())
    assert detect_kind(p) == "vlnce"
    data = load_vlnce_episodes(p)
    assert data.word_list[:3] == ["<PAD>", "<UNK>", "stop"] and len(data.episodes) == 2
    e = data.episodes[0]
    assert (e.episode_id, e.trajectory_id, e.scan) == ("1", 4, SCAN)
    assert e.instruction_text == "walk past the couch and stop 0" and e.instruction_tokens == [5, 9, 2, 0, 0]
    assert len(e.reference_path) == 3 and e.goals[0]["radius"] == 3.0 and e.geodesic_distance == 9.89
    # The old misreading: it used to load as PointNav and drop the instruction. Now refused, by name.
    with pytest.raises(FormatError, match="VLN-CE"):
        H.load_habitat_pointnav(p)
    s = check_file(p).summary
    assert s["episodes"] == 2 and s["trajectories"] == 2 and s["vocabulary"] == 10
    assert _cli(["check", str(p)]) == 0
    assert ": vlnce" in capsys.readouterr().out


def test_vlnce_into_lingonav_pointnav_and_graph_vln(tmp_path):
    data = parse_vlnce_episodes(r2r_ce())
    pn = pointnav_from_vlnce(data.episodes, split="val_seen")[0]
    # Habitat (X, Y, Z) -> lingonav (X, -Z): start (1, 2), goal (4, 6); 90 degrees about +Y faces west.
    assert pn.start_position == (1.0, 2.0) and pn.goal_position == (4.0, 6.0) and pn.scene_id == SCAN
    assert math.isclose(pn.start_heading, 1.5 * math.pi) and pn.euclidean_distance == pytest.approx(5.0)
    r2r = [R2REpisode(4, SCAN, ["a", "b", "c"], 0.5, 7.5, ["walk past the couch"]), R2REpisode(5, SCAN, ["c", "d"], 1.0, 2.0, ["x"])]
    vln = vln_episodes_from_vlnce(data.episodes, r2r, split="val_seen")
    assert [(v.episode_id, v.path, v.start_heading, v.distance) for v in vln] == [("1", ["a", "b", "c"], 0.5, 7.5), ("2", ["c", "d"], 1.0, 2.0)]
    assert vln[0].instruction == "walk past the couch and stop 0"
    with pytest.raises(FormatError, match="path_id 4") as err:
        vln_episodes_from_vlnce(data.episodes, r2r[1:])
    assert err.value.field == "trajectory_id" and err.value.record == "1"
    with pytest.raises(FormatError, match="scan"):
        vln_episodes_from_vlnce(data.episodes, [R2REpisode(4, "other", ["a"], 0.0, 0.0, []), r2r[1]])


def test_rxr_ce_keeps_language_and_bad_records_name_their_field(tmp_path):
    p = _gz(tmp_path / "val_unseen_guide.json.gz", rxr_ce())
    assert detect_kind(p) == "vlnce"
    data = load_vlnce_episodes(p)
    assert data.word_list is None and data.languages == {"hi-IN": 1}
    assert data.episodes[0].instruction_tokens is None and data.episodes[0].instruction["instruction_id"] == "26"
    bad = r2r_ce()
    bad["episodes"][1]["instruction"] = {"text": "no instruction_text"}
    with pytest.raises(FormatError) as err:
        parse_vlnce_episodes(bad, source="f.json.gz")
    assert err.value.record == 1 and err.value.field == "instruction.instruction_text"


# --- Habitat ObjectNav and PointNav content/ ------------------------------------------------------
def test_habitat_objectnav_split_with_content_is_read_with_goals_resolved(tmp_path, capsys):
    split = _gz(tmp_path / "objectnav" / "mp3d" / "v1" / "val" / "val.json.gz",
                {"episodes": [], "category_to_task_category_id": CATS, "category_to_mp3d_category_id": {"chair": 3, "table": 5, "bed": 11}})
    content = _gz(split.parent / "content" / f"{SCAN}.json.gz", objectnav_content())
    assert detect_kind(split) == "habitat_objectnav" and detect_kind(content) == "habitat_objectnav"
    data = H.load_habitat_objectnav(split)
    assert data.categories == ["bed", "chair", "table"] and data.category_to_scene_annotation_category_id["bed"] == 11
    chair, table = data.episodes
    assert chair.object_category == "chair" and [g["object_id"] for g in chair.goals] == [12, 13]
    assert table.goals_key == f"{SCAN}.glb_table" and table.goals[0]["view_points"][0]["iou"] == 0.3
    assert chair.geodesic_distance == 3.5 and chair.extra["info"]["closest_goal_object_id"] == 12 and chair.scan == SCAN
    # Formerly "expected a non-empty list of goals" from the PointNav reader; now it says what the file is.
    with pytest.raises(FormatError, match="ObjectNav"):
        H.load_habitat_pointnav(content)
    s = check_file(split).summary
    assert s["episodes"] == 2 and s["categories"] == 3 and s["goal objects"] == 3
    assert _cli(["check", str(content)]) == 0 and ": habitat_objectnav" in capsys.readouterr().out


def test_habitat_objectnav_inline_goals_and_missing_goal_key(tmp_path):
    data = objectnav_content()
    inline = {"episodes": [dict(data["episodes"][0], goals=data["goals_by_category"][f"{SCAN}.glb_chair"])]}
    del inline["episodes"][0]["object_category"]  # old files: the category comes from the first goal
    onav = H.parse_habitat_objectnav(inline)
    assert onav.episodes[0].object_category == "chair" and len(onav.episodes[0].goals) == 2
    del data["goals_by_category"][f"{SCAN}.glb_table"]
    with pytest.raises(FormatError, match="glb_table") as err:
        H.parse_habitat_objectnav(data, source="c.json.gz")
    assert err.value.record == 1 and err.value.field == "object_category"


def test_habitat_pointnav_reads_content_files_like_habitat_lab(tmp_path):
    eps = H.habitat_from_pointnav([PointNavEpisode(f"e{k}", "Adrian", start_position=(k, 0.0), goal_position=(3.0, 4.0)) for k in range(3)])
    split = _gz(tmp_path / "pointnav" / "gibson" / "v1" / "train" / "train.json.gz", {"episodes": []})
    H.write_habitat_pointnav(eps[:2], split.parent / "content" / "Adrian.json.gz")
    H.write_habitat_pointnav(eps[2:], split.parent / "content" / "Bolton.json.gz")
    assert detect_kind(split) == "habitat_pointnav"
    assert [e.episode_id for e in H.load_habitat_pointnav(split)] == ["e0", "e1", "e2"]


@pytest.mark.parametrize("first, what", [
    ({"question": {"question_text": "what color is the sofa?"}}, "EQA"),
    ({"goal_object_id": "12", "goal_image_id": 3}, "ImageNav"),
    ({"rigid_objs": [], "ao_states": {}, "targets": {}}, "rearrangement"),
])  # fmt: skip
def test_other_habitat_tasks_are_refused_by_name(tmp_path, first, what):
    ep = {"episode_id": "0", "scene_id": "a.glb", "start_position": [0, 0, 0], "start_rotation": [0, 0, 0, 1], "goals": [], **first}
    p = _gz(tmp_path / "x.json.gz", {"episodes": [ep]})
    with pytest.raises(FormatError, match=f"{what}.*not supported"):
        detect_kind(p)


# --- RxR ----------------------------------------------------------------------------------------
def test_rxr_guide_is_detected_and_read_into_vln_episodes(tmp_path, capsys):
    p = _jsonl_gz(tmp_path / "rxr_val_seen_guide.jsonl.gz", rxr_guide_records())
    assert detect_kind(p) == "rxr"
    eps = load_rxr_guide(p)
    assert [(e.instruction_id, e.path_id, e.language) for e in eps] == [(26, 11, "en-IN"), (27, 11, "te-IN")]
    assert eps[0].timed_instruction[0]["word"] == "Okay," and eps[0].edit_distance == 0.111 and eps[1].instruction == "ముందుకు నడవండి"
    assert [e.instruction_id for e in load_rxr_guide(p, languages={"te-IN"})] == [27]
    with pytest.raises(FormatError, match="unknown language"):
        load_rxr_guide(p, languages={"fr-FR"})
    g = NavGraph(["a", "b", "c"], np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0]], float), [(0, 1), (1, 2)], symmetric=True)
    vln = vln_episodes_from_rxr(eps, graphs={"scanA": g}, languages={"en-IN"})
    assert len(vln) == 1
    v = vln[0]
    assert (v.episode_id, v.scene_id, v.split, v.start_node, v.path) == ("26", "scanA", "val_seen", "a", ["a", "b", "c"])
    assert v.start_heading == 3.105 and v.distance == pytest.approx(7.0)
    # The data check: with graphs, a path viewpoint missing from the graph is named.
    conn = tmp_path / "conn"
    conn.mkdir()
    from lingonav.datasets.formats.mp3d import write_connectivity

    write_connectivity(g, conn / "scanA_connectivity.json")
    s = check_file(p, connectivity=conn).summary
    assert s["instructions"] == 2 and s["paths"] == 1 and s["languages"] == "en-IN: 1, te-IN: 1"
    recs = rxr_guide_records()
    recs[1]["path"] = ["a", "zz"]
    _jsonl_gz(p, recs)
    assert _cli(["check", str(p), "--connectivity", str(conn)]) == 1
    assert "record 1, field 'path[1]'" in capsys.readouterr().out


def test_rxr_bad_records_and_unsupported_rxr_files(tmp_path):
    recs = rxr_guide_records()
    recs[0]["heading"] = "north"
    with pytest.raises(FormatError) as err:
        parse_rxr_guide(recs, source="g.jsonl")
    assert err.value.record == 0 and err.value.field == "heading"
    follower = _jsonl_gz(tmp_path / "rxr_val_seen_follower.jsonl.gz", [
        {"demonstration_id": 26, "instruction_id": 26, "annotator_id": 43, "path": ["a", "b"],
         "metrics": {"ne": 0, "sr": 1.0, "spl": 0.95, "dtw": 1.5, "ndtw": 0.9, "sdtw": 0.9}}])  # fmt: skip
    with pytest.raises(FormatError, match="RxR follower.*not supported"):
        detect_kind(follower)
    pose = tmp_path / "000026_guide_pose_trace.npz"
    np.savez(pose, pano=np.array([["a"]]))
    with pytest.raises(FormatError, match="RxR pose trace.*not supported"):
        detect_kind(pose)
    gt = _gz(tmp_path / "val_seen_gt.json.gz", {"1": {"locations": [[0, 0, 0]], "forward_steps": 3, "actions": [1, 1, 0]}})
    with pytest.raises(FormatError, match="VLN-CE ground-truth.*not supported"):
        detect_kind(gt)
    # lingonav's own JSON Lines episodes are still lingonav's.
    lj = tmp_path / "eps.jsonl"
    lj.write_text(json.dumps({"task": "vln", "episode_id": "e", "scene_id": "s"}) + "\n")
    assert detect_kind(lj) == "lingonav_episodes"


# --- merged BBoxes.json -------------------------------------------------------------------------
def test_merged_bboxes_json_is_detected_and_read(tmp_path):
    box = {"name": "sofa", "visible_pos": [3, 4], "bbox2d": [[0, 0, 10, 10], [5, 5, 10, 10]]}
    data = {"scanA_vp1": {"7": box}, "scanA_vp2": {}, "scanB_vp9": {"7": dict(box, visible_pos=[], bbox2d=[])}}
    p = tmp_path / "BBoxes.json"
    p.write_text(json.dumps(data))
    assert detect_kind(p) == "reverie_bboxes"
    objs = load_bboxes_json(p)
    assert objs.scans == ["scanA", "scanB"] and objs.viewpoints_seeing("scanA", 7) == ["vp1"] and not objs.sees("scanB", "vp9", 7)
    assert check_file(p).summary == {"scans": 2, "viewpoints": 3, "objects": 2}
    with pytest.raises(FormatError, match="<scan>_<viewpoint>"):
        parse_bboxes_json({"novp": {}})


# --- fuzzing: a loader raises FormatError or succeeds ---------------------------------------------
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True, allow_infinity=True) | st.text("ab_0", max_size=4),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text("ab_0", max_size=3), inner, max_size=3),
    max_leaves=10,
)
VALID = {"vlnce": r2r_ce(1), "objectnav": objectnav_content(), "rxr": rxr_guide_records()[:1]}
PARSERS = {
    "vlnce": lambda d: pointnav_from_vlnce(parse_vlnce_episodes(d).episodes),
    "objectnav": lambda d: H.parse_habitat_objectnav(d),
    "rxr": lambda d: vln_episodes_from_rxr(parse_rxr_guide(d)),
}
KEYS = ["episode_id", "scene_id", "start_position", "start_rotation", "goals", "instruction", "reference_path", "info", "trajectory_id",
        "object_category", "instruction_id", "path_id", "scan", "path", "heading", "language", "timed_instruction", "edit_distance"]


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(sorted(PARSERS)), st.lists(st.sampled_from(KEYS), max_size=3), st.lists(json_values, min_size=3, max_size=3), json_values)
def test_fuzzed_records_raise_format_error_or_parse(kind, keys, values, junk):
    good = json.loads(json.dumps(VALID[kind]))
    rec = good[0] if isinstance(good, list) else good["episodes"][0]
    for k, v in zip(keys, values):
        if v is None:
            rec.pop(k, None)
        else:
            rec[k] = v
    for d in (good, junk, [junk], {"episodes": [junk]}):
        try:
            PARSERS[kind](d)
        except FormatError:
            pass


def test_empty_split_files_are_told_by_their_name(tmp_path):
    for name, kind in (("R2R_val_unseen.json", "r2r"), ("REVERIE_val_unseen.json", "reverie")):
        (tmp_path / name).write_text("[]\n")
        assert detect_kind(tmp_path / name) == kind and check_file(tmp_path / name).summary["paths"] == 0
    (tmp_path / "x.json").write_text("[]\n")
    with pytest.raises(FormatError, match="non-empty"):
        detect_kind(tmp_path / "x.json")

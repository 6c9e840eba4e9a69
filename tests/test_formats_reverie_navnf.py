"""NAV-NF on real data: MP3D house segmentations, REVERIE episodes and boxes on a real connectivity graph."""

from __future__ import annotations

import json
import math
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.cli import main as lingonav_main
from lingonav.datasets.formats import mp3d_regions as MR
from lingonav.datasets.formats.mp3d import load_connectivity
from lingonav.datasets.formats.reverie import ObjectBox, ReverieEpisode, ReverieObjects, load_bboxes, load_reverie_episodes
from lingonav.datasets.formats.reverie_navnf import (
    AnnotationVerifier,
    ReverieRewriter,
    build_reverie_navnf,
    estimate_object_position,
    navnf_pairs_from_reverie,
    object_category,
    scene_from_reverie,
    sight_heading,
    split_of_file,
)
from lingonav.datasets.formats.views import IMAGE_HEIGHT, IMAGE_WIDTH, VFOV_DEG
from lingonav.datasets.navnf import read_navnf_dataset
from lingonav.errors import FormatError, OptionError
from lingonav.language.rewriter import RewriteRequest
from lingonav.language.verifier import objects_seen_from_room
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.navnf import NavNFEpisode, NavNFTaskBatch
from lingonav.world.visibility import object_visibility
from shared_data import MP3D

SCAN = "17DRP5sb8fy"
CONN = MP3D / "connectivity"
PATHS = MP3D / "sample_room_paths.json"
pytestmark = pytest.mark.skipif(not (CONN / f"{SCAN}_connectivity.json").exists(), reason="shared Matterport3D test data not present")

#: Region code -> the objects placed in such a room (REVERIE box names, '#' for spaces) and a verb for each.
ROOM_OBJECTS = {
    "a": [("toilet", "clean"), ("sink", "clean"), ("bath#towel", "bring me"), ("mirror", "wipe")],
    "k": [("refrigerator", "open"), ("stove", "turn off"), ("kitchen#cabinet", "open"), ("fruit bowl", "bring me")],
    "b": [("bed", "make"), ("nightstand", "dust"), ("lamp", "turn off"), ("pillow", "fluff")],
    "l": [("couch", "sit on"), ("coffee#table", "wipe"), ("tv", "turn off"), ("potted plant", "water")],
    "h": [("picture", "straighten"), ("door", "close"), ("rug", "vacuum"), ("clock", "check")],
    "o": [("desk", "clean"), ("office#chair", "move"), ("bookshelf", "dust"), ("computer#monitor", "turn off")],
    "d": [("dining#table", "clear"), ("dining#chair", "pull out"), ("chandelier", "dust"), ("vase", "bring me")],
}
MPCAT = {"toilet": (18, "toilet"), "sink": (15, "sink"), "mirror": (21, "mirror"), "bed": (11, "bed"), "couch": (10, "sofa"),
         "picture": (6, "picture"), "door": (4, "door"), "desk": (5, "table")}  # fmt: skip
ROOM_NAME = {"a": "bathroom", "k": "kitchen", "b": "bedroom", "l": "living room", "h": "hallway", "o": "office", "d": "dining room"}


def box_toward(p: np.ndarray, q: tuple[float, float, float]) -> tuple[int, list[float]]:
    """The level view (12-23) from ``p`` that shows point ``q``, and a 40 x 60 box centred on it."""
    h = math.atan2(q[0] - p[0], q[1] - p[1]) % (2 * math.pi)
    k = round(h / math.radians(30)) % 12
    off = (h - k * math.radians(30) + math.pi) % (2 * math.pi) - math.pi
    f = (IMAGE_HEIGHT / 2) / math.tan(math.radians(VFOV_DEG) / 2)
    cx = IMAGE_WIDTH / 2 + f * math.tan(off)
    return 12 + k, [cx - 20, 200.0, 40.0, 60.0]


def write_inputs(root: Path) -> dict:
    """Write a .house file (MP3D layout), REVERIE boxes and episodes for the real graph of ``SCAN``.

    Regions: every viewpoint joins the region of the nearest (graph distance) endpoint of a
    real R2R path of the scan, whose region index ``sample_room_paths.json`` gives; endpoints
    in no region (-1) stay in none. Objects: four per region, each 0.9 m from a viewpoint of
    it, plus one at every path end; seen from the viewpoints of its region within 2.5 m.
    Half the objects have O / C lines (exact positions). Episodes: the real paths.
    """
    g = load_connectivity(CONN / f"{SCAN}_connectivity.json")
    paths = [p for p in json.loads(PATHS.read_text()).values() if p["scan"] == SCAN]
    ends = {p["path"][0]: p["start_region"] for p in paths} | {p["path"][-1]: p["goal_region"] for p in paths}
    seeds = {v: r for v, r in ends.items() if r >= 0}
    sidx = [g.index(v) for v in seeds]
    region = {vp: list(seeds.values())[int(np.argmin(g.distances[g.index(vp), sidx]))] for vp in g.node_ids}
    region.update({v: -1 for v, r in ends.items() if r < 0})
    regs = sorted(set(region.values()) - {-1})
    label = {r: "akblhod"[k % 7] for k, r in enumerate(regs)}
    nodes_of = {r: [v for v in g.node_ids if region[v] == r] for r in regs}
    objs: dict[int, dict] = {}

    def place(anchor: str, name: str, verb: str) -> int:
        oid = 100 + len(objs)
        p = g.positions[g.index(anchor)]
        ang = 0.7 + 1.9 * oid
        objs[oid] = {"name": name, "verb": verb, "region": region[anchor], "anchor": anchor,
                     "xyz": (p[0] + 0.9 * math.sin(ang), p[1] + 0.9 * math.cos(ang), p[2] - 1.0)}  # fmt: skip
        return oid

    for r in regs:
        for k, vp in enumerate(nodes_of[r][:4]):
            place(vp, *ROOM_OBJECTS[label[r]][k])
    for p in paths:
        end = p["path"][-1]
        if not any(o["anchor"] == end for o in objs.values()):
            if region[end] < 0:
                place(end, "potted plant", "water")
            else:
                place(end, *ROOM_OBJECTS[label[region[end]]][len(objs) % 4])
    boxes: dict[str, dict] = {}
    for oid, o in objs.items():
        q = o["xyz"]
        for vp in g.node_ids:
            p = g.positions[g.index(vp)]
            if vp == o["anchor"] or (region[vp] == o["region"] and math.hypot(q[0] - p[0], q[1] - p[1]) <= 2.5):
                ix, bb = box_toward(p, q)
                boxes.setdefault(vp, {})[str(oid)] = {"name": o["name"], "visible_pos": [ix], "bbox2d": [bb]}
    bdir = root / "BBoxes"
    bdir.mkdir(parents=True, exist_ok=True)
    for vp in g.node_ids:
        (bdir / f"{SCAN}_{vp}.json").write_text(json.dumps({vp: boxes.get(vp, {})}))
    exact = [oid for oid in objs if oid % 2 == 0]
    lines = ["ASCII 1.1", f"H {SCAN} - 0 {len(g)} 0 0 0 {len(exact)} {len(exact)} {len(regs)} 0 1  0 0 0 0 0  0 0 0 0 0 0  0 0 0 0 0"]
    for r in regs:
        pts = np.array([g.positions[g.index(v)] for v in nodes_of[r]])
        lo, hi, c = pts.min(0) - 0.5, pts.max(0) + 0.5, pts.mean(0)
        lines.append(f"R {r} 0 0 0 {label[r]}  {c[0]:.4f} {c[1]:.4f} {c[2]:.4f}  {lo[0]:.4f} {lo[1]:.4f} {lo[2] - 1.6:.4f} "
                     f"{hi[0]:.4f} {hi[1]:.4f} {hi[2] + 1:.4f}  2.5 0 0 0 0")  # fmt: skip
    lines.append("P 0 2 3 d  0 0 0 1 1 1  0 0 0 0")  # a portal line (skipped)
    for k, vp in enumerate(g.node_ids):
        p = g.positions[k]
        lines.append(f"P {vp} {k} {region[vp]} 0  {p[0]:.4f} {p[1]:.4f} {p[2]:.4f}  0 0 0 0 0")
    for k, oid in enumerate(exact):
        cat = MPCAT.get(objs[oid]["name"], (40, "misc"))
        lines.append(f"C {k} {k} {objs[oid]['name'].replace(' ', '#')} {cat[0]} {cat[1]} 0 0 0 0 0")
    for k, oid in enumerate(exact):
        q = objs[oid]["xyz"]
        lines.append(f"O {oid} {objs[oid]['region']} {k}  {q[0]:.4f} {q[1]:.4f} {q[2]:.4f}  1 0 0  0 1 0  0.3 0.2 0.4  0 0 0 0 0 0 0 0")
    house = root / "v1" / "scans" / SCAN / "house_segmentations" / f"{SCAN}.house"
    house.parent.mkdir(parents=True, exist_ok=True)
    house.write_text("\n".join(lines) + "\n")
    eps = []
    for p in paths:
        end = p["path"][-1]
        tgt = next(oid for oid, o in objs.items() if o["anchor"] == end)
        o = objs[tgt]
        room = ROOM_NAME.get(label.get(o["region"], ""), "room")
        name = o["name"].replace("#", " ")
        eps.append({"distance": p["distance"], "scan": SCAN, "heading": 0.5, "path_id": p["path_id"], "objId": tgt,
                    "id": f"{p['path_id']}_{tgt}", "path": p["path"],
                    "instructions": [f"Go to the {room} and {o['verb']} the {name}", f"Find the {name.split()[-1]} in the {room}."]})  # fmt: skip
    # Records NAV-NF cannot use: a viewpoint off the graph, a target the path end does not see,
    # an unknown target, and an instruction that names no object (on a path that makes pairs).
    first = paths[0]["path"]
    other = next(oid for oid, o in objs.items() if o["region"] >= 0 and str(oid) not in boxes.get(first[-1], {}))
    good = next((e for e in eps if e["path_id"] == 681), eps[0])
    eps += [
        {"scan": SCAN, "path_id": 9001, "objId": good["objId"], "id": "9001_x", "path": [first[0], "nowhere"], "instructions": ["Go."]},
        {"scan": SCAN, "path_id": 9002, "objId": other, "path": first, "instructions": ["Go to the end and look."]},
        {"scan": SCAN, "path_id": 9003, "objId": 424242, "path": first, "instructions": ["Find the unicorn."]},
        {"scan": SCAN, "path_id": 9004, "objId": good["objId"], "path": good["path"], "instructions": ["Walk there and look around."]},
    ]  # fmt: skip
    (root / "REVERIE_val_unseen.json").write_text(json.dumps(eps))
    return {"graph": g, "objects": objs, "region": region, "label": label, "house": house, "exact": set(exact)}


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    root = tmp_path_factory.mktemp("reverie_navnf")
    info = write_inputs(root)
    regions = MR.load_regions(root)
    boxes = load_bboxes(root / "BBoxes")
    episodes = load_reverie_episodes(root / "REVERIE_val_unseen.json")
    scene = scene_from_reverie(info["graph"], regions[SCAN], boxes)
    pairs, stats = navnf_pairs_from_reverie(scene, episodes, boxes, seed=3)
    return {**info, "root": root, "regions": regions, "boxes": boxes, "episodes": episodes, "scene": scene, "pairs": pairs, "stats": stats}


# --- the .house reader ------------------------------------------------------------------------
def test_house_file_gives_regions_panoramas_and_objects(real, tmp_path):
    h = real["regions"][SCAN]
    assert h.scan == SCAN and h.source == str(real["house"])
    assert set(h.regions) == set(real["label"])
    for r, code in real["label"].items():
        assert h.regions[r].label == code and h.regions[r].type == MR.room_type_of_label(code)
    assert h.viewpoint_region == real["region"]  # the portal line is skipped
    assert h.regions[min(h.regions)].bbox is not None and h.regions[min(h.regions)].height == 2.5
    assert set(h.objects) == real["exact"] and h.object_category(min(real["exact"])) in {"toilet", "misc"}
    assert MR.room_type_of_label("k") == "kitchen" and MR.room_type_of_label("B") == "bar" and MR.room_type_of_label("-") == "other room"
    # write_house -> parse_house keeps the rooms, the panoramas' regions and the objects.
    back = MR.load_house(MR.write_house(h, tmp_path / f"{SCAN}.house"))
    assert back.viewpoint_region == h.viewpoint_region and back.objects == h.objects
    assert {k: (r.label, r.level, r.bbox) for k, r in back.regions.items()} == {
        k: (r.label, r.level, tuple(round(v, 4) for v in r.bbox)) for k, r in h.regions.items()}  # fmt: skip
    assert MR.load_regions(real["house"]).keys() == {SCAN}


@pytest.mark.parametrize(
    ("text", "field", "record"),
    [
        ("R 0 0 0 0 q  0 0 0  0 0 0 1 1 1  2 0 0 0 0", "label", 1),
        ("R 0 0 0 0 kitchen  0 0 0  0 0 0 1 1 1  2 0 0 0 0", "label", 1),
        ("R 0 0 0 0 k  0 0 0  0 0 0", "xhi", 1),
        ("R x 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0", "region_index", 1),
        ("R 0 0 0 0 k  0 nan 0  0 0 0 1 1 1  2 0 0 0 0", "py", 1),
        ("R 0 0 0 0 k  0 0 0  0 0 0 -1 1 1  2 0 0 0 0", "xhi", 1),
        ("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\nR 0 0 0 0 b  0 0 0  0 0 0 1 1 1  2 0 0 0 0", "region_index", 2),
        ("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\nP vp1 0 4 0  0 0 0  0 0 0 0 0", "region_index", 2),
        ("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\nP vp1 0 0 0  0 0 0  0 0 0 0 0\nP vp1 1 0 0  0 0 0  0 0 0 0 0", "name", 3),
        ("P vp1 zero 0 0  0 0 0  0 0 0 0 0", "panorama_index", 1),
        ("P vp1 0 0", "px", 1),
        ("ASCII 1.1\nH s - 0 0 0 0 0 0 0 2 0 1\nR 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0", "#regions", 2),
        ("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\nO 0 3 0  0 0 0  1 0 0  0 1 0  1 1 1  0 0 0 0 0 0 0 0", "region_index", 2),
        ("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\nQ skipped\nRx what", "type", 3),
        ("", None, None),
    ],
)
def test_malformed_house_lines_raise_format_error_naming_line_and_field(text, field, record):
    with pytest.raises(FormatError) as err:
        MR.parse_house(text, source="x.house")
    assert (err.value.path, err.value.record, err.value.field) == ("x.house", record, field)


def test_region_json_alternative_groups_viewpoints_by_type(real, tmp_path):
    g = real["graph"]
    region = real["region"]
    labelled = {vp: real["label"][r] for vp, r in region.items() if r >= 0}
    kitchen_ids = [vp for vp, code in labelled.items() if code == "k"]
    data = {SCAN: {**{vp: (code if k % 2 else MR.room_type_of_label(code)) for k, (vp, code) in enumerate(labelled.items())},
                   kitchen_ids[0]: {"region": 40, "label": "k"}}}  # fmt: skip
    p = tmp_path / "regions.json"
    p.write_text(json.dumps(data))
    h = MR.load_regions(p)[SCAN]
    assert h.viewpoint_region == {kitchen_ids[0]: 40} and len(h.viewpoint_type) == len(labelled) - 1
    rooms, regions = MR.node_regions(g, h)
    # Viewpoints of one true region form one connected group of one type, hence one room.
    for r in real["label"]:
        members = [g.index(vp) for vp, rr in region.items() if rr == r and vp != kitchen_ids[0]]
        got = set(rooms[members].tolist())
        assert len(got) >= 1 and all(regions[x].type == MR.room_type_of_label(real["label"][r]) for x in got)
    assert rooms[g.index(kitchen_ids[0])] == 40
    assert all(rooms[g.index(vp)] == -1 for vp, r in region.items() if r < 0)
    scene = scene_from_reverie(g, h, real["boxes"], SCAN)
    assert {r.type for r in scene.rooms} == {MR.room_type_of_label(c) for c in real["label"].values()}


@pytest.mark.parametrize(
    ("data", "record", "field"),
    [
        ({SCAN: {"v": "attic"}}, f"{SCAN}/v", "label"),
        ({SCAN: {"v": 3}}, f"{SCAN}/v", "label"),
        ({SCAN: {"v": {"region": "x", "label": "k"}}}, f"{SCAN}/v", "region"),
        ({SCAN: {"v": {"region": 2}}}, f"{SCAN}/v", "label"),
        ({SCAN: {"v": {"region": 2, "label": "k"}, "w": {"region": 2, "label": "b"}}}, f"{SCAN}/w", "label"),
        ({SCAN: ["v"]}, SCAN, None),
        ([], None, None),
    ],
)
def test_malformed_region_json_raises_format_error(data, record, field):
    with pytest.raises(FormatError) as err:
        MR.parse_region_json(data, source="r.json")
    assert (err.value.path, err.value.record, err.value.field) == ("r.json", record, field)


def test_missing_house_files_are_reported(tmp_path):
    with pytest.raises(FormatError, match="no \\*.house files"):
        MR.load_regions(tmp_path)
    (tmp_path / "a.house").write_text("R 0 0 0 0 k  0 0 0  0 0 0 1 1 1  2 0 0 0 0\n")
    with pytest.raises(FormatError, match="no .house file for scan 'b'"):
        MR.load_regions(tmp_path, ["a", "b"])
    with pytest.raises(FormatError, match="file not found"):
        MR.load_house(tmp_path / "c.house")


_TOKENS = ["0", "1", "-1", "2", "3", "17", "0.5", "-2.25", "nan", "inf", "1e309", "k", "b", "Z", "-", "q", "kitchen", "vp1", "vp2",
           "misc", "toilet", "#", "ASCII", "H", "R", "P", "x"]  # fmt: skip
_VALID = [
    "ASCII 1.1",
    "H s - 0 2 0 0 0 1 1 2 0 1",
    "R 0 0 0 0 k  0 0 0  -1 -1 -1 1 1 1  2 0 0 0 0",
    "R 1 0 0 0 b  2 0 0  1 -1 -1 3 1 1  2 0 0 0 0",
    "P vp1 0 0 0  0 0 0  0 0 0 0 0",
    "P vp2 1 1 0  2 0 0  0 0 0 0 0",
    "C 0 5 bath#towel 20 towel 0 0 0 0 0",
    "O 0 1 0  2 0 0.5  1 0 0  0 1 0  0.3 0.2 0.4  0 0 0 0 0 0 0 0",
]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(["H", "R", "P", "C", "O", "L", "E", "ASCII", "Y", "R", "P"]),
                       st.lists(st.one_of(st.sampled_from(_TOKENS), st.text(string.printable, max_size=6)), max_size=24)),
             max_size=6),
    st.lists(st.tuples(st.integers(0, len(_VALID) - 1), st.integers(0, 30), st.sampled_from(_TOKENS)), max_size=3),
)  # fmt: skip
def test_fuzzed_house_files_raise_format_error_or_parse(lines, edits):
    random_text = "\n".join(" ".join([kind, *tok]) for kind, tok in lines)
    valid = [line.split() for line in _VALID]
    for row, col, tok in edits:
        if col < len(valid[row]):
            valid[row][col] = tok
        else:
            del valid[row][-1:]
    for text in (random_text, "\n".join(" ".join(t) for t in valid), "\n".join(_VALID) + "\n" + random_text):
        try:
            h = MR.parse_house(text, source="f.house")
        except FormatError as e:
            assert e.path == "f.house"
            continue
        assert all(r == -1 or r in h.regions for r in h.viewpoint_region.values())
        assert all(reg.type in MR.ROOM_TYPE_INDEX for reg in h.regions.values())


# --- the scene --------------------------------------------------------------------------------
def test_scene_rooms_objects_and_visibility_come_from_the_files(real):
    scene, g, boxes = real["scene"], real["graph"], real["boxes"]
    ng = scene.navgraph
    assert ng is not g and ng.node_ids == g.node_ids and np.all(g.node_rooms == -1)
    assert [int(ng.node_rooms[ng.index(vp)]) for vp in ng.node_ids] == [real["region"][vp] for vp in ng.node_ids]
    assert sorted(r.id for r in scene.rooms) == sorted(real["label"])
    assert {o.id for o in scene.objects} == set(real["objects"])
    visible, dist = object_visibility(scene)
    for k, o in enumerate(scene.objects):
        seen = [boxes.sees(SCAN, vp, o.id) for vp in ng.node_ids]
        assert visible[:, k].tolist() == seen
        truth = real["objects"][o.id]
        assert o.name == truth["name"].replace("#", " ")
        if o.id in real["exact"]:
            assert o.position == pytest.approx(truth["xyz"], abs=1e-3) and o.size == pytest.approx((0.6, 0.4, 0.8))
            assert o.room == truth["region"]
        else:
            # Approximate: on the sight rays; exact where two or more viewpoints see it.
            seen_from = np.flatnonzero(seen)
            err = math.hypot(o.position[0] - truth["xyz"][0], o.position[1] - truth["xyz"][1])
            assert err < (0.05 if len(seen_from) >= 2 else 0.7)
            assert dist[seen_from, k].min() <= 3.0
            assert o.room == truth["region"] or truth["region"] < 0
    cats = {o.name: o.category for o in scene.objects}
    assert cats["toilet"] == "toilet" and cats.get("couch", "sofa") == "sofa" and cats.get("bath towel", "towel") == "towel"
    assert scene.meta["object_positions"] == {"house": len(real["exact"]), "estimated": len(real["objects"]) - len(real["exact"])}
    # A smaller radius cuts the annotation by the (approximate) distance; the cache keeps both.
    near, _ = object_visibility(scene, 1.0)
    assert not (near & ~visible).any() and near.sum() < visible.sum()


def test_object_category_maps_raw_names_to_mpcat40():
    assert object_category("toilet") == "toilet"
    assert object_category("bath#towel") == "towel"
    assert object_category("Couch") == "sofa"
    assert object_category("fridge") == "appliances"
    assert object_category("kitchen_cabinet") == "cabinet"
    assert object_category("door frame") == "door"
    assert object_category("chairs") == "chair"
    assert object_category("picture of a dog") == "picture"
    assert object_category("wall lamp") == "lighting"
    assert object_category("flux capacitor") == "misc" and object_category("") == "misc"


def test_sight_rays_meet_at_the_object():
    q = (1.0, 2.0, 0.0)
    pts = np.array([[0.0, 0.0, 1.5], [2.5, 0.5, 1.5], [-0.5, 3.5, 1.5]])
    heads = [sight_heading(*box_toward(p, q)) for p in pts]
    assert estimate_object_position(pts, heads) == pytest.approx(q[:2], abs=1e-6)
    # One ray: 1.5 m along it.
    x, y = estimate_object_position(pts[:1], heads[:1])
    assert math.hypot(x, y) == pytest.approx(1.5) and math.atan2(x, y) == pytest.approx(heads[0])
    # Parallel rays do not meet: the mean of the points 1.5 m along them.
    x, y = estimate_object_position(np.array([[0.0, 0.0], [1.0, 0.0]]), [0.0, 0.0])
    assert (x, y) == pytest.approx((0.5, 1.5))


# --- pairs ------------------------------------------------------------------------------------
def test_pairs_build_with_feasible_goals_seeing_and_infeasible_objects_absent(real):
    scene, pairs, st_, boxes = real["scene"], real["pairs"], real["stats"], real["boxes"]
    b = st_.build
    assert b.pairs >= 8 and len(pairs) == 2 * b.pairs
    assert st_.path_not_in_graph == 1 and st_.target_not_seen == 1 and st_.end_not_seeing_target == 1
    assert st_.goal_room_unknown == 2  # path 1154 ends in no region (both instructions)
    assert b.rewrite_failed == 1  # "Walk there and look around." names no object
    dropped = (st_.path_not_in_graph + st_.target_not_seen + st_.end_not_seeing_target + st_.goal_room_unknown
               + b.goal_outside_room + b.low_coverage + b.trivial_explore + b.rewrite_failed)  # fmt: skip
    assert st_.instructions == b.pairs + dropped
    assert b.sampled == st_.instructions - st_.path_not_in_graph - st_.target_not_seen - st_.end_not_seeing_target - st_.goal_room_unknown
    g = scene.navgraph
    by_id = {o.id: o for o in scene.objects}
    for f, i in zip(pairs[::2], pairs[1::2]):
        assert f.feasible and not i.feasible and f.pair_id == i.pair_id and f.episode_id == f"{f.pair_id}_f"
        assert f.split == "val_unseen" and f.scene_id == SCAN
        # Feasible: every goal viewpoint's box file lists the target; the path ends at one.
        assert f.goal_nodes and f.path[-1] in f.goal_nodes
        assert all(boxes.sees(SCAN, vp, f.target_object) for vp in f.goal_nodes)
        assert set(f.goal_nodes) == {vp for vp in g.node_ids if boxes.sees(SCAN, vp, f.target_object)}
        assert int(g.node_rooms[g.index(f.path[-1])]) == f.target_room
        assert f.object_name == by_id[f.target_object].name and f.target_room_type == scene.room(f.target_room).type
        # Infeasible: the new object is neither in the room nor visible from it, by name or by class.
        around = [scene.objects[k] for k in objects_seen_from_room(scene, i.target_room)]
        assert i.object_name not in {o.name for o in around}
        assert object_category(i.object_name) not in {o.category for o in around}
        assert i.instruction != f.instruction and i.goal_nodes == [] and i.target_object == -1
        assert i.path[: len(i.reach_path)] == i.reach_path and i.explore_length > 0 and i.explore_coverage >= 0.85
        assert i.room_nodes == [vp for vp in g.node_ids if int(g.node_rooms[g.index(vp)]) == i.target_room]
    # The rewrite keeps the route words and replaces the target mention.
    first = pairs[1]
    assert first.instruction.startswith("Go to the ") or first.instruction.startswith("Find the ")


def test_expert_reaches_and_answers_on_navnf_batch(real):
    pairs = real["pairs"]
    scenes = {SCAN: real["scene"]}
    batch = NavNFTaskBatch(scenes, len(pairs))
    for s, ep in enumerate(pairs):
        batch.load(s, ep)
    for _ in range(60):
        if batch.done.all():
            break
        batch.step(batch.expert_actions())
    assert batch.done.all() and batch.success.all()
    for s, ep in enumerate(pairs):
        rec = batch.result(s)
        assert rec["answer"] == ("stop" if ep.feasible else "not_found")
        assert rec["metrics"]["reach_success"] == 1.0 and rec["metrics"]["correct"] == 1.0
        if not ep.feasible:
            assert rec["metrics"]["coverage"] == pytest.approx(ep.explore_coverage)
    # Answering NOT_FOUND on a feasible episode is wrong.
    batch.load(0, pairs[0])
    batch.step(np.array([GraphSim.NOT_FOUND] + [GraphSim.STOP] * (len(pairs) - 1)), mask=np.arange(len(pairs)) == 0)
    assert not batch.success[0]


def test_pairs_are_deterministic_and_max_pairs_caps(real):
    again, _ = navnf_pairs_from_reverie(real["scene"], real["episodes"], real["boxes"], seed=3)
    assert [e.to_dict() for e in again] == [e.to_dict() for e in real["pairs"]]
    few, st_ = navnf_pairs_from_reverie(real["scene"], real["episodes"], real["boxes"], seed=3, max_pairs=2)
    assert len(few) == 4 and st_.build.pairs == 2


def test_reverie_rewriter_replaces_the_named_target():
    rw = ReverieRewriter({"Go to the bedroom and touch the wooden sculpture by the bed.": "sculpture",
                          "Go upstairs and clean the big white bath towel": "bath#towel"})  # fmt: skip
    out = rw.rewrite(RewriteRequest("Go to the bedroom and touch the wooden sculpture by the bed.", "bedroom", ("bed",), seed=1))
    assert out.instruction.startswith("Go to the bedroom and touch the ") and out.instruction.endswith(" by the bed.")
    assert "sculpture" not in out.instruction and out.old_phrase == "wooden sculpture" and out.verb == ""
    out = rw.rewrite(RewriteRequest("Go upstairs and clean the big white bath towel", "bathroom", ("toilet",), seed=2))
    assert "towel" not in out.instruction and out.verb and out.instruction.startswith("Go upstairs and ")
    assert object_category(out.new_object) not in {"towel", "toilet"}
    # No known target: the generic "<verb> the <object>" rewrite.
    out = rw.rewrite(RewriteRequest("Walk to the kitchen and open the refrigerator", "kitchen", ("stove",), seed=0))
    assert "refrigerator" not in out.instruction and out.new_object not in ("stove", "refrigerator", "oven", "microwave")


def test_annotation_verifier_uses_names_and_classes(real):
    scene = real["scene"]
    ver = AnnotationVerifier()
    room = next(r.id for r in scene.rooms if any(o.name == "toilet" for o in scene.objects if o.room == r.id))
    assert ver.check(scene, room, "toilet").present
    assert ver.check(scene, room, "bathroom sink").present  # a "sink" is there: by name (whole-word containment)
    assert AnnotationVerifier(category_rule=False).check(scene, room, "bathroom sink").present
    assert ver.check(scene, room, "hand towel").present  # a "bath towel" is there: same class, another name
    assert not AnnotationVerifier(category_rule=False).check(scene, room, "hand towel").present
    assert not ver.check(scene, room, "treadmill").present


def test_build_for_splits_and_missing_scans(real):
    eps = real["episodes"]
    graphs = {SCAN: real["graph"]}
    splits, scenes, st_ = build_reverie_navnf({"val_unseen": eps}, graphs, real["regions"], real["boxes"], seed=1)
    assert set(splits) == {"train", "val_seen", "val_unseen"} and scenes.keys() == {SCAN} and splits["val_unseen"]
    stranger = ReverieEpisode("5_1", 5, 1, "nosuchscan", ["a", "b"], instructions=["x", "y"])
    with pytest.raises(FormatError, match="nosuchscan") as err:
        build_reverie_navnf({"train": [stranger]}, graphs, real["regions"], real["boxes"])
    assert err.value.field == "scan"
    _, scenes, st_ = build_reverie_navnf({"train": [stranger, *eps]}, graphs, real["regions"], real["boxes"], skip_missing=True)
    assert st_.scans_skipped == 1 and st_.instructions == 2 + real["stats"].instructions
    with pytest.raises(OptionError):
        build_reverie_navnf({"test": eps}, graphs, real["regions"], real["boxes"])
    assert split_of_file("REVERIE_val_unseen.json") == "val_unseen" and split_of_file("REVERIE_train_enc.json") == "train"
    assert split_of_file("REVERIE_test.json") is None


def test_cli_writes_a_navnf_dataset_that_reads_back_and_runs(real, tmp_path, capsys):
    root = real["root"]
    out = tmp_path / "navnf_real"
    rc = lingonav_main([
        "data", "reverie-navnf", "--episodes", str(root / "REVERIE_val_unseen.json"), "--bboxes", str(root / "BBoxes"),
        "--regions", str(root / "v1"), "--connectivity", str(CONN), "--out", str(out), "--seed", "3", "--json",
    ])  # fmt: skip
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["counts"]["val_unseen"] >= 16 and summary["stats"]["goal_room_unknown"] == 2
    splits, scenes = read_navnf_dataset(out)
    eps = splits["val_unseen"]
    want, _, _ = build_reverie_navnf({"val_unseen": real["episodes"]}, {SCAN: real["graph"]}, real["regions"], real["boxes"], seed=3)
    assert [e.to_dict() for e in eps] == [e.to_dict() for e in want["val_unseen"]]
    assert all(isinstance(e, NavNFEpisode) for e in eps) and splits["train"] == []
    loaded = scenes[SCAN]
    np.testing.assert_array_equal(object_visibility(loaded)[0], object_visibility(real["scene"])[0])
    batch = NavNFTaskBatch(scenes, len(eps))
    for s, ep in enumerate(eps):
        batch.load(s, ep)
    while not batch.done.all():
        batch.step(batch.expert_actions())
    assert batch.success.all()
    # Errors name the option or the file.
    assert lingonav_main(["data", "reverie-navnf", "--episodes", str(root / "REVERIE_val_unseen.json"), "--split", "test",
                          "--bboxes", str(root / "BBoxes"), "--regions", str(root), "--connectivity", str(CONN),
                          "--out", str(tmp_path / "x")]) == 2  # fmt: skip
    bad = tmp_path / "bad.house"
    bad.write_text("R 0 0 0 0 q  0 0 0  0 0 0 1 1 1  2 0 0 0 0\n")
    assert lingonav_main(["data", "reverie-navnf", "--episodes", str(root / "REVERIE_val_unseen.json"),
                          "--bboxes", str(root / "BBoxes"), "--regions", str(bad), "--connectivity", str(CONN),
                          "--out", str(tmp_path / "y")]) == 2  # fmt: skip
    assert "bad.house, record 1, field 'label'" in capsys.readouterr().err


def test_reverie_objects_with_no_view_are_left_out(real):
    g = real["graph"]
    vp = g.node_ids[0]
    objs = ReverieObjects({SCAN: {vp: {7: ObjectBox("ghost", [], []), 8: ObjectBox("chair", [13], [[300, 200, 40, 60]])}}})
    scene = scene_from_reverie(g, real["regions"][SCAN], objs)
    assert [o.id for o in scene.objects] == [8] and scene.objects[0].category == "chair"
    assert object_visibility(scene)[0][:, 0].tolist() == [v == vp for v in g.node_ids]


def test_data_check_summarises_house_files(real, tmp_path, capsys):
    from lingonav.datasets.formats.check import check_file, detect_kind

    house = MR.write_house(real["regions"][SCAN], tmp_path / "scans" / SCAN / "house_segmentations" / f"{SCAN}.house")
    assert detect_kind(house) == "mp3d_regions" and detect_kind(tmp_path / "scans") == "mp3d_regions"
    h = real["regions"][SCAN]
    s = check_file(tmp_path / "scans", connectivity=CONN).summary
    assert s["scans"] == 1 and s["regions"] == len(h.regions) and s["objects"] == len(h.objects)
    assert s["viewpoints with a region"] == sum(1 for r in h.viewpoint_region.values() if r >= 0)
    g = load_connectivity(CONN / f"{SCAN}_connectivity.json")
    assert s["graph viewpoints in no region"] == sum(1 for vp in g.node_ids if h.region_of(vp) < 0)
    assert s["panoramas not in the graph"] == sum(1 for vp in h.viewpoint_region if vp not in g)
    assert lingonav_main(["data", "check", str(house)]) == 0 and "regions" in capsys.readouterr().out
    house.write_text(house.read_text().replace("\nR ", "\nR x", 1))
    assert lingonav_main(["data", "check", str(house)]) == 2
    assert f"{SCAN}.house, record 3, field 'region_index'" in capsys.readouterr().err

"""Real Matterport3D graphs and R2R-style paths: R2R / REVERIE episodes run on GraphTaskBatch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lingonav.tasks.registry import make_batch

from lingonav.datasets.formats.check import Skipped, check_paths_in_graphs
from lingonav.datasets.formats.mp3d import load_connectivity_dir, scene_from_graph
from lingonav.datasets.formats.r2r import parse_r2r_episodes, vln_episodes_from_r2r
from lingonav.datasets.formats.reverie import (
    ObjectBox,
    ReverieEpisode,
    ReverieObjects,
    ReverieResult,
    evaluate_reverie,
    objectnav_episodes_from_reverie,
)
from lingonav.errors import FormatError
from lingonav.tasks.vln import GraphTaskConfig
from shared_data import MP3D

DATA = MP3D
PATHS = DATA / "sample_room_paths.json"
pytestmark = pytest.mark.skipif(not PATHS.exists(), reason="shared Matterport3D test data not present")


@pytest.fixture(scope="module")
def real():
    records = list(json.loads(PATHS.read_text()).values())
    for r in records:
        r["instructions"] = [f"walk from region {r['start_region']} to region {r['goal_region']}"]
    episodes = parse_r2r_episodes(records, source=str(PATHS))
    graphs = load_connectivity_dir(DATA / "connectivity", sorted({e.scan for e in episodes}))
    return episodes, graphs


def run_expert(task: str, episodes, scenes, slots: int = 64):
    batch = make_batch(task, scenes, slots, config=GraphTaskConfig(max_steps=40))
    results = []
    for start in range(0, len(episodes), slots):
        chunk = episodes[start : start + slots]
        for s, ep in enumerate(chunk):
            batch.load(s, ep)
        live = np.zeros(slots, dtype=bool)
        live[: len(chunk)] = True
        while not batch.done[live].all():
            batch.step(batch.expert_actions(), mask=live)
        results += [batch.result(s) for s in range(len(chunk))]
    return results


def test_every_sample_path_is_on_its_graph_and_has_its_length(real):
    episodes, graphs = real
    assert len(episodes) == 1963
    assert check_paths_in_graphs(episodes, graphs, source=str(PATHS)) == episodes
    lengths = np.array([graphs[e.scan].path_length(e.path) for e in episodes])
    np.testing.assert_allclose(lengths, [e.distance for e in episodes], rtol=1e-6, atol=1e-6)


def test_expert_scores_sr_1_on_r2r_paths_over_real_graphs(real):
    r2r_eps, graphs = real
    vln = vln_episodes_from_r2r(r2r_eps, split="val_unseen")
    assert all(e.scene_id == r.scan for e, r in zip(vln, r2r_eps))
    scenes = {scan: scene_from_graph(g, scan) for scan, g in graphs.items()}
    results = run_expert("vln", vln, scenes)
    sr = np.mean([r["metrics"]["success"] for r in results])
    spl = np.mean([r["metrics"]["spl"] for r in results])
    assert sr == 1.0
    # Shortest-path expert on shortest reference paths: SPL is 1 up to float rounding.
    assert spl == pytest.approx(1.0, abs=1e-9)


def test_reverie_episodes_on_real_graphs_expert_and_official_metrics(real):
    r2r_eps, graphs = real
    eps = r2r_eps[:150]
    # A target object seen from each path's last viewpoint and its graph neighbours.
    objects = ReverieObjects()
    rev = []
    for k, e in enumerate(eps):
        g = graphs[e.scan]
        obj = 1000 + k
        for vp in [e.path[-1], *g.neighbors(e.path[-1])]:
            objects.boxes.setdefault(e.scan, {}).setdefault(vp, {})[obj] = ObjectBox("coffee#table", [12], [[0, 0, 10, 10]])
        rev.append(ReverieEpisode(f"{e.path_id}_{obj}", e.path_id, obj, e.scan, e.path, e.heading, e.distance, ["find it"]))
    on = objectnav_episodes_from_reverie(rev, objects, split="val_unseen")
    assert on[0].object_name == "coffee table" and on[0].episode_id == rev[0].instr_ids[0]
    scenes = {scan: scene_from_graph(graphs[scan], scan) for scan in {e.scan for e in eps}}
    results = run_expert("objectnav", on, scenes)
    assert np.mean([r["metrics"]["success"] for r in results]) == 1.0
    # The expert stops at the nearest goal viewpoint: REVERIE success 1, SPL >= 1 (never
    # longer than the reference), RGS = 1 with the right object and 0 with a wrong one.
    res = [ReverieResult(ep.episode_id, [(v, 0.0, 0.0) for v in r["trajectory"]], ep.target_object if k % 2 else -1)
           for k, (ep, r) in enumerate(zip(on, results))]
    ev = evaluate_reverie(rev, res, graphs, objects)
    assert ev.means["success"] == 1.0 and ev.means["oracle_success"] == 1.0
    assert ev.means["spl"] == pytest.approx(1.0)
    assert ev.means["rgs"] == pytest.approx(np.mean([k % 2 for k in range(len(rev))]))
    for iid, p in ev.per_episode.items():
        assert p["rgspl"] == pytest.approx(p["rgs"] * p["spl"])


def test_viewpoint_not_in_graph_is_reported_with_record_and_field(real):
    episodes, graphs = real
    bad = list(episodes[:5])
    broken = parse_r2r_episodes([{**bad[3].to_dict(), "path": [*bad[3].path[:2], "nowhere", *bad[3].path[2:]]}])[0]
    bad[3] = broken
    with pytest.raises(FormatError) as err:
        check_paths_in_graphs(bad, graphs, source="x.json")
    assert err.value.record == 3 and err.value.field == "path[2]" and "nowhere" in str(err.value)
    skipped = Skipped()
    kept = check_paths_in_graphs(bad, graphs, source="x.json", skip_bad=True, skipped=skipped)
    assert len(kept) == 4 and skipped.count == 1 and skipped.by_field() == {"path[2]": 1}

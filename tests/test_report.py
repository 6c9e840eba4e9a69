"""`lingonav report`: run loading and alignment, the page's numbers, episode details, serving, errors."""

from __future__ import annotations

import base64
import io
import json
import re
import shutil
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from lingonav.cli import main
from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
from lingonav.errors import FormatError, OptionError
from lingonav.evaluation.evaluate_cli import run_evaluation
from lingonav.report import FrameOptions, Report, ReportOptions, align_runs, build_report, load_run, outcome


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A small dataset and runs on it: RoomNav with mixed outcomes (the expert finished the first
    episodes, the random agent resumed the log for the rest), RoomNav random, VLN random and expert."""
    root = tmp_path_factory.mktemp("report")
    data = root / "data"
    generate_dataset(DatasetSpec(tasks=("roomnav", "vln"), houses=3, episodes=4, seed=1, rooms=(4, 6)), data)
    out = {"data": data}
    mixed = root / "roomnav_mixed"
    expert3 = root / "roomnav_expert3"
    run_evaluation(str(data), "roomnav", "expert", "train", str(expert3), limit=3, quiet=True)
    # `lingonav evaluate` refuses to resume another agent's run directory; the runner API resumes any log.
    from lingonav.agents.baselines import make_agent
    from lingonav.datasets.generate import Dataset
    from lingonav.evaluation.runner import evaluate, write_outputs

    mixed.mkdir()
    (mixed / "trajectories.jsonl").write_bytes((expert3 / "trajectories.jsonl").read_bytes())
    ds = Dataset(data)
    eps = ds.episodes("roomnav", "train")
    res = evaluate(make_agent("random"), "roomnav", eps, ds.scenes_for(eps), log_path=mixed / "trajectories.jsonl")
    write_outputs(res, mixed, {"data": str(data), "task": "roomnav", "agent": "random", "split": "train",
                               "episodes": len(eps), "seed": 0, "resumed_from": res.skipped})
    out["mixed"] = mixed
    for task, agent in (("roomnav", "random"), ("vln", "random"), ("vln", "expert")):
        d = root / f"{task}_{agent}"
        run_evaluation(str(data), task, agent, "train", str(d), quiet=True)
        out[f"{task}_{agent}"] = d
    return out


def _records(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "trajectories.jsonl").read_text().splitlines() if line.strip()]


def _page_data(html_path: Path) -> dict:
    m = re.search(r'<script id="ln-data" type="application/json">(.*?)</script>', html_path.read_text(), re.S)
    assert m is not None
    return json.loads(m.group(1))


def _detail(assets: Path, k: int, kind: str = "episodes") -> dict:
    text = (assets / kind / f"{k}.js").read_text()
    m = re.fullmatch(r"LN\.on(?:Detail|Scene)\((.*)\);\n", text, re.S)
    assert m is not None
    return json.loads(m.group(1))


def _image(data_url: str):
    from PIL import Image

    head, b64 = data_url.split(",", 1)
    return head, Image.open(io.BytesIO(base64.b64decode(b64)))


def test_mixed_fixture_has_both_outcomes(runs):
    succ = [r["metrics"]["success"] for r in _records(runs["mixed"])]
    assert 0 < sum(succ) < len(succ)


def test_single_run_page_shows_the_runs_numbers(runs, tmp_path):
    out = tmp_path / "rep.html"
    rep = build_report([runs["mixed"]], out, ReportOptions(details=4, frames=FrameOptions(max_frames=5)))
    page = out.read_text()
    summary = json.loads((runs["mixed"] / "metrics.json").read_text())["summary"]
    cells = dict(re.findall(r'<td data-metric="(\w+)" data-mean="([^"]+)"', page.split('id="difficulty-table"')[0]))
    assert set(cells) == set(summary)
    for name, s in summary.items():
        assert float(cells[name]) == pytest.approx(s["mean"], rel=1e-5, abs=1e-9)
    assert 'id="difficulty-table"' in page and 'id="plot-success-length"' in page and 'id="plot-histograms"' in page
    # Nothing is fetched from the internet.
    assert not re.search(r'(?:src|href)\s*=\s*["\']?(?:https?:)?//', page)
    data = _page_data(out)
    recs = _records(runs["mixed"])
    rows = data["index"]["rows"]
    assert [r["id"] for r in rows] == [r["episode_id"] for r in recs]  # one run keeps its log order
    assert [r["r"][0][0] for r in rows] == ["S" if r["metrics"]["success"] else "F" for r in recs]
    assert [r["x"] for r in rows] == [1] * 4 + [0] * (len(recs) - 4)
    assert sorted(p.name for p in rep.assets.joinpath("episodes").iterdir()) == [f"{k}.js" for k in range(4)]
    assert data["assets"] == "rep_assets" and rep.assets == tmp_path / "rep_assets"


def test_grid_episode_detail(runs, tmp_path):
    out = tmp_path / "rep.html"
    rep = build_report([runs["mixed"]], out, ReportOptions(details=2, frames=FrameOptions(max_frames=5, width=40, height=30)))
    rec = _records(runs["mixed"])[0]
    det = _detail(rep.assets, 0)
    ep = {e.episode_id: e for e in Dataset(runs["data"]).episodes("roomnav", "train")}[rec["episode_id"]]
    assert det["episode_id"] == rec["episode_id"] and det["instruction"] == ep.instruction
    traj = det["runs"][0]["trajectory"]
    assert np.allclose(traj, [p[:2] for p in rec["trajectory"]], atol=1e-3)
    assert det["runs"][0]["metrics"]["spl"] == pytest.approx(rec["metrics"]["spl"], abs=1e-4)
    # The reference is the geodesic route from the start into a room of the target type.
    scene = Dataset(runs["data"]).scene(ep.scene_id)
    assert np.allclose(det["reference"][0], ep.start_position, atol=scene.resolution)
    end_room = scene.room_ids[tuple(int(v) for v in scene.world_to_cell(*det["reference"][-1]))]
    assert scene.rooms[[r.id for r in scene.rooms].index(int(end_room))].type == ep.target_room_type
    frames = det["runs"][0]["frames"]
    n = len(rec["trajectory"])
    assert len(frames) == min(5, n) and frames[0]["pose"] == 0 and frames[-1]["pose"] == n - 1
    names = {0: "STOP", 1: "FORWARD", 2: "TURN_LEFT", 3: "TURN_RIGHT", 4: "LOOK_UP", 5: "LOOK_DOWN"}
    for f in frames:
        assert f["action"] == (names[rec["actions"][f["pose"]]] if f["pose"] < len(rec["actions"]) else "end")
        head, img = _image(f["image"])
        assert head == "data:image/jpeg;base64" and img.size == (40, 30)
    scene_js = _detail(rep.assets, 0, "scenes")
    head, img = _image(scene_js["image"])
    assert img.size == (scene.shape[1], scene.shape[0]) and scene_js["extent"] == pytest.approx(list(scene.extent), abs=1e-3)


def test_graph_episode_detail_has_panoramas_and_reference_path(runs, tmp_path):
    rep = build_report([runs["vln_random"]], tmp_path / "v.html", ReportOptions(details=1, frames=FrameOptions(max_frames=3, width=20, height=16)))
    rec = _records(runs["vln_random"])[0]
    det = _detail(rep.assets, 0)
    ds = Dataset(runs["data"])
    ep = {e.episode_id: e for e in ds.episodes("vln", "train")}[rec["episode_id"]]
    g = ds.scene(ep.scene_id).navgraph
    assert np.allclose(det["reference"], [g.positions[g.index(n), :2] for n in ep.path], atol=1e-3)
    assert np.allclose(det["goal"], g.positions[g.index(ep.path[-1]), :2], atol=1e-3)
    assert np.allclose(det["runs"][0]["trajectory"], [g.positions[g.index(n), :2] for n in rec["trajectory"]], atol=1e-3)
    frames = det["runs"][0]["frames"]
    assert len(frames) == min(3, len(rec["trajectory"]))
    assert all(_image(f["image"])[1].size == (4 * 20, 16) for f in frames)  # four views side by side
    assert frames[0]["viewpoint"] == rec["trajectory"][0]
    last = frames[-1]
    if last["pose"] == len(rec["trajectory"]) - 1:
        assert last["action"] in ("STOP", "NOT_FOUND", "end (step limit)")
    assert "graph" in _detail(rep.assets, 0, "scenes")


def test_compare_orders_by_disagreement_and_pairs_differences(runs, tmp_path):
    out = tmp_path / "cmp.html"
    rep = build_report([runs["vln_random"], runs["vln_expert"]], out, ReportOptions(details=0))
    a = {r["episode_id"]: r for r in _records(runs["vln_random"])}
    b = {r["episode_id"]: r for r in _records(runs["vln_expert"])}
    ids = rep.alignment.episode_ids
    assert sorted(ids) == sorted(a)
    key = [(abs(a[e]["metrics"]["success"] - b[e]["metrics"]["success"]), abs(a[e]["metrics"]["spl"] - b[e]["metrics"]["spl"])) for e in ids]
    assert key == sorted(key, reverse=True)
    paired = rep.paired_differences()
    diff = np.array([b[e]["metrics"]["success"] - a[e]["metrics"]["success"] for e in ids])
    assert paired["success"][0]["mean"] == pytest.approx(diff.mean())
    assert paired["success"][0]["lo"] <= diff.mean() <= paired["success"][0]["hi"]
    page = out.read_text()
    assert 'id="paired-table"' in page and "episodes where the runs differ most first" in page
    rows = _page_data(out)["index"]["rows"]
    assert [len(r["r"]) for r in rows] == [2] * len(ids) and all(r["x"] == 0 for r in rows)


def test_compare_keeps_shared_episodes_and_recomputes_summaries(runs, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(runs["roomnav_random"], partial)
    lines = (partial / "trajectories.jsonl").read_text().splitlines(keepends=True)
    (partial / "trajectories.jsonl").write_text("".join(lines[1:]))
    al = align_runs([load_run(runs["mixed"]), load_run(partial)])
    assert len(al.episode_ids) == len(lines) - 1 and al.missing == [1, 0]
    rep = Report([runs["mixed"], partial], ReportOptions(details=0))
    sums = rep.summaries()
    assert all(s["success"]["n"] == len(lines) - 1 for s in sums)
    kept = [r for r in _records(runs["mixed"]) if r["episode_id"] in set(al.episode_ids)]
    assert sums[0]["success"]["mean"] == pytest.approx(np.mean([r["metrics"]["success"] for r in kept]))


def test_outcome_classes():
    rec = {"metrics": {"success": 0.0}, "trajectory": ["a", "b"], "actions": [0, -2]}
    assert outcome(rec) == "not_found"
    assert outcome({"metrics": {"success": 0.0}, "trajectory": [[0, 0, 0]], "actions": [2, 0]}) == "failure"  # TURN_LEFT is not NOT_FOUND
    assert outcome({"metrics": {"success": 1.0}, "trajectory": ["a"], "actions": [-1]}) == "success"
    assert outcome({"metrics": {"success": 0.0, "not_found": 1}, "trajectory": []}) == "not_found"


def test_report_is_deterministic(runs, tmp_path):
    opts = ReportOptions(details=2, frames=FrameOptions(max_frames=3))
    a, b = tmp_path / "a.html", tmp_path / "b.html"
    build_report([runs["mixed"]], a, opts)
    build_report([runs["mixed"]], b, opts)
    assert a.read_text().replace("a_assets", "X_assets") == b.read_text().replace("b_assets", "X_assets")
    assert (tmp_path / "a_assets/episodes/1.js").read_bytes() == (tmp_path / "b_assets/episodes/1.js").read_bytes()


def test_serve_renders_details_on_demand(runs, tmp_path):
    from lingonav.report.serve import make_server

    out = tmp_path / "s.html"
    rep = build_report([runs["mixed"]], out, ReportOptions(details=1, frames=FrameOptions(max_frames=2)))
    server = make_server(rep, out, port=0)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        base = f"http://127.0.0.1:{server.server_address[1]}"
        assert "ln-data" in urllib.request.urlopen(f"{base}/s.html", timeout=10).read().decode()
        assert not (rep.assets / "episodes" / "3.js").exists()
        body = urllib.request.urlopen(f"{base}/s_assets/episodes/3.js", timeout=30).read().decode()
        assert body.startswith("LN.onDetail(") and (rep.assets / "episodes" / "3.js").exists()
        assert json.loads(body[len("LN.onDetail("):-3])["episode_id"] == _records(runs["mixed"])[3]["episode_id"]
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"{base}/s_assets/episodes/{rep.n_episodes}.js", timeout=10)
        assert e.value.code == 404
    finally:
        server.shutdown()
        server.server_close()


def test_rebuild_clears_old_details_and_refuses_foreign_folders(runs, tmp_path):
    out = tmp_path / "r.html"
    build_report([runs["mixed"]], out, ReportOptions(details=3, frames=FrameOptions(max_frames=0)))
    build_report([runs["mixed"]], out, ReportOptions(details=1, frames=FrameOptions(max_frames=0)))
    assert [p.name for p in (tmp_path / "r_assets/episodes").iterdir()] == ["0.js"]
    assert _detail(tmp_path / "r_assets", 0)["runs"][0]["frames"] == []
    (tmp_path / "x_assets").mkdir()
    with pytest.raises(OptionError, match="--out"):
        build_report([runs["mixed"]], tmp_path / "x.html")


def test_errors_name_the_file_or_option(runs, tmp_path):
    with pytest.raises(OptionError, match="RUN_DIR"):
        load_run(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FormatError, match="metrics.json"):
        load_run(tmp_path / "empty")
    bad = tmp_path / "bad"
    shutil.copytree(runs["mixed"], bad, ignore=shutil.ignore_patterns("report*"))
    (bad / "trajectories.jsonl").write_text('{"episode_id": "x", "scene_id": "s", "metrics": {}}\n')
    with pytest.raises(FormatError, match=r"record 0.*'trajectory'"):
        load_run(bad)
    with pytest.raises(OptionError, match="different tasks"):
        Report([runs["mixed"], runs["vln_random"]])
    moved = tmp_path / "moved"
    shutil.copytree(runs["mixed"], moved, ignore=shutil.ignore_patterns("report*"))
    meta = json.loads((moved / "metrics.json").read_text())
    meta["meta"]["data"] = str(tmp_path / "gone")
    (moved / "metrics.json").write_text(json.dumps(meta))
    with pytest.raises(OptionError, match="--data"):
        Report([moved])
    assert Report([moved], ReportOptions(data=str(runs["data"]), details=0)).n_episodes == len(_records(moved))
    with pytest.raises(OptionError, match="--out"):
        build_report([runs["mixed"]], tmp_path / "report.txt")


def test_cli_writes_the_report(runs, tmp_path, capsys):
    out = tmp_path / "cli.html"
    assert main(["report", str(runs["vln_random"]), str(runs["vln_expert"]), "--out", str(out), "--details", "2", "--frames", "2"]) == 0
    assert out.exists() and len(list((tmp_path / "cli_assets/episodes").iterdir())) == 2
    assert "wrote" in capsys.readouterr().out
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "RUN_DIR" in capsys.readouterr().err

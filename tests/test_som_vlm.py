"""The Set-of-Mark VLM baseline (issue 17 item 5): the candidate-view sensor, the marks drawn on
the views, the images sent in the OpenAI ``image_url`` format to a local fake vision server, the
answer parser and its counted safe action, record / replay with image-keyed requests, and the
bench's ``--vlm-*`` options.

The server is ``http.server`` in a thread on 127.0.0.1 (a free port); nothing else is contacted.
"""

from __future__ import annotations

import argparse
import base64
import io
import json

import numpy as np
import pytest

pytest.importorskip("openai")
pytest.importorskip("torch")
from PIL import Image

from lingonav.agents.navnf_agents import LLMNavNFAgent, slot_view
from lingonav.agents.som_vlm import (
    OBJECT_COLOURS,
    VIEWPOINT_COLOURS,
    SetOfMarkVLMAgent,
    build_marks,
    marked_views,
    parse_mark,
    png_data_url,
    wants_candidate_views,
    with_candidate_views,
)
from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf
from lingonav.errors import OptionError
from lingonav.language.chatlog import ChatLog, ReplayMiss, image_digest, request_key
from lingonav.language.rewriter import LLMConfig, SchemaError
from lingonav.sim.render import RenderConfig, Renderer
from lingonav.tasks.loop import describe_agent
from lingonav.tasks.navnf import NavNFTaskBatch
from lingonav.tasks.navnf_sensors import (
    CANDIDATE_VIEW_KEYS,
    OBSERVATION_KEYS,
    CandidateViewConfig,
    NavNFSensorConfig,
    RoomRecognizer,
    RoomRecognizerConfig,
)
from lingonav.training.navnf_trainer import rollout

from fake_chat_server import FakeChatServer

def _parts(body: dict) -> list[dict]:
    return body["messages"][-1]["content"]


def _text(body: dict) -> str:
    return _parts(body)[0]["text"]


def _images(body: dict) -> list[Image.Image]:
    out = []
    for p in _parts(body):
        if p["type"] == "image_url":
            url = p["image_url"]["url"]
            assert url.startswith("data:image/png;base64,")
            out.append(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"))
    return out


def _legend(body: dict) -> dict[int, str]:
    text = _text(body).split("Marks:\n", 1)[1]
    out = {}
    for line in text.splitlines():
        head, _, rest = line.strip().partition(": ")
        if head.isdigit():
            out[int(head)] = rest
    return out


def _step(body: dict) -> int:
    return int(_text(body).split("Step ", 1)[1].split(" ", 1)[0])


@pytest.fixture(scope="module")
def world():
    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=1, val_seen_pairs=0, seed=1))
    train = [scenes[s] for s in sorted({e.scene_id for e in splits["train"]})]
    sensors = NavNFSensorConfig(recognizer=RoomRecognizer.train(train, RoomRecognizerConfig(epochs=2)))
    eps = [e for v in splits.values() for e in v]
    return eps, scenes, sensors


def _records(recs):
    return [(r["episode_id"], r["answer"], r["metrics"]["steps"], round(r["metrics"]["path_length"], 9)) for r in recs]


# --- the parser -----------------------------------------------------------------------------
def test_parse_mark_reads_numbers_and_not_found_and_refuses_garbage():
    for text, want in (("3", 3), ("mark 3", 3), ("Mark #3.", 3), ("**3**", 3), (" `2` ", 2), ('{"mark": 4}', 4),
                       ('{"answer": "NOT_FOUND"}', 0), ("NOT_FOUND", 0), ("not found", 0), ("Not_Found.", 0),
                       ("The sink is behind the door.\nAnswer: 1", 1), ("I searched everything.\nNOT_FOUND", 0),
                       ("Mark number 2", 2)):  # fmt: skip
        assert parse_mark(text, 4) == want, text
    for garbage in ("I think 3 or maybe 5", "the kitchen", "", "mark three", "3 and 4", '{"mark": true}'):
        with pytest.raises(SchemaError):
            parse_mark(garbage, 4)
    for bad in ("9", "0", "mark 5", '{"mark": 7}'):
        with pytest.raises(ValueError, match="not one of 1..4"):
            parse_mark(bad, 4)


# --- the candidate-view sensor --------------------------------------------------------------
def test_candidate_views_are_rendered_only_when_asked_and_show_the_detections(world):
    eps, scenes, sensors = world
    ep = eps[0]
    plain = NavNFTaskBatch(scenes, 1, sensors=sensors)
    plain.load(0, ep)
    assert set(plain.observe()) == set(OBSERVATION_KEYS)  # the other agents do not pay for renders
    cv = CandidateViewConfig(width=96, height=72)
    b = NavNFTaskBatch(scenes, 1, sensors=with_candidate_views(sensors, cv))
    b.load(0, ep)
    obs = b.observe()
    assert set(obs) == set(OBSERVATION_KEYS) | set(CANDIDATE_VIEW_KEYS)
    k = obs["candidate_node"].shape[1]
    assert obs["candidate_rgb"].shape == (1, k, 72, 96, 3) and obs["detection_box"].shape[2:] == (k, 4)
    cols = np.flatnonzero(obs["candidate_mask"][0])
    scene = scenes[ep.scene_id]
    sim = b.sim(ep.scene_id)
    here = int(sim.nodes[0])
    # each view faces its candidate: the same pixels as a render toward the candidate's position
    g = scene.navgraph
    d = g.positions[obs["candidate_node"][0, cols], :2] - g.positions[here, :2]
    heading = float(sim.headings[0]) + obs["candidate_heading"][0, cols].astype(float)
    bearing = np.arctan2(d[:, 0], d[:, 1])
    assert np.allclose(np.mod(heading - bearing + np.pi, 2 * np.pi) - np.pi, 0.0, atol=1e-6)
    ref = Renderer(scene, RenderConfig(width=96, height=72, hfov_deg=90.0, camera_height=1.5, outputs=("rgb", "semantic_object")))
    out = ref.render(np.repeat(g.positions[here : here + 1, :2], len(cols), 0), heading)
    assert np.array_equal(out["rgb"], obs["candidate_rgb"][0, cols])
    # a candidate's own floor point lies on its view's centre column
    for j in cols:
        assert abs(obs["candidate_point"][0, j, j, 0] - 48.0) < 1e-3
    # boxes are the extents of the instances the agents' detector reported, in every view that shows them
    det = b.sensors.detections(scene, here, ep.episode_id, 0)
    assert len(det) > 0
    boxed = 0
    for i, o in enumerate(det.true_object[: obs["detection_box"].shape[1]]):
        oid = scene.objects[int(o)].id
        for v, j in enumerate(cols):
            ys, xs = np.nonzero(out["semantic_object"][v] == oid)
            want = (xs.min(), ys.min(), xs.max(), ys.max()) if len(ys) else (-1, -1, -1, -1)
            assert tuple(obs["detection_box"][0, i, j]) == want
            boxed += int(len(ys) > 0)
    assert boxed > 0
    assert (obs["detection_box"][0, len(det) :] == -1).all()  # rows past the detections stay -1


def _synthetic_obs() -> dict[str, np.ndarray]:
    """One slot, two candidates (ahead and 30 degrees right), one detection boxed in view 0."""
    k, d, h, w = 2, 3, 72, 96
    o = {
        "active": np.array([True]), "instruction": np.array(["Go into the kitchen and open the oven."], dtype=object),
        "viewpoint": np.array([0]), "candidate_node": np.array([[1, 2]]), "candidate_heading": np.array([[0.0, 0.5]], np.float32),
        "candidate_distance": np.array([[2.5, 3.0]], np.float32), "candidate_mask": np.array([[True, True]]),
        "candidate_free": np.zeros((1, k), np.float32), "candidate_room_type": np.zeros((1, k), np.int64),
        "candidate_room_probs": np.zeros((1, k, 3), np.float32), "room_type": np.array([0]), "room_probs": np.zeros((1, 3)),
        "detection_name": np.array([["oven", "stove", ""]], dtype=object), "detection_score": np.array([[0.9, 0.8, 0]], np.float32),
        "detection_depth": np.array([[2.0, 3.0, 0]], np.float32), "detection_heading": np.array([[0.1, 3.0, 0]], np.float32),
        "detection_mask": np.array([[True, True, False]]),
        "candidate_rgb": np.full((1, k, h, w, 3), 128, np.uint8),
        "candidate_point": np.full((1, k, k, 2), np.nan, np.float32),
        "detection_box": np.full((1, d, k, 4), -1, np.int16),
    }  # fmt: skip
    o["candidate_point"][0, 0, 0] = (48.0, 60.0)
    o["candidate_point"][0, 0, 1] = (80.0, 55.0)
    o["candidate_point"][0, 1, 1] = (48.0, 58.0)
    o["detection_box"][0, 0, 0] = (10, 10, 40, 40)  # the oven, in view 0 only; the stove is boxed nowhere
    return o


def test_marks_are_numbered_and_drawn_where_they_belong():
    obs = _synthetic_obs()
    view = slot_view(obs, 0)
    marks = build_marks(obs, 0, view, {2})
    assert [(m.number, m.kind) for m in marks] == [(1, "viewpoint"), (2, "viewpoint"), (3, "object")]
    assert "visited" in marks[1].text and "detector label 'oven'" in marks[2].text  # the stove has no box: no mark
    views = marked_views(obs, 0, marks)
    assert [m.number for m, _ in views] == [1, 2]
    a = np.asarray(views[0][1])
    b = np.asarray(views[1][1])
    assert a.shape == (72, 96, 3)
    yellow, blue = np.array(VIEWPOINT_COLOURS[0]), np.array(OBJECT_COLOURS[0])
    # view 0: both viewpoint labels near their points, the oven's box outline and its label
    assert (a[50:70, 38:58] == yellow).all(axis=-1).any() and (a[45:65, 70:90] == yellow).all(axis=-1).any()
    assert (a[40, 20:30] == blue).all() and (a[20:30, 40] == blue).all()
    assert (a[10:31, 10:40] == np.array(OBJECT_COLOURS[1])).all(axis=-1).any()  # white digits on the blue label
    # view 1: only candidate 2's label; nothing blue (the oven is not in it)
    assert (b == yellow).all(axis=-1).any() and not (b == blue).all(axis=-1).any()
    assert not (b[:, :40] == yellow).all(axis=-1).any()
    # the same observations draw the same pixels (stable replay keys)
    again = marked_views(obs, 0, build_marks(obs, 0, view, {2}))
    assert image_digest(png_data_url(again[0][1]))[1] == image_digest(png_data_url(views[0][1]))[1]


# --- the agent against a fake vision server -------------------------------------------------
def test_som_agent_sends_marked_images_and_acts_on_the_chosen_mark(world):
    eps, scenes, sensors = world
    ep = eps[0]

    def reply(body, n):
        if n == 0:
            return "mark 1"
        if n == 1:
            objects = [m for m, t in _legend(body).items() if t.startswith("object box")]
            return str(objects[0]) if objects else "NOT_FOUND"
        return "NOT_FOUND"

    srv = FakeChatServer(reply)
    try:
        agent = SetOfMarkVLMAgent(vlm_config=srv.config(retries=0, timeout=5.0, model="fake-vlm"))
        assert agent.llm == "fake-vlm" and describe_agent(agent)["privileged"] is False and wants_candidate_views(agent)
        cv = CandidateViewConfig(width=112, height=84)
        b = NavNFTaskBatch(scenes, 1, sensors=with_candidate_views(sensors, cv))
        b.load(0, ep)
        agent.reset(np.ones(1, dtype=bool), [ep.episode_id])
        obs = b.observe()
        first_view = slot_view(obs, 0)
        b.step(agent.act(obs))
        # mark 1 = the first listed candidate: the agent moved there
        assert int(b.sim(ep.scene_id).nodes[0]) == first_view.candidates[0].node
        obs2 = b.observe()
        a2 = agent.act(obs2)
        body = srv.requests[0]
        assert body["model"] == "fake-vlm" and "NOT_FOUND" in body["messages"][0]["content"]
        parts = _parts(body)
        assert parts[0]["type"] == "text" and f"Instruction: {ep.instruction}" in parts[0]["text"]
        imgs = _images(body)
        legend = _legend(body)
        n_vp = sum(t.startswith("viewpoint") for t in legend.values())
        assert n_vp == len(first_view.candidates) == len(imgs) and all(im.size == (112, 84) for im in imgs)
        assert sum(p["type"] == "image_url" for p in parts) == len(imgs)
        for im in imgs:  # every view carries at least one viewpoint label
            assert (np.asarray(im) == np.array(VIEWPOINT_COLOURS[0])).all(axis=-1).any()
        # object marks name the agents' detector's outputs (the detector sensor), nothing else
        names = {str(x) for x in obs["detection_name"][0][obs["detection_mask"][0]]}
        labels = {t.split("'")[1] for t in legend.values() if t.startswith("object box")}
        assert labels <= names
        # step 2: the history holds step 1, and an object mark is a STOP (found)
        assert "step 1: chose mark 1 (viewpoint" in _text(srv.requests[1]) and "moved there" in _text(srv.requests[1])
        objects2 = [m for m, t in _legend(srv.requests[1]).items() if t.startswith("object box")]
        assert objects2 and a2[0] == -1  # GraphSim.STOP: found
        assert agent.fallbacks == 0 and agent.llm_planner.stats.answered == 2
    finally:
        srv.close()
    with pytest.raises(OptionError, match="candidate views"):  # run without the sensor it asks for
        SetOfMarkVLMAgent(vlm_config=LLMConfig(base_url="http://127.0.0.1:9/v1", model="m")).act(
            {k: v for k, v in obs2.items() if k not in CANDIDATE_VIEW_KEYS})


def test_som_agent_survives_garbage_with_counted_safe_actions(world):
    eps, scenes, sensors = world
    srv = FakeChatServer(lambda body, n: "The picture shows a hallway, I would go left probably.")
    try:
        agent = SetOfMarkVLMAgent(vlm_config=srv.config(retries=1, timeout=5.0, model="fake-vlm"))
        recs = rollout(agent, eps[:2], scenes, sensors=with_candidate_views(sensors, CandidateViewConfig(width=64, height=48)))
        steps = sum(r["metrics"]["steps"] for r in recs)
        c = agent.chat.counters
        assert agent.fallbacks == steps == agent.llm_planner.stats.steps and agent.llm_planner.stats.answered == 0
        assert c.requests == 2 * steps and c.schema_errors == 2 * steps and c.unparsable_answers == 2 * steps and c.failed == steps
        # the safe action is the rule planner's: the same walks as the offline LLM-only agent
        assert _records(recs) == _records(rollout(LLMNavNFAgent(), eps[:2], scenes, sensors=sensors))
        later = [r for r in srv.requests if _step(r) >= 2]
        assert later and all("no valid answer; safe action" in _text(r) for r in later)
    finally:
        srv.close()
    srv = FakeChatServer(lambda body, n: "I'm sorry, I can't help with that.")
    try:
        nf = SetOfMarkVLMAgent(vlm_config=srv.config(retries=0, timeout=5.0, model="fake-vlm"), fallback="not_found")
        recs = rollout(nf, eps[:1], scenes, sensors=with_candidate_views(sensors, CandidateViewConfig(width=64, height=48)))
        assert [r["answer"] for r in recs] == ["not_found"] and nf.fallbacks == 1 and nf.chat.counters.refusals == 1
    finally:
        srv.close()


def test_som_record_then_replay_offline_is_identical_and_keyed_by_pixels(world, tmp_path, monkeypatch):
    for k in ("LINGONAV_LLM_BASE_URL", "OPENAI_BASE_URL", "LINGONAV_LLM_MODEL", "LINGONAV_LLM_API_KEY", "OPENAI_API_KEY"):
        monkeypatch.delenv(k, raising=False)
    eps, scenes, sensors = world
    cv_sensors = with_candidate_views(sensors, CandidateViewConfig(width=64, height=48))

    def reply(body, n):
        if n % 5 == 3:
            return "hmm"
        if n % 7 == 4:
            return 500, "overloaded"
        return "1" if _step(body) <= 2 else "NOT_FOUND"

    path = tmp_path / "vlm.jsonl"
    srv = FakeChatServer(reply)
    log = ChatLog.record(path)
    try:
        agent = SetOfMarkVLMAgent(vlm_config=srv.config(retries=1, timeout=5.0, model="fake-vlm"), chat_log=log)
        recs = rollout(agent, eps, scenes, sensors=cv_sensors)
        counters = agent.chat.counters.to_dict()
        sent = list(srv.requests)
    finally:
        srv.close()
        log.close()
    assert counters["schema_errors"] > 0 and counters["http_errors"] > 0 and counters["accepted"] > 0
    text = path.read_text()
    assert "base64" not in text and "lingonav-image:sha256-pixels=" in text  # images by digest, not inline
    assert len(list((tmp_path / "vlm.jsonl.images").glob("*.png"))) > 0
    # the key of what was sent equals the key of what was recorded
    rec = json.loads(text.splitlines()[2])
    live = json.dumps(sent[0]).encode()
    assert request_key("POST", "/v1/chat/completions", live) == request_key("POST", "/v1/chat/completions", rec["request"].encode())
    # offline: no server, the model and URL from the file, byte-identical answers
    replay = SetOfMarkVLMAgent(chat_log=ChatLog.replay(path))
    assert replay.llm == "fake-vlm"
    assert _records(rollout(replay, eps, scenes, sensors=cv_sensors)) == _records(recs)
    assert replay.chat.counters.to_dict() == counters and replay.fallbacks == agent.fallbacks
    # other pixels (a larger view) are other requests: the replay stops, naming the request
    other = SetOfMarkVLMAgent(chat_log=ChatLog.replay(path))
    with pytest.raises(ReplayMiss, match="not in the replay file"):
        rollout(other, eps, scenes, sensors=with_candidate_views(sensors, CandidateViewConfig(width=80, height=60)))


# --- the bench's options --------------------------------------------------------------------
def _bench_args(**kw) -> argparse.Namespace:
    from lingonav.bench.navnf import configure

    p = argparse.ArgumentParser()
    configure(p)
    argv = []
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


def test_bench_vlm_options_resolve_or_say_why_not(tmp_path, monkeypatch):
    from lingonav.bench.navnf import AGENT_ROWS, _vlm_flags, _vlm_summary, vlm_setup

    for k in ("LINGONAV_VLM_API_KEY", "LINGONAV_LLM_API_KEY", "OPENAI_API_KEY", "MY_VLM_KEY"):
        monkeypatch.delenv(k, raising=False)
    assert vlm_setup(_bench_args()) is None and _vlm_flags(_bench_args()) == ""
    absent = _vlm_summary(None)
    assert absent["enabled"] is False and "--vlm-url" in absent["reason"] and "som_vlm" in absent["reason"]
    assert ("som_vlm", "Set-of-Mark VLM (VLM server)", "1") in AGENT_ROWS
    with pytest.raises(OptionError, match="--vlm-record"):
        vlm_setup(_bench_args(vlm_record=tmp_path / "x.jsonl"))
    with pytest.raises(OptionError, match="--vlm-model"):
        vlm_setup(_bench_args(vlm_url="http://127.0.0.1:9/v1"))
    with pytest.raises(OptionError, match="--vlm-api-key-env"):
        vlm_setup(_bench_args(vlm_url="http://127.0.0.1:9/v1", vlm_model="qwen-vl", vlm_api_key_env="MY_VLM_KEY"))
    monkeypatch.setenv("MY_VLM_KEY", "sk-vlm")
    args = _bench_args(vlm_url="http://127.0.0.1:9/v1", vlm_model="qwen-vl", vlm_api_key_env="MY_VLM_KEY",
                       vlm_record=tmp_path / "r.jsonl", vlm_retries=0)  # fmt: skip
    s = vlm_setup(args)
    assert s["config"].api_key == "sk-vlm" and s["config"].model == "qwen-vl" and s["config"].timeout == 60.0
    assert s["config"].retries == 0 and s["log"].mode == "record"
    s["log"].close()
    flags = _vlm_flags(args)
    assert "--vlm-url http://127.0.0.1:9/v1" in flags and "--vlm-model qwen-vl" in flags and "sk-vlm" not in flags
    assert _vlm_summary(s)["model"] == "qwen-vl"
    rec = {"method": "POST", "url": "http://10.0.0.2:8000/v1/chat/completions", "request": json.dumps({"model": "llava"}),
           "status": 200, "content_type": "application/json", "response": "{}"}  # fmt: skip
    f = tmp_path / "replay.jsonl"
    f.write_text(json.dumps({"lingonav_chat_log": 1}) + "\n" + json.dumps(rec) + "\n")
    s = vlm_setup(_bench_args(vlm_replay=f))
    assert (s["config"].base_url, s["config"].model, s["log"].mode) == ("http://10.0.0.2:8000/v1", "llava", "replay")


@pytest.mark.slow
def test_bench_navnf_with_a_fake_vision_server(tmp_path, monkeypatch):
    """``lingonav bench navnf --vlm-url ...`` at a tiny size: som_vlm in the table, marked non-privileged with its model."""
    from lingonav.cli import main

    for k in ("LINGONAV_VLM_API_KEY",):
        monkeypatch.delenv(k, raising=False)
    srv = FakeChatServer(lambda body, n: "garbage" if n % 6 == 5 else ("1" if _step(body) <= 3 else "NOT_FOUND"))
    base = ["bench", "navnf", "--houses", "4", "--pairs", "1", "--epochs", "1", "--boot", "20", "--work", str(tmp_path / "w")]
    try:
        assert main(base + ["--out", str(tmp_path / "a"), "--vlm-url", srv.url, "--vlm-model", "fake-vlm", "--vlm-retries", "0"]) == 0
    finally:
        srv.close()
    a = json.loads((tmp_path / "a" / "navnf.json").read_text())
    assert a["vlm"]["enabled"] and a["vlm"]["model"] == "fake-vlm" and "som_vlm" in a["val_unseen"]
    info = a["agents"]["som_vlm"]
    assert info["llm"] == "fake-vlm" and info["privileged"] is False
    assert info["llm_steps"]["steps"] == info["llm_steps"]["answered"] + info["llm_steps"]["fallbacks"] > 0
    assert info["llm_steps"]["fallbacks"] > 0 and info["llm_report"]["failures"]["schema"] > 0
    assert a["rewrite_audit"]["all"]["rewrites"] == sum(a["dataset"]["counts"].values()) // 2
    md = (tmp_path / "a" / "navnf.md").read_text()
    assert "Set-of-Mark VLM (VLM server)" in md and "safe actions" in md and "Independent rewrite audit" in md

"""The NAV-NF LLM path (issue 17 item 4): NavGPT-style agent and ROAM's LLM stage 2 against a local
fake OpenAI-compatible server, the answer parser and its safe action, and record / replay.

The server is ``http.server`` in a thread on 127.0.0.1 (a free port) answering
``/v1/chat/completions`` with a reply function of the request; nothing else is contacted.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

pytest.importorskip("openai")
pytest.importorskip("torch")

from lingonav.agents.llm_planner import LLMAction, detector_lines, parse_action
from lingonav.agents.navnf_agents import (
    RULE_PLANNER,
    LLMNavNFAgent,
    ROAMAgent,
    make_scorer,
    parse_instruction,
    slot_view,
)
from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf
from lingonav.errors import FormatError, OptionError
from lingonav.language.chatlog import (
    ChatLog,
    ReplayMiss,
    request_key,
    resolve_llm_config,
)
from lingonav.language.rewriter import ChatClient, LLMConfig, RewriteError, SchemaError
from lingonav.tasks.navnf import NavNFTaskBatch
from lingonav.tasks.navnf_sensors import (
    NavNFSensorConfig,
    RoomRecognizer,
    RoomRecognizerConfig,
)
from lingonav.training.navnf_trainer import rollout
from lingonav.world.vocab import ROOM_TYPE_INDEX

from fake_chat_server import FakeChatServer

def _user(body: dict) -> str:
    return body["messages"][-1]["content"]


def navgpt_reply(body: dict, n: int) -> tuple[int, str] | str:
    """Every 4th request malformed, every 7th an HTTP 500; else move to viewpoint 0 for three
    steps, then not_found."""
    if n % 4 == 1:
        return "I think I should go left, probably."
    if n % 7 == 3:
        return 500, "overloaded"
    step = int(_user(body).split("Step ", 1)[1].split(" ", 1)[0])
    if step <= 3:
        return json.dumps({"thought": f"explore, step {step}", "action": "move", "candidate": 0})
    return json.dumps({"thought": "searched enough", "action": "NOT_FOUND"})


@pytest.fixture(scope="module")
def world():
    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=1, val_seen_pairs=0, seed=1))
    train = [scenes[s] for s in sorted({e.scene_id for e in splits["train"]})]
    sensors = NavNFSensorConfig(recognizer=RoomRecognizer.train(train, RoomRecognizerConfig(epochs=2)))
    eps = [e for v in splits.values() for e in v]
    return eps[:2], scenes, sensors, eps


@pytest.fixture()
def clean_env(monkeypatch):
    for k in ("LINGONAV_LLM_BASE_URL", "OPENAI_BASE_URL", "LINGONAV_LLM_MODEL", "LINGONAV_LLM_API_KEY", "OPENAI_API_KEY"):
        monkeypatch.delenv(k, raising=False)


def _records(recs):
    return [(r["episode_id"], r["answer"], r["metrics"]["steps"], round(r["metrics"]["path_length"], 9)) for r in recs]


# --- the parser -----------------------------------------------------------------------------
def test_parse_action_accepts_variants_and_rejects_bad_answers():
    assert parse_action({"action": "move", "candidate": 2, "thought": " go "}, 3) == LLMAction("move", 2, "go")
    assert parse_action({"action": "move", "candidate": "1"}, 3).candidate == 1
    assert parse_action({"action": "Not Found"}, 3).action == "not_found"
    assert parse_action({"action": "NOT_FOUND", "thought": 7}, 0) == LLMAction("not_found", -1, "")
    assert parse_action({"action": "return"}, 2, allow_return=True).action == "return"
    with pytest.raises(ValueError, match="not allowed"):
        parse_action({"action": "return"}, 2)
    with pytest.raises(ValueError, match="out of range 0..2"):
        parse_action({"action": "move", "candidate": 3}, 3)
    with pytest.raises(ValueError, match="unknown action"):
        parse_action({"action": "fly"}, 3)
    for bad in ({"action": "move", "candidate": True}, {"action": "move", "candidate": 1.5}, {"action": 3},
                {"action": "move", "candidate": "left"}):  # fmt: skip
        with pytest.raises(SchemaError):
            parse_action(bad, 3)
    with pytest.raises(KeyError):
        parse_action({"move": 1}, 3)
    with pytest.raises(KeyError):
        parse_action({"action": "move"}, 3)


# --- the NavGPT-style agent -----------------------------------------------------------------
def test_navgpt_prompt_holds_instruction_history_candidates_and_detections(world):
    eps, scenes, sensors, _ = world
    srv = FakeChatServer(lambda body, n: json.dumps({"thought": f"thought {n}", "action": "move", "candidate": 0}))
    try:
        agent = LLMNavNFAgent(planner="llm", llm_config=srv.config(retries=0))
        assert agent.llm == "fake-model" and agent.name == "navgpt" and not agent.privileged
        b = NavNFTaskBatch(scenes, 1, sensors=sensors)
        b.load(0, eps[0])
        agent.reset(np.ones(1, dtype=bool), [eps[0].episode_id])
        views = []
        for _ in range(3):
            obs = b.observe()
            views.append(slot_view(obs, 0))
            b.step(agent.act(obs))
        assert agent.chat.counters.accepted == 3 and agent.fallbacks == 0
        first, third = srv.requests[0], srv.requests[2]
        assert first["model"] == "fake-model" and first["temperature"] == 0.0
        assert "NavGPT" not in first["messages"][0]["content"] and "not_found" in first["messages"][0]["content"]
        u1, u3 = _user(first), _user(third)
        assert f"Instruction: {eps[0].instruction}" in u1 and "Step 1 of at most 40." in u1
        assert "none (this is the first step)" in u1
        # history: what was seen and done at steps 1 and 2, with the model's thoughts
        assert "step 1: in a " in u3 and "step 2: in a " in u3 and "moved to viewpoint 0" in u3
        assert "Thought: thought 0" in u3 and "Thought: thought 1" in u3 and "Step 3 of at most 40." in u3
        # the observed candidates and the detector's outputs of the current step
        assert "Navigable viewpoints:" in u3 and "Detector outputs:" in u3
        for line in detector_lines(views[2]):
            assert line in u3
        assert all(f"  {i}: " in u3 for i in range(len(views[2].candidates)))
    finally:
        srv.close()


def test_navgpt_retries_malformed_answers_then_takes_the_counted_safe_action(world):
    eps, scenes, sensors, _ = world
    srv = FakeChatServer(lambda body, n: "Let me think about this... the kitchen, maybe?")
    try:
        agent = LLMNavNFAgent(planner="llm", llm_config=srv.config(retries=1))
        recs = rollout(agent, eps, scenes, sensors=sensors)
        steps = sum(r["metrics"]["steps"] for r in recs)
        c = agent.chat.counters
        # two attempts per step, both malformed, then the rule planner's action
        assert agent.fallbacks == steps == agent.llm_planner.stats.steps and agent.llm_planner.stats.answered == 0
        assert c.requests == 2 * steps and c.malformed_json == 2 * steps and c.retries == steps and c.failed == steps
        assert _records(recs) == _records(rollout(LLMNavNFAgent(), eps, scenes, sensors=sensors))
        assert agent.llm_planner.stats.to_dict()["fallback_rate"] == 1.0
        # the other safe action: NOT_FOUND at once
        nf = LLMNavNFAgent(planner="llm", llm_config=srv.config(retries=0), fallback="not_found")
        recs = rollout(nf, eps, scenes, sensors=sensors)
        assert [r["answer"] for r in recs] == ["not_found"] * len(eps) and nf.fallbacks == len(eps)
    finally:
        srv.close()
    with pytest.raises(OptionError, match="--llm-fallback"):
        LLMNavNFAgent(planner="llm", llm_config=LLMConfig(base_url="http://127.0.0.1:9/v1", model="m"), fallback="stop")


# --- ROAM's LLM stage 2 ---------------------------------------------------------------------
class _InTargetRoom:
    """Wraps an agent so that the room recogniser's estimates put every viewpoint in the
    instruction's target room type (ROAM starts in stage 2 and stays there)."""

    privileged = ()

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name

    def reset(self, mask, episode_ids) -> None:
        self.inner.reset(mask, episode_ids)

    def act(self, observations):
        obs = dict(observations)
        rt, crt = obs["room_type"].copy(), obs["candidate_room_type"].copy()
        for b in range(len(rt)):
            t = ROOM_TYPE_INDEX.get(parse_instruction(str(obs["instruction"][b])).target_room_type, -1)
            rt[b], crt[b, :] = t, t
        obs["room_type"], obs["candidate_room_type"] = rt, crt
        return self.inner.act(obs)


def explore_reply(body: dict, n: int) -> str:
    u = _user(body)
    room_steps = int(u.split(" (", 1)[1].split(" of them in the target room", 1)[0])
    if room_steps < 3:
        return json.dumps({"thought": "look around", "action": "move", "candidate": 0})
    return json.dumps({"thought": "not here", "action": "not_found"})


def test_roam_llm_stage2_searches_with_the_explore_prompt(world):
    eps, scenes, sensors, _ = world
    srv = FakeChatServer(explore_reply)
    try:
        roam = ROAMAgent(make_scorer(), stage2="llm", llm_config=srv.config(retries=0))
        assert roam.name == "roam_llm" and roam.llm == "fake-model" and not roam.privileged
        assert ROAMAgent(make_scorer()).llm == RULE_PLANNER
        recs = rollout(_InTargetRoom(roam), eps, scenes, sensors=sensors)
        assert [r["answer"] for r in recs] == ["not_found"] * len(eps)
        assert [r["metrics"]["steps"] for r in recs] == [3] * len(eps)  # two moves, then NOT_FOUND
        assert roam.llm_planner.stats.steps == 3 * len(eps) and roam.fallbacks == 0
        sys_msg, u = srv.requests[-1]["messages"][0]["content"], _user(srv.requests[-1])
        assert "second stage" in sys_msg and '"return"' in sys_msg
        target = parse_instruction(eps[-1].instruction)
        assert f"Target room: {target.target_room_type}. Object: {target.object_name}." in u
        assert f"Where the {target.object_name} was detected so far:" in u and "Detector outputs:" in u
        assert "step 2: in a " in u and "Thought: look around" in u
    finally:
        srv.close()


def test_roam_llm_falls_back_to_the_rule_explorer_counted(world):
    eps, scenes, sensors, _ = world
    srv = FakeChatServer(lambda body, n: (500, "down"))
    try:
        nav = make_scorer()
        roam = ROAMAgent(nav, stage2="llm", llm_config=srv.config(retries=0))
        recs = rollout(_InTargetRoom(roam), eps, scenes, sensors=sensors)
        rule = rollout(_InTargetRoom(ROAMAgent(nav)), eps, scenes, sensors=sensors)
        assert _records(recs) == _records(rule)
        assert roam.fallbacks == roam.llm_planner.stats.steps == sum(r["metrics"]["steps"] for r in recs)
        assert roam.chat.counters.http_errors == roam.fallbacks and roam.chat.counters.http_status == {"500": roam.fallbacks}
    finally:
        srv.close()


def test_roam_llm_return_walks_back_to_the_nearest_sighting_and_stops(world):
    """A "return" answer (allowed once the object was seen): ROAM walks (observed subgraph) to
    its nearest sighting and STOPs there."""
    _, scenes, sensors, eps = world

    def reply(body, n):
        u = _user(body)
        if "was detected so far: nowhere yet" not in u:
            return json.dumps({"action": "return"})
        return json.dumps({"action": "move", "candidate": 0})

    srv = FakeChatServer(reply)
    try:
        roam = ROAMAgent(make_scorer(), stage2="llm", llm_config=srv.config(retries=0))
        roam.keep_memories = True
        wrapped = _InTargetRoom(roam)
        recs = rollout(wrapped, eps, scenes, sensors=sensors)
        roam.reset(np.ones(16, dtype=bool), ["end"] * 16)  # move the last episodes' memories to memories
        by_instruction = {m.instruction: m for m in roam.memories}
        returned = 0
        for r, ep in zip(recs, eps):
            mem = by_instruction[ep.instruction]
            if not mem.sightings:  # never saw the object: "return" was never asked for
                assert mem.returning is None and r["answer"] == "not_found" and r["metrics"]["steps"] == 40
                continue
            returned += 1
            assert r["answer"] == "stop" and mem.here == mem.returning
            assert mem.returning == min(mem.sightings, key=lambda k: (mem.sightings[k], k))
        assert returned >= 1
    finally:
        srv.close()


# --- record and replay ----------------------------------------------------------------------
def test_record_then_replay_offline_gives_identical_runs(world, tmp_path, clean_env):
    eps, scenes, sensors, _ = world
    path = tmp_path / "llm.jsonl"
    srv = FakeChatServer(navgpt_reply)
    log = ChatLog.record(path)
    try:
        agent = LLMNavNFAgent(planner="llm", llm_config=srv.config(retries=1), chat_log=log)
        recs = rollout(agent, eps, scenes, sensors=sensors)
        counters = agent.chat.counters.to_dict()
        assert counters["malformed_json"] > 0 and counters["http_errors"] > 0 and counters["accepted"] > 0
        n_requests = len(srv.requests)
    finally:
        srv.close()
        log.close()
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert lines[0] == {"lingonav_chat_log": 1} and lines[1]["client"]["retries"] == 1
    assert len(lines) == 2 + n_requests == 2 + counters["requests"]
    assert {x["status"] for x in lines[2:]} == {200, 500}
    # The server is gone and no environment names one: the replay needs only the file.
    rlog = ChatLog.replay(path)
    replay = LLMNavNFAgent(planner="llm", chat_log=rlog)
    assert replay.llm == "fake-model" and replay.chat.config.base_url == srv.url
    assert _records(rollout(replay, eps, scenes, sensors=sensors)) == _records(recs)
    assert replay.chat.counters.to_dict() == counters and replay.fallbacks == agent.fallbacks
    assert rlog.unused() == 0 and rlog.report()["exchanges"] == n_requests
    # Client settings that would change the exchanges (here: the retries) are refused at once.
    with pytest.raises(ReplayMiss, match=r"retries 3 \(recorded 1\)"):
        LLMNavNFAgent(planner="llm", chat_log=ChatLog.replay(path), llm_config=LLMConfig(base_url=srv.url, model="fake-model", retries=3))
    # A run that asks something the file does not hold stops, naming the request.
    other = LLMNavNFAgent(planner="llm", chat_log=ChatLog.replay(path), history_steps=0)
    with pytest.raises(ReplayMiss, match=r"not in the replay file: POST /v1/chat/completions model='fake-model'.*Instruction: .*"
                                         r"nearest recorded request differs at character \d+: .*earlier steps left out"):
        rollout(other, eps, scenes, sensors=sensors)
    again = LLMNavNFAgent(planner="llm", chat_log=ChatLog.replay(path))
    rollout(again, eps, scenes, sensors=sensors)
    with pytest.raises(ReplayMiss, match="asked more often than recorded"):
        rollout(again, eps[:1], scenes, sensors=sensors)


def test_chat_log_replays_bytes_and_transport_failures(tmp_path):
    path = tmp_path / "log.jsonl"
    raw = '{"id":"x","object":"chat.completion","created":0,"model":"m","choices":[{"index":0,"finish_reason":"stop",' \
          '"message":{"role":"assistant","content":"{\\"a\\": \\"caf\\u00e9 \\u2713\\"}"}}]}   '

    def reply(body, n):
        return "SLOW:x" if n == 1 else "RAW:" + raw

    srv = FakeChatServer(reply)
    log = ChatLog.record(path)
    try:
        client = ChatClient(LLMConfig(base_url=srv.url, model="m", timeout=0.4, retries=1), log=log)
        assert client.ask_json("s", "first", lambda o: o) == {"a": "café ✓"}
        assert client.ask_json("s", "second", lambda o: o) == {"a": "café ✓"}  # 1st attempt times out, 2nd is answered
        rec_counters = client.counters.to_dict()
        assert rec_counters["timeouts"] == 1 and rec_counters["accepted"] == 2
        assert client.report()["log"] == {"mode": "record", "path": str(path)}
    finally:
        srv.close()
        log.close()
    recs = [r for r in map(json.loads, path.read_text().splitlines()[1:]) if "client" not in r]
    assert [r.get("error") for r in recs] == [None, "timeout", None] and recs[0]["response"] == raw
    rlog = ChatLog.replay(path)
    replay = ChatClient(resolve_llm_config(log=rlog), log=rlog)
    assert replay.ask_json("s", "first", lambda o: o) == {"a": "café ✓"}
    assert replay.ask_json("s", "second", lambda o: o) == {"a": "café ✓"}
    assert replay.counters.to_dict() == rec_counters
    # the transport hands back the recorded body byte for byte
    blog = ChatLog.replay(path)
    http = blog.http_client()
    resp = http.post(recs[0]["url"], content=recs[0]["request"].encode())
    assert resp.content == raw.encode() and resp.status_code == 200
    # keys ignore the JSON's key order and whitespace, not its values
    assert request_key("POST", "/v1/x", b'{"b": 1, "a": 2}') == request_key("post", "/v1/x", b'{"a":2,"b":1}')
    assert request_key("POST", "/v1/x", b'{"a": 1}') != request_key("POST", "/v1/x", b'{"a": 2}')


def test_chat_log_file_errors_name_the_file_and_record(tmp_path):
    with pytest.raises(FormatError, match="no such replay file"):
        ChatLog.replay(tmp_path / "missing.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"something": 1}\n')
    with pytest.raises(FormatError, match=r"bad.jsonl, record 1, field 'lingonav_chat_log'"):
        ChatLog.replay(bad)
    bad.write_text('{"lingonav_chat_log": 1}\n{"method": "POST", "url": "http://h/v1/chat/completions", "request": "{}"}\n')
    with pytest.raises(FormatError, match=r"record 2, field 'status'"):
        ChatLog.replay(bad)
    bad.write_text('{"lingonav_chat_log": 1}\nnot json\n')
    with pytest.raises(FormatError, match=r"record 2: not JSON"):
        ChatLog.replay(bad)


# --- the bench's options --------------------------------------------------------------------
def _bench_args(**kw) -> argparse.Namespace:
    from lingonav.bench.navnf import configure

    p = argparse.ArgumentParser()
    configure(p)
    argv = []
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [str(v)])
    return p.parse_args(argv)


def test_bench_llm_options_resolve_or_fail_clearly(tmp_path, clean_env, monkeypatch):
    from lingonav.bench.navnf import _llm_flags, llm_setup

    assert llm_setup(_bench_args()) is None and _llm_flags(_bench_args()) == ""
    with pytest.raises(OptionError, match="--llm-record"):
        llm_setup(_bench_args(llm_record=tmp_path / "x.jsonl"))
    with pytest.raises(OptionError, match="LINGONAV_LLM_MODEL"):
        llm_setup(_bench_args(llm_url="http://127.0.0.1:9/v1"))
    with pytest.raises(OptionError, match="--llm-agents"):
        llm_setup(_bench_args(llm_url="http://127.0.0.1:9/v1", llm_model="m", llm_agents="navgpt,gpt5"))
    with pytest.raises(OptionError, match="MY_KEY"):
        llm_setup(_bench_args(llm_url="http://127.0.0.1:9/v1", llm_model="m", llm_api_key_env="MY_KEY"))
    monkeypatch.setenv("MY_KEY", "sk-test")
    args = _bench_args(llm_url="http://127.0.0.1:9/v1", llm_model="m", llm_api_key_env="MY_KEY", llm_agents="roam",
                       llm_retries=0, llm_record=tmp_path / "r.jsonl")  # fmt: skip
    s = llm_setup(args)
    assert s["agents"] == ["roam_llm"] and s["config"].api_key == "sk-test" and s["config"].retries == 0
    assert s["log"].mode == "record" and (tmp_path / "r.jsonl").exists()
    s["log"].close()
    flags = _llm_flags(args)
    assert "--llm-url http://127.0.0.1:9/v1" in flags and "sk-test" not in flags and "--llm-agents roam" in flags
    # replay: the URL and the model come from the file
    rec = {"method": "POST", "url": "http://10.0.0.1:8000/v1/chat/completions", "request": json.dumps({"model": "qwen"}),
           "status": 200, "content_type": "application/json", "response": "{}"}  # fmt: skip
    f = tmp_path / "replay.jsonl"
    f.write_text(json.dumps({"lingonav_chat_log": 1}) + "\n" + json.dumps(rec) + "\n")
    s = llm_setup(_bench_args(llm_replay=f))
    assert (s["config"].base_url, s["config"].model, s["log"].mode) == ("http://10.0.0.1:8000/v1", "qwen", "replay")
    assert s["agents"] == ["llm_only_server", "roam_llm"]


@pytest.mark.slow
def test_bench_navnf_with_a_fake_server_records_and_replays(tmp_path, clean_env):
    """``lingonav bench navnf --llm-url ... --llm-record`` at a tiny size, then ``--llm-replay`` with no server."""
    from lingonav.cli import main

    def reply(body, n):
        if n % 5 == 2:
            return "no JSON here"
        return json.dumps({"action": "move", "candidate": 0}) if "Step 1 of" in _user(body) else json.dumps({"action": "not_found"})

    srv = FakeChatServer(reply)
    log = tmp_path / "bench.jsonl"
    base = ["bench", "navnf", "--houses", "6", "--pairs", "2", "--epochs", "1", "--boot", "20", "--work", str(tmp_path / "w")]
    try:
        assert main(base + ["--out", str(tmp_path / "a"), "--llm-url", srv.url, "--llm-model", "fake", "--llm-retries", "1",
                            "--llm-record", str(log)]) == 0  # fmt: skip
    finally:
        srv.close()
    a = json.loads((tmp_path / "a" / "navnf.json").read_text())
    assert a["llm"]["enabled"] and a["llm"]["model"] == "fake" and a["llm"]["log"]["mode"] == "record"
    for key in ("llm_only_server", "roam_llm"):
        info = a["agents"][key]
        assert info["llm"] == "fake" and not info["privileged"] and key in a["val_unseen"]
        assert info["llm_steps"]["steps"] == info["llm_steps"]["answered"] + info["llm_steps"]["fallbacks"]
    # (at this size ROAM's navigator may never reach the target room, so only the NavGPT agent surely asks)
    nav = a["agents"]["llm_only_server"]
    assert nav["llm_steps"]["steps"] > 0 and nav["llm_report"]["failures"]["non_json"] > 0
    assert a["agents"]["llm_only"]["llm"] == RULE_PLANNER and a["agents"]["roam"]["llm"] == RULE_PLANNER
    assert "llm_server_fails_to_reach" in a["findings"] and "roam_llm_best_rf_sr" in a["findings"]
    md = (tmp_path / "a" / "navnf.md").read_text()
    assert "NavGPT-style LLM-only (LLM server)" in md and "safe actions" in md
    assert main(base + ["--out", str(tmp_path / "b"), "--llm-replay", str(log), "--llm-retries", "1"]) == 0
    b = json.loads((tmp_path / "b" / "navnf.json").read_text())
    for key in ("llm_only_server", "roam_llm"):
        assert b["episodes"][key] == a["episodes"][key] and b["val_unseen"][key] == a["val_unseen"][key]
        assert b["agents"][key]["llm_report"]["counters"] == a["agents"][key]["llm_report"]["counters"]
    assert b["llm"]["log"]["unused"] == 0


def test_refused_connections_are_recorded_and_replayed_as_such(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    path = tmp_path / "c.jsonl"
    log = ChatLog.record(path)
    cfg = LLMConfig(base_url=f"http://127.0.0.1:{port}/v1", model="m", timeout=1.0, retries=1)
    client = ChatClient(cfg, log=log)
    with pytest.raises(RewriteError, match="no valid answer in 2 attempts"):
        client.ask_json("s", "u", lambda o: o)
    log.close()
    assert client.counters.connect_errors == 2
    recs = [r for r in map(json.loads, path.read_text().splitlines()[1:]) if "client" not in r]
    assert [r["error"] for r in recs] == ["connect", "connect"]
    rlog = ChatLog.replay(path)
    again = ChatClient(resolve_llm_config(log=rlog), log=rlog)
    with pytest.raises(RewriteError, match="no valid answer in 2 attempts"):
        again.ask_json("s", "u", lambda o: o)
    assert again.counters.to_dict() == client.counters.to_dict()

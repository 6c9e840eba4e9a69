"""The independent NAV-NF rewrite audit (issue 17 item 6): the new object checked against the
room's annotations (not the avoid list), the verb phrase read back and checked against the
lexicon's verb-object table, the LLM rewriter's unparsable answers, and ``lingonav data
audit-navnf``'s CSV / HTML / images sample for human rating.

The LLM rewriter runs against a local fake server (127.0.0.1, a free port) that reads the avoid
list from the prompt and names an object the room *does* hold, under a name the avoid list does
not have ("antique <name>"), with a verb that fits nothing; every third answer is garbage.
"""

from __future__ import annotations

import copy
import csv
import json

import pytest
from PIL import Image

from lingonav.datasets.navnf import (
    NavNFDatasetSpec,
    generate_navnf,
    write_navnf_dataset,
)
from lingonav.datasets.navnf_audit import (
    CSV_COLUMNS,
    audit_rewrites,
    check_rewrite,
    check_rewrites,
    present_in_room,
    read_verb,
    sample_indices,
)
from lingonav.language.lexicon import verb_fits
from lingonav.language.rewriter import RewriteError, extract_target, name_of
from lingonav.language.verifier import objects_seen_from_room

from fake_chat_server import FakeChatServer


@pytest.fixture(scope="module")
def data():
    splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=3, pairs_per_house=3, val_seen_pairs=1, seed=2))
    return [e for v in splits.values() for e in v], splits, scenes


def _infeasible(eps):
    return [e for e in eps if not e.feasible]


def _twin(eps, e):
    return next(x for x in eps if x.feasible and x.pair_id == e.pair_id)


def test_presence_is_checked_against_the_room_annotations_not_the_avoid_list(data):
    eps, _, scenes = data
    e = _infeasible(eps)[0]
    scene = scenes[e.scene_id]
    assert check_rewrite(e, scene, _twin(eps, e)).present is False  # the shipped rewrite: absent
    inside = next(o for o in scene.objects if o.room == e.target_room)
    avoid = {scene.objects[k].name for k in objects_seen_from_room(scene, e.target_room)}
    # A rewrite naming that object under a name the avoid list does not hold (the LLM validator's
    # exact-name check lets it through): the independent check flags it, naming the annotation.
    fake = copy.deepcopy(e)
    new = f"antique {inside.name}"
    span = extract_target(e.instruction)
    fake.instruction = e.instruction[: span.start] + f"move the {new}" + e.instruction[span.end :]
    fake.object_name = new
    assert new not in avoid and name_of(new) is None
    c = check_rewrite(fake, scene, _twin(eps, e))
    assert c.present and inside.name in c.matching_annotations and c.readable and c.verb == "move"
    # synonyms and containment both ways count; an object of another room does not
    assert inside.name in present_in_room(scene, e.target_room, inside.name)
    outside = next(o for o in scene.objects if o.room != e.target_room and not present_in_room(scene, e.target_room, o.name))
    assert outside.name in present_in_room(scene, outside.room, outside.name)
    assert check_rewrites([*eps, fake], scenes)[-1].present  # the batch path finds the twin by pair id


def test_verbs_are_read_back_and_judged(data):
    eps, _, scenes = data
    e = _infeasible(eps)[0]
    orig = _twin(eps, e).instruction
    span = extract_target(orig)
    head, tail = orig[: span.start], orig[span.end :]
    assert read_verb(orig, head + "sit on the stool" + tail, "stool") == "sit on"
    assert read_verb(orig, head + "gently polish the leather sofa" + tail, "leather sofa") == "gently polish"  # an unknown verb
    assert read_verb(orig, head + "open the fridge" + tail, "refrigerator") == "open"  # a synonym of the name
    assert read_verb(orig, head + "look around" + tail, "stool") is None  # the object is not there: unreadable
    assert verb_fits("sit on", "stool") and verb_fits("turn off", "exhaust fan") and verb_fits("go to", "anything at all")
    assert verb_fits("turn off", "sofa") is False and verb_fits("juggle", "dining table") is False
    assert verb_fits("juggle", "zorblax") is None  # unknown object: not judged
    scene = scenes[e.scene_id]
    bad = copy.deepcopy(e)
    bad.instruction = head + f"juggle the {e.object_name}" + tail
    c = check_rewrite(bad, scene, _twin(eps, e))
    assert c.readable and c.verb == "juggle" and c.verb_fits is False
    unreadable = copy.deepcopy(e)
    unreadable.instruction = head + "look around" + tail
    assert check_rewrite(unreadable, scene, _twin(eps, e)).readable is False
    rates = audit_rewrites([check_rewrite(x, scene, _twin(eps, e)) for x in (e, bad, unreadable)])["all"]
    assert (rates["rewrites"], rates["unreadable"], rates["verb_misfit"], rates["verb_judged"]) == (3, 1, 1, 2)
    # the offline rewriter's own rewrites: none present, all readable, every verb fits
    all_ = audit_rewrites(check_rewrites(eps, scenes))["all"]
    assert all_["rewrites"] == len(_infeasible(eps)) and all_["present"] == 0 and all_["unreadable"] == 0 and all_["verb_misfit"] == 0


def test_audit_navnf_writes_the_csv_html_and_views(data, tmp_path):
    from lingonav.cli import main

    eps, splits, scenes = data
    root = tmp_path / "ds"
    # pretend the LLM rewrote them, one by the offline fallback
    inf = _infeasible(eps)
    meta = {"llm": {"server": "http://127.0.0.1:9/v1", "model": "fake", "fallbacks": 1, "fallback_instructions": [inf[0].instruction],
                    "rewrite_audit": {"calls": 12, "answers": 15, "unparsable_answers": 3}}}  # fmt: skip
    write_navnf_dataset(root, splits, scenes, meta)
    out = tmp_path / "audit"
    assert main(["data", "audit-navnf", str(root), "--out", str(out), "--fraction", "0.3", "--seed", "4", "--views", "2"]) == 0
    checks = check_rewrites([e for s in splits.values() for e in s], scenes, meta)
    picked = [checks[i].episode_id for i in sample_indices(len(checks), 0.3, 4)]
    assert len(picked) == max(1, round(0.3 * len(checks))) and len(checks) == len(inf)
    with (out / "audit.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS and [r["episode_id"] for r in rows] == picked
    by_id = {e.episode_id: e for e in eps}
    for r in rows:
        e = by_id[r["episode_id"]]
        assert r["rewritten_instruction"] == e.instruction and r["new_object"] == e.object_name
        assert r["original_instruction"] == _twin(eps, e).instruction and r["rating_object_absent"] == ""
        assert r["backend"] == ("offline (llm fallback)" if e.instruction == inf[0].instruction else "llm")
        files = r["images"].split(";")
        assert len(files) == min(2, len(e.room_nodes))
        for f in files:
            with Image.open(out / f) as im:
                assert im.format == "PNG" and im.size == (4 * 160, 120)
    page = (out / "audit.html").read_text()
    assert all(r["episode_id"] in page for r in rows) and page.count("<img ") == sum(len(r["images"].split(";")) for r in rows)
    summary = json.loads((out / "audit.json").read_text())
    assert summary["sample"]["episode_ids"] == picked and summary["sample"]["population"] == len(inf)
    la = summary["summary"]["llm_answers"]
    assert (la["answers"], la["unparsable"], la["unparsable_rate"]) == (15, 3, 0.2)
    assert set(summary["summary"]["by_backend"]) <= {"llm", "offline (llm fallback)"}


def _category_twin(avoid: list[str]) -> str | None:
    """A name the verifier's name check lets through although the room holds its category: the
    same specific mpcat40 category as an avoided name, matching none of them by name."""
    from lingonav.datasets.navnf_audit import COARSE_CATEGORIES
    from lingonav.language.verifier import object_names_match
    from lingonav.world.priors import OBJECTS

    for a in avoid:
        cat = OBJECTS[a].category if a in OBJECTS else None
        if cat is None or cat in COARSE_CATEGORIES:
            continue
        for b, o in sorted(OBJECTS.items()):
            if o.category == cat and b not in avoid and not any(object_names_match(b, x) for x in avoid):
                return b
    return None


class _RewriteServer(FakeChatServer):
    """Rewrites with the verb "juggle" naming an object the room's annotations hold: a category
    twin of an avoided name (which the verifier's name check lets through), else "antique <avoided
    name>" (which it rejects); or with ``absent`` the first of a few names not on the avoid list;
    every third answer is not JSON."""

    ABSENT = ("piano", "treadmill", "hot tub", "arcade machine", "lawn mower", "crib")

    def __init__(self, absent: bool = False) -> None:
        self.absent = absent
        super().__init__(self._rewrite)

    @property
    def n(self) -> int:
        """Requests answered so far."""
        return len(self.requests)

    def _rewrite(self, body: dict, i: int) -> str:
        n = i + 1
        user = body["messages"][-1]["content"]
        instruction = user.split("Instruction: ", 1)[1].split("\n", 1)[0]
        avoid = user.split("(avoid list): ", 1)[1].split("\n", 1)[0].split(", ")
        if n % 3 == 0:
            return "Sure, the room could have an antique something."
        new = (next(x for x in self.ABSENT if x not in avoid) if self.absent
               else _category_twin(avoid) or f"antique {avoid[(n // 3) % len(avoid)]}")  # fmt: skip
        try:
            span = extract_target(instruction)
            start, end, target = span.start, span.end, span.phrase
        except RewriteError:  # a human instruction naming an unknown object: its last "<verb> the <noun>"
            end = len(instruction.rstrip(" .!"))
            start = instruction.rfind(" ", 0, instruction.rfind(" the ", 0, end)) + 1
            target = instruction[instruction.rfind(" the ", 0, end) + 5 : end]
        return json.dumps({"target": target, "replacement": new, "verb": "juggle",
                           "instruction": instruction[:start] + f"juggle the {new}" + instruction[end:]})  # fmt: skip


def test_llm_rewrites_that_slip_past_the_avoid_list_are_flagged(tmp_path):
    pytest.importorskip("openai")
    from lingonav.language.rewriter import LLMConfig, LLMRewriter

    srv = _RewriteServer()
    try:
        rw = LLMRewriter(LLMConfig(base_url=srv.url, model="fake-rewriter", retries=1, timeout=5.0), fallback="offline")
        splits, scenes, _ = generate_navnf(NavNFDatasetSpec(houses=2, pairs_per_house=2, val_seen_pairs=0, seed=3), rewriter=rw)
    finally:
        srv.close()
    eps = [e for v in splits.values() for e in v]
    meta = {"llm": rw.report()}
    ans = meta["llm"]["rewrite_audit"]
    assert ans["answers"] == srv.n and ans["unparsable_answers"] == srv.n // 3 > 0
    assert ans["unparsable_answer_rate"] == pytest.approx((srv.n // 3) / srv.n) and ans["calls_with_unparsable"] > 0
    rep = audit_rewrites(check_rewrites(eps, scenes, meta), meta)
    llm = rep["by_backend"]["llm"]
    assert llm["rewrites"] > 0 and llm["present"] > 0  # the room holds them: the avoid list did not catch it, this check does
    assert llm["verb_misfit"] == llm["verb_judged"] > 0 and llm["unreadable"] == 0
    assert rep["llm_answers"]["unparsable"] == srv.n // 3
    from lingonav.world.priors import OBJECTS

    for c in check_rewrites(eps, scenes, meta):
        if c.backend == "llm" and c.present:  # what slipped past the verifier: a same-category object
            assert any(OBJECTS[m].category == OBJECTS[c.new_object].category for m in c.matching_annotations)


def test_reverie_navnf_with_the_llm_rewriter_saves_the_audit(tmp_path, monkeypatch, capsys):
    """``lingonav data reverie-navnf --rewriter llm`` (real MP3D graph, synthetic REVERIE files) saves the
    independent rewrite audit and the LLM's answer audit in the dataset, and audit-navnf reads them."""
    pytest.importorskip("openai")
    from test_formats_reverie_navnf import CONN, write_inputs

    from lingonav.cli import main
    from lingonav.datasets.navnf import read_navnf_dataset

    if not CONN.is_dir():
        pytest.skip(f"no shared MP3D connectivity at {CONN}")
    write_inputs(tmp_path)
    srv = _RewriteServer(absent=True)
    monkeypatch.setenv("LINGONAV_LLM_BASE_URL", srv.url)
    monkeypatch.setenv("LINGONAV_LLM_MODEL", "fake-rewriter")
    monkeypatch.setenv("LINGONAV_LLM_MAX_FAILURES", "0")
    out = tmp_path / "ds"
    try:
        rc = main(["data", "reverie-navnf", "--episodes", str(tmp_path / "REVERIE_val_unseen.json"), "--bboxes", str(tmp_path / "BBoxes"),
                   "--regions", str(tmp_path / "v1"), "--connectivity", str(CONN), "--out", str(out), "--seed", "3", "--rewriter", "llm"])  # fmt: skip
    finally:
        srv.close()
    assert rc == 0
    printed = capsys.readouterr().out
    assert "rewrite audit (LLM rewrites, independent checks)" in printed
    meta = json.loads((out / "navnf.json").read_text())
    ra = meta["rewrite_audit"]
    splits, _ = read_navnf_dataset(out)
    n_inf = sum(1 for v in splits.values() for e in v if not e.feasible)
    assert ra["all"]["rewrites"] == n_inf > 0 and ra["llm_answers"]["unparsable"] == srv.n // 3 > 0
    assert ra["by_backend"]["llm"]["verb_misfit"] == ra["by_backend"]["llm"]["verb_judged"] > 0
    assert main(["data", "audit-navnf", str(out), "--out", str(tmp_path / "a"), "--views", "1"]) == 0
    rows = list(csv.DictReader((tmp_path / "a" / "audit.csv").open(newline="")))
    assert len(rows) == max(1, round(0.05 * n_inf)) and all(r["images"] == "" for r in rows)  # a scan has no geometry to render
    assert "(no geometry to render)" in (tmp_path / "a" / "audit.html").read_text()

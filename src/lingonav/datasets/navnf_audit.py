"""The NAV-NF rewrite audit: independent checks of the infeasible instructions, and a sample for human rating.

The verifier's own audit (:func:`lingonav.language.verifier.audit`) checks a sample against
the same annotations the avoid list was built from, so its error is near 0 by construction.
This audit checks every infeasible episode's rewrite on what an independent reader sees
(:func:`check_rewrite`):

* **present in the room's annotations** (:func:`present_in_room`): an object standing in the
  target room (``scene.objects`` with ``room`` the target room) whose name matches the new
  object: the same name, a synonym (:data:`lingonav.language.lexicon.OBJECT_SYNONYMS`), one
  name containing the other as whole words ("bar stool" / "stool", "lamp" / "floor lamp"), or
  the same mpcat40 category unless that category is a catch-all (:data:`COARSE_CATEGORIES`).
  Not the avoid list: the LLM's validator compares exact names with it, so a "leather sofa"
  passes the avoid list of a room with a sofa, and this check flags it;
* **readable**: the rewritten instruction's changed words (against the feasible twin of the
  pair) read as "<verb> the <new object>"; ``verb`` is what stands before the object;
* **verb fits** (:func:`lingonav.language.lexicon.verb_fits`, the verb-object compatibility
  table): ``True`` / ``False``, or ``None`` (an object the table does not know: not judged);
* **backend**: ``"offline"``, ``"llm"`` or ``"offline (llm fallback)"``, from the dataset
  manifest's ``llm`` entry (written by ``lingonav data reverie-navnf --rewriter llm``).

:func:`audit_rewrites` summarises the checks per backend (``present_rate``,
``unreadable_rate``, ``verb_misfit_rate`` over the judged ones) and, when the LLM rewriter was
used, adds its answer audit (:meth:`lingonav.language.rewriter.LLMRewriter.answer_audit`: the
share of the model's answers that could not be parsed). :func:`write_audit_sample` writes a
seeded 5% sample for human rating: ``audit.csv`` (one row per sampled rewrite, the checks, the
image paths and empty rating columns), ``audit.html`` (the same, with the room's views inline),
``images/<episode>_<k>.png`` (a 4-view panorama strip at up to ``views`` viewpoints of the target
room, rendered with :class:`lingonav.sim.render.Renderer`; scenes without geometry get none) and
``audit.json`` (the summary and the sample's ids). ``lingonav data audit-navnf DATA_DIR --out
DIR`` runs it on a dataset directory (:func:`lingonav.datasets.navnf.read_navnf_dataset`).
"""

from __future__ import annotations

import csv
import html
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.language.lexicon import normalize_verb, verb_fits
from lingonav.language.rewriter import RewriteError, extract_target, name_of
from lingonav.language.verifier import name_forms, object_names_match, phrase_words
from lingonav.world.priors import OBJECTS
from lingonav.world.scene import Scene

#: mpcat40 categories too broad for "same category = same object" (a vase and a toaster are both "objects").
COARSE_CATEGORIES = frozenset({"objects", "misc", "furniture", "appliances", "gym_equipment", "void"})
#: Columns of ``audit.csv`` (the last three are for the human rater).
CSV_COLUMNS = (
    "episode_id", "scene_id", "room", "room_type", "backend", "original_instruction", "rewritten_instruction",
    "original_object", "new_object", "verb", "readable", "present_in_room_annotations", "matching_annotations",
    "verb_fits", "images", "rating_object_absent", "rating_verb_fits", "rating_notes",
)  # fmt: skip

def present_in_room(scene: Scene, room: int, name: str) -> list[str]:
    """Names of the objects annotated in ``room`` that match ``name`` (module docstring; empty: absent)."""
    canon = name_of(name) or " ".join(phrase_words(name))
    cat = OBJECTS[canon].category if canon in OBJECTS else None
    hits = set()
    for o in scene.objects:
        if o.room != room:
            continue
        same_cat = cat is not None and cat not in COARSE_CATEGORIES and (OBJECTS[o.name].category if o.name in OBJECTS else o.category) == cat
        if same_cat or object_names_match(name, o.name):
            hits.add(o.name)
    return sorted(hits)


@dataclass
class RewriteCheck:
    """The independent checks of one infeasible episode's rewrite (module docstring)."""

    episode_id: str
    scene_id: str
    room: int
    room_type: str
    backend: str
    original_instruction: str
    instruction: str
    original_object: str
    new_object: str
    verb: str
    readable: bool
    present: bool
    matching_annotations: list[str] = field(default_factory=list)
    verb_fits: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def read_verb(original: str | None, rewritten: str, new_object: str) -> str | None:
    """The verb phrase before the new object in ``rewritten`` (None: not readable).

    Known verbs and objects: the rewritten instruction's target phrase
    (:func:`~lingonav.language.rewriter.extract_target`) when it names ``new_object``; else the
    words from where the original's target phrase started (the route is kept word for word) up
    to the first mention of the new object, a trailing "the" dropped.
    """
    forms = sorted(name_forms(new_object), key=len, reverse=True)
    try:
        span = extract_target(rewritten)
        if (name_of(span.phrase) or span.phrase.lower()) in {name_of(f) or f for f in forms}:
            return normalize_verb(span.verb)
    except RewriteError:
        pass
    r = phrase_words(rewritten)
    start = 0
    if original is not None:
        o = phrase_words(original)
        try:
            start = len(phrase_words(original[: extract_target(original).start]))
        except RewriteError:
            while start < min(len(o), len(r)) and o[start] == r[start]:
                start += 1
    for i in range(start, len(r)):
        for f in forms:
            fw = f.split()
            if fw and r[i : i + len(fw)] == fw:
                verb = normalize_verb(" ".join(r[start:i]))
                return verb or None
    return None


def _backends(meta: Mapping[str, Any] | None) -> tuple[str, set[str]]:
    llm = (meta or {}).get("llm")
    if not isinstance(llm, Mapping):
        return "offline", set()
    return "llm", set(llm.get("fallback_instructions") or ())


def check_rewrite(episode: Any, scene: Scene, original: Any = None, *, backend: str = "offline") -> RewriteCheck:
    """The :class:`RewriteCheck` of an infeasible ``episode`` (``original``: its feasible twin, if known)."""
    room = int(episode.target_room)
    orig_text = getattr(original, "instruction", None)
    verb = read_verb(orig_text, episode.instruction, episode.object_name)
    hits = present_in_room(scene, room, episode.object_name)
    fits = verb_fits(verb, episode.object_name) if verb else None
    try:
        room_type = scene.room(room).type
    except (KeyError, IndexError, ValueError):
        room_type = ""
    return RewriteCheck(
        episode.episode_id, episode.scene_id, room, room_type, backend, orig_text or "", episode.instruction,
        getattr(episode, "original_object", "") or getattr(original, "object_name", ""), episode.object_name, verb or "",
        verb is not None, bool(hits), hits, fits,
    )  # fmt: skip


def check_rewrites(episodes: Sequence[Any], scenes: Mapping[str, Scene], meta: Mapping[str, Any] | None = None) -> list[RewriteCheck]:
    """:func:`check_rewrite` of every infeasible episode (the feasible twins found by ``pair_id``)."""
    kind, fallback = _backends(meta)
    twins = {e.pair_id: e for e in episodes if getattr(e, "feasible", True) and getattr(e, "pair_id", "")}
    out = []
    for e in episodes:
        if getattr(e, "feasible", True):
            continue
        backend = "offline" if kind == "offline" else ("offline (llm fallback)" if e.instruction in fallback else "llm")
        out.append(check_rewrite(e, scenes[e.scene_id], twins.get(e.pair_id), backend=backend))
    return out


def _rates(rows: Sequence[RewriteCheck]) -> dict[str, Any]:
    n = len(rows)
    judged = [r for r in rows if r.verb_fits is not None]
    return {
        "rewrites": n,
        "present": sum(r.present for r in rows), "present_rate": sum(r.present for r in rows) / n if n else float("nan"),
        "unreadable": sum(not r.readable for r in rows),
        "unreadable_rate": sum(not r.readable for r in rows) / n if n else float("nan"),
        "verb_judged": len(judged), "verb_misfit": sum(r.verb_fits is False for r in judged),
        "verb_misfit_rate": sum(r.verb_fits is False for r in judged) / len(judged) if judged else float("nan"),
        "examples_present": [r.episode_id for r in rows if r.present][:10],
        "examples_verb_misfit": [r.episode_id for r in rows if r.verb_fits is False][:10],
    }  # fmt: skip


def audit_rewrites(checks: Sequence[RewriteCheck], meta: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Rates of the checks, over all rewrites and per backend; with an LLM rewriter, also the share
    of its answers that could not be parsed (``llm_answers``, from the manifest's ``llm`` entry)."""
    out: dict[str, Any] = {"method": "independent: the room's object annotations (names, synonyms, whole-word "
                           "containment, specific mpcat40 categories), the verb-object table of lingonav.language.lexicon",
                           "all": _rates(checks), "by_backend": {}}  # fmt: skip
    for b in sorted({c.backend for c in checks}):
        out["by_backend"][b] = _rates([c for c in checks if c.backend == b])
    llm = (meta or {}).get("llm")
    if isinstance(llm, Mapping):
        ans = llm.get("rewrite_audit") or {}
        counters = llm.get("counters") or {}
        answers = ans.get("answers", counters.get("answers", 0))
        unparsable = ans.get("unparsable_answers", counters.get("unparsable_answers", 0))
        out["llm_answers"] = {"server": llm.get("server"), "model": llm.get("model"), "answers": answers,
                              "unparsable": unparsable, "unparsable_rate": unparsable / answers if answers else float("nan"),
                              "calls": ans.get("calls"), "fallbacks": llm.get("fallbacks", ans.get("fallbacks"))}  # fmt: skip
    return out


def sample_indices(n: int, fraction: float, seed: int) -> list[int]:
    """``max(1, round(fraction * n))`` indices of ``0..n-1``, seeded, sorted."""
    if not 0.0 < fraction <= 1.0:
        raise OptionError("--fraction", f"must be in (0, 1], got {fraction}")
    if n == 0:
        return []
    k = max(1, round(fraction * n))
    return sorted(np.random.default_rng(seed).choice(n, size=k, replace=False).tolist())


def room_view_images(scene: Scene, nodes: Sequence[str], views: int = 3, *, width: int = 160, height: int = 120) -> list[Any]:
    """Pillow images of the room: at up to ``views`` of its viewpoints (evenly spread over
    ``nodes``), a strip of 4 level views (90 degrees each, 1.5 m up). Empty without geometry."""
    from PIL import Image

    from lingonav.sim.render import RenderConfig, Renderer
    from lingonav.tasks.navnf_sensors import renderable

    g = scene.navgraph
    if not nodes or g is None or not renderable(scene):
        return []
    pick = sorted({round(float(x)) for x in np.linspace(0, len(nodes) - 1, min(views, len(nodes)))})
    idx = [g.index(nodes[i]) for i in pick]
    key = ("navnf_audit_renderer", width, height)
    if key not in scene.cache:
        scene.cache[key] = Renderer(scene, RenderConfig(width=width, height=height, hfov_deg=90.0, camera_height=1.5, outputs=("rgb",)))
    pano = scene.cache[key].render_panorama(g.positions[idx, :2], np.zeros(len(idx)), 4)["rgb"]  # (n, 4, H, W, 3)
    return [Image.fromarray(np.ascontiguousarray(np.concatenate(list(p), axis=1)), "RGB") for p in pano]


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def write_audit_sample(
    episodes: Sequence[Any], scenes: Mapping[str, Scene], out: str | Path, *, fraction: float = 0.05, seed: int = 0,
    views: int = 3, meta: Mapping[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Check every infeasible rewrite, write the rating sample (module docstring) under ``out``;
    returns ``audit.json``'s content."""
    checks = check_rewrites(episodes, scenes, meta)
    if not checks:
        raise OptionError("episodes", "no infeasible episodes to audit")
    summary = audit_rewrites(checks, meta)
    pick = sample_indices(len(checks), fraction, seed)
    root = Path(out)
    (root / "images").mkdir(parents=True, exist_ok=True)
    by_id = {e.episode_id: e for e in episodes}
    rows = []
    for i in pick:
        c = checks[i]
        ep = by_id[c.episode_id]
        files = []
        for k, img in enumerate(room_view_images(scenes[c.scene_id], list(getattr(ep, "room_nodes", []) or []), views)):
            rel = f"images/{_safe(c.episode_id)}_{k}.png"
            img.save(root / rel, format="PNG")
            files.append(rel)
        rows.append((c, files))
    with (root / "audit.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for c, files in rows:
            w.writerow([c.episode_id, c.scene_id, c.room, c.room_type, c.backend, c.original_instruction, c.instruction,
                        c.original_object, c.new_object, c.verb, int(c.readable), int(c.present), ";".join(c.matching_annotations),
                        "" if c.verb_fits is None else int(c.verb_fits), ";".join(files), "", "", ""])  # fmt: skip
    (root / "audit.html").write_text(_html(rows, summary, fraction, seed), encoding="utf-8")
    payload = {"summary": summary, "sample": {"fraction": fraction, "seed": seed, "size": len(rows), "population": len(checks),
                                              "episode_ids": [c.episode_id for c, _ in rows]},
               "files": {"csv": "audit.csv", "html": "audit.html", "images": sum(len(f) for _, f in rows)}}  # fmt: skip
    (root / "audit.json").write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
    return payload


def _html(rows: Sequence[tuple[RewriteCheck, list[str]]], summary: Mapping[str, Any], fraction: float, seed: int) -> str:
    e = html.escape
    a = summary["all"]

    def pct(x: float) -> str:
        return "-" if not np.isfinite(x) else f"{100 * x:.1f}%"

    head = (f"<h1>NAV-NF rewrite audit</h1><p>Sample: {len(rows)} of {a['rewrites']} infeasible rewrites ({pct(fraction)}, seed {seed}). "
            f"Independent checks over all rewrites: new object present in the room's annotations {pct(a['present_rate'])}, "
            f"unreadable {pct(a['unreadable_rate'])}, verb does not fit {pct(a['verb_misfit_rate'])} (of {a['verb_judged']} judged).")
    if "llm_answers" in summary:
        la = summary["llm_answers"]
        head += f" LLM rewriter {e(str(la['model']))}: {la['unparsable']} of {la['answers']} answers unparsable ({pct(la['unparsable_rate'])})."
    head += ("</p><p>Rate each row in <code>audit.csv</code>: <code>rating_object_absent</code> (1 if the new object is not "
             "in the room shown, 0 if it is), <code>rating_verb_fits</code> (1/0), <code>rating_notes</code>.</p>")  # fmt: skip
    out = ["<!doctype html><html><head><meta charset='utf-8'><title>NAV-NF rewrite audit</title>",
           ("<style>body{font-family:sans-serif}td{vertical-align:top;border-bottom:1px solid #ccc;padding:4px}"
            ".flag{color:#b00;font-weight:bold}img{display:block;margin:2px 0}</style></head><body>"), head,
           "<table><tr><th>episode</th><th>instructions</th><th>checks</th><th>the room's views</th></tr>"]  # fmt: skip
    for c, files in rows:
        present = f"<span class='flag'>yes: {e(', '.join(c.matching_annotations))}</span>" if c.present else "no"
        fits = "not judged" if c.verb_fits is None else ("yes" if c.verb_fits else "<span class='flag'>no</span>")
        imgs = "".join(f"<img src='{e(f)}' alt='{e(f)}'>" for f in files) or "(no geometry to render)"
        out.append(
            f"<tr><td>{e(c.episode_id)}<br>{e(c.scene_id)}, room {c.room} ({e(c.room_type)})<br>backend: {e(c.backend)}</td>"
            f"<td><b>original:</b> {e(c.original_instruction)}<br><b>rewritten:</b> {e(c.instruction)}</td>"
            f"<td>new object: <b>{e(c.new_object)}</b> (was {e(c.original_object)})<br>verb: {e(c.verb) or '<span class=flag>unreadable</span>'}"
            f"<br>in the room's annotations: {present}<br>verb fits: {fits}</td><td>{imgs}</td></tr>"
        )  # fmt: skip
    out.append("</table></body></html>")
    return "\n".join(out)

"""NAV-NF's Set-of-Mark VLM baseline: numbered marks drawn on the candidate views, one mark chosen by a vision model.

Every step :class:`SetOfMarkVLMAgent` (``"som_vlm"``, non-privileged: ``act(observations)``)
reads the NAV-NF observations with the optional candidate views
(:class:`lingonav.tasks.navnf_sensors.CandidateViewConfig`; :func:`with_candidate_views` turns
them on for a sensor configuration, so no other agent pays for the renders), and:

1. numbers the marks (:func:`build_marks`): ``1 .. K`` the navigable candidates in their listed
   order, then ``K + 1 ..`` the agents' detections (the detector *sensor*, never the
   verifier's detector or the ground truth) that show a box in at least one candidate view,
   highest score first;
2. draws them with Pillow on each candidate's view (:func:`marked_views`): a yellow label with
   black digits at each candidate's floor point (clipped to the image; near candidates sit at
   the bottom edge), a blue box with a white label around each detection's box. The digits are
   a built-in 3 x 5 pixel font drawn as rectangles (no font file, no antialiasing), so the same
   observations give the same pixels on any install, and so the same replay keys
   (:mod:`lingonav.language.chatlog` keys images by their decoded pixels);
3. sends the instruction, the step history and the marks' legend (viewpoints: angle, distance,
   visited; objects: the detector's label, score, distance and bearing) as text, followed by one
   PNG per candidate view as a ``data:image/png;base64,...`` URL in an OpenAI chat-completions
   ``image_url`` content part (:meth:`SoMPlanner.content`), to any OpenAI-compatible vision
   server through :class:`lingonav.language.rewriter.ChatClient` (timeouts, retries, failures
   counted by kind, :class:`~lingonav.language.chatlog.ChatLog` record / replay);
4. parses the answer (:func:`parse_mark`): ``"3"``, ``"mark 3"``, ``"Mark #3."``, ``"**3**"``,
   ``{"mark": 3}``, a final line ``"Answer: 3"`` after some reasoning, or ``"NOT_FOUND"`` /
   ``"not found"``; anything else is retried (counted as ``schema``; a number that is no mark as
   ``rules``), and after the last attempt the agent takes its safe action
   (``fallback="rule"``, default: the LLM-only rule planner's action for that step,
   :func:`lingonav.agents.navnf_agents.plan_from_text`; ``"not_found"``), counted in
   :attr:`SetOfMarkVLMAgent.fallbacks`.

The chosen mark becomes the action: a viewpoint mark moves there (on the episode's last step:
NOT_FOUND), an object mark is STOP (found, here), NOT_FOUND is NOT_FOUND.
"""

from __future__ import annotations

import base64
import dataclasses
import io
import re
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.agents.llm_planner import FALLBACKS, PlannerStats, history_lines
from lingonav.agents.navnf_agents import (
    _angle_words,
    _MemoryAgent,
    describe_observation,
    plan_from_text,
)
from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.navnf_sensors import (
    CANDIDATE_VIEW_KEYS,
    CandidateViewConfig,
    NavNFSensorConfig,
)

#: Label colours: viewpoint marks (background, digits), object marks (box and background, digits).
VIEWPOINT_COLOURS = ((255, 221, 0), (0, 0, 0))
OBJECT_COLOURS = ((30, 110, 255), (255, 255, 255))
#: Pixels per glyph pixel of the digits (3 x 5 glyphs: 9 x 15 pixels at 3).
DIGIT_SCALE = 3

# A 3 x 5 pixel font for the mark numbers (rows top to bottom, "1" = ink).
_GLYPHS = {
    "0": ("111", "101", "101", "101", "111"), "1": ("010", "110", "010", "010", "111"),
    "2": ("111", "001", "111", "100", "111"), "3": ("111", "001", "111", "001", "111"),
    "4": ("101", "101", "111", "001", "001"), "5": ("111", "100", "111", "001", "111"),
    "6": ("111", "100", "111", "101", "111"), "7": ("111", "001", "010", "010", "010"),
    "8": ("111", "101", "111", "101", "111"), "9": ("111", "101", "111", "001", "111"),
}  # fmt: skip


@dataclass(frozen=True)
class Mark:
    """One numbered mark: ``number`` (from 1), ``kind`` ``"viewpoint"`` (``column``: the
    candidate column, ``listed``: its listed index) or ``"object"`` (``detection``: its row in
    the ``detection_*`` observations), and its legend line ``text``."""

    number: int
    kind: str
    column: int = -1
    listed: int = -1
    detection: int = -1
    text: str = ""


def with_candidate_views(sensors: NavNFSensorConfig | None = None, views: CandidateViewConfig | None = None) -> NavNFSensorConfig:
    """``sensors`` (default: a fresh :class:`NavNFSensorConfig`) with the candidate views on
    (same detector, camera, recogniser)."""
    base = sensors if sensors is not None else NavNFSensorConfig()
    return dataclasses.replace(base, candidate_views=views or base.candidate_views or CandidateViewConfig())


def wants_candidate_views(agent: Any) -> bool:
    """Whether ``agent`` asks for the candidate views (its ``sensor_requests`` names them)."""
    return "candidate_views" in tuple(getattr(agent, "sensor_requests", ()))


def build_marks(observations: Mapping[str, np.ndarray], b: int, view: Any, visited: Collection[int] = ()) -> list[Mark]:
    """The marks of slot ``b`` (module docstring): candidates first, then the boxed detections."""
    marks = []
    for i, c in enumerate(view.candidates):
        text = f"viewpoint, {_angle_words(c.rel_heading)}, {c.distance:.1f} m" + (", visited" if c.node in visited else "")
        marks.append(Mark(i + 1, "viewpoint", column=c.j, listed=i, text=text))
    boxes = observations["detection_box"][b]
    cols = [c.j for c in view.candidates]
    dm = np.asarray(observations["detection_mask"][b], dtype=bool)
    for i in np.flatnonzero(dm):
        if not cols or not (boxes[i, cols, 0] >= 0).any():
            continue
        name = str(observations["detection_name"][b, i])
        text = (f"object box, detector label '{name}', score {float(observations['detection_score'][b, i]):.2f}, "
                f"{float(observations['detection_depth'][b, i]):.1f} m, {_angle_words(float(observations['detection_heading'][b, i]))}")  # fmt: skip
        marks.append(Mark(len(marks) + 1, "object", detection=int(i), text=text))
    return marks


def unmarked_detections(observations: Mapping[str, np.ndarray], b: int, marks: Sequence[Mark]) -> list[str]:
    """Detections of slot ``b`` that no candidate view shows (no mark), as legend text."""
    boxed = {m.detection for m in marks if m.kind == "object"}
    dm = np.asarray(observations["detection_mask"][b], dtype=bool)
    return [f"'{observations['detection_name'][b, i]}' (score {float(observations['detection_score'][b, i]):.2f}, "
            f"{float(observations['detection_depth'][b, i]):.1f} m, {_angle_words(float(observations['detection_heading'][b, i]))})"
            for i in np.flatnonzero(dm) if int(i) not in boxed]  # fmt: skip


def _label_size(text: str, scale: int = DIGIT_SCALE) -> tuple[int, int]:
    return (len(text) * 4 - 1) * scale + 2 * scale, 5 * scale + 2 * scale


def draw_label(draw: Any, x: int, y: int, text: str, colours: tuple[tuple[int, int, int], tuple[int, int, int]],
               scale: int = DIGIT_SCALE) -> None:  # fmt: skip
    """A filled label with ``text`` (digits) at top-left ``(x, y)``, drawn as rectangles only."""
    bg, fg = colours
    w, h = _label_size(text, scale)
    draw.rectangle((x, y, x + w - 1, y + h - 1), fill=bg)
    cx = x + scale
    for ch in text:
        for r, row in enumerate(_GLYPHS[ch]):
            for c, bit in enumerate(row):
                if bit == "1":
                    px, py = cx + c * scale, y + scale + r * scale
                    draw.rectangle((px, py, px + scale - 1, py + scale - 1), fill=fg)
        cx += 4 * scale


def _place(x: int, y: int, lw: int, lh: int, w: int, h: int, placed: list[tuple[int, int, int, int]]) -> tuple[int, int]:
    """The top-left of a ``lw x lh`` label nearest ``(x, y)`` that overlaps no label in ``placed``
    (tried: up, down, left, right by whole label sizes), clipped to the image; added to ``placed``."""
    def clip(px: int, py: int) -> tuple[int, int]:
        return int(np.clip(px, 0, w - lw)), int(np.clip(py, 0, h - lh))

    def free(px: int, py: int) -> bool:
        return all(px + lw <= a or a + c <= px or py + lh <= b or b + d <= py for a, b, c, d in placed)

    best = clip(x, y)
    for r in range(6):
        for dx, dy in ((0, -r), (0, r), (-r, 0), (r, 0), (-r, -r), (r, -r)):
            px, py = clip(x + dx * (lw + 1), y + dy * (lh + 1))
            if free(px, py):
                placed.append((px, py, lw, lh))
                return px, py
    placed.append((*best, lw, lh))
    return best


def marked_views(observations: Mapping[str, np.ndarray], b: int, marks: Sequence[Mark]) -> list[tuple[Mark, Any]]:
    """One Pillow image per viewpoint mark: the view toward that candidate with every object box
    it shows and every candidate's floor point inside it marked. Boxes are drawn first; the
    viewpoint labels are placed at their floor points, then the object labels at their boxes'
    top-left corners, each moved by whole label sizes until it overlaps no other label."""
    from PIL import Image, ImageDraw

    rgb = observations["candidate_rgb"][b]
    pts = observations["candidate_point"][b]
    boxes = observations["detection_box"][b]
    vp = [m for m in marks if m.kind == "viewpoint"]
    objs = [m for m in marks if m.kind == "object"]
    out = []
    for m in vp:
        k = m.column
        img = Image.fromarray(np.ascontiguousarray(rgb[k]), "RGB")
        w, h = img.size
        d = ImageDraw.Draw(img)
        placed: list[tuple[int, int, int, int]] = []
        labels = []
        shown = [(o, tuple(int(v) for v in boxes[o.detection, k])) for o in objs if boxes[o.detection, k, 0] >= 0]
        for _, (x0, y0, x1, y1) in shown:
            d.rectangle((x0, y0, x1, y1), outline=OBJECT_COLOURS[0], width=2)
        for v in vp:
            x, y = pts[k, v.column]
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            lw, lh = _label_size(str(v.number))
            labels.append((_place(round(float(x)) - lw // 2, round(float(y)) - lh // 2, lw, lh, w, h, placed),
                           str(v.number), VIEWPOINT_COLOURS))  # fmt: skip
        for o, (x0, y0, _, _) in shown:
            lw, lh = _label_size(str(o.number))
            labels.append((_place(x0, y0, lw, lh, w, h, placed), str(o.number), OBJECT_COLOURS))
        for (lx, ly), text, colours in labels:
            draw_label(d, lx, ly, text, colours)
        out.append((m, img))
    return out


def png_data_url(image: Any) -> str:
    """A ``data:image/png;base64,...`` URL of a Pillow image."""
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


_NOT_FOUND = re.compile(r"^(?:(?:final\s+)?answer\s*[:=-]?\s*)?not[\s_-]*found$", re.IGNORECASE)
_MARK = re.compile(r"^(?:(?:final\s+)?answer\s*[:=-]?\s*)?(?:mark\s*(?:number\s*)?#?\s*)?(\d+)$", re.IGNORECASE)


def _clean(line: str) -> str:
    return re.sub(r"^[\s*_`\"'\[(]+|[\s*_`\"'\]).!]+$", "", line.strip())


def parse_mark(text: str, n_marks: int) -> int:
    """The mark a VLM answer chooses (``1 .. n_marks``), or 0 for NOT_FOUND (module docstring).

    Raises :class:`~lingonav.language.rewriter.SchemaError` when the answer names neither a mark
    nor NOT_FOUND, and ``ValueError`` for a number that is not a mark (marks start at 1).
    """
    from lingonav.language.rewriter import SchemaError, parse_json_object

    not_found = -1

    def read(s: str) -> int | None:
        s = _clean(s)
        if _NOT_FOUND.match(s):
            return not_found
        m = _MARK.match(s)
        return int(m.group(1)) if m else None

    value: int | None = None
    obj = parse_json_object(text) if "{" in text else None
    if obj is not None:
        for key in ("mark", "answer", "action", "choice"):
            v = obj.get(key)
            if isinstance(v, bool):
                continue
            if isinstance(v, int):
                value = v
            elif isinstance(v, str):
                value = read(v)
            if value is not None:
                break
    if value is None:
        value = read(text)
    if value is None:
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        value = read(lines[-1]) if len(lines) > 1 else None
    if value is None:
        raise SchemaError(f"the answer names no mark and is not NOT_FOUND: {text.strip()[:80]!r}")
    if value == not_found:
        return 0
    if not 1 <= value <= n_marks:
        raise ValueError(f"mark {value} is not one of 1..{n_marks}" if n_marks else f"mark {value}: there are no marks")
    return value


class SoMPlanner:
    """One vision-model decision per step: the prompt (``prompts/som_*.txt``), the images, the
    parser, the counts (:class:`~lingonav.agents.llm_planner.PlannerStats`).

    Args:
        chat: the :class:`~lingonav.language.rewriter.ChatClient`.
        max_steps: the episode's step limit (told to the model).
        history_steps: earlier steps shown in the prompt.
        fallback: ``"rule"`` or ``"not_found"`` (the agent applies it; the planner counts it).
    """

    role = "set-of-mark"

    def __init__(self, chat: Any, *, max_steps: int = 40, history_steps: int = 12, fallback: str = "rule") -> None:
        from lingonav.language.rewriter import load_prompt

        if fallback not in FALLBACKS:
            raise OptionError("--vlm-fallback", f"must be one of {FALLBACKS}, got {fallback!r}")
        if isinstance(history_steps, bool) or not isinstance(history_steps, int) or history_steps < 0:
            raise OptionError("--vlm-history", f"must be an integer >= 0, got {history_steps!r}")
        self.chat = chat
        self.max_steps = max_steps
        self.history_steps = history_steps
        self.fallback = fallback
        self.system = load_prompt("som_system")
        self.user = load_prompt("som_user")
        self.stats = PlannerStats()

    def content(self, observations: Mapping[str, np.ndarray], b: int, mem: Any, marks: Sequence[Mark]) -> list[dict[str, Any]]:
        """The user message's content parts: the text, then per viewpoint mark a caption and its PNG."""
        legend = [f"  {m.number}: {m.text}" for m in marks] or ["  none"]
        other = unmarked_detections(observations, b, marks)
        if other:
            legend.append("Also detected, outside these views (no mark): " + "; ".join(other))
        views = marked_views(observations, b, marks)
        images = (f"{len(views)} images follow, one per viewpoint mark." if views
                  else "There is no viewpoint to move to (no images).")  # fmt: skip
        text = self.user.format(instruction=mem.instruction, step=mem.steps + 1, max_steps=self.max_steps,
                                history=history_lines(mem, self.history_steps), marks="\n".join(legend), images=images)  # fmt: skip
        parts: list[dict[str, Any]] = [{"type": "text", "text": text}]
        for m, img in views:
            parts.append({"type": "text", "text": f"Image toward viewpoint mark {m.number}:"})
            parts.append({"type": "image_url", "image_url": {"url": png_data_url(img)}})
        return parts

    def ask(self, observations: Mapping[str, np.ndarray], b: int, mem: Any, marks: Sequence[Mark]) -> int | None:
        """The chosen mark (0: NOT_FOUND), or ``None`` (counted) when no attempt gave a valid one."""
        from lingonav.language.rewriter import RewriteError

        self.stats.steps += 1
        parts = self.content(observations, b, mem, marks)
        try:
            value = self.chat.ask_text(self.system, parts, lambda text: parse_mark(text, len(marks)))
        except RewriteError:
            self.stats.fallbacks += 1
            return None
        self.stats.answered += 1
        return int(value)

    def report(self) -> dict[str, Any]:
        """For a result file: role, safe action, history length, :class:`PlannerStats` and the client's report."""
        return {"role": self.role, "fallback": self.fallback, "history_steps": self.history_steps,
                "steps": self.stats.to_dict(), "client": self.chat.report()}  # fmt: skip


class SetOfMarkVLMAgent(_MemoryAgent):
    """The Set-of-Mark VLM baseline (module docstring); non-privileged.

    Args:
        seed: seeds the per-episode random streams.
        max_steps: the episode's step limit.
        vlm_config: the vision server (:class:`lingonav.language.rewriter.LLMConfig`; default:
            the replayed log's, else the environment's).
        chat_log: a :class:`lingonav.language.chatlog.ChatLog` to record or replay every exchange.
        fallback: the safe action after a step without a valid answer, ``"rule"`` or ``"not_found"``.
        history_steps: earlier steps shown in the prompt.

    Its observations must hold the candidate views (:data:`sensor_requests`; run it with
    ``sensors=with_candidate_views(...)``).
    """

    name = "som_vlm"
    #: Optional sensors this agent needs (:func:`with_candidate_views`).
    sensor_requests = ("candidate_views",)

    def __init__(
        self, seed: int = 0, max_steps: int = 40, vlm_config: Any = None, *, chat_log: Any = None, fallback: str = "rule",
        history_steps: int = 12,
    ) -> None:  # fmt: skip
        from lingonav.language.chatlog import resolve_llm_config
        from lingonav.language.rewriter import ChatClient

        super().__init__(seed, max_steps)
        config = vlm_config if vlm_config is not None else resolve_llm_config(log=chat_log)
        self.llm_planner = SoMPlanner(ChatClient(config, log=chat_log), max_steps=max_steps, history_steps=history_steps,
                                      fallback=fallback)  # fmt: skip
        self.chat = self.llm_planner.chat
        self.llm = str(config.model)
        self._obs: Mapping[str, np.ndarray] = {}

    @property
    def fallbacks(self) -> int:
        """Steps that took the safe action (no valid answer)."""
        return self.llm_planner.stats.fallbacks

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        missing = [k for k in CANDIDATE_VIEW_KEYS if k not in observations]
        if missing:
            raise OptionError("sensors", f"the Set-of-Mark agent needs the candidate views ({', '.join(missing)} missing): "
                              "run it with sensors=lingonav.agents.som_vlm.with_candidate_views(sensors)")  # fmt: skip
        self._obs = observations
        try:
            return super().act(observations)
        finally:
            self._obs = {}

    def decide(self, views: dict[int, Any], slots: list[int]) -> list[int]:
        out = []
        for b in slots:
            view, mem = views[b], self.mem[b]
            marks = build_marks(self._obs, b, view, mem.visited)
            choice = self.llm_planner.ask(self._obs, b, mem, marks)
            last = mem.steps >= self.max_steps - 1
            if choice is None:
                rule = self.llm_planner.fallback == "rule"
                plan = plan_from_text(mem.instruction, describe_observation(view, mem), mem.history) if rule else {"action": "not_found"}
                note = "no valid answer; safe action: "
                if plan["action"] == "move" and not last and 0 <= plan["candidate"] < len(view.candidates):
                    choice_mark: Mark | None = next(m for m in marks if m.listed == int(plan["candidate"]))
                elif plan["action"] == "stop":
                    out.append(GraphSim.STOP)
                    mem.log.append(f"  step {mem.steps + 1}: {note}stopped.")
                    continue
                else:
                    choice_mark = None
            else:
                note = ""
                choice_mark = marks[choice - 1] if choice > 0 else None
            if choice_mark is None:
                out.append(GraphSim.NOT_FOUND)
                mem.log.append(f"  step {mem.steps + 1}: {note}answered NOT_FOUND.")
            elif choice_mark.kind == "object":
                out.append(GraphSim.STOP)
                mem.log.append(f"  step {mem.steps + 1}: {note}chose mark {choice_mark.number} ({choice_mark.text}): stopped (found).")
            elif last:
                out.append(GraphSim.NOT_FOUND)
                mem.log.append(f"  step {mem.steps + 1}: {note}chose mark {choice_mark.number} on the last step: NOT_FOUND.")
            else:
                mem.history.append(str(choice_mark.listed))
                out.append(choice_mark.column)
                mem.log.append(f"  step {mem.steps + 1}: {note}chose mark {choice_mark.number} ({choice_mark.text}): moved there.")
        return out


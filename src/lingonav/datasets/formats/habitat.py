"""Habitat PointNav and ObjectNav episode files (``*.json.gz``), with Habitat's axes mapped to lingonav's.

A Habitat PointNav dataset file (``pointnav/<dataset>/v1/<split>/<split>.json.gz`` or one
``content/<scene>.json.gz`` per scene) is ``{"episodes": [...]}`` with::

    {"episode_id": "0", "scene_id": "data/scene_datasets/gibson/Adrian.glb",
     "start_position": [x, y, z], "start_rotation": [qx, qy, qz, qw],
     "goals": [{"position": [x, y, z], "radius": null}],
     "info": {"geodesic_distance": 6.3}, "shortest_paths": null, "start_room": null}

As in habitat-lab's ``PointNavDatasetV1``, when a ``content/`` directory sits beside the split
file, the episodes are those of ``content/*.json.gz`` (the split file then usually holds
``"episodes": []``).

A Habitat ObjectNav file (``objectnav/<mp3d|hm3d>/v1/<split>/<split>.json.gz`` and its
``content/<scene>.json.gz``) has, besides ``episodes``, ``category_to_task_category_id``,
``category_to_mp3d_category_id`` (or ``..._scene_annotation_...``) and ``goals_by_category``:
``{"<scene file name>_<category>": [goal, ...]}``, each goal
``{"position", "radius", "object_id", "object_name", "object_category", "room_id",
"room_name", "view_points": [{"agent_state": {"position", "rotation"}, "iou"}]}``. An episode
has ``"goals": []`` and an ``object_category``; its goals are
``goals_by_category[basename(scene_id) + "_" + object_category]`` (habitat-lab's
``goals_key``). Older files without ``goals_by_category`` carry the goals in each episode.
:func:`load_habitat_objectnav` reads them into :class:`HabitatObjectNavEpisode` s with the goals
resolved; lingonav has no continuous ObjectNav task, so there is no conversion to lingonav
episodes (:func:`pointnav_from_habitat` needs a point goal; VLN-CE files are read by
:mod:`lingonav.datasets.formats.vlnce`). :func:`load_habitat_pointnav` refuses ObjectNav and
VLN-CE files, naming them, instead of reading them as PointNav.

Axes. Habitat is y-up, and an agent with the identity rotation looks along ``-z``. lingonav is
z-up with ``x`` east and ``y`` north, heading 0 facing north, clockwise. The mapping used here,
a proper rotation (determinant +1), is::

    habitat (X, Y, Z) = (x, z, -y)        lingonav (x, y, z) = (X, -Z, Y)

so Habitat's forward ``-Z`` at identity is north (heading 0). A rotation by ``theta`` about
Habitat's ``+Y`` (counter-clockwise seen from above) turns the agent left, so
``heading = -theta``: the quaternion of heading ``h`` is ``(0, sin(-h/2), 0, cos(-h/2))``
(Habitat's ``[x, y, z, w]`` order, scalar last). Reading takes the heading of the rotated
forward vector projected on the floor (so a quaternion with some tilt still reads right).
lingonav's PointNav episodes are 2-D: the height (Habitat ``Y``) of the start is kept on the
:class:`HabitatEpisode`, not on the :class:`PointNavEpisode`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from lingonav.datasets.episodes import read_text, write_text
from lingonav.datasets.formats.records import Skipped, habitat_kind, parse_records
from lingonav.errors import FormatError
from lingonav.tasks.episode import PointNavEpisode


def to_habitat_position(x: float, y: float, height: float = 0.0) -> list[float]:
    """lingonav ``(x, y)`` at ``height`` -> Habitat ``[X, Y, Z] = [x, height, -y]``."""
    return [float(x), float(height), -float(y) + 0.0]  # + 0.0 turns -0.0 into 0.0


def from_habitat_position(p: Any) -> tuple[float, float, float]:
    """Habitat ``[X, Y, Z]`` -> lingonav ``(x, y, height) = (X, -Z, Y)``."""
    return float(p[0]), -float(p[2]) + 0.0, float(p[1])


def heading_to_quaternion(heading: float) -> list[float]:
    """The Habitat ``[x, y, z, w]`` rotation of an upright agent with lingonav ``heading``."""
    half = -float(heading) / 2.0
    return [0.0, math.sin(half), 0.0, math.cos(half)]


def quaternion_to_heading(q: Any) -> float:
    """lingonav heading in ``[0, 2 pi)`` of a Habitat ``[x, y, z, w]`` rotation.

    The agent's forward ``(0, 0, -1)`` is rotated, mapped to lingonav axes and its floor
    direction taken: ``heading = atan2(east, north)``.
    """
    f = Rotation.from_quat(np.asarray(q, dtype=float)).apply([0.0, 0.0, -1.0])
    east, north = f[0], -f[2]
    if math.hypot(east, north) < 1e-9:
        raise ValueError("the rotation points the agent straight up or down; it has no heading")
    return float(math.atan2(east, north) % (2 * math.pi))


def scene_name(scene_id: str) -> str:
    """The scene name of a Habitat ``scene_id``: its file stem (``".../Adrian.glb"`` -> ``"Adrian"``)."""
    name = PurePosixPath(scene_id.replace("\\", "/")).name
    for suffix in (".basis.glb", ".glb", ".ply", ".navmesh"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


@dataclass
class HabitatEpisode:
    """One Habitat PointNav episode in Habitat's own coordinates.

    Attributes:
        episode_id, scene_id: as in the file (``scene_id`` is usually a ``.glb`` path).
        start_position: ``[X, Y, Z]``, y-up.
        start_rotation: ``[x, y, z, w]`` quaternion.
        goals: ``[{"position": [X, Y, Z], "radius": r or None}, ...]``.
        geodesic_distance: ``info["geodesic_distance"]`` (metres).
        extra: every other field (``info`` minus the distance under ``"info"``, ``shortest_paths``...).
    """

    episode_id: str
    scene_id: str
    start_position: list[float]
    start_rotation: list[float]
    goals: list[dict[str, Any]]
    geodesic_distance: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        extra = dict(self.extra)
        info = dict(extra.pop("info", {}) or {})
        info["geodesic_distance"] = self.geodesic_distance
        d: dict[str, Any] = {
            "episode_id": self.episode_id, "scene_id": self.scene_id,
            "start_position": list(self.start_position), "start_rotation": list(self.start_rotation),
            "info": info, "goals": [dict(g) for g in self.goals],
        }
        d.update(extra)
        return d

    @property
    def scan(self) -> str:
        """The scene name: the file stem of ``scene_id`` (``".../Adrian.glb"`` -> ``"Adrian"``)."""
        return scene_name(self.scene_id)


def _episode_head(item: Any, k: int, extra: tuple[str, ...], *, source: str) -> tuple[str | int, list[float], list[float]]:
    """``(episode_id, start_position, start_rotation)`` of episode record ``k``, checked: an
    object with ``episode_id`` (string or integer), a non-empty ``scene_id``, 3 + 4 numbers, and
    the ``extra`` fields present. Errors name ``source``, the record and the field."""
    if not isinstance(item, dict):
        raise FormatError("expected an object", path=source, record=k)
    for key in ("episode_id", "scene_id", "start_position", "start_rotation", *extra):
        if key not in item:
            raise FormatError("missing field", path=source, record=k, field=key)
    eid = item["episode_id"]
    if isinstance(eid, bool) or not isinstance(eid, (str, int)):
        raise FormatError(f"expected a string or integer, got {eid!r}", path=source, record=k, field="episode_id")
    if not isinstance(item["scene_id"], str) or not item["scene_id"]:
        raise FormatError("expected a non-empty string", path=source, record=k, field="scene_id")
    start = _vec(item["start_position"], 3, source=source, record=k, fld="start_position")
    rot = _vec(item["start_rotation"], 4, source=source, record=k, fld="start_rotation")
    return eid, start, rot


def _vec(value: Any, n: int, *, source: str, record: int, fld: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise FormatError(f"expected {n} numbers", path=source, record=record, field=fld)
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise FormatError(f"expected finite numbers, got {v!r}", path=source, record=record, field=fld)
        out.append(float(v))
    return out


def parse_habitat_pointnav(
    data: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None
) -> list[HabitatEpisode]:
    """Validate a parsed PointNav file (``{"episodes": [...]}``) and return its episodes.

    Required: ``episode_id`` (str or int), ``scene_id`` (str), ``start_position`` (3 numbers),
    ``start_rotation`` (4 numbers, a non-zero quaternion), ``goals`` (non-empty list of
    ``{"position": 3 numbers, "radius": number or null}``). ``info.geodesic_distance`` is
    optional (0 when absent).
    """
    if not isinstance(data, dict) or "episodes" not in data:
        raise FormatError("expected an object with 'episodes'", path=source, field="episodes")
    if not isinstance(data["episodes"], list):
        raise FormatError("expected a list", path=source, field="episodes")

    def one(k: int, item: Any) -> HabitatEpisode:
        eid, start, rot = _episode_head(item, k, ("goals",), source=source)
        if math.sqrt(sum(v * v for v in rot)) < 1e-9:
            raise FormatError("zero quaternion", path=source, record=k, field="start_rotation")
        goals = item["goals"]
        if not isinstance(goals, list) or not goals:
            raise FormatError("expected a non-empty list of goals", path=source, record=k, field="goals")
        parsed_goals = []
        for t, g in enumerate(goals):
            fld = f"goals[{t}]"
            if not isinstance(g, dict) or "position" not in g:
                raise FormatError("expected an object with 'position'", path=source, record=k, field=fld)
            pos = _vec(g["position"], 3, source=source, record=k, fld=f"{fld}.position")
            radius = g.get("radius")
            if radius is not None:
                radius = _vec([radius], 1, source=source, record=k, fld=f"{fld}.radius")[0]
            parsed_goals.append({**g, "position": pos, "radius": radius})
        info = item.get("info") or {}
        if not isinstance(info, dict):
            raise FormatError("expected an object", path=source, record=k, field="info")
        geo = info.get("geodesic_distance", 0.0)
        geo = _vec([geo], 1, source=source, record=k, fld="info.geodesic_distance")[0]
        extra = {key: v for key, v in item.items() if key not in ("episode_id", "scene_id", "start_position", "start_rotation", "goals", "info")}
        rest = {key: v for key, v in info.items() if key != "geodesic_distance"}
        if rest:
            extra["info"] = rest
        return HabitatEpisode(str(eid), item["scene_id"], start, rot, parsed_goals, geo, extra)

    return parse_records(data["episodes"], one, skip_bad=skip_bad, skipped=skipped)


def _read_json_file(p: Path) -> Any:
    text = read_text(p)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None


def content_files(path: str | PathLike[str]) -> list[Path]:
    """The per-scene ``content/*.json.gz`` files beside a Habitat split file (empty when there is no ``content/``)."""
    d = Path(path).parent / "content"
    return sorted(d.glob("*.json.gz")) if d.is_dir() else []


_OTHER_FORMAT = {
    "vlnce": ("a VLN-CE (R2R-CE / RxR-CE) episode file", "read it with lingonav.datasets.formats.vlnce.load_vlnce_episodes"),
    "habitat_objectnav": ("a Habitat ObjectNav episode file", "read it with load_habitat_objectnav"),
    "lingonav_episodes": ("a lingonav episode file", "read it with lingonav.datasets.episodes.read_episodes"),
}


def _expect_kind(data: Any, p: Path, kind: str) -> None:
    found = habitat_kind(data, p) if isinstance(data, dict) else kind
    if found != kind:
        what, hint = _OTHER_FORMAT[found]
        raise FormatError(f"this is {what}, not {kind.replace('_', ' ')}", path=p, hint=hint)


def load_habitat_pointnav(
    path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None
) -> list[HabitatEpisode]:
    """Read a Habitat PointNav ``.json.gz`` (or ``.json``) episode file.

    With a ``content/`` directory beside it, the episodes of every ``content/*.json.gz``
    (sorted by name) are read instead, as habitat-lab does. A VLN-CE or ObjectNav file is
    refused with an error naming it.
    """
    p = Path(path)
    data = _read_json_file(p)
    _expect_kind(data, p, "habitat_pointnav")
    parts = content_files(p)
    if not parts:
        return parse_habitat_pointnav(data, source=str(p), skip_bad=skip_bad, skipped=skipped)
    out: list[HabitatEpisode] = []
    for c in parts:
        cdata = _read_json_file(c)
        _expect_kind(cdata, c, "habitat_pointnav")
        out += parse_habitat_pointnav(cdata, source=str(c), skip_bad=skip_bad, skipped=skipped)
    return out


def write_habitat_pointnav(episodes: Iterable[HabitatEpisode], path: str | PathLike[str]) -> Path:
    """Write ``{"episodes": [...]}`` (gzipped with a fixed header when the name ends in ``.gz``)."""
    data = {"episodes": [e.to_dict() for e in episodes]}
    return write_text(path, json.dumps(data, separators=(",", ":")) + "\n")


# --- ObjectNav ------------------------------------------------------------------------------
@dataclass
class HabitatObjectNavEpisode:
    """One Habitat ObjectNav episode in Habitat's coordinates, with its goals resolved.

    Attributes:
        episode_id, scene_id: as in the file.
        object_category: the target category (``"chair"``).
        start_position, start_rotation: ``[X, Y, Z]`` and ``[x, y, z, w]``.
        goals: the category's goal objects in this scene: dicts with ``position`` (3 numbers),
            ``object_id``, ``object_category``, ``view_points`` (each ``{"agent_state":
            {"position", "rotation"}, "iou"}``) and the file's other goal fields.
        geodesic_distance: ``info["geodesic_distance"]`` (0 when absent).
        extra: every other episode field (``info`` minus the distance, ``shortest_paths``, ...).
    """

    episode_id: str
    scene_id: str
    object_category: str
    start_position: list[float]
    start_rotation: list[float]
    goals: list[dict[str, Any]]
    geodesic_distance: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def goals_key(self) -> str:
        """habitat-lab's key into ``goals_by_category``: ``"<scene file name>_<category>"``."""
        return f"{PurePosixPath(self.scene_id).name}_{self.object_category}"

    @property
    def scan(self) -> str:
        """The scene name (file stem of ``scene_id``)."""
        return scene_name(self.scene_id)


@dataclass
class HabitatObjectNavData:
    """What an ObjectNav file (or split with ``content/``) holds."""

    episodes: list[HabitatObjectNavEpisode]
    category_to_task_category_id: dict[str, int] = field(default_factory=dict)
    category_to_scene_annotation_category_id: dict[str, int] = field(default_factory=dict)
    goals_by_category: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    @property
    def categories(self) -> list[str]:
        """Target categories: those of the category table, or of the episodes when it is absent."""
        return sorted(self.category_to_task_category_id or {e.object_category for e in self.episodes})


def _category_map(value: Any, *, source: str, fld: str) -> dict[str, int]:
    if not isinstance(value, dict):
        raise FormatError("expected an object {category: id}", path=source, field=fld)
    out = {}
    for k, v in value.items():
        if isinstance(v, bool) or not isinstance(v, int):
            raise FormatError(f"expected an integer id, got {v!r}", path=source, record=k, field=fld)
        out[str(k)] = v
    return out


def _parse_goal(g: Any, *, source: str, record: int | str, fld: str) -> dict[str, Any]:
    if not isinstance(g, dict) or "position" not in g:
        raise FormatError("expected a goal object with 'position'", path=source, record=record, field=fld)
    out = dict(g)
    out["position"] = _vec(g["position"], 3, source=source, record=record, fld=f"{fld}.position")
    views = g.get("view_points") or []
    if not isinstance(views, list):
        raise FormatError("expected a list", path=source, record=record, field=f"{fld}.view_points")
    parsed = []
    for t, v in enumerate(views):
        vf = f"{fld}.view_points[{t}]"
        state = v.get("agent_state") if isinstance(v, dict) else None
        if not isinstance(state, dict) or "position" not in state:
            raise FormatError("expected {'agent_state': {'position', 'rotation'}, 'iou'}", path=source, record=record, field=vf)
        parsed.append({**v, "agent_state": {**state, "position": _vec(state["position"], 3, source=source, record=record, fld=f"{vf}.agent_state.position")}})
    out["view_points"] = parsed
    return out


def parse_habitat_objectnav(
    data: Any, *, source: str = "<memory>", skip_bad: bool = False, skipped: Skipped | None = None,
    categories: HabitatObjectNavData | None = None,
) -> HabitatObjectNavData:
    """Validate a parsed ObjectNav file and return its episodes with their goals resolved.

    Required per episode: ``episode_id``, ``scene_id``, ``start_position`` (3 numbers),
    ``start_rotation`` (4), and an ``object_category`` (or, in files without
    ``goals_by_category``, inline goals whose first has one). ``goals_by_category`` must hold
    the episode's :attr:`HabitatObjectNavEpisode.goals_key` with at least one goal.
    ``categories``: the category tables of the split file, for a content file that lacks them.
    """
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise FormatError("expected an object with an 'episodes' list", path=source, field="episodes")
    out = HabitatObjectNavData([])
    if categories is not None:
        out.category_to_task_category_id = dict(categories.category_to_task_category_id)
        out.category_to_scene_annotation_category_id = dict(categories.category_to_scene_annotation_category_id)
    if "category_to_task_category_id" in data:
        out.category_to_task_category_id = _category_map(data["category_to_task_category_id"], source=source, fld="category_to_task_category_id")
    for key in ("category_to_scene_annotation_category_id", "category_to_mp3d_category_id"):
        if key in data:
            out.category_to_scene_annotation_category_id = _category_map(data[key], source=source, fld=key)
    gbc = data.get("goals_by_category")
    if gbc is not None:
        if not isinstance(gbc, dict):
            raise FormatError("expected an object {'<scene>_<category>': [goals]}", path=source, field="goals_by_category")
        for key, goals in gbc.items():
            if not isinstance(goals, list):
                raise FormatError("expected a list of goals", path=source, record=key, field="goals_by_category")
            out.goals_by_category[str(key)] = [_parse_goal(g, source=source, record=key, fld=f"goals_by_category[{t}]") for t, g in enumerate(goals)]

    def one(k: int, item: Any) -> HabitatObjectNavEpisode:
        eid, start, rot = _episode_head(item, k, (), source=source)
        inline = item.get("goals") or []
        if not isinstance(inline, list):
            raise FormatError("expected a list", path=source, record=k, field="goals")
        cat = item.get("object_category")
        if cat is None and inline and isinstance(inline[0], dict):
            cat = inline[0].get("object_category")
        if not isinstance(cat, str) or not cat:
            raise FormatError("expected the target category (a non-empty string)", path=source, record=k, field="object_category")
        ep = HabitatObjectNavEpisode(str(eid), item["scene_id"], cat, start, rot, [])
        if inline:
            ep.goals = [_parse_goal(g, source=source, record=k, fld=f"goals[{t}]") for t, g in enumerate(inline)]
        else:
            goals = out.goals_by_category.get(ep.goals_key)
            if not goals:
                raise FormatError(
                    f"no goals for {ep.goals_key!r} in goals_by_category", path=source, record=k, field="object_category",
                    hint="ObjectNav goals are looked up by '<scene file name>_<object_category>'",
                )
            ep.goals = goals
        info = item.get("info") or {}
        if not isinstance(info, dict):
            raise FormatError("expected an object", path=source, record=k, field="info")
        ep.geodesic_distance = _vec([info.get("geodesic_distance", 0.0)], 1, source=source, record=k, fld="info.geodesic_distance")[0]
        known = ("episode_id", "scene_id", "start_position", "start_rotation", "goals", "info", "object_category")
        ep.extra = {key: v for key, v in item.items() if key not in known}
        rest = {key: v for key, v in info.items() if key != "geodesic_distance"}
        if rest:
            ep.extra["info"] = rest
        return ep

    out.episodes = parse_records(data["episodes"], one, skip_bad=skip_bad, skipped=skipped)
    return out


def load_habitat_objectnav(
    path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None
) -> HabitatObjectNavData:
    """Read a Habitat ObjectNav split file, with its ``content/*.json.gz`` when that directory exists.

    The split file's category tables apply to content files that lack them; the goals of
    each content file are its own ``goals_by_category``. A PointNav or VLN-CE file is refused.
    """
    p = Path(path)
    data = _read_json_file(p)
    _expect_kind(data, p, "habitat_objectnav")
    top = parse_habitat_objectnav(data, source=str(p), skip_bad=skip_bad, skipped=skipped)
    parts = content_files(p)
    if not parts:
        return top
    for c in parts:
        part = parse_habitat_objectnav(_read_json_file(c), source=str(c), skip_bad=skip_bad, skipped=skipped, categories=top)
        top.episodes += part.episodes
        top.goals_by_category.update(part.goals_by_category)
        top.category_to_task_category_id = top.category_to_task_category_id or part.category_to_task_category_id
        top.category_to_scene_annotation_category_id = (
            top.category_to_scene_annotation_category_id or part.category_to_scene_annotation_category_id
        )
    return top


# --- lingonav episodes ---------------------------------------------------------------------
def pointnav_from_habitat(episodes: Iterable[HabitatEpisode], *, split: str = "train") -> list[PointNavEpisode]:
    """lingonav :class:`PointNavEpisode` s (``scene_id`` = :attr:`HabitatEpisode.scan`; first goal).

    ``euclidean_distance`` is the floor-plane distance from start to goal.
    """
    out = []
    for e in episodes:
        sx, sy, _ = from_habitat_position(e.start_position)
        gx, gy, _ = from_habitat_position(e.goals[0]["position"])
        try:
            heading = quaternion_to_heading(e.start_rotation)
        except ValueError as err:
            raise FormatError(str(err), record=e.episode_id, field="start_rotation") from None
        out.append(
            PointNavEpisode(
                episode_id=e.episode_id, scene_id=e.scan, split=split,
                start_position=(sx, sy), start_heading=heading, goal_position=(gx, gy),
                geodesic_distance=e.geodesic_distance, euclidean_distance=float(math.hypot(gx - sx, gy - sy)),
            )
        )
    return out


def habitat_from_pointnav(
    episodes: Iterable[PointNavEpisode], *, height: float = 0.0, goal_radius: float | None = None,
    scene_path: str = "{scene_id}",
) -> list[HabitatEpisode]:
    """Habitat episodes of lingonav PointNav episodes.

    Args:
        height: Habitat ``Y`` of start and goal (lingonav houses have one floor at 0).
        goal_radius: written as each goal's ``radius`` (Habitat's PointNav leaves it null and
            uses the task's success distance).
        scene_path: ``scene_id`` template, e.g. ``"data/scene_datasets/lingonav/{scene_id}.glb"``.

    The records have exactly the fields of habitat-lab's ``NavigationEpisode``
    (``PointNavDatasetV1`` builds one from each with ``NavigationEpisode(**record)``), but
    lingonav writes **no scene asset**: ``scene_id`` names a lingonav scene, for which there is
    no ``.glb`` mesh or ``.navmesh``, so habitat-sim cannot load it.
    """
    out = []
    for e in episodes:
        out.append(
            HabitatEpisode(
                episode_id=e.episode_id, scene_id=scene_path.format(scene_id=e.scene_id),
                start_position=to_habitat_position(*e.start_position, height),
                start_rotation=heading_to_quaternion(e.start_heading),
                goals=[{"position": to_habitat_position(*e.goal_position, height), "radius": goal_radius}],
                geodesic_distance=float(e.geodesic_distance),
                extra={"shortest_paths": None, "start_room": None},
            )
        )
    return out

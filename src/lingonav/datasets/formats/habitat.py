"""Habitat PointNav episode files (``*.json.gz``), with Habitat's axes mapped to lingonav's.

A Habitat PointNav dataset file (``pointnav/<dataset>/v1/<split>/<split>.json.gz`` or one
``content/<scene>.json.gz`` per scene) is ``{"episodes": [...]}`` with::

    {"episode_id": "0", "scene_id": "data/scene_datasets/gibson/Adrian.glb",
     "start_position": [x, y, z], "start_rotation": [qx, qy, qz, qw],
     "goals": [{"position": [x, y, z], "radius": null}],
     "info": {"geodesic_distance": 6.3}, "shortest_paths": null, "start_room": null}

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
from lingonav.datasets.formats.check import Skipped, parse_records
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
        name = PurePosixPath(self.scene_id.replace("\\", "/")).name
        for suffix in (".basis.glb", ".glb", ".ply", ".navmesh"):
            if name.endswith(suffix):
                return name[: -len(suffix)]
        return name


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
        if not isinstance(item, dict):
            raise FormatError("expected an object", path=source, record=k)
        for key in ("episode_id", "scene_id", "start_position", "start_rotation", "goals"):
            if key not in item:
                raise FormatError("missing field", path=source, record=k, field=key)
        eid = item["episode_id"]
        if isinstance(eid, bool) or not isinstance(eid, (str, int)):
            raise FormatError(f"expected a string or integer, got {eid!r}", path=source, record=k, field="episode_id")
        if not isinstance(item["scene_id"], str) or not item["scene_id"]:
            raise FormatError("expected a non-empty string", path=source, record=k, field="scene_id")
        start = _vec(item["start_position"], 3, source=source, record=k, fld="start_position")
        rot = _vec(item["start_rotation"], 4, source=source, record=k, fld="start_rotation")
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


def load_habitat_pointnav(
    path: str | PathLike[str], *, skip_bad: bool = False, skipped: Skipped | None = None
) -> list[HabitatEpisode]:
    """Read a Habitat PointNav ``.json.gz`` (or ``.json``) episode file."""
    p = Path(path)
    text = read_text(p)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    return parse_habitat_pointnav(data, source=str(p), skip_bad=skip_bad, skipped=skipped)


def write_habitat_pointnav(episodes: Iterable[HabitatEpisode], path: str | PathLike[str]) -> Path:
    """Write ``{"episodes": [...]}`` (gzipped with a fixed header when the name ends in ``.gz``)."""
    data = {"episodes": [e.to_dict() for e in episodes]}
    return write_text(path, json.dumps(data, separators=(",", ":")) + "\n")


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

"""ImageNav on GridSim: reach the place a picture was taken from.

The goal is given as an image: ``imagegoal``, the RGB view a camera at the goal pose
(``goal_position``, ``goal_heading``, level) sees, rendered once when the episode loads with
the same camera as the agent's ``rgb`` (size, field of view, height). There is no GPS or
compass: the agent must recognise the place (Zhu et al., 2017; habitat-lab's
``ImageGoalSensor``).

Actions: STOP, FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT 30 degrees, LOOK_UP / LOOK_DOWN.

Success rule: the agent calls STOP while its geodesic distance to the goal position is below
``success_distance`` (1 m, habitat-lab's ImageNav ``SUCCESS_DISTANCE``, strict ``<``); the
goal heading is not scored.

Episodes are PointNav's (same rejection sampling and distances) plus a goal heading drawn on
the turn grid, so that the goal image can be matched head-on after a whole number of turns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.episode import Episode, PointNavEpisode
from lingonav.tasks.pointnav import (
    PointNavBatch,
    PointNavConfig,
    goal_field,
    grid_route,
    sample_pointnav_episodes,
    start_heading,
)
from lingonav.tasks.registry import TaskSpec, register_task
from lingonav.world.scene import Scene


@dataclass
class ImageNavEpisode(PointNavEpisode):
    """A PointNav episode whose goal is shown as the view from ``goal_position`` facing ``goal_heading``."""

    goal_heading: float = 0.0
    task: ClassVar[str] = "imagenav"


@dataclass
class ImageNavConfig(PointNavConfig):
    """ImageNav parameters: PointNav's, with habitat-lab's 1 m success distance."""

    success_distance: float = 1.0


def sample_imagenav_episodes(
    scene: Scene, count: int, *, seed: int, config: ImageNavConfig | None = None, split: str = "train",
) -> list[ImageNavEpisode]:
    """``count`` ImageNav episodes in ``scene``: PointNav's sampling plus a goal heading (deterministic in ``seed``)."""
    cfg = config or ImageNavConfig()
    rng = np.random.default_rng([int(seed), 0x1A6E])
    out = []
    for ep in sample_pointnav_episodes(scene, count, seed=seed, config=cfg, split=split):
        d = ep.to_dict()
        d.pop("task")
        d["episode_id"] = ep.episode_id.replace("_pn", "_in")
        out.append(ImageNavEpisode(**d, goal_heading=start_heading(rng, cfg.turn_angle_deg)))
    return out


class ImageNavBatch(PointNavBatch):
    """ImageNav episodes on GridSim; the goal observation is ``imagegoal`` (``(H, W, 3)`` uint8)."""

    task = "imagenav"
    config_type = ImageNavConfig

    def __init__(
        self, scenes: Any, num_slots: int, config: Any = None, visual: VisualConfig | None = None, seed: int = 0,
    ) -> None:
        super().__init__(scenes, num_slots, config=config, visual=visual, seed=seed)
        v = self.visual
        self._goal_images = np.zeros((self.num_slots, v.height, v.width, 3), dtype=np.uint8)
        self._goal_renderers: dict[str, Any] = {}

    def _goal_renderer(self, scene_id: str) -> Any:
        if scene_id not in self._goal_renderers:
            from lingonav.sim.render import RenderConfig, Renderer

            v = self.visual
            cfg = RenderConfig(width=v.width, height=v.height, hfov_deg=v.hfov_deg, camera_height=v.camera_height, outputs=("rgb",))
            self._goal_renderers[scene_id] = Renderer(self.scenes[scene_id], cfg)
        return self._goal_renderers[scene_id]

    def on_load(self, slot: int, episode: Episode) -> None:
        super().on_load(slot, episode)
        assert isinstance(episode, ImageNavEpisode)
        view = self._goal_renderer(episode.scene_id).render(
            np.asarray([episode.goal_position], dtype=float), np.asarray([episode.goal_heading]), np.zeros(1)
        )
        self._goal_images[slot] = view["rgb"][0]

    def goal_observation(self, pos: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        return {"imagegoal": self._goal_images.copy()}

    def goal_observation_space(self) -> dict[str, Any]:  # type: ignore[override]
        from gymnasium import spaces

        v = self.visual
        return {"imagegoal": spaces.Box(0, 255, (v.height, v.width, 3), np.uint8)}


IMAGENAV = register_task(TaskSpec(
    name="imagenav",
    episode_type=ImageNavEpisode,
    config_type=ImageNavConfig,
    make_batch=lambda scenes, n, *, config=None, visual=None, seed=0: ImageNavBatch(
        scenes, n, config=config, visual=visual, seed=seed),
    sample=lambda scene, count, *, seed, split, config=None: list(
        sample_imagenav_episodes(scene, count, seed=seed, split=split, config=config)),
    kind="grid",
    actions=("STOP", "FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN"),
    success="STOP within 1 m geodesic of the goal position (habitat-lab's ImageNav, strict <)",
    sensors=("imagegoal", "rgb", "depth", "semantic"),
    env_id="lingonav/ImageNav-v0",
    in_datasets=False,  # opt in with --task imagenav
    reference_route=lambda scene, ep: (
        grid_route(scene, goal_field(scene, ep, ImageNavConfig()), ep.start_position), tuple(ep.goal_position)),
))  # fmt: skip

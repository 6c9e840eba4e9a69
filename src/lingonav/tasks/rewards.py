"""Reward terms shared by the navigation tasks.

Per step ``t`` (Habitat's PointNav reward, with a collision term added):

    r_t = progress_scale * (d_{t-1} - d_t)      # progress in geodesic distance to the goal
          + slack                               # a small cost per step (default -0.01)
          + collision * collided_t              # default -0.01 when the step hit a wall
          + success_bonus * success_t           # default 2.5, on the step that stops successfully

Defaults follow habitat-lab's ``PointNav`` config (``success_reward: 2.5``,
``slack_reward: -0.01``). RoomNav's PPO fine-tuning uses ``success_bonus=10`` as its source
paper does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RewardConfig:
    """Weights of the reward terms (see the module docstring for the formula)."""

    progress_scale: float = 1.0
    """Weight of the decrease in geodesic distance to the goal (metres) per step."""
    slack: float = -0.01
    """Added every step (a time penalty)."""
    collision: float = -0.01
    """Added on a step that collided."""
    success_bonus: float = 2.5
    """Added on the step that ends the episode with success."""


def step_reward(
    config: RewardConfig,
    prev_distance: np.ndarray,
    distance: np.ndarray,
    collided: np.ndarray,
    success: np.ndarray,
) -> np.ndarray:
    """Vectorised reward for a batch (``inf`` distances contribute no progress)."""
    prev = np.asarray(prev_distance, dtype=float)
    cur = np.asarray(distance, dtype=float)
    progress = np.where(np.isfinite(prev) & np.isfinite(cur), prev - cur, 0.0)
    return (
        config.progress_scale * progress
        + config.slack
        + config.collision * np.asarray(collided, dtype=float)
        + config.success_bonus * np.asarray(success, dtype=float)
    )

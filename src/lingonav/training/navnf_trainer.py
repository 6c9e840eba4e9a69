"""Training of the NAV-NF graph agents: behaviour cloning of the candidate scorers and the
rollout loop they are evaluated with.

The demonstrations (:func:`collect_demonstrations`), :func:`train_scorer`, its config
(:class:`NavNFTrainConfig`) and log (:class:`EpochLog`) and :func:`rollout` are defined, and
documented, in :mod:`lingonav.agents.navnf_bc` -- below the evaluation layer, so that an agent
fitted when it is built (``lingonav evaluate --agent roam``) reaches them -- and re-exported here
unchanged; this module adds what only the trainers and benchmarks use: the validation
metric of a rollout, the scorer's checkpoints and the log rows.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from typing import Any

from lingonav.agents.navnf_bc import (
    Demonstrations,
    EpochLog,
    NavNFTrainConfig,
    collect_demonstrations,
    rollout,
    train_scorer,
)
from lingonav.evaluation.navnf_metrics import navnf_metrics
from lingonav.tasks.navnf import NavNFEpisode
from lingonav.tasks.navnf_sensors import NavNFSensorConfig
from lingonav.tasks.navnf_sensors import sensor_settings as _sensor_settings
from lingonav.world.scene import Scene

__all__ = ["Demonstrations", "EpochLog", "NavNFTrainConfig", "collect_demonstrations", "log_rows", "rollout",
           "rollout_metric", "train_scorer"]  # fmt: skip


def rollout_metric(
    make_agent: Callable[[Any], Any], episodes: Sequence[NavNFEpisode], scenes: Mapping[str, Scene], metric: str,
    sensors: NavNFSensorConfig | None = None,
) -> Callable[[Any], float]:
    """A ``validate`` for :func:`train_scorer`: build the agent around the model, roll it out, read ``metric``."""

    def validate(model: Any) -> float:
        recs = rollout(make_agent(model), episodes, scenes, sensors=sensors)
        return navnf_metrics([r["terms"] for r in recs])[metric]

    return validate


#: Checkpoint kind of each NAV-NF agent built around a trained scorer.
SCORER_AGENTS = {"supervised": "navnf_supervised", "roam": "navnf_roam"}


def sensor_settings(sensors: NavNFSensorConfig | None) -> dict[str, Any]:
    """The NAV-NF sensor settings as plain data (what a checkpoint's ``meta["sensors"]`` holds: the
    task sensors it was trained on; the room recogniser, a sensor of the task, is named by its
    config and training houses, not stored): :func:`lingonav.tasks.navnf_sensors.sensor_settings`,
    the one conversion, which ``lingonav evaluate`` inverts
    (:func:`~lingonav.tasks.navnf_sensors.sensor_config_from_settings`)."""
    return _sensor_settings(sensors)


def scorer_checkpoint(
    model: Any, agent: str = "supervised", *, agent_settings: Mapping[str, Any] | None = None,
    sensors: NavNFSensorConfig | None = None, log: Sequence[EpochLog] = (), meta: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The self-describing checkpoint dict of a trained :class:`CandidateScorer` run as ``agent``
    (``"supervised"`` or ``"roam"``; ``agent_settings`` are that agent's keyword arguments, e.g.
    ``{"use_free": False}`` or ``{"max_steps": 40}``)."""
    from lingonav.agents.checkpoint import checkpoint_dict

    if agent not in SCORER_AGENTS:
        raise ValueError(f"agent must be one of {', '.join(SCORER_AGENTS)}, got {agent!r}")
    config = {"scorer": asdict(model.config), "agent": dict(agent_settings or {})}
    info = {"name": agent, "trainer": "lingonav.training.navnf_trainer", "log": log_rows(log), "sensors": sensor_settings(sensors),
            **dict(meta or {})}  # fmt: skip
    return checkpoint_dict(kind=SCORER_AGENTS[agent], task="navnf", config=config, visual={}, meta=info,
                           state_dict={k: v.detach().clone() for k, v in model.state_dict().items()})  # fmt: skip


def save_scorer_checkpoint(path: Any, model: Any, agent: str = "supervised", **kwargs: Any) -> Any:
    """Write :func:`scorer_checkpoint` (same arguments) to ``path`` (parents created); returns the path."""
    from lingonav.agents.checkpoint import save_checkpoint_file

    return save_checkpoint_file(path, scorer_checkpoint(model, agent, **kwargs))


def scorer_from_checkpoint(checkpoint: Mapping[str, Any]) -> Any:
    """The :class:`CandidateScorer` (eval mode) a ``navnf_*`` checkpoint holds."""
    import torch

    from lingonav.agents.checkpoint import dataclass_from_dict
    from lingonav.agents.navnf_agents import ScorerConfig, make_scorer

    with torch.random.fork_rng():  # building the model draws initial weights: leave the caller's stream alone
        model = make_scorer(dataclass_from_dict(ScorerConfig, checkpoint["config"]["scorer"]))
    model.load_state_dict(checkpoint["state_dict"])
    return model.eval()


def log_rows(rows: Sequence[EpochLog]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]

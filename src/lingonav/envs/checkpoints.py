"""Run a trained checkpoint in the Gymnasium envs: :func:`make_for_checkpoint` and :class:`CheckpointPolicy`.

A checkpoint (:mod:`lingonav.agents.checkpoint`) says which task its agent was trained on,
which sensors it must be shown (``visual``) and the task settings it was trained with
(``task_config``: street's instruction parts and view features, RoomNav's turn angle, step
limit and panorama camera). :func:`make_for_checkpoint` builds that task's env with those
settings, as ``lingonav evaluate`` builds its batch; :class:`CheckpointPolicy` runs the
checkpoint's agent on the env's single observations (a batch of one), in the env's action
convention::

    import lingonav.envs

    env = lingonav.envs.make_for_checkpoint("agent.pt", seed=0)
    policy = lingonav.envs.CheckpointPolicy("agent.pt", env=env)   # checks the env's settings
    obs, info = env.reset(seed=0)
    policy.reset(info.get("episode_id"))                           # a new episode: fresh state
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    print(info["metrics"])

    # or, the same in one call: reset, play one episode, its actions and metrics
    run = policy.run_episode(env, seed=0)

Kinds: ``bc`` and ``ppo`` (``lingonav/PointNav-v0``, with the sensors and resolution the
checkpoint names), ``street_seq2seq`` (``lingonav/Street-v0`` with ``instruction_text=True``:
the agent tokenises the instruction text with its own vocabulary), ``roomnav``
(``lingonav/RoomNav-v0`` with the checkpoint's panorama camera) and the NAV-NF candidate
scorers ``navnf_supervised`` and ``navnf_roam`` (``lingonav/NavNF-v0`` with ``task_sensors``:
the task's own sensors these agents read -- the instruction text, the viewpoint and candidate
indices, FREE, the agents' detector and the room recogniser, with their error models, never
the verifier's detector -- set as the checkpoint's ``meta["sensors"]`` records them; see
:mod:`lingonav.envs.navnf_env`). A NAV-NF checkpoint whose room recogniser was trained on named
houses records only their names, not the recogniser: pass that recogniser,
``make_for_checkpoint(p, task_sensors=NavNFSensorConfig(recognizer=rec))``; the default one is
built as ``lingonav evaluate`` builds it. NAV-NF's actions: STOP ``0``, NOT_FOUND ``1``,
candidate ``k`` is ``k + 2``.

The agent sees the env's observations only (a checkpoint's agent is never privileged; one
that declares privileged inputs is refused). An env whose task, task settings or sensors
differ from the checkpoint's is an :class:`~lingonav.errors.OptionError` naming every field
that differs (``allow_changes`` names task-config fields that may differ, e.g. ``max_steps``).
Played on the same episode (``reset(options={"episode_id": ...})``), the policy takes the
actions the evaluation runner's batch takes, and the env's ``info["metrics"]`` are the
runner's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from lingonav.agents.checkpoint import (
    LoadedAgent,
    load_agent,
    read_checkpoint,
    settings_differences,
    task_config_from,
)
from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.loop import agent_actions, is_privileged
from lingonav.tasks.registry import get_task

#: Checkpoint kinds the Gymnasium envs can run.
ENV_KINDS = ("bc", "ppo", "street_seq2seq", "roomnav", "navnf_supervised", "navnf_roam")
#: The kinds that read the NAV-NF task's sensors (their env needs ``task_sensors``).
NAVNF_KINDS = ("navnf_supervised", "navnf_roam")

CheckpointLike = str | PathLike[str] | Mapping[str, Any]


def _read(checkpoint: CheckpointLike) -> tuple[dict[str, Any], str]:
    """The checkpoint dict and how to name it in messages (its path, or ``"checkpoint"``)."""
    if isinstance(checkpoint, Mapping):
        return dict(checkpoint), "the checkpoint"
    return read_checkpoint(checkpoint), str(Path(checkpoint))


def _env_id(ck: Mapping[str, Any], name: str) -> str:
    kind, task = ck["kind"], ck["task"]
    if kind not in ENV_KINDS:
        raise OptionError("checkpoint", f"{name}: a {kind!r} checkpoint cannot run in a Gymnasium env (its agent reads "
                          f"sensors the {task} env does not observe); run it with `lingonav evaluate --agent {name}`; "
                          f"env kinds: {', '.join(ENV_KINDS)}")  # fmt: skip
    env_id = get_task(task).env_id
    if env_id is None:
        raise OptionError("checkpoint", f"{name}: task {task!r} has no Gymnasium env")
    return env_id


def _required_resolution(ck: Mapping[str, Any], name: str) -> int | None:
    visual = ck.get("visual") or {}
    if not visual.get("sensors"):
        return None
    w, h = int(visual.get("width", 0)), int(visual.get("height", 0))
    if w != h:
        raise OptionError("checkpoint", f"{name}: the agent reads {w}x{h} images; the envs render square ones (resolution=)")
    return w


def _navnf_sensor_settings(ck: Mapping[str, Any]) -> dict[str, Any]:
    """The NAV-NF sensor settings a checkpoint records (``meta["sensors"]``; the defaults when it
    records none), without candidate views: the scorer agents do not read them."""
    from lingonav.envs.navnf_env import task_sensor_settings
    from lingonav.tasks.navnf_sensors import NavNFSensorConfig

    saved = dict((ck.get("meta") or {}).get("sensors") or task_sensor_settings(NavNFSensorConfig()))
    saved.pop("candidate_views", None)
    return saved


def checkpoint_env_kwargs(checkpoint: CheckpointLike) -> tuple[str, dict[str, Any]]:
    """``(env_id, kwargs)``: the Gymnasium id of the checkpoint's task and the keywords that give
    its env the checkpoint's task settings and sensors (``gym.make(env_id, **kwargs)``, or
    ``gym.make_vec(env_id, num_envs=n, **kwargs)`` for the native vector env).

    ``kwargs`` holds ``config`` (the checkpoint's ``task_config`` as the task's config, where it
    has one) with ``max_episode_steps`` equal to its ``max_steps``, ``sensors`` (and
    ``resolution``) for an agent that reads images, ``instruction_text=True`` for a street
    agent, and ``task_sensors`` (a :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig` of
    the recorded sensor settings) for a NAV-NF agent; one whose room recogniser was trained on
    named houses is an :class:`~lingonav.errors.OptionError` (the checkpoint names it, it does
    not hold it: pass it to :func:`make_for_checkpoint` as ``task_sensors``)."""
    ck, name = _read(checkpoint)
    return _env_kwargs(ck, name, sensors_given=False)


def _env_kwargs(ck: Mapping[str, Any], name: str, *, sensors_given: bool) -> tuple[str, dict[str, Any]]:
    env_id = _env_id(ck, name)
    kwargs: dict[str, Any] = {}
    if ck.get("task_config"):
        config = task_config_from(ck["task"], ck["task_config"])
        kwargs["config"] = config
        kwargs["max_episode_steps"] = int(config.max_steps)
    if get_task(ck["task"]).kind == "grid":
        kwargs["sensors"] = tuple((ck.get("visual") or {}).get("sensors", ()))
        resolution = _required_resolution(ck, name)
        if resolution is not None:
            kwargs["resolution"] = resolution
    if ck["kind"] == "street_seq2seq":
        kwargs["instruction_text"] = True
    if ck["kind"] in NAVNF_KINDS and not sensors_given:
        from lingonav.envs.navnf_env import task_sensor_config

        try:
            kwargs["task_sensors"] = task_sensor_config(_navnf_sensor_settings(ck), where="task_sensors")
        except OptionError as e:
            raise OptionError("task_sensors", f"{name} records the sensors its agent was trained with, but {e.option}: "
                              f"{e.message}") from None  # fmt: skip
    return env_id, kwargs


def make_for_checkpoint(checkpoint: CheckpointLike, *, allow_changes: Sequence[str] = (), **kwargs: Any) -> gym.Env:
    """``gym.make`` of the checkpoint's task env with the settings it was trained with.

    ``kwargs`` are the env's other keywords (``seed``, ``data``, ``split``, ``houses``,
    ``episodes_per_house``, ``render_mode``, ...). Task settings among them must equal the
    checkpoint's unless named in ``allow_changes`` (``make_for_checkpoint(p, max_steps=200,
    allow_changes=("max_steps",))``); ``sensors`` may add sensors to those the agent reads (for
    rendering); ``task_sensors`` (NAV-NF) replaces the recorded sensor settings, e.g. with the
    room recogniser a checkpoint names but cannot hold, and must agree with them. Anything
    else that differs is an :class:`~lingonav.errors.OptionError` naming each field (see
    :func:`env_differences`).
    """
    ck, name = _read(checkpoint)
    env_id, base = _env_kwargs(ck, name, sensors_given="task_sensors" in kwargs)
    if "config" in kwargs and "config" in base:
        raise OptionError("config", f"{name}: make_for_checkpoint builds the task config from the checkpoint; "
                          "pass single settings (and allow_changes) instead")  # fmt: skip
    kw = {**base, **kwargs}
    if "sensors" in kwargs and "sensors" in base:
        extra = tuple(s for s in kwargs["sensors"] if s not in base["sensors"])
        kw["sensors"] = (*base["sensors"], *extra)
    if "max_steps" in kwargs and "max_episode_steps" in base and "max_episode_steps" not in kwargs:
        kw["max_episode_steps"] = int(kwargs["max_steps"])  # gym.make's TimeLimit follows the new limit
    env = gym.make(env_id, **kw)
    diffs = env_differences(ck, env, allow_changes=allow_changes)
    if diffs:
        env.close()
        raise OptionError("env", f"{name}: the settings asked for differ from those the checkpoint was trained with: "
                          + "; ".join(diffs) + " (name the field in allow_changes to accept it)")  # fmt: skip
    return env


def _allowed(difference: str, allow: Sequence[str]) -> bool:
    field_name = difference.partition(":")[0]
    return any(field_name == a or field_name.startswith(f"{a}.") for a in allow)


def env_differences(checkpoint: CheckpointLike, env: Any, *, allow_changes: Sequence[str] = ()) -> list[str]:
    """What differs between the env (a lingonav Gymnasium env, wrapped or not) and what the
    checkpoint's agent was trained with, one ``"field: checkpoint X, env Y"`` line each: the
    task, every task-config field the checkpoint records (nested fields dotted, e.g.
    ``panorama.depth``; those in ``allow_changes`` and below them are not compared), the sensors
    and resolution it reads, and observations it needs that the env lacks (NAV-NF: the task's
    sensors, and each of their recorded settings, dotted under ``task_sensors.``, e.g.
    ``task_sensors.detector.seed`` or ``task_sensors.recognizer``)."""
    ck, _name = _read(checkpoint)
    inner = getattr(env, "unwrapped", env)
    task = getattr(inner, "task", None)
    if task != ck["task"]:
        return [f"task: checkpoint {ck['task']!r}, env {task!r}"]
    out: list[str] = []
    saved = ck.get("task_config") or {}
    if saved:
        config = inner.batch.config
        current = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else dict(config)
        diffs = settings_differences(saved, {k: v for k, v in current.items() if k in saved})  # the fields it records
        out += [d.replace(", this run ", ", env ") for d in diffs if not _allowed(d, allow_changes)]
    visual = ck.get("visual") or {}
    needed = [str(s) for s in visual.get("sensors", ())]
    if needed:
        have = inner.visual
        missing = [s for s in needed if have is None or s not in have.sensors]
        if missing:
            out.append(f"sensors: checkpoint reads {', '.join(needed)}, env lacks {', '.join(missing)}")
        size = (int(visual.get("width", 0)), int(visual.get("height", 0)))
        if have is not None and size != (have.width, have.height):
            out.append(f"resolution: checkpoint {size[0]}x{size[1]}, env {have.width}x{have.height}")
    if ck["kind"] == "street_seq2seq" and "instruction_text" not in inner.observation_space.spaces:
        out.append("instruction_text: the checkpoint's agent reads it, the env does not observe it (make it with "
                   "instruction_text=True)")  # fmt: skip
    if ck["kind"] in NAVNF_KINDS:
        from lingonav.envs.navnf_env import task_sensor_settings

        sensors = getattr(inner, "task_sensors", None)
        if sensors is None:
            out.append("task_sensors: the checkpoint's agent reads the task's sensors (detector, room recogniser, FREE), "
                       "the env does not observe them (make it with task_sensors=True)")  # fmt: skip
        else:
            have = task_sensor_settings(sensors)
            have.pop("candidate_views", None)
            diffs = settings_differences(_navnf_sensor_settings(ck), have, "task_sensors.")
            out += [d.replace(", this run ", ", env ") for d in diffs if not _allowed(d, allow_changes)]
    return out


@dataclass
class EpisodeRun:
    """One episode played by :meth:`CheckpointPolicy.run_episode`.

    ``actions`` are in the env's convention (what was passed to ``env.step``);
    ``task_actions`` in the task batch's (what the evaluation runner's logs record as
    ``actions``: a graph task's STOP is ``-1``, NAV-NF's NOT_FOUND ``-2`` and candidate ``k`` is
    ``k``)."""

    episode_id: str | None
    actions: list[int]
    task_actions: list[int]
    rewards: list[float]
    terminated: bool
    truncated: bool
    metrics: dict[str, Any] = field(default_factory=dict)


class CheckpointPolicy:
    """A checkpoint's agent acting on one Gymnasium env's observations (a batch of one).

    Args:
        checkpoint: a checkpoint file, or what :func:`lingonav.agents.checkpoint.load_agent` returned.
        env: when given, checked now (:func:`env_differences`; an :class:`~lingonav.errors.OptionError`
            if it differs from the checkpoint's settings).
        seed: the agent's seed (as ``lingonav evaluate --seed``; the greedy agents do not draw).
        allow_changes: task-config fields the env may set otherwise (see :func:`env_differences`).

    :meth:`reset` starts a new episode (the agent's recurrent state is cleared); the first
    :meth:`act` after construction starts one by itself. :meth:`act` (also the call
    ``policy(obs)``) takes one observation of the env and returns the env's action: the
    agent's action in the task's convention, moved to the env's (graph tasks: STOP ``-1`` ->
    ``0``, candidate ``k`` -> ``k + 1``; NAV-NF: STOP ``-1`` -> ``0``, NOT_FOUND ``-2`` -> ``1``,
    candidate ``k`` -> ``k + 2``), and tells the agent it was executed (its ``record_taken``, as
    the episode loop does). A NAV-NF observation's ``detection_name`` ids are read with the
    env's ``detection_names`` (learnt from ``env`` or :meth:`check_env`; without one, the
    procedural houses' table, :func:`lingonav.envs.navnf_env.detection_names`).
    """

    def __init__(
        self, checkpoint: str | PathLike[str] | LoadedAgent, *, env: Any = None, seed: int = 0,
        allow_changes: Sequence[str] = (),
    ) -> None:
        if isinstance(checkpoint, LoadedAgent):
            self.loaded, self.source = checkpoint, "the checkpoint"
        else:
            self.loaded, self.source = load_agent(checkpoint, seed=seed), str(Path(checkpoint))
        lo = self.loaded
        self._checkpoint: dict[str, Any] = {"kind": lo.kind, "task": lo.task, "visual": lo.visual, "task_config": lo.task_config,
                                            "meta": lo.meta}  # fmt: skip
        _env_id(self._checkpoint, self.source)
        self.agent = self.loaded.agent
        if is_privileged(self.agent):
            raise OptionError("checkpoint", f"{self.source}: its agent reads privileged state "
                              f"({', '.join(self.agent.privileged)}); a Gymnasium env gives observations only")  # fmt: skip
        self.task = self.loaded.task
        self.allow_changes = tuple(allow_changes)
        # Graph tasks: the env's action 0 is STOP and k + 1 candidate k; the batch's STOP is -1.
        # NAV-NF: 0 STOP, 1 NOT_FOUND, k + 2 candidate k; the batch's NOT_FOUND is -2.
        self._graph = get_task(self.task).kind == "graph"
        self._navnf = self.loaded.kind in NAVNF_KINDS
        self._answer_actions: dict[int, int] = {}  # the batch's answers -> the env's actions
        self._offset = 0  # the env's action of candidate k is k + offset
        if self._navnf:
            from lingonav.envs import navnf_env

            self._answer_actions = {GraphSim.STOP: navnf_env.STOP_ACTION, GraphSim.NOT_FOUND: navnf_env.NOT_FOUND_ACTION}
            self._offset = navnf_env.FIRST_MOVE
        elif self._graph:
            self._answer_actions, self._offset = {GraphSim.STOP: 0}, 1
        self._names: tuple[str, ...] | None = None
        self._started = False
        if env is not None:
            self.check_env(env)

    @property
    def name(self) -> str:
        """The agent's name (what reports call it)."""
        return str(getattr(self.agent, "name", self.loaded.kind))

    def check_env(self, env: Any) -> None:
        """An :class:`~lingonav.errors.OptionError` naming every setting in which ``env``
        differs from the checkpoint's (see :func:`env_differences`); nothing if none."""
        diffs = env_differences(self._checkpoint, env, allow_changes=self.allow_changes)
        if diffs:
            raise OptionError("env", f"{self.source} was trained with other settings than this env's: " + "; ".join(diffs)
                              + " (build the env with lingonav.envs.make_for_checkpoint)")  # fmt: skip
        if self._navnf:
            self._names = tuple(getattr(env, "unwrapped", env).detection_names)

    def reset(self, episode_id: str | None = None) -> None:
        """A new episode starts (``episode_id``: the env's ``info["episode_id"]``, if known)."""
        self.agent.reset(np.ones(1, dtype=bool), [episode_id])
        self._started = True

    def batch_observations(self, observation: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """One env observation as the task batch's observations of one slot (what the agent reads)."""
        out: dict[str, np.ndarray] = {}
        for key, value in observation.items():
            if isinstance(value, str):
                out[key] = np.array([value], dtype=object)
            else:
                out[key] = np.asarray(value)[None]
        if self._navnf:
            return self._navnf_observations(out)
        if self._graph:
            if "compass" in out:
                out["compass"] = out["compass"].reshape(1)  # the env's (1,) Box; the batch's is per slot
            if "candidate_mask" in out:
                out["candidate_mask"] = out["candidate_mask"].astype(bool)  # the env's MultiBinary
        return out

    def _navnf_observations(self, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The env's NAV-NF observation (``task_sensors``) as the task batch's: the instruction as
        text, detection labels as names, boolean masks and ``active`` (a single env's episode
        runs while it is stepped)."""
        if "instruction_text" not in out:
            raise OptionError("env", f"{self.source}: the observation lacks the task's sensors (make the env with "
                              "task_sensors=True, or lingonav.envs.make_for_checkpoint)")  # fmt: skip
        if self._names is None:
            from lingonav.envs.navnf_env import detection_names

            self._names = detection_names()
        names = np.asarray(self._names, dtype=object)
        out["instruction"] = out.pop("instruction_text")
        out["detection_name"] = np.where(out["detection_mask"].astype(bool), names[out["detection_name"]], "")
        out["detection_mask"] = out["detection_mask"].astype(bool)
        out["candidate_mask"] = out["candidate_mask"].astype(bool)
        out["active"] = np.ones(1, dtype=bool)
        return out

    def act_task(self, observation: Mapping[str, Any]) -> int:
        """The agent's action in the task batch's convention (told to the agent as executed)."""
        if not self._started:
            self.reset()
        a = agent_actions(self.agent, self.batch_observations(observation), None).reshape(-1)[:1]
        if hasattr(self.agent, "record_taken"):
            self.agent.record_taken(a)
        return int(a[0])

    def to_env_action(self, task_action: int) -> int:
        """An action in the task batch's convention as the env's (see the class docstring)."""
        a = int(task_action)
        return self._answer_actions.get(a, a + self._offset)

    def act(self, observation: Mapping[str, Any]) -> int:
        """The env action for ``observation`` (see the class docstring)."""
        return self.to_env_action(self.act_task(observation))

    __call__ = act

    def run_episode(self, env: Any, *, seed: int | None = None, options: dict[str, Any] | None = None) -> EpisodeRun:
        """Reset ``env`` (``seed``, ``options``: e.g. ``{"episode_id": id}``), play one episode
        to its end and return what happened (``metrics``: the env's ``info["metrics"]``)."""
        self.check_env(env)
        obs, info = env.reset(seed=seed, options=options)
        episode_id = info.get("episode_id")
        self.reset(episode_id)
        actions: list[int] = []
        task_actions: list[int] = []
        rewards: list[float] = []
        while True:
            a = self.act_task(obs)
            task_actions.append(a)
            actions.append(self.to_env_action(a))
            obs, reward, terminated, truncated, info = env.step(actions[-1])
            rewards.append(float(reward))
            if terminated or truncated:
                break
        metrics = dict(info.get("metrics", {}))
        return EpisodeRun(episode_id, actions, task_actions, rewards, bool(terminated), bool(truncated), metrics)


__all__ = ["ENV_KINDS", "NAVNF_KINDS", "CheckpointPolicy", "EpisodeRun", "checkpoint_env_kwargs", "env_differences", "make_for_checkpoint"]

"""The NAV-NF Gymnasium environment ``lingonav/NavNF-v0``, single (``NavNFEnv``) and natively vectorised (``NavNFVectorEnv``).

Subclasses of :class:`lingonav.envs.nav_env.NavEnv` / :class:`~lingonav.envs.nav_env.NavVectorEnv`
over :class:`lingonav.tasks.navnf.NavNFTaskBatch`; everything not said here (seeding, the
vector env's autoreset and ``info`` masks, rendering, keyword checking) is as in
:mod:`lingonav.envs.nav_env`.

## Description

NAV-NF ("navigate, or say not found"): the agent walks a house's navigation graph following a
REVERIE-style object instruction ("go to the kitchen and open the fridge next to the stove")
that may name an object that is **not there**. Episodes come in pairs with the same start,
route and target room: the feasible one names the real target object; its infeasible twin
names an object absent from the target room (rewritten and checked by the verifier,
:mod:`lingonav.language.rewriter`, :mod:`lingonav.language.verifier`). The agent must reach
the room and either stop at the object or, after searching the room, answer NOT_FOUND.

## Action Space

``Discrete(K + 2)``, ``K = max(max_candidates, largest viewpoint degree)``:

| action | meaning |
|---|---|
| 0 | STOP: "the object is here" |
| 1 | NOT_FOUND: "it is not in the room" |
| ``k + 2`` | move to candidate ``k`` (an index beyond the viewpoint's candidates stays put for a step) |

## Observation Space

As the other graph tasks: ``instruction`` (``Box(0, V, (80,), int64)`` token ids, 0-padded),
``candidate_heading`` (``Box(-pi, pi, (K,), float32)``, radians from the agent's heading,
clockwise positive), ``candidate_distance`` (``Box(0, 100, (K,), float32)``, metres) and
``candidate_mask`` (``MultiBinary(K)``). By default no perception: what objects and rooms the
agent sees is its own business.

With ``task_sensors`` (off by default: the space above, and what SB3 is fed, stay as they are)
the observation also holds the NAV-NF task's own sensors (:mod:`lingonav.tasks.navnf_sensors`),
exactly those the NAV-NF agents read (the scorer checkpoints ``navnf_supervised`` and
``navnf_roam``, :mod:`lingonav.agents.navnf_agents`), computed by the task's
:class:`~lingonav.tasks.navnf_sensors.NavNFSensors` with their error models: the **agents'**
detector (misses, score noise, label confusions, noisy depth and bearing) and the trained room
recogniser's estimates -- never the verifier's detector or a ground-truth room label. ``N`` is
the most viewpoints of the env's houses, ``T`` the 29 room types
(:data:`lingonav.world.vocab.ROOM_TYPES`), ``D`` the detector's ``max_detections`` (48) and
``M`` the number of labels, ``len(env.unwrapped.detection_names)``:

| key | space | meaning |
|---|---|---|
| ``instruction_text`` | ``Text(L, min_length=0)`` | the instruction as text (what the agents parse); ``L`` the longest instruction, at least 2,048 characters |
| ``viewpoint`` | ``Discrete(N)`` | index of the viewpoint the agent stands on (its house's navigation graph) |
| ``candidate_node`` | ``Box(-1, N - 1, (K,), int64)`` | viewpoint index of candidate ``k`` (-1: padding), so an agent can map what it has seen |
| ``candidate_free`` | ``Box(0, far, (K,), float32)`` | FREE: metres of free floor toward candidate ``k`` read from a depth view (``far``: the FREE view's, 15 m) |
| ``room_probs`` | ``Box(0, 1, (T,), float32)`` | the room recogniser's probabilities of the viewpoint's room type |
| ``room_type`` | ``Discrete(T)`` | their argmax |
| ``candidate_room_probs`` | ``Box(0, 1, (K, T), float32)`` | its probabilities for what the view toward candidate ``k`` shows (0: padding) |
| ``candidate_room_type`` | ``Box(-1, T - 1, (K,), int64)`` | their argmax (-1: padding) |
| ``detection_name`` | ``Box(0, M - 1, (D,), int64)`` | the label of detection ``i``, an index into ``env.unwrapped.detection_names`` (0 is ``""``: no detection; then every object name of :data:`lingonav.world.priors.OBJECTS`, sorted, then any other name in the env's houses), highest score first |
| ``detection_score`` | ``Box(0, 1, (D,), float32)`` | its score (0: none) |
| ``detection_depth`` | ``Box(0, 100, (D,), float32)`` | its depth, metres, with the detector's depth noise |
| ``detection_heading`` | ``Box(-pi, pi, (D,), float32)`` | its bearing from the agent's heading, radians, clockwise positive, with bearing noise |
| ``detection_mask`` | ``MultiBinary(D)`` | which rows hold a detection |

The detector draws with a generator seeded by the detector's seed, the episode id and the
viewpoint, so an episode shows the same detections in the env as in ``lingonav evaluate`` (and
a viewpoint seen again shows the same ones). Houses without geometry (real scans) give no
detections, uniform room probabilities and zero FREE. The room recogniser is the task's
default (:func:`~lingonav.tasks.navnf_sensors.default_room_recognizer`, trained once per
process on first use, 10-20 s) unless the sensor config names one.

## Rewards

``r_t = (d_{t-1} - d_t) + success_bonus * success_t``: progress in graph distance (metres) to
the nearest goal viewpoint (feasible episodes: the viewpoints that see the target object
within 3 m) or to the nearest viewpoint of the target room (infeasible episodes), plus
``success_bonus`` (2.5) on the step that ends the episode with Reach&Found success: the walk
entered the target room and the answer is right (STOP at a goal viewpoint of a feasible
episode, NOT_FOUND on an infeasible one). A wrong answer gets no bonus and no penalty.

## Starting State

An episode drawn uniformly, with replacement, from the split's episodes (sub-env ``i`` of a
vector env from its own generator), feasible and infeasible alike; the agent stands at the
episode's start viewpoint with its start heading. The default episodes are generated in
memory (:func:`lingonav.datasets.navnf.generate_navnf`): ``houses`` houses (16) split into
training houses (train and val_seen) and about 30% held-out houses (val_unseen), with
``episodes_per_house // 2`` pairs asked of each (16 -> 8 pairs; houses whose rooms offer
fewer give fewer), about 170 train episodes; ``gym.make`` takes about 2 s.

## Episode End

- **Termination**: STOP or NOT_FOUND (actions 0 and 1), right or wrong.
- **Truncation**: ``max_steps`` steps (40, NAV-NF's graph config) without an answer; the
  registration's ``spec.max_episode_steps`` is the same 40, so ``gym.make``'s ``TimeLimit``
  truncates on the same step.

On the last step ``info["metrics"]`` holds the episode's metrics: ``success`` (Reach&Found),
``reach_success``, ``correct`` (the answer), ``coverage`` (fraction of the room's objects
seen within 3 m), ``p_reach`` and ``p_explore`` (the path-efficiency terms of Reach SPL and
Reach&Found SPL, :mod:`lingonav.evaluation.navnf_metrics`), ``distance_to_goal``,
``path_length``, ``steps`` and ``oracle_success``. ObjectNav's SPL is left out: it is
meaningless on infeasible episodes.

## Arguments

    gym.make("lingonav/NavNF-v0", data=None, split="train", seed=None, houses=16, episodes_per_house=16,
             rooms=(4, 6), max_candidates=12, render_mode=None, config=None, task_sensors=False,
             **task_settings)

- ``data``: a NAV-NF dataset directory (``navnf.json``, written by ``lingonav bench navnf``);
  ``split``: ``train``, ``val_seen`` or ``val_unseen``.
- ``seed``, ``houses``, ``episodes_per_house``, ``rooms``, ``max_candidates``, ``render_mode``:
  as in :mod:`lingonav.envs.nav_env` (``render()`` is the top-down map, with the target room
  tinted and, for a feasible episode, the goal viewpoints starred and the object outlined).
- ``config``: a :class:`~lingonav.tasks.vln.GraphTaskConfig` (default
  ``NavNFConfig().graph``, ``max_steps=40``); ``**task_settings``: any of its fields
  (``max_steps``, ``success_bonus``, ``success_distance``, ...).
- ``task_sensors``: also observe the task's sensors (the table above). ``False`` (default):
  not; ``True``: the task's default sensor settings
  (:class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`, what ``lingonav evaluate`` runs);
  a :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`: its detector, camera, FREE view
  and room recogniser; or those settings as plain data (the ``meta["sensors"]`` of a NAV-NF
  checkpoint, whose room recogniser must be ``"default_room_recognizer"``: a trained one is
  not stored in settings). Candidate views (the Set-of-Mark agent's) are not observed by the
  env: a config with ``candidate_views`` is an error. A checkpoint's env with the sensors it
  was trained with: :func:`lingonav.envs.make_for_checkpoint`.

## Version History

Bumped as :mod:`lingonav.envs.nav_env` says.

- v0: initial release. Before the first release (not versioned): default 16 houses x 8 pairs
  (was 2 x 2), ``spec.max_episode_steps = 40``, fresh entropy when no seed is given,
  top-down ``render()``, vector ``info`` with ``_`` masks. Added since, without a bump (off by
  default, the default spaces unchanged): the ``task_sensors`` option.
"""

from __future__ import annotations

import string
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf, read_navnf_dataset
from lingonav.envs.nav_env import (
    MAX_DISTANCE,
    NavEnv,
    NavVectorEnv,
    SlotDraws,
    episode_cap,
    resolve_seed,
    task_config,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.episode import Episode
from lingonav.tasks.navnf import NavNFConfig, NavNFTaskBatch
from lingonav.tasks.navnf_sensors import (
    DEFAULT_RECOGNIZER,
    SENSOR_SETTINGS,
    NavNFSensorConfig,
    RoomRecognizer,
    sensor_config_from_settings,
    sensor_settings,
)
from lingonav.tasks.registry import TaskSpec, get_task
from lingonav.world.priors import OBJECTS
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPES

ENV_ID = "lingonav/NavNF-v0"
STOP_ACTION, NOT_FOUND_ACTION, FIRST_MOVE = 0, 1, 2
#: Size of the default in-memory dataset: houses, and episodes asked per house (two per pair).
DEFAULT_HOUSES = 16
DEFAULT_EPISODES_PER_HOUSE = 16
#: Observation keys the ``task_sensors`` option adds (the module docstring's table).
TASK_SENSOR_KEYS = (
    "instruction_text", "viewpoint", "candidate_node", "candidate_free", "room_probs", "room_type",
    "candidate_room_probs", "candidate_room_type", "detection_name", "detection_score", "detection_depth",
    "detection_heading", "detection_mask",
)  # fmt: skip
#: Least ``max_length`` of the ``instruction_text`` space (characters; as the street env's).
MIN_INSTRUCTION_CHARS = 2048
#: Characters the ``instruction_text`` space always allows (printable ASCII, space the only whitespace).
INSTRUCTION_CHARSET = frozenset(string.ascii_letters + string.digits + string.punctuation + " ")
_SENSOR_FIELDS = SENSOR_SETTINGS


def detection_names(scenes: Mapping[str, Scene] | Sequence[Scene] = ()) -> tuple[str, ...]:
    """The labels ``detection_name`` indexes: ``""`` (no detection), every object name of
    :data:`lingonav.world.priors.OBJECTS` sorted (every name the agents' detector can confuse an
    object with), then the other object names of ``scenes``, sorted. Procedural houses name
    only prior objects, so their table is the same for every env."""
    found = scenes.values() if isinstance(scenes, Mapping) else scenes
    extra = sorted({o.name for sc in found for o in sc.objects} - set(OBJECTS))
    return ("", *sorted(OBJECTS), *extra)


def task_sensor_config(value: Any, *, where: str = "task_sensors") -> NavNFSensorConfig | None:
    """The sensor config a ``task_sensors`` value asks for (``None``: the option is off).

    ``False``/``None``: off; ``True``: :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`'s
    defaults; a ``NavNFSensorConfig``: itself; a mapping: the plain settings of
    :func:`task_sensor_settings` (a NAV-NF checkpoint's ``meta["sensors"]``), with ``recognizer``
    ``"default_room_recognizer"`` (or absent, or a :class:`~lingonav.tasks.navnf_sensors.RoomRecognizer`).
    A config with candidate views, a trained recogniser named only by its settings, or another
    type is an error naming ``where``."""
    from lingonav.errors import OptionError

    if value is None or value is False:
        return None
    if value is True:
        return NavNFSensorConfig()
    if isinstance(value, NavNFSensorConfig):
        cfg = value
    elif isinstance(value, Mapping):
        unknown = sorted(set(value) - set(_SENSOR_FIELDS))
        if unknown:
            raise TypeError(f"{where}: unknown sensor setting(s) {', '.join(unknown)}; settings are {', '.join(_SENSOR_FIELDS)}")
        rec = value.get("recognizer", DEFAULT_RECOGNIZER)
        if isinstance(rec, Mapping):
            raise OptionError(f"{where}.recognizer", f"a room recogniser trained on {list(rec.get('trained_on', []))} is named by its "
                              "settings, not stored in them; pass task_sensors=NavNFSensorConfig(recognizer=<that recogniser>)")  # fmt: skip
        if not (rec is None or rec == DEFAULT_RECOGNIZER or isinstance(rec, RoomRecognizer)):
            raise TypeError(f"{where}.recognizer must be {DEFAULT_RECOGNIZER!r} or a RoomRecognizer, not {rec!r}")
        cfg = sensor_config_from_settings(value, where=where)
    else:
        raise TypeError(f"{where} must be True, False, a NavNFSensorConfig or its settings, not {type(value).__name__}")
    if cfg.candidate_views is not None:
        raise OptionError(f"{where}.candidate_views", f"{ENV_ID} does not observe candidate views (the Set-of-Mark agent's "
                          "images); run that agent with lingonav evaluate")  # fmt: skip
    return cfg


def task_sensor_settings(config: NavNFSensorConfig) -> dict[str, Any]:
    """A sensor config as plain data, in the form a NAV-NF checkpoint records the sensors it was
    trained on (``meta["sensors"]``; :func:`lingonav.tasks.navnf_sensors.sensor_settings`, the one conversion):
    the detector, camera, FREE view and candidate-view settings, and the room recogniser as
    ``"default_room_recognizer"`` or its config and training houses."""
    return sensor_settings(config)


class _NavNFCore:
    """Episode loading, spaces and action mapping shared by the single and the vector env."""

    _fused_graph_step = False  # NAV-NF maps its actions first (_batch_step)
    #: The ``task_sensors`` option's sensor config (``None``: off).
    task_sensors: NavNFSensorConfig | None = None

    @classmethod
    def default_config(cls, spec: TaskSpec) -> Any:
        """NAV-NF's graph config (``max_steps=40``), not the registry's plain ``GraphTaskConfig``."""
        return NavNFConfig().graph

    def _setup(  # type: ignore[override]
        self, task: str, num_slots: int, data: str | None, split: str, seed: int | None, houses: int,
        episodes_per_house: int, rooms: tuple[int, int], sensors: Sequence[str], resolution: int, max_candidates: int,
        options: dict[str, Any] | None = None, max_episode_steps: int | None = None,
    ) -> None:
        self.task = "navnf"
        spec = get_task("navnf")
        opts = dict(options or {})
        opts.setdefault("config", self.default_config(spec))
        where = "lingonav env 'navnf'"
        config = task_config(spec, opts, where=where)
        config = episode_cap(config, self.default_config(spec).max_steps, max_episode_steps, where=where)
        world_seed, self.draw_seed = resolve_seed(seed)
        if data is not None:
            splits, scenes = read_navnf_dataset(data)
        else:
            splits, scenes, _ = generate_navnf(NavNFDatasetSpec(
                houses=max(2, houses), pairs_per_house=max(1, episodes_per_house // 2), seed=world_seed, rooms=rooms))  # fmt: skip
        if split not in splits:
            raise gym.error.Error(f"unknown split {split!r}; choose from {sorted(splits)}")
        self.episodes: list[Episode] = list(splits[split])
        self.scenes = {sid: scenes[sid] for sid in sorted({e.scene_id for e in self.episodes})}
        if not self.episodes:
            raise gym.error.Error(f"no navnf episodes in split {split!r}")
        self.batch = NavNFTaskBatch(self.scenes, num_slots, config=config, sensors=self.task_sensors)
        self.draws = SlotDraws([self.draw_seed + i for i in range(num_slots)], len(self.episodes))
        self._graph = True  # the graph-task _load, _observe and _frame of _NavCore
        self.visual = None
        self._setup_graph_observations(num_slots, max_candidates, first_move=FIRST_MOVE)  # type: ignore[attr-defined]
        if self.task_sensors is not None:
            self._setup_task_sensors()

    def _setup_task_sensors(self) -> None:
        """The ``task_sensors`` observation spaces (the module docstring's table)."""
        cfg = self.task_sensors
        assert cfg is not None
        k, d, t = self.k, cfg.detector.max_detections, len(ROOM_TYPES)  # type: ignore[attr-defined]
        n = max(len(s.navgraph) for s in self.scenes.values())  # type: ignore[arg-type]
        self.detection_names = detection_names(self.scenes)
        self._name_ids = {name: i for i, name in enumerate(self.detection_names)}
        texts = [e.instruction for e in self.episodes]  # type: ignore[attr-defined]
        charset = INSTRUCTION_CHARSET | {c for text in texts for c in text}
        self.single_obs.spaces.update({  # type: ignore[attr-defined]
            "instruction_text": spaces.Text(max(MIN_INSTRUCTION_CHARS, *map(len, texts)), min_length=0,
                                            charset="".join(sorted(charset))),
            "viewpoint": spaces.Discrete(n),
            "candidate_node": spaces.Box(-1, n - 1, (k,), np.int64),
            "candidate_free": spaces.Box(0.0, float(cfg.free.far), (k,), np.float32),
            "room_probs": spaces.Box(0.0, 1.0, (t,), np.float32),
            "room_type": spaces.Discrete(t),
            "candidate_room_probs": spaces.Box(0.0, 1.0, (k, t), np.float32),
            "candidate_room_type": spaces.Box(-1, t - 1, (k,), np.int64),
            "detection_name": spaces.Box(0, len(self.detection_names) - 1, (d,), np.int64),
            "detection_score": spaces.Box(0.0, 1.0, (d,), np.float32),
            "detection_depth": spaces.Box(0.0, MAX_DISTANCE, (d,), np.float32),
            "detection_heading": spaces.Box(-np.pi, np.pi, (d,), np.float32),
            "detection_mask": spaces.MultiBinary(d),
        })  # fmt: skip

    def _graph_observation(self, c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = super()._graph_observation(c)  # type: ignore[misc]
        if self.task_sensors is None:
            return out
        hd = c["heading_distance"]
        o = self.batch.sensors.observe(self.batch, {"node": c["node"], "heading": hd[0], "distance": hd[1], "mask": c["mask"]})
        names = o["detection_name"]
        ids = np.zeros(names.shape, dtype=np.int64)
        for idx in zip(*np.nonzero(o["detection_mask"])):
            ids[idx] = self._name_ids[names[idx]]
        out.update(
            instruction_text=o["instruction"], viewpoint=np.maximum(o["viewpoint"], 0), candidate_node=o["candidate_node"],
            candidate_free=o["candidate_free"], room_probs=o["room_probs"], room_type=np.maximum(o["room_type"], 0),
            candidate_room_probs=o["candidate_room_probs"], candidate_room_type=o["candidate_room_type"], detection_name=ids,
            detection_score=o["detection_score"], detection_depth=o["detection_depth"],
            detection_heading=o["detection_heading"], detection_mask=o["detection_mask"].astype(np.int8),
        )  # fmt: skip
        return out

    def _to_batch_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions, dtype=np.int64)
        k = a - FIRST_MOVE
        n = self.batch.num_candidates()
        moves = np.where(k < n, k, NavNFTaskBatch.NOOP)
        return np.where(a == STOP_ACTION, GraphSim.STOP, np.where(a == NOT_FOUND_ACTION, GraphSim.NOT_FOUND, moves))

    def _batch_step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.batch.step(self._to_batch_actions(actions), mask=mask)

    def _answers(self, actions: np.ndarray) -> np.ndarray:
        return (actions == STOP_ACTION) | (actions == NOT_FOUND_ACTION)


def _defaults(env: _NavNFCore, kwargs: dict[str, Any]) -> dict[str, Any]:
    kwargs.pop("task", None)
    env.task_sensors = task_sensor_config(kwargs.pop("task_sensors", False))
    kwargs.setdefault("sensors", ())
    kwargs.setdefault("houses", DEFAULT_HOUSES)
    kwargs.setdefault("episodes_per_house", DEFAULT_EPISODES_PER_HOUSE)
    return kwargs


class NavNFEnv(_NavNFCore, NavEnv):
    """``lingonav/NavNF-v0``, one episode at a time (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("navnf", **_defaults(self, kwargs))


class NavNFVectorEnv(_NavNFCore, NavVectorEnv):
    """``num_envs`` NAV-NF episodes stepped together in one process, next-step autoreset."""

    def __init__(self, num_envs: int = 4, **kwargs: Any) -> None:
        super().__init__("navnf", num_envs, **_defaults(self, kwargs))


__all__ = ["ENV_ID", "TASK_SENSOR_KEYS", "NavNFEnv", "NavNFVectorEnv", "detection_names", "task_sensor_config",
           "task_sensor_settings"]  # fmt: skip

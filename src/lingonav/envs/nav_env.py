"""Gymnasium environments of the house tasks, single (``NavEnv``) and natively vectorised (``NavVectorEnv``).

Ids: ``lingonav/PointNav-v0``, ``lingonav/RoomNav-v0``, ``lingonav/ImageNav-v0`` (grid tasks:
continuous poses on :class:`~lingonav.sim.grid_sim.GridSim`) and ``lingonav/VLN-v0``,
``lingonav/ObjectNav-v0`` (graph tasks: viewpoints on :class:`~lingonav.sim.graph_sim.GraphSim`).
NAV-NF has its own module, :mod:`lingonav.envs.navnf_env`.

    import gymnasium as gym
    import lingonav.envs  # noqa: F401  (registers the ids)
    env = gym.make("lingonav/PointNav-v0", success_distance=0.2)      # task settings by keyword
    vec = gym.make_vec("lingonav/ObjectNav-v0", num_envs=16, seed=0)  # native batched vector env

## Description

An agent in a procedural multi-room house (or a dataset's scenes, ``data=DIR``) must reach a
goal and say that it is there with STOP:

- **PointNav**: a point given as GPS+compass (Habitat's PointNav, Anderson et al. 2018).
- **RoomNav**: any room of a named type, "go to the kitchen" (House3D's RoomNav, Wu et al. 2018).
- **ImageNav**: the place a picture was taken from (Zhu et al. 2017; habitat-lab's ImageNav).
- **VLN**: the end of a route described in words (R2R-like, Anderson et al. 2018).
- **ObjectNav**: a viewpoint that sees the object an instruction names (REVERIE-like, Qi et al. 2020).

Each env is a thin layer over the task's batch (:mod:`lingonav.tasks`), so the rewards,
success and metrics are exactly those the evaluation runner reports.

## Action Space

Grid tasks, ``Discrete(6)`` (PointNav, ImageNav) or ``Discrete(4)`` (RoomNav):

| action | meaning |
|---|---|
| 0 | STOP: end the episode, claiming the goal is reached |
| 1 | FORWARD 0.25 m (sliding along walls on collision) |
| 2 | TURN_LEFT by 30 degrees (RoomNav: 10 degrees) |
| 3 | TURN_RIGHT by 30 degrees (RoomNav: 10 degrees) |
| 4 | LOOK_UP by 30 degrees (camera pitch clipped to +-60 degrees; not in RoomNav) |
| 5 | LOOK_DOWN by 30 degrees (not in RoomNav) |

Graph tasks (VLN, ObjectNav), ``Discrete(K + 1)``: ``0`` = STOP, ``k + 1`` = move to candidate
``k`` (the ``k``-th navigable neighbour of the current viewpoint, see ``candidate_*`` below;
the agent then faces the direction it moved in). An index beyond the current viewpoint's
candidates (``candidate_mask[k] == 0``) stays put for a step. ``K = max(max_candidates,
largest viewpoint degree)``.

## Observation Space

A ``Dict``; ``R`` = ``resolution``; the camera has a 90 degree field of view, 0.88 m high.

| key | space | tasks |
|---|---|---|
| ``pointgoal`` | ``Box([0, -pi], [100, pi], (2,), float32)``: ``(rho, phi)`` of the goal | PointNav |
| ``target_room`` | ``Discrete(29)``: index into :data:`lingonav.world.vocab.ROOM_TYPES` | RoomNav |
| ``panorama_rgb`` | ``Box(0, 255, (V, H, W, 3), uint8)``: the agent's ``V`` level views around it (if ``panorama=``) | RoomNav |
| ``panorama_depth`` | ``Box(0, far, (V, H, W, 1), float32)``, metres (if ``panorama=`` with ``depth=True``) | RoomNav |
| ``imagegoal`` | ``Box(0, 255, (R, R, 3), uint8)``: the RGB view from the goal pose | ImageNav |
| ``rgb`` | ``Box(0, 255, (R, R, 3), uint8)`` (if ``"rgb"`` in ``sensors``) | grid tasks |
| ``depth`` | ``Box(0, 100, (R, R, 1), float32)``, metres (if ``"depth"`` in ``sensors``) | grid tasks |
| ``semantic`` | ``Box(-1, 29, (R, R), int16)``: room type per pixel, ``-1`` none (if ``"semantic"``) | grid tasks |
| ``instruction`` | ``Box(0, V, (80,), int64)``: token ids, 0-padded (0 pad, 1 unknown, then the episodes' words sorted) | graph tasks |
| ``candidate_heading`` | ``Box(-pi, pi, (K,), float32)``: bearing of each candidate from the agent's heading, radians, clockwise positive | graph tasks |
| ``candidate_distance`` | ``Box(0, 100, (K,), float32)``: metres to each candidate | graph tasks |
| ``candidate_mask`` | ``MultiBinary(K)``: 1 for the viewpoint's real candidates | graph tasks |

Candidates are ordered by relative heading from just clockwise of behind, through straight
ahead, to directly behind (:mod:`lingonav.sim.graph_sim`); padding rows are zeros.

RoomNav's panorama is its own camera, apart from ``sensors``: ``gym.make("lingonav/RoomNav-v0",
panorama=PanoramaSensorConfig(depth=True), sensors=())`` (:class:`~lingonav.tasks.roomnav.PanoramaSensorConfig`:
``views`` (3: left, front, right), ``width``/``height`` (32), ``hfov_deg`` (90), ``camera_height``
(1.25 m), ``depth``, ``far`` (15 m)), the views RoomNav's navigator reads; ``panorama=None``
(the default) observes ``target_room`` (and ``sensors``) only.

PointNav ``pointgoal`` = ``(rho, phi)``: ``rho`` the Euclidean distance to the goal in metres,
``phi`` its bearing from the agent's heading in radians, with the sign chosen by the
``pointgoal_convention`` keyword (``gym.make("lingonav/PointNav-v0", pointgoal_convention=...)``):

- ``"lingonav"`` (the default): ``phi > 0`` = goal to the agent's **right** (clockwise, like
  lingonav headings), ``phi = wrap(atan2(dx, dy) - heading)`` in ``[-pi, pi)`` (``x`` east,
  ``y`` north, headings clockwise from north).
- ``"habitat"``: ``phi > 0`` = goal to the agent's **left** (counter-clockwise), ``phi =
  atan2(left, forward)`` in ``[-pi, pi]``, exactly habitat-lab's ``PointGoalWithGPSCompassSensor``
  (``goal_format="POLAR"``, ``dimensionality=2``), so a policy trained on habitat-lab reads it
  unchanged. The two differ only in the sign of ``phi``.

It is a PointNav config field; other tasks reject it, like any unknown keyword. See
:func:`lingonav.tasks.pointnav.pointgoal_polar`.

## Rewards

Grid tasks (:mod:`lingonav.tasks.rewards`, Habitat's PointNav reward plus a collision term),
per step ``t`` with ``d_t`` the geodesic distance (metres, for the agent's 0.18 m radius) to
the goal point (PointNav, ImageNav) or to the nearest cell of any target room (RoomNav)::

    r_t = progress_scale * (d_{t-1} - d_t) + slack + collision * collided_t + success_bonus * success_t

with defaults ``progress_scale=1.0``, ``slack=-0.01``, ``collision=-0.01``, ``success_bonus=2.5``
(each settable by keyword, e.g. ``gym.make(id, success_bonus=10.0)``).

Graph tasks: ``r_t = (d_{t-1} - d_t) + success_bonus * success_t``, ``d_t`` the shortest-path
distance along the graph (metres) from the viewpoint to the goal viewpoint (VLN) or to the
nearest goal viewpoint (ObjectNav); ``success_bonus=2.5``; no step cost.

``success_t`` is 1 only on the step that STOPs successfully:

- PointNav: geodesic distance to the goal below ``success_distance`` (0.36 m, two agent radii,
  strict ``<``, habitat-lab's rule).
- ImageNav: geodesic distance to the goal position below ``success_distance`` (1 m,
  habitat-lab's ImageNav); the goal heading is not scored.
- RoomNav: standing inside any room of the target type.
- VLN: within ``success_distance`` (3 m) of the goal along the graph (strict ``<``, R2R's eval).
- ObjectNav: at a viewpoint from which the target object is visible within 3 m (REVERIE's rule).

## Starting State

On each reset the env draws an episode uniformly, with replacement, from its episode list
(sub-env ``i`` of a vector env from its own generator) and puts the agent at the episode's
start: a position and a heading on the turn grid, camera level, for grid tasks (start and
goal at least 1 m apart along the floor, PointNav/ImageNav pairs with geodesic / Euclidean
ratio above 1.1 as Habitat samples them; RoomNav starts in a room of another type), and a
start viewpoint with a uniform heading for graph tasks (VLN routes 5-20 m over at least 4
viewpoints, as R2R's; ObjectNav starts in another room than the object's, at least 5 m from
its nearest goal viewpoint). The default episodes are generated in memory:
``houses`` houses of ``rooms`` rooms from ``seed`` and ``episodes_per_house`` episodes each
(32 x 32 = 1,024 episodes by default; ``gym.make`` takes about 1-2 s, see
``benchmarks/env_make_bench.py``).

``reset(options={"episode_id": id})`` plays that episode (one of ``env.unwrapped.episodes``)
instead of a drawn one; it draws nothing, so the episode draws after it go on as if it had not
been asked. An unknown id or option is a ``ValueError``. (Single envs; the vector env takes no
options.)

## Episode End

- **Termination**: the agent takes STOP (action 0), successful or not (``info["success"]``
  tells which).
- **Truncation**: ``max_steps`` steps without STOP (grid tasks 500, VLN and ObjectNav 30; the
  ``max_steps`` keyword). The registrations set ``spec.max_episode_steps`` to the same
  default, so Gymnasium's ``TimeLimit`` (applied by ``gym.make``) truncates on the same step
  as the task. ``gym.make(id, max_steps=N)`` with ``N`` below the default truncates at ``N``;
  for ``N`` above it, also pass ``max_episode_steps=N`` (``gym.make`` applies its
  ``TimeLimit`` from the registration otherwise, which the env cannot see; it warns on the
  next reset when an episode was cut at exactly the registered step). ``gym.make(id,
  max_episode_steps=N)`` alone moves only the wrapper (its truncations carry no
  ``info["metrics"]``): set the limit with ``max_steps``. ``gym.make_vec`` and direct
  construction take either keyword; two different explicit values are an error.

On the step an episode ends, ``info["metrics"]`` holds its per-episode metrics (success,
SPL, soft SPL (grid), distance to goal, path length, steps, collisions and return (grid),
oracle success (graph), RoomNav's non-stop SPL/success, VLN's nDTW).

## Arguments

    gym.make(id, data=None, split="train", seed=None, houses=32, episodes_per_house=32, rooms=(4, 6),
             sensors=("rgb", "depth"), resolution=64, max_candidates=12, render_mode=None,
             render_view="auto", config=None, **task_settings)

- ``data``, ``split``: read episodes and scenes from a dataset directory
  (``lingonav dataset generate``) instead of generating houses.
- ``seed``: seeds the generated houses and episodes, the episode draws and the actuation
  noise. ``None`` (the default, Gymnasium's convention) draws fresh entropy
  (``numpy.random.SeedSequence().entropy``) for the episode draws and the noise, and keeps the
  houses and episodes of seed 0 (the default dataset, like a dataset on disk). ``reset(seed=s)``
  reseeds the episode draws.
- ``houses``, ``episodes_per_house``, ``rooms``: size of the generated dataset.
- ``sensors`` (grid tasks): any of ``"rgb"``, ``"depth"``, ``"semantic"``; ``resolution``: their side.
- ``max_candidates`` (graph tasks): the least ``K``.
- ``render_mode``: ``"rgb_array"`` or ``None``; ``render_view``: ``"auto"`` (the egocentric RGB
  where ``"rgb"`` is a sensor, else a top-down map), ``"egocentric"`` or ``"topdown"``.
- ``config``: a whole task config (:class:`~lingonav.tasks.pointnav.PointNavConfig`,
  :class:`~lingonav.tasks.roomnav.RoomNavConfig`, :class:`~lingonav.tasks.imagenav.ImageNavConfig`,
  :class:`~lingonav.tasks.vln.GraphTaskConfig`); ``**task_settings``: any of its fields
  (``success_distance=0.2``, ``max_steps=200``, ``pointgoal_convention="habitat"``) or of its
  ``rewards`` (``success_bonus=10.0``, ``slack=0.0``). Anything else is a ``TypeError`` naming
  the accepted keywords. Settings may be given in their JSON form (``panorama={"depth": True}``,
  ``config={...}`` as a dict), so ``gym.make(id, **checkpoint["task_config"])`` works; a trained
  checkpoint's env is :func:`lingonav.envs.make_for_checkpoint` (and
  :class:`lingonav.envs.CheckpointPolicy` runs the checkpoint's agent on it).

## Vector environment

``gym.make_vec(id, num_envs=n, ...)`` builds ``NavVectorEnv``: ``n`` episodes of one task in
one :class:`~lingonav.tasks.batch.TaskBatch` (state batched in one process, no subprocesses),
autoresetting on the step after an episode ends (``AutoresetMode.NEXT_STEP``, Gymnasium's
default; that step ignores the action, returns reward 0 and the new episode's first
observation). Sub-env ``i`` of a vector env reset with ``seed=s`` plays exactly the episodes
(and sees exactly the observations) of a ``NavEnv`` reset with ``seed=s+i``. Its ``info``
follows Gymnasium's vector convention, key by key as ``SyncVectorEnv`` builds it: each key
comes with a boolean mask ``"_key"`` of the sub-envs that set it: ``success`` (the live
sub-envs), ``metrics`` (a dict of arrays, each with its own mask, plus ``info["_metrics"]``:
the sub-envs whose episode ended this step) and ``episode_id`` (object array; on ``reset()``
for all, on autoreset steps for the sub-envs that started a new episode). The sub-envs that
autoreset on a step start their episodes in one batched load, and the metrics of the episodes
that ended are computed together (graph tasks: one compiled call each).

Observations (and the reward, termination, truncation and info arrays) are new arrays on every
``reset()`` and ``step()``: an array the env has returned is never written again, so callers
may keep them (as with Gymnasium's ``SyncVectorEnv(copy=True)``); only internal buffers are
reused.

## Rendering

``render()`` (``render_mode="rgb_array"``) returns a ``uint8`` RGB frame: the egocentric
camera (``(R, R, 3)``) where the task renders ``"rgb"``, otherwise a ``(256, 256, 3)`` top-down
map of the scene with the target rooms tinted, the goal (star), the reference route (green),
the walk so far (blue) and the agent (red arrowhead) (:mod:`lingonav.envs.render`). The vector
env's ``render()`` returns a tuple of the sub-envs' frames, as Gymnasium's vector envs do.

## Version History

The version (``-vN``) is bumped when a change alters, for the same arguments and seed, what
an agent observes, the rewards, the episode ends or the spaces; new keywords with
behaviour-preserving defaults, new info keys and rendering keep it.

- v0: initial release. Before the first release (not versioned): default dataset of 32 houses
  x 32 episodes (was 2 x 4), ``spec.max_episode_steps`` set from the task's ``max_steps``,
  fresh entropy when no seed is given (was seed 0), ``render()`` for every task, vector
  ``info`` with ``_`` masks, ``lingonav/ImageNav-v0`` added, tilted views (LOOK_UP / LOOK_DOWN,
  36-view panoramas) drawn by columns, each pixel's ray within half a pixel of its own
  (``lingonav.sim.render``, ``RenderConfig.tilt``). Added since, without a bump (new
  options; the defaults behave as before): ``reset(options={"episode_id": ...})``, settings in
  their JSON form (``config`` as a dict), RoomNav's ``panorama`` keys documented.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AutoresetMode, VectorEnv

from lingonav.envs.render import TopDownMap
from lingonav.language.speaker import tokenize
from lingonav.tasks.batch import TaskBatchLike, VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.registry import TaskSpec, get_task
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPES

MAX_INSTRUCTION_TOKENS = 80
#: Upper bound of distance observations, metres (houses are far smaller; depth is clipped at ``far``).
MAX_DISTANCE = 100.0
#: Size of the default in-memory dataset (``houses`` x ``episodes_per_house`` episodes).
DEFAULT_HOUSES = 32
DEFAULT_EPISODES_PER_HOUSE = 32
RENDER_VIEWS = ("auto", "egocentric", "topdown")
#: The keyword arguments every lingonav env takes besides the task settings (error messages list them).
ENV_ARGUMENTS = (
    "data", "split", "seed", "houses", "episodes_per_house", "rooms", "sensors", "resolution", "max_candidates",
    "render_mode", "render_view", "max_episode_steps", "config",
)  # fmt: skip


def load_episodes(
    task: str, data: str | None, split: str, seed: int, houses: int, episodes_per_house: int, rooms: tuple[int, int],
    config: Any = None,
) -> tuple[list[Episode], dict[str, Scene]]:
    """Episodes and their scenes, from a dataset directory or generated in memory (with the
    task config's sampling settings, e.g. PointNav's ``max_geodesic``)."""
    if data is not None:
        from lingonav.datasets.generate import Dataset

        ds = Dataset(data)
        eps = ds.episodes(task, split)
        return eps, ds.scenes_for(eps)
    from lingonav.datasets.generate import derived_seed, sample_episodes
    from lingonav.world.house import generate_house

    if get_task(task).sample is None:
        raise gym.error.Error(f"task {task!r} has no per-house sampler; pass data=DIR (a dataset with {task} episodes)")

    eps: list[Episode] = []
    scenes: dict[str, Scene] = {}
    for k in range(houses):
        scene = generate_house(seed * 1_000_003 + k, rooms=rooms)
        scenes[scene.id] = scene
        eps += sample_episodes(
            task, scene, episodes_per_house, seed=derived_seed(seed, task, scene.id), split=split, config=config
        )
    return eps, scenes


def resolve_seed(seed: int | None) -> tuple[int, int]:
    """``(world_seed, draw_seed)`` of a constructor ``seed``.

    A given seed is both (the houses, episodes, episode draws and actuation noise all follow
    it). ``None`` keeps the default world (seed 0) and draws fresh entropy,
    ``numpy.random.SeedSequence().entropy``, for the episode draws and the noise, so that
    unseeded envs (e.g. the sub-envs of a ``SyncVectorEnv``) play different episodes.
    """
    if seed is None:
        return 0, int(np.random.SeedSequence().entropy)  # type: ignore[arg-type]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int or None, not {type(seed).__name__}")
    return int(seed), int(seed)


class InstructionVocab:
    """Token ids for instructions: 0 = padding, 1 = unknown, then words in sorted order."""

    def __init__(self, texts: Sequence[str]) -> None:
        words = sorted({w for t in texts for w in tokenize(t)})
        self.itos = ["<pad>", "<unk>", *words]
        self.stoi = {w: i for i, w in enumerate(self.itos)}

    def __len__(self) -> int:
        return len(self.itos)

    def encode(self, text: str, length: int = MAX_INSTRUCTION_TOKENS) -> np.ndarray:
        ids = [self.stoi.get(w, 1) for w in tokenize(text)][:length]
        out = np.zeros(length, dtype=np.int64)
        out[: len(ids)] = ids
        return out


class SlotDraws:
    """Which episode each slot plays next: slot ``i`` draws uniformly from its own generator
    seeded ``seeds[i]``, in blocks of :attr:`BLOCK` (one generator call per block instead of one
    per autoreset; the single and the vector env draw the same way, so they agree)."""

    BLOCK = 64

    def __init__(self, seeds: Sequence[int], n: int) -> None:
        self.n = int(n)
        self.rngs = [np.random.default_rng(int(s)) for s in seeds]
        self._blocks = np.zeros((len(self.rngs), self.BLOCK), dtype=np.int64)
        self._pos = np.full(len(self.rngs), self.BLOCK, dtype=np.int64)  # every block used up: draw on first use

    def _refill(self, slot: int) -> None:
        self._blocks[slot] = self.rngs[slot].integers(self.n, size=self.BLOCK)
        self._pos[slot] = 0

    def next(self, slot: int) -> int:
        """The next episode index of ``slot``."""
        if self._pos[slot] >= self.BLOCK:
            self._refill(slot)
        k = self._pos[slot]
        self._pos[slot] = k + 1
        return int(self._blocks[slot, k])

    def next_many(self, slots: np.ndarray) -> np.ndarray:
        """:meth:`next` of each of ``slots`` (distinct slot indices), as an int64 array."""
        if len(slots) <= 4:  # a few slots: cheaper one by one than as array operations
            return np.array([self.next(s) for s in slots.tolist()], dtype=np.int64)
        pos = self._pos[slots]
        for slot in slots[pos >= self.BLOCK].tolist():
            self._refill(slot)
        pos = self._pos[slots]
        self._pos[slots] = pos + 1
        return self._blocks[slots, pos]


def task_config(spec: TaskSpec, options: dict[str, Any], *, where: str) -> Any:
    """The task's config built from keyword ``options`` (its fields, and reward fields by name).

    ``config=`` passes a whole config object; a field name (``success_distance=0.2``) sets
    that field; a field of the config's ``rewards`` (``success_bonus=10``) sets the reward.
    Values may also come in their ``dataclasses.asdict`` / JSON form (a dict for a nested
    config such as RoomNav's ``panorama`` or ``rewards``, a list for a tuple; ``config`` as a
    dict), so a checkpoint's ``task_config`` can be passed as it is stored:
    ``gym.make(id, **checkpoint["task_config"])``.
    Anything else is an error naming the accepted names: nothing is silently ignored.
    """
    from lingonav.agents.checkpoint import dataclass_from_dict, field_from_plain

    cfg = options.pop("config", None)
    if cfg is None:
        cfg = spec.config_type()
    elif isinstance(cfg, dict):
        try:
            cfg = dataclass_from_dict(spec.config_type, cfg)
        except TypeError as e:
            raise TypeError(f"{where}: config: {e}") from None
    elif not isinstance(cfg, spec.config_type):
        raise TypeError(f"{where}: config must be a {spec.config_type.__name__}, not {type(cfg).__name__}")
    if not options:
        return cfg
    fields = {f.name for f in dataclasses.fields(cfg)} if dataclasses.is_dataclass(cfg) else set()
    rewards = getattr(cfg, "rewards", None)
    reward_fields = {f.name for f in dataclasses.fields(rewards)} if dataclasses.is_dataclass(rewards) else set()
    unknown = sorted(set(options) - fields - reward_fields)
    if unknown:
        accepted = sorted(fields | reward_fields)
        raise TypeError(
            f"{where}: unknown keyword argument(s) {', '.join(unknown)} for task {spec.name!r}; "
            f"env arguments are {', '.join(a for a in ENV_ARGUMENTS if a != 'config')}; "
            f"task settings are config or {', '.join(accepted)}"
        )
    mine = {k: field_from_plain(type(cfg), k, v) for k, v in options.items() if k in fields}
    theirs = {k: v for k, v in options.items() if k not in fields}
    if theirs:
        mine["rewards"] = dataclasses.replace(rewards, **theirs)  # type: ignore[type-var]
    return dataclasses.replace(cfg, **mine)


def episode_cap(config: Any, default: int, max_episode_steps: int | None, *, where: str) -> Any:
    """``config`` with its ``max_steps`` reconciled with Gymnasium's ``max_episode_steps``.

    ``gym.make_vec`` passes the registration's ``max_episode_steps`` (``default``, the default
    config's ``max_steps``) to the vector env unless the caller passes one. So: no value, ``-1``
    (Gymnasium's "no TimeLimit") or the config's own value changes nothing; a value that
    differs from the default sets ``max_steps`` when ``max_steps`` is the default; the default
    leaves a changed ``max_steps`` alone; two different changed values are a ``TypeError``.
    """
    if max_episode_steps is None or max_episode_steps == -1 or max_episode_steps == config.max_steps:
        return config
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps <= 0:
        raise ValueError(f"{where}: max_episode_steps must be a positive int (or -1), got {max_episode_steps!r}")
    if config.max_steps == default:
        return dataclasses.replace(config, max_steps=int(max_episode_steps))
    if max_episode_steps == default:
        return config
    raise TypeError(
        f"{where}: max_steps={config.max_steps} and max_episode_steps={max_episode_steps} disagree; pass one of them"
    )


class _NavCore:
    """Spaces, episode choice, observation assembly and frames shared by the single and vector envs."""

    task: str
    _last_rgb: np.ndarray | None = None
    _topdown: TopDownMap | None = None

    @property
    def task_spec(self) -> TaskSpec:
        """The task's registry entry (looked up, not stored: specs hold lambdas, envs must pickle)."""
        return get_task(self.task)

    @classmethod
    def default_config(cls, spec: TaskSpec) -> Any:
        """The task config an env of this class uses when given no settings (the registration
        reads its ``max_steps`` for ``spec.max_episode_steps``)."""
        return spec.config_type()

    def _setup(
        self, task: str, num_slots: int, data: str | None, split: str, seed: int | None, houses: int,
        episodes_per_house: int, rooms: tuple[int, int], sensors: Sequence[str], resolution: int,
        max_candidates: int, options: dict[str, Any] | None = None, max_episode_steps: int | None = None,
    ) -> None:
        try:
            spec = get_task(task)
        except KeyError as e:
            raise gym.error.Error(str(e.args[0])) from None
        self.task = task
        self._graph = spec.kind == "graph"
        where = f"lingonav env {task!r}"
        config = task_config(spec, dict(options or {}), where=where)
        config = episode_cap(config, self.default_config(spec).max_steps, max_episode_steps, where=where)
        world_seed, self.draw_seed = resolve_seed(seed)
        self.episodes, self.scenes = load_episodes(
            task, data, split, world_seed, houses, episodes_per_house, rooms, config
        )
        if not self.episodes:
            raise gym.error.Error(f"no {task} episodes in split {split!r}")
        self.visual = VisualConfig(sensors=tuple(sensors), width=resolution, height=resolution)
        self.batch: TaskBatchLike = spec.make_batch(  # type: ignore[misc]
            self.scenes, num_slots, config=config, visual=self.visual, seed=self.draw_seed
        )
        self.draws = SlotDraws([self.draw_seed + i for i in range(num_slots)], len(self.episodes))
        if not self._graph:
            self.single_action = spaces.Discrete(len(spec.actions))
            obs: dict[str, spaces.Space] = dict(self.batch.goal_observation_space())  # type: ignore[union-attr]
            if "rgb" in sensors:
                obs["rgb"] = spaces.Box(0, 255, (resolution, resolution, 3), np.uint8)
            if "depth" in sensors:
                obs["depth"] = spaces.Box(0.0, MAX_DISTANCE, (resolution, resolution, 1), np.float32)
            if "semantic" in sensors:
                obs["semantic"] = spaces.Box(-1, len(ROOM_TYPES), (resolution, resolution), np.int16)
        else:
            self._setup_graph_observations(num_slots, max_candidates, first_move=1)
            return
        self.single_obs = spaces.Dict(obs)

    def _setup_graph_observations(self, num_slots: int, max_candidates: int, first_move: int) -> None:
        """Instruction vocabulary, candidate width ``K`` and the graph tasks' spaces
        (actions below ``first_move`` are answers, ``first_move + k`` moves to candidate ``k``)."""
        self.vocab = InstructionVocab([e.instruction for e in self.episodes])  # type: ignore[attr-defined]
        self._encoded = {e.episode_id: self.vocab.encode(e.instruction) for e in self.episodes}  # type: ignore[attr-defined]
        self._encoded_rows = np.stack([self._encoded[e.episode_id] for e in self.episodes])  # row i: episode i
        self._instructions = np.zeros((num_slots, MAX_INSTRUCTION_TOKENS), dtype=np.int64)
        degree = max(int(s.navgraph.adjacency.getnnz(axis=1).max()) for s in self.scenes.values())  # type: ignore[union-attr]
        self.k = int(max(max_candidates, degree))
        self._node_scratch = np.empty((num_slots, self.k), dtype=np.int64)  # candidate node ids (not observed)
        self.single_action = spaces.Discrete(self.k + first_move)
        self.single_obs = spaces.Dict({
            "instruction": spaces.Box(0, len(self.vocab), (MAX_INSTRUCTION_TOKENS,), np.int64),
            "candidate_heading": spaces.Box(-np.pi, np.pi, (self.k,), np.float32),
            "candidate_distance": spaces.Box(0.0, MAX_DISTANCE, (self.k,), np.float32),
            "candidate_mask": spaces.MultiBinary(self.k),
        })  # fmt: skip

    def _setup_render(self, render_mode: str | None, render_view: str, modes: Sequence[str]) -> None:
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode={render_mode!r} is not supported; choose from {list(modes)} or None")
        if render_view not in RENDER_VIEWS:
            raise ValueError(f"render_view={render_view!r}; choose from {', '.join(RENDER_VIEWS)}")
        has_rgb = not self._graph and self.visual is not None and "rgb" in self.visual.sensors
        if render_view == "egocentric" and not has_rgb:
            raise ValueError(f"render_view='egocentric' needs a grid task with the 'rgb' sensor (task {self.task!r})")
        self.render_view = render_view
        self._egocentric = has_rgb and render_view != "topdown"

    def _load(self, slot: int, index: int | None = None) -> Episode:
        """Start a new episode in ``slot``: episode ``index`` (of :attr:`episodes`), or by
        default one drawn by that slot's generator."""
        ep = self.episodes[self.draws.next(slot) if index is None else index]
        self.batch.load(slot, ep)
        if self._graph:
            self._instructions[slot] = self._encoded[ep.episode_id]
        return ep

    def episode_index(self, episode_id: str) -> int:
        """The index in :attr:`episodes` of the episode ``episode_id`` (``reset(options={"episode_id": ...})``)."""
        index = self._episode_index
        if index is None:
            index = self._episode_index = {e.episode_id: i for i, e in enumerate(self.episodes)}
        try:
            return index[str(episode_id)]
        except KeyError:
            raise ValueError(
                f"episode_id {episode_id!r} is not one of this env's {len(self.episodes)} episodes "
                f"(env.unwrapped.episodes; e.g. {self.episodes[0].episode_id!r})"
            ) from None

    _episode_index: dict[str, int] | None = None

    def _reset_choice(self, options: dict[str, Any] | None) -> int | None:
        """The episode a ``reset(options=...)`` asks for (``{"episode_id": id}``), ``None`` for a
        drawn one; any other option is an error (nothing is silently ignored)."""
        if not options:
            return None
        unknown = sorted(set(options) - {"episode_id"})
        if unknown:
            raise ValueError(f"reset(options=...): unknown option(s) {', '.join(map(repr, unknown))}; the option is 'episode_id'")
        episode_id = options.get("episode_id")
        return None if episode_id is None else self.episode_index(episode_id)

    def _load_many(self, slots: np.ndarray) -> np.ndarray:
        """:meth:`_load` of every slot in ``slots`` (distinct; each draws from its own generator,
        as :meth:`_load` does) in one batched :meth:`~lingonav.tasks.batch.GraphTaskBatch.load_many`;
        returns the indices (into :attr:`episodes`) of the episodes started."""
        picks = self.draws.next_many(slots)
        episodes = self.episodes
        self.batch.load_many(slots, [episodes[i] for i in picks.tolist()])
        if self._graph:
            if len(picks) <= 4:
                for b, i in zip(slots.tolist(), picks.tolist()):
                    self._instructions[b] = self._encoded_rows[i]
            else:
                self._instructions[slots] = self._encoded_rows[picks]
        return picks

    def _observe(self) -> dict[str, np.ndarray]:
        if not self._graph:
            obs = self.batch.observe()
            if "rgb" in obs:
                self._last_rgb = obs["rgb"]
            return {k: obs[k] for k in self.single_obs.spaces}
        c = self.batch.candidate_arrays(self.k, out=self._candidate_out())  # type: ignore[union-attr]
        return self._graph_observation(c)

    def _candidate_out(self) -> dict[str, np.ndarray]:
        """Arrays for the graph observation's candidate tables. The observed ones are new on
        every step (callers may keep observations; nothing of theirs is overwritten later);
        the node indices, not observed, go to a reused scratch buffer. Every row is written."""
        b = self.batch.num_slots
        return {
            "node": self._node_scratch,
            "heading_distance": np.empty((2, b, self.k), dtype=np.float32),  # rows: the two observations
            "mask": np.empty((b, self.k), dtype=np.int8),
        }

    def _graph_observation(self, c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        hd = c["heading_distance"]
        return {
            "instruction": self._instructions.copy(),
            "candidate_heading": hd[0],
            "candidate_distance": hd[1],
            "candidate_mask": c["mask"],
        }

    #: Whether a graph task's step and its candidate observation run as one compiled call
    #: (:meth:`~lingonav.tasks.batch.GraphTaskBatch.step`'s ``candidates_out``); off for envs
    #: that map actions or observe in their own way.
    _fused_graph_step: bool = True

    def _batch_step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the task batch with actions in this env's convention."""
        if self._graph:
            return self.batch.step(actions, mask, gym_actions=True)  # type: ignore[call-arg]
        return self.batch.step(actions, mask)

    def _step_observe(
        self, actions: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`_batch_step` then :meth:`_observe`: ``(rewards, ended, success, observations)``."""
        if self._graph and self._fused_graph_step:
            b, k = self.batch.num_slots, self.k
            hd = np.empty((2, b, k), dtype=np.float32)  # fresh observations (see _candidate_out)
            cmask = np.empty((b, k), dtype=np.int8)
            if mask is None:
                mask = np.ones(b, dtype=bool)
            step_flags = np.zeros((2, b), dtype=bool)
            rewards, _ = self.batch._step_fused(actions, mask, self._node_scratch, hd, cmask, step_flags)  # type: ignore[union-attr]
            obs = {"instruction": self._instructions.copy(), "candidate_heading": hd[0], "candidate_distance": hd[1],
                   "candidate_mask": cmask}  # fmt: skip
            return rewards, step_flags[0], step_flags[1], obs
        rewards, ended, success = self._batch_step(actions, mask)
        return rewards, ended, success, self._observe()

    def _answers(self, actions: np.ndarray) -> np.ndarray:
        """Which actions end an episode by the agent's choice (termination, not truncation)."""
        return actions == 0

    def _frame(self, slot: int) -> np.ndarray:
        """The ``rgb_array`` frame of ``slot`` (see the module docstring, Rendering)."""
        if self._egocentric:
            v = self.visual
            if self._last_rgb is None:
                return np.zeros((v.height, v.width, 3), dtype=np.uint8)
            return np.array(self._last_rgb[slot], dtype=np.uint8)
        if self._topdown is None:
            self._topdown = TopDownMap(self.scenes, self.task, show_graph=self._graph)
        ep = self.batch.episodes[slot]
        if ep is None:
            return self._topdown.blank()
        scene = self.scenes[ep.scene_id]
        if self._graph:
            g = scene.navgraph
            assert g is not None
            walk = g.positions[[g.index(n) for n in self.batch.path(slot)], :2]  # type: ignore[union-attr]
            heading = float(self.batch.sim(ep.scene_id).headings[slot])
        else:
            n = int(self.batch.steps[slot])
            traj = self.batch._traj[slot, : n + 1]  # type: ignore[union-attr]  # x, y, heading after each step
            walk, heading = traj[:, :2], float(traj[-1, 2])
        return self._topdown.frame(scene, ep, walk, heading)


class NavEnv(_NavCore, gym.Env):
    """One lingonav house task as a Gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    _env_spec: EnvSpec | None = None

    def __init__(
        self, task: str = "pointnav", *, data: str | None = None, split: str = "train", seed: int | None = None,
        houses: int = DEFAULT_HOUSES, episodes_per_house: int = DEFAULT_EPISODES_PER_HOUSE,
        rooms: tuple[int, int] = (4, 6), sensors: Sequence[str] = ("rgb", "depth"), resolution: int = 64,
        max_candidates: int = 12, render_mode: str | None = None, render_view: str = "auto",
        max_episode_steps: int | None = None, **task_options: Any,
    ) -> None:
        self._setup(
            task, 1, data, split, seed, houses, episodes_per_house, rooms, sensors, resolution, max_candidates,
            task_options, max_episode_steps,
        )
        self.action_space = self.single_action
        self.observation_space = self.single_obs
        self.render_mode = render_mode
        self._setup_render(render_mode, render_view, self.metadata["render_modes"])

    @property
    def max_steps(self) -> int:
        """The task's step limit (episodes are truncated on this step)."""
        return int(self.batch.config.max_steps)

    @property  # type: ignore[override]
    def spec(self) -> EnvSpec | None:
        """The Gymnasium ``EnvSpec`` (set by ``gym.make``; ``None`` for an env built directly)."""
        return self._env_spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        # gym.make sets the spec, then wraps the env in TimeLimit(the registration's
        # max_episode_steps, or gym.make's own max_episode_steps argument, which the env never
        # sees). With max_steps above the registered value, reset() checks whether an episode
        # was cut at exactly that step (a TimeLimit did it) and says so, once.
        self._env_spec = value
        registered = gym.registry.get(value.id) if value is not None else None
        cap = registered.max_episode_steps if registered is not None else None
        self._registered_cap = cap if cap is not None and self.max_steps > cap else None

    _registered_cap: int | None = None

    def _check_cut_short(self) -> None:
        cap = self._registered_cap
        if cap is not None and self.batch.episodes[0] is not None and not self.batch.done[0] and self.batch.steps[0] == cap:
            self._registered_cap = None
            gym.logger.warn(
                f"{self.spec.id if self.spec else 'env'}: the episode was cut at step {cap} (gym.make's TimeLimit, the "
                f"registered max_episode_steps) before max_steps={self.max_steps}; pass max_episode_steps={self.max_steps} "
                f"to gym.make as well"
            )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        self._check_cut_short()
        if seed is not None:
            self.draws = SlotDraws([seed], len(self.episodes))
        ep = self._load(0, self._reset_choice(options))
        return {k: v[0] for k, v in self._observe().items()}, {"episode_id": ep.episode_id}

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        if not self.action_space.contains(np.int64(action)):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        a = np.array([action], dtype=np.int64)
        rewards, ended, success, obs = self._step_observe(a)
        terminated = bool(ended[0] and self._answers(a)[0])
        truncated = bool(ended[0] and not terminated)
        info: dict[str, Any] = {"success": bool(success[0])}
        if ended[0]:
            info["metrics"] = self.batch.result(0)["metrics"]
        return {k: v[0] for k, v in obs.items()}, float(rewards[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The current frame as a ``uint8`` RGB array (``render_mode="rgb_array"``); ``None``
        (with Gymnasium's warning) when the env was made without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode; pass render_mode='rgb_array'")
            return None
        return self._frame(0)


class NavVectorEnv(_NavCore, VectorEnv):
    """``num_envs`` episodes of one house task stepped together in one process (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, task: str = "pointnav", num_envs: int = 4, *, data: str | None = None, split: str = "train",
        seed: int | None = None, houses: int = DEFAULT_HOUSES, episodes_per_house: int = DEFAULT_EPISODES_PER_HOUSE,
        rooms: tuple[int, int] = (4, 6), sensors: Sequence[str] = ("rgb", "depth"), resolution: int = 64,
        max_candidates: int = 12, render_mode: str | None = None, render_view: str = "auto",
        max_episode_steps: int | None = None, **task_options: Any,
    ) -> None:
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self._setup(
            task, self.num_envs, data, split, seed, houses, episodes_per_house, rooms, sensors, resolution,
            max_candidates, task_options, max_episode_steps,
        )
        self._setup_render(render_mode, render_view, self.metadata["render_modes"])
        self.single_action_space = self.single_action
        self.single_observation_space = self.single_obs
        self.action_space = gym.vector.utils.batch_space(self.single_action, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_obs, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._ended_count = 0  # episodes that ended on the last step (autoreset on the next one)
        self._every_env = np.ones(self.num_envs, dtype=bool)  # copied for each step's mask (cheaper than np.ones)

    @property
    def max_steps(self) -> int:
        """The task's step limit (episodes are truncated on this step)."""
        return int(self.batch.config.max_steps)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            self.draws = SlotDraws(seeds, len(self.episodes))
        every = np.arange(self.num_envs)
        infos: dict[str, Any] = {}
        self._add_episode_ids(infos, every, self._load_many(every), np.ones(self.num_envs, dtype=bool))
        self._autoreset[:] = False
        self._ended_count = 0
        return self._observe(), infos

    def step(self, actions: Any) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        a = actions
        if not (isinstance(a, np.ndarray) and a.dtype == np.int64 and a.shape == (self.num_envs,)):
            a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if self._graph and self._fused_graph_step:
            return self._step_graph(a)
        # Next-step autoreset: envs that ended last step start a new episode now, ignoring the
        # action; all of them in one batched load.
        # (np.count_nonzero: far cheaper than ndarray.any on small arrays; _ended_count, last
        # step's count, spares even that on the steps after which nothing ended.)
        restarted = self._autoreset
        if self._ended_count and np.count_nonzero(restarted):
            slots = np.flatnonzero(restarted)
            started = self._load_many(slots)
            live = ~restarted
        else:
            slots, started, live = None, None, self._every_env.copy()
        rewards, ended, success, obs = self._step_observe(a, live)
        self._ended_count = n_ended = int(np.count_nonzero(ended))
        any_ended = n_ended > 0
        if any_ended:
            terminated = ended & self._answers(a)
            truncated = ended ^ terminated  # terminated is a subset of ended
        else:
            terminated, truncated = np.zeros((2, self.num_envs), dtype=bool)  # two fresh rows
        self._autoreset = ended  # a fresh array each step; ended (and success) only where live
        infos: dict[str, Any] = {}
        if slots is None or len(slots) < self.num_envs:
            infos["success"] = success  # fresh from the batch, False where not live
            infos["_success"] = live
        if any_ended:
            self._add_metrics(infos, ended)
        if slots is not None:
            self._add_episode_ids(infos, slots, started, restarted)
        return obs, rewards, terminated, truncated, infos

    def _step_graph(self, a: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        """:meth:`step` of a graph task whose step and observation are one compiled call: the
        same, with the per-step arrays in as few allocations as it takes (the graph step is
        cheap enough that they show)."""
        b, k = self.num_envs, self.k
        # Fresh rows, one allocation: live (acting) mask, ended, success, terminated, truncated.
        flags = np.zeros((5, b), dtype=bool)
        live, ended, success, terminated, truncated = flags
        restarted = self._autoreset
        slots = started = None
        if self._ended_count and np.count_nonzero(restarted):
            slots = np.flatnonzero(restarted)
            started = self._load_many(slots)
            np.logical_not(restarted, out=live)
        else:
            live[:] = True
        hd = np.empty((2, b, k), dtype=np.float32)  # the two candidate observations, fresh
        cmask = np.empty((b, k), dtype=np.int8)
        rewards, n_ended = self.batch._step_fused(a, live, self._node_scratch, hd, cmask, flags[1:3])  # type: ignore[union-attr]
        obs = {"instruction": self._instructions.copy(), "candidate_heading": hd[0], "candidate_distance": hd[1],
               "candidate_mask": cmask}  # fmt: skip
        self._autoreset = ended
        self._ended_count = n_ended
        infos: dict[str, Any] = {}
        if slots is None or len(slots) < b:
            infos["success"] = success  # False where not live
            infos["_success"] = live
        if n_ended:
            np.logical_and(ended, self._answers(a), out=terminated)
            np.logical_xor(ended, terminated, out=truncated)  # terminated is a subset of ended
            self._add_metrics(infos, ended)
        if slots is not None:
            self._add_episode_ids(infos, slots, started, restarted)
        return obs, rewards, terminated, truncated, infos

    def _add_metrics(self, infos: dict[str, Any], ended: np.ndarray) -> None:
        """``info["metrics"]`` of the episodes that ended this step, as ``SyncVectorEnv`` merges
        the sub-envs' infos (a ``"_key"`` mask per metric and ``info["_metrics"]``), from the
        batch's :meth:`~lingonav.tasks.batch.GraphTaskBatch.metrics_table` where it has one."""
        slots = np.flatnonzero(ended)
        table = self.batch.metrics_table(slots, by_slot=True)
        if table is None:
            for b in slots.tolist():
                self._add_info(infos, {"metrics": self.batch.result(b)["metrics"]}, b)
            return
        masks = np.empty((len(table) + 1, self.num_envs), dtype=bool)  # one mask (row) per key, fresh
        masks[:] = ended
        metrics: dict[str, np.ndarray] = {}
        for j, (key, column) in enumerate(table.items()):
            metrics[key] = column
            metrics[f"_{key}"] = masks[j]
        infos["metrics"] = metrics
        infos["_metrics"] = masks[-1]

    def _add_episode_ids(self, infos: dict[str, Any], slots: np.ndarray, picks: np.ndarray, mask: np.ndarray) -> None:
        """``info["episode_id"]`` (an object array) of the sub-envs ``slots`` that started the
        episodes ``picks`` (indices into :attr:`episodes`) now."""
        if self._episode_ids is None:
            self._episode_ids = np.array([e.episode_id for e in self.episodes], dtype=object)
        ids = np.empty(self.num_envs, dtype=object)  # None everywhere
        ids[slots] = self._episode_ids[picks]
        infos["episode_id"] = ids
        infos["_episode_id"] = mask.copy()

    _episode_ids: np.ndarray | None = None

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``uint8`` RGB frame per sub-env (a tuple, as Gymnasium's vector envs return);
        ``None`` (with a warning) when made without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode; pass render_mode='rgb_array'")
            return None
        return tuple(self._frame(b) for b in range(self.num_envs))

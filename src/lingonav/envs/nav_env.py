"""Gymnasium environments for every task, single and natively vectorised.

``NavEnv`` is one episode at a time; ``NavVectorEnv`` holds ``num_envs`` episodes in one
:class:`~lingonav.tasks.batch.TaskBatch` (state batched in one process, no subprocesses)
and autoresets on the step after an episode ends (``AutoresetMode.NEXT_STEP``, Gymnasium's
default). Sub-environment ``i`` of a vector env reset with ``seed=s`` plays exactly the
episodes (and, for learners, sees exactly the observations) of a ``NavEnv`` reset with
``seed=s+i``.

Episodes come from a dataset directory (``data=...``, ``split=...``) or, by default, from a
few small houses generated in memory from ``seed``.

Spaces:
- grid tasks: ``Discrete(6)`` (PointNav: STOP, FORWARD, TURN_LEFT, TURN_RIGHT, LOOK_UP,
  LOOK_DOWN) or ``Discrete(4)`` (RoomNav, no looking up or down); observations
  ``pointgoal`` (rho, phi) or ``target_room`` (room-type index) plus the rendered sensors.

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

It is a PointNav config field; other tasks reject it, like any unknown keyword. See :func:`lingonav.tasks.pointnav.pointgoal_polar`.
- graph tasks: ``Discrete(K + 1)``: 0 = STOP, ``k + 1`` = move to candidate ``k`` (an index
  beyond the current viewpoint's candidates, see ``candidate_mask``, stays put for a step);
  observations ``instruction`` (token ids, 0-padded), ``candidate_heading``,
  ``candidate_distance``, ``candidate_mask``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from lingonav.language.speaker import tokenize
from lingonav.tasks.batch import TaskBatchLike, VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.registry import TaskSpec, get_task
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPES

MAX_INSTRUCTION_TOKENS = 80
#: Upper bound of distance observations, metres (houses are far smaller; depth is clipped at ``far``).
MAX_DISTANCE = 100.0


def load_episodes(
    task: str, data: str | None, split: str, seed: int, houses: int, episodes_per_house: int, rooms: tuple[int, int],
) -> tuple[list[Episode], dict[str, Scene]]:
    """Episodes and their scenes, from a dataset directory or generated in memory."""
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
        eps += sample_episodes(task, scene, episodes_per_house, seed=derived_seed(seed, task, scene.id), split=split)
    return eps, scenes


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
        self._blocks: list[list[int]] = [[] for _ in self.rngs]
        self._pos = [0] * len(self.rngs)

    def next(self, slot: int) -> int:
        """The next episode index of ``slot``."""
        if self._pos[slot] >= len(self._blocks[slot]):
            self._blocks[slot] = self.rngs[slot].integers(self.n, size=self.BLOCK).tolist()
            self._pos[slot] = 0
        self._pos[slot] += 1
        return self._blocks[slot][self._pos[slot] - 1]


def task_config(spec: TaskSpec, options: dict[str, Any], *, where: str) -> Any:
    """The task's config built from keyword ``options`` (its fields, and reward fields by name).

    ``config=`` passes a whole config object; a field name (``success_distance=0.2``) sets
    that field; a field of the config's ``rewards`` (``success_bonus=10``) sets the reward.
    Anything else is an error naming the accepted names: nothing is silently ignored.
    """
    import dataclasses

    cfg = options.pop("config", None)
    if cfg is None:
        cfg = spec.config_type()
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
            f"env arguments are data, split, seed, houses, episodes_per_house, rooms, sensors, resolution, "
            f"max_candidates; task settings are {', '.join(accepted)}"
        )
    mine = {k: v for k, v in options.items() if k in fields}
    theirs = {k: v for k, v in options.items() if k not in fields}
    if theirs:
        mine["rewards"] = dataclasses.replace(rewards, **theirs)
    return dataclasses.replace(cfg, **mine)


class _NavCore:
    """Spaces, episode choice and observation assembly shared by the single and vector envs."""

    def _setup(
        self, task: str, num_slots: int, data: str | None, split: str, seed: int, houses: int,
        episodes_per_house: int, rooms: tuple[int, int], sensors: Sequence[str], resolution: int,
        max_candidates: int, options: dict[str, Any] | None = None,
    ) -> None:
        try:
            self.spec = get_task(task)
        except KeyError as e:
            raise gym.error.Error(str(e.args[0])) from None
        self.task = task
        self._graph = self.spec.kind == "graph"
        config = task_config(self.spec, dict(options or {}), where=f"lingonav env {task!r}")
        self.episodes, self.scenes = load_episodes(task, data, split, seed, houses, episodes_per_house, rooms)
        if not self.episodes:
            raise gym.error.Error(f"no {task} episodes in split {split!r}")
        self.visual = VisualConfig(sensors=tuple(sensors), width=resolution, height=resolution)
        self.batch: TaskBatchLike = self.spec.make_batch(  # type: ignore[misc]
            self.scenes, num_slots, config=config, visual=self.visual, seed=seed
        )
        self.draws = SlotDraws([seed + i for i in range(num_slots)], len(self.episodes))
        if not self._graph:
            self.single_action = spaces.Discrete(len(self.spec.actions))
            obs: dict[str, spaces.Space] = dict(self.batch.goal_observation_space())  # type: ignore[union-attr]
            if "rgb" in sensors:
                obs["rgb"] = spaces.Box(0, 255, (resolution, resolution, 3), np.uint8)
            if "depth" in sensors:
                obs["depth"] = spaces.Box(0.0, MAX_DISTANCE, (resolution, resolution, 1), np.float32)
            if "semantic" in sensors:
                obs["semantic"] = spaces.Box(-1, len(ROOM_TYPES), (resolution, resolution), np.int16)
        else:
            self.vocab = InstructionVocab([e.instruction for e in self.episodes])  # type: ignore[attr-defined]
            self._encoded = {e.episode_id: self.vocab.encode(e.instruction) for e in self.episodes}  # type: ignore[attr-defined]
            self._instructions = np.zeros((num_slots, MAX_INSTRUCTION_TOKENS), dtype=np.int64)
            degree = max(s.navgraph.adjacency.getnnz(axis=1).max() for s in self.scenes.values())  # type: ignore[union-attr]
            self.k = int(max(max_candidates, degree))
            self._node_scratch = np.empty((num_slots, self.k), dtype=np.int64)  # candidate node ids (not observed)
            self.single_action = spaces.Discrete(self.k + 1)
            obs = {
                "instruction": spaces.Box(0, len(self.vocab), (MAX_INSTRUCTION_TOKENS,), np.int64),
                "candidate_heading": spaces.Box(-np.pi, np.pi, (self.k,), np.float32),
                "candidate_distance": spaces.Box(0.0, MAX_DISTANCE, (self.k,), np.float32),
                "candidate_mask": spaces.MultiBinary(self.k),
            }
        self.single_obs = spaces.Dict(obs)

    def _load(self, slot: int) -> Episode:
        """Start a new episode in ``slot``, drawn by that slot's generator."""
        ep = self.episodes[self.draws.next(slot)]
        self.batch.load(slot, ep)
        if self._graph:
            self._instructions[slot] = self._encoded[ep.episode_id]
        return ep

    def _observe(self) -> dict[str, np.ndarray]:
        if not self._graph:
            obs = self.batch.observe()
            return {k: obs[k] for k in self.single_obs.spaces}
        b = self.batch.num_slots
        # Fresh arrays every step (callers may keep observations); the kernel fills every row.
        c = self.batch.candidate_arrays(  # type: ignore[union-attr]
            self.k,
            out={
                "node": self._node_scratch,
                "heading": np.empty((b, self.k), dtype=np.float32),
                "distance": np.empty((b, self.k), dtype=np.float32),
                "mask": np.empty((b, self.k), dtype=np.int8),
            },
        )
        return {
            "instruction": self._instructions.copy(),
            "candidate_heading": c["heading"],
            "candidate_distance": c["distance"],
            "candidate_mask": c["mask"],
        }

    def _batch_step(self, actions: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the task batch with actions in this env's convention."""
        if self._graph:
            return self.batch.step(actions, mask, gym_actions=True)  # type: ignore[call-arg]
        return self.batch.step(actions, mask)

    def _stop_code(self) -> int:
        return 0


class NavEnv(_NavCore, gym.Env):
    """One lingonav task as a Gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, task: str = "pointnav", *, data: str | None = None, split: str = "train", seed: int = 0,
        houses: int = 2, episodes_per_house: int = 4, rooms: tuple[int, int] = (4, 6),
        sensors: Sequence[str] = ("rgb", "depth"), resolution: int = 64, max_candidates: int = 12,
        render_mode: str | None = None, **task_options: Any,
    ) -> None:
        self._setup(
            task, 1, data, split, seed, houses, episodes_per_house, rooms, sensors, resolution, max_candidates,
            task_options,
        )
        self.action_space = self.single_action
        self.observation_space = self.single_obs
        self.render_mode = render_mode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self.draws = SlotDraws([seed], len(self.episodes))
        ep = self._load(0)
        return {k: v[0] for k, v in self._observe().items()}, {"episode_id": ep.episode_id}

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        if not self.action_space.contains(np.int64(action)):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        rewards, ended, success = self._batch_step(np.array([action], dtype=np.int64))
        terminated = bool(ended[0] and int(action) == self._stop_code())
        truncated = bool(ended[0] and not terminated)
        info: dict[str, Any] = {"success": bool(success[0])}
        if ended[0]:
            info["metrics"] = self.batch.result(0)["metrics"]
        return {k: v[0] for k, v in self._observe().items()}, float(rewards[0]), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if not self._graph and "rgb" in self.visual.sensors:
            return self.batch.observe()["rgb"][0]
        return None


class NavVectorEnv(_NavCore, VectorEnv):
    """``num_envs`` episodes of one task stepped together in one process (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, task: str = "pointnav", num_envs: int = 4, *, data: str | None = None, split: str = "train",
        seed: int = 0, houses: int = 2, episodes_per_house: int = 4, rooms: tuple[int, int] = (4, 6),
        sensors: Sequence[str] = ("rgb", "depth"), resolution: int = 64, max_candidates: int = 12,
        render_mode: str | None = None, **task_options: Any,
    ) -> None:
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self._setup(
            task, self.num_envs, data, split, seed, houses, episodes_per_house, rooms, sensors, resolution,
            max_candidates, task_options,
        )
        self.single_action_space = self.single_action
        self.single_observation_space = self.single_obs
        self.action_space = gym.vector.utils.batch_space(self.single_action, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_obs, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            self.draws = SlotDraws(seeds, len(self.episodes))
        ids = []
        for b in range(self.num_envs):
            ids.append(self._load(b).episode_id)
        self._autoreset[:] = False
        return self._observe(), {"episode_id": np.array(ids)}

    def step(self, actions: Any) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        # Next-step autoreset: envs that ended last step start a new episode now, ignoring the action.
        if self._autoreset.any():
            for b in np.flatnonzero(self._autoreset).tolist():
                self._load(b)
        rewards, ended, success = self._batch_step(a, ~self._autoreset)
        terminated = ended & (a == self._stop_code())
        truncated = ended ^ terminated
        self._autoreset = ended  # a fresh array each step; ended (and success) only where live
        infos: dict[str, Any] = {"success": success}
        return self._observe(), rewards, terminated, truncated, infos

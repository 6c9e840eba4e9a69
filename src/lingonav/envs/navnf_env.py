"""The NAV-NF Gymnasium environment ``lingonav/NavNF-v0``, single and natively vectorised.

Subclasses of :class:`lingonav.envs.nav_env.NavEnv` / :class:`~lingonav.envs.nav_env.NavVectorEnv`
over :class:`lingonav.tasks.navnf.NavNFTaskBatch`. Action space ``Discrete(K + 2)``:
``0`` = STOP ("the object is here"), ``1`` = NOT_FOUND ("it is not in the room"), ``k + 2``
= move to candidate ``k`` (an index beyond the current candidates stays put for a step).
Both answers terminate the episode; the step limit truncates it. Observations as the other
graph tasks: ``instruction`` token ids, ``candidate_heading``, ``candidate_distance``,
``candidate_mask``. ``info["metrics"]`` of the last step holds the episode's NAV-NF terms
(reach, answer correct, coverage, path lengths).

Episodes come from a NAV-NF dataset directory (``data=``, written by ``lingonav bench navnf``)
or, by default, from a few small houses generated in memory from ``seed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lingonav.envs.nav_env import (
    MAX_DISTANCE,
    MAX_INSTRUCTION_TOKENS,
    InstructionVocab,
    NavEnv,
    NavVectorEnv,
    SlotDraws,
    task_config,
)
from lingonav.sim.graph_sim import GraphSim
from lingonav.tasks.episode import Episode
from lingonav.tasks.registry import get_task
from lingonav.tasks.navnf import (
    NavNFConfig,
    NavNFDatasetSpec,
    NavNFTaskBatch,
    generate_navnf,
    read_navnf_dataset,
)

ENV_ID = "lingonav/NavNF-v0"
STOP_ACTION, NOT_FOUND_ACTION, FIRST_MOVE = 0, 1, 2


class _NavNFCore:
    """Episode loading, spaces and action mapping shared by the single and the vector env."""

    def _setup(  # type: ignore[override]
        self, task: str, num_slots: int, data: str | None, split: str, seed: int, houses: int,
        episodes_per_house: int, rooms: tuple[int, int], sensors: Sequence[str], resolution: int, max_candidates: int,
        options: dict[str, Any] | None = None,
    ) -> None:
        self.task = "navnf"
        self.spec = get_task("navnf")
        opts = dict(options or {})
        opts.setdefault("config", NavNFConfig().graph)
        config = task_config(self.spec, opts, where="lingonav env 'navnf'")
        if data is not None:
            splits, scenes = read_navnf_dataset(data)
        else:
            splits, scenes, _ = generate_navnf(NavNFDatasetSpec(
                houses=max(2, houses), pairs_per_house=max(1, episodes_per_house // 2), seed=seed, rooms=rooms))  # fmt: skip
        if split not in splits:
            raise gym.error.Error(f"unknown split {split!r}; choose from {sorted(splits)}")
        self.episodes: list[Episode] = list(splits[split])
        self.scenes = {sid: scenes[sid] for sid in sorted({e.scene_id for e in self.episodes})}
        if not self.episodes:
            raise gym.error.Error(f"no navnf episodes in split {split!r}")
        self.batch = NavNFTaskBatch(self.scenes, num_slots, config=config)
        self.draws = SlotDraws([seed + i for i in range(num_slots)], len(self.episodes))
        self.vocab = InstructionVocab([e.instruction for e in self.episodes])  # type: ignore[attr-defined]
        self._encoded = {e.episode_id: self.vocab.encode(e.instruction) for e in self.episodes}  # type: ignore[attr-defined]
        self._instructions = np.zeros((num_slots, MAX_INSTRUCTION_TOKENS), dtype=np.int64)
        degree = max(int(s.navgraph.adjacency.getnnz(axis=1).max()) for s in self.scenes.values())  # type: ignore[union-attr]
        self.k = int(max(max_candidates, degree))
        self._graph = True  # the graph-task _load and _observe of _NavCore
        self._node_scratch = np.empty((num_slots, self.k), dtype=np.int64)
        self.single_action = spaces.Discrete(self.k + FIRST_MOVE)
        self.single_obs = spaces.Dict({
            "instruction": spaces.Box(0, len(self.vocab), (MAX_INSTRUCTION_TOKENS,), np.int64),
            "candidate_heading": spaces.Box(-np.pi, np.pi, (self.k,), np.float32),
            "candidate_distance": spaces.Box(0.0, MAX_DISTANCE, (self.k,), np.float32),
            "candidate_mask": spaces.MultiBinary(self.k),
        })  # fmt: skip
        self.visual = None

    def _to_batch_actions(self, actions: np.ndarray) -> np.ndarray:
        a = np.asarray(actions, dtype=np.int64)
        k = a - FIRST_MOVE
        n = self.batch.num_candidates()
        moves = np.where(k < n, k, NavNFTaskBatch.NOOP)
        return np.where(a == STOP_ACTION, GraphSim.STOP, np.where(a == NOT_FOUND_ACTION, GraphSim.NOT_FOUND, moves))


class NavNFEnv(_NavNFCore, NavEnv):
    """``lingonav/NavNF-v0``, one episode at a time (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("task", None)
        kwargs.setdefault("sensors", ())
        super().__init__("navnf", **kwargs)

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        if not self.action_space.contains(np.int64(action)):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        rewards, ended, success = self.batch.step(self._to_batch_actions(np.array([action])))
        terminated = bool(ended[0] and int(action) in (STOP_ACTION, NOT_FOUND_ACTION))
        truncated = bool(ended[0] and not terminated)
        info: dict[str, Any] = {"success": bool(success[0])}
        if ended[0]:
            info["metrics"] = self.batch.result(0)["metrics"]
        return {k: v[0] for k, v in self._observe().items()}, float(rewards[0]), terminated, truncated, info

    def render(self) -> None:
        return None


class NavNFVectorEnv(_NavNFCore, NavVectorEnv):
    """``num_envs`` NAV-NF episodes stepped together in one process, next-step autoreset."""

    def __init__(self, num_envs: int = 4, **kwargs: Any) -> None:
        kwargs.pop("task", None)
        kwargs.setdefault("sensors", ())
        super().__init__("navnf", num_envs, **kwargs)

    def step(self, actions: Any) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        a = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        for b in np.flatnonzero(self._autoreset):
            self._load(int(b))
        live = ~self._autoreset
        rewards, ended, success = self.batch.step(self._to_batch_actions(a), mask=live)
        terminated = ended & ((a == STOP_ACTION) | (a == NOT_FOUND_ACTION))
        truncated = ended & ~terminated
        self._autoreset = ended.copy()
        return self._observe(), rewards.astype(np.float64), terminated, truncated, {"success": success & live}

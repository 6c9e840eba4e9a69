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
``candidate_mask`` (``MultiBinary(K)``). No images: perception of objects is the agent's own
business (the verifier's detector is not an observation).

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
             rooms=(4, 6), max_candidates=12, render_mode=None, config=None, **task_settings)

- ``data``: a NAV-NF dataset directory (``navnf.json``, written by ``lingonav bench navnf``);
  ``split``: ``train``, ``val_seen`` or ``val_unseen``.
- ``seed``, ``houses``, ``episodes_per_house``, ``rooms``, ``max_candidates``, ``render_mode``:
  as in :mod:`lingonav.envs.nav_env` (``render()`` is the top-down map, with the target room
  tinted and, for a feasible episode, the goal viewpoints starred and the object outlined).
- ``config``: a :class:`~lingonav.tasks.vln.GraphTaskConfig` (default
  ``NavNFConfig().graph``, ``max_steps=40``); ``**task_settings``: any of its fields
  (``max_steps``, ``success_bonus``, ``success_distance``, ...).

## Version History

Bumped as :mod:`lingonav.envs.nav_env` says.

- v0: initial release. Before the first release (not versioned): default 16 houses x 8 pairs
  (was 2 x 2), ``spec.max_episode_steps = 40``, fresh entropy when no seed is given,
  top-down ``render()``, vector ``info`` with ``_`` masks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from lingonav.datasets.navnf import NavNFDatasetSpec, generate_navnf, read_navnf_dataset
from lingonav.envs.nav_env import (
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
from lingonav.tasks.registry import TaskSpec, get_task

ENV_ID = "lingonav/NavNF-v0"
STOP_ACTION, NOT_FOUND_ACTION, FIRST_MOVE = 0, 1, 2
#: Size of the default in-memory dataset: houses, and episodes asked per house (two per pair).
DEFAULT_HOUSES = 16
DEFAULT_EPISODES_PER_HOUSE = 16


class _NavNFCore:
    """Episode loading, spaces and action mapping shared by the single and the vector env."""

    _fused_graph_step = False  # NAV-NF maps its actions first (_batch_step)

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
        self.batch = NavNFTaskBatch(self.scenes, num_slots, config=config)
        self.draws = SlotDraws([self.draw_seed + i for i in range(num_slots)], len(self.episodes))
        self._graph = True  # the graph-task _load, _observe and _frame of _NavCore
        self.visual = None
        self._setup_graph_observations(num_slots, max_candidates, first_move=FIRST_MOVE)  # type: ignore[attr-defined]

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


def _defaults(kwargs: dict[str, Any]) -> dict[str, Any]:
    kwargs.pop("task", None)
    kwargs.setdefault("sensors", ())
    kwargs.setdefault("houses", DEFAULT_HOUSES)
    kwargs.setdefault("episodes_per_house", DEFAULT_EPISODES_PER_HOUSE)
    return kwargs


class NavNFEnv(_NavNFCore, NavEnv):
    """``lingonav/NavNF-v0``, one episode at a time (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("navnf", **_defaults(kwargs))


class NavNFVectorEnv(_NavNFCore, NavVectorEnv):
    """``num_envs`` NAV-NF episodes stepped together in one process, next-step autoreset."""

    def __init__(self, num_envs: int = 4, **kwargs: Any) -> None:
        super().__init__("navnf", num_envs, **_defaults(kwargs))

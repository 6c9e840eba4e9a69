"""The baselines every table starts with: random, forward-only, and the (privileged) expert.

Agents follow :mod:`lingonav.tasks.loop`'s protocol: ``reset(mask, episode_ids)`` and
``act(observations)``. Random agents draw from a generator seeded per episode, so an
episode's actions do not depend on which other episodes share the batch, and a resumed
evaluation reproduces them. The expert is privileged (it reads the batch's goal fields) and
says so.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridAction
from lingonav.tasks.loop import Agent, PrivilegedAgent, is_privileged

__all__ = ["AGENTS", "Agent", "ExpertAgent", "ForwardOnlyAgent", "PrivilegedAgent", "RandomAgent", "episode_seed",
           "is_privileged", "make_agent"]  # fmt: skip


def episode_seed(seed: int, episode_id: str) -> int:
    """A stable per-episode seed (CRC32 of the id, mixed with ``seed``)."""
    return (zlib.crc32(episode_id.encode("utf-8")) ^ (seed * 0x9E3779B1)) & 0xFFFFFFFF


def num_slots(observations: Mapping[str, np.ndarray]) -> int:
    """The batch width of ``observations`` (the length of any of its arrays)."""
    for v in observations.values():
        return len(v)
    raise ValueError("empty observations")


class _PerSlotRng:
    def __init__(self, seed: int) -> None:
        self.seed = seed
        self.rngs: dict[int, np.random.Generator] = {}
        self.count: dict[int, int] = {}

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        for s in np.flatnonzero(mask):
            self.rngs[int(s)] = np.random.default_rng(episode_seed(self.seed, str(episode_ids[s])))
            self.count[int(s)] = 0


class RandomAgent(_PerSlotRng):
    """Random actions, as the random baselines of the source benchmarks.

    Grid tasks: FORWARD, TURN_LEFT or TURN_RIGHT uniformly, and STOP with probability
    ``stop_prob`` per step (default 0.02, so about 50 steps on average). Graph tasks (R2R's
    random baseline, Anderson et al. 2018): a uniformly random candidate for ``moves`` steps
    (default 5), then STOP. Reads only ``candidate_mask`` (graph tasks).
    """

    name = "random"

    def __init__(self, seed: int = 0, stop_prob: float = 0.02, moves: int = 5) -> None:
        super().__init__(seed)
        self.stop_prob = stop_prob
        self.moves = moves

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        n = num_slots(observations)
        masks = observations.get("candidate_mask")
        graph = masks is not None
        out = np.full(n, GraphSim.STOP if graph else int(GridAction.STOP), dtype=np.int64)
        for b, rng in self.rngs.items():
            if graph:
                k = int(np.asarray(masks[b]).sum())  # type: ignore[index]
                out[b] = GraphSim.STOP if self.count[b] >= self.moves or k == 0 else int(rng.integers(k))
                self.count[b] += 1
            else:
                stop = rng.random() < self.stop_prob
                move = int(rng.integers(1, 4))  # always drawn, so the stream does not depend on stop
                out[b] = int(GridAction.STOP) if stop else move
        return out


class ForwardOnlyAgent(_PerSlotRng):
    """Always forward.

    Grid tasks: FORWARD every step, never STOP (episodes end at the step limit). Graph tasks:
    the candidate closest to straight ahead (``candidate_heading``), for ``moves`` steps, then STOP.
    """

    name = "forward"

    def __init__(self, seed: int = 0, moves: int = 5) -> None:
        super().__init__(seed)
        self.moves = moves

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        n = num_slots(observations)
        if "candidate_mask" not in observations:
            return np.full(n, int(GridAction.FORWARD), dtype=np.int64)
        mask = np.asarray(observations["candidate_mask"], dtype=bool)
        score = np.where(mask, np.abs(observations["candidate_heading"]), np.inf)
        out = np.argmin(score, axis=1).astype(np.int64)
        for b in range(n):
            k = self.count.get(b, 0)
            if k >= self.moves or not mask[b].any():
                out[b] = GraphSim.STOP
            self.count[b] = k + 1
        return out


class ExpertAgent:
    """The task's shortest-path expert. Privileged: it reads the batch's goal distance fields."""

    name = "expert"
    privileged = ("expert_actions",)

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        return None

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:
        return batch.expert_actions()


AGENTS: dict[str, Callable[..., Agent]] = {
    "random": RandomAgent,
    "forward": ForwardOnlyAgent,
    "expert": ExpertAgent,
}


def make_agent(name: str, seed: int = 0) -> Agent:
    """An agent from the registry by name, or from a checkpoint file (``PATH.pt``, see
    :mod:`lingonav.agents.checkpoint`); :class:`OptionError` listing the known names.

    A checkpoint's agent carries ``required_visual`` (the sensors it was trained on, which
    the runner then renders) and ``trained_task``.
    """
    from lingonav.agents.checkpoint import is_checkpoint_path, load_agent

    if is_checkpoint_path(name):
        loaded = load_agent(name, seed=seed)
        agent = loaded.agent
        agent.required_visual = loaded.visual
        agent.trained_task = loaded.task
        return agent
    try:
        factory = AGENTS[name]
    except KeyError:
        raise OptionError(
            "--agent", f"unknown agent {name!r}; choose one of: {', '.join(sorted(AGENTS))}, or a checkpoint file PATH.pt"
        ) from None
    return factory(seed=seed)

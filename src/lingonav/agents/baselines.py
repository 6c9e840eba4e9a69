"""The Agent protocol and the baselines every table starts with: random, forward-only, expert.

Agents are batched: ``reset`` is told which slots start which episodes, ``act`` returns one
action per slot of the :class:`~lingonav.tasks.batch.TaskBatch`. An agent may read the
batch (the expert does: it is privileged); learned agents use only the observations.
Random agents draw from a generator seeded per episode, so an episode's actions do not
depend on which other episodes share the batch, and a resumed evaluation reproduces them.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridAction
from lingonav.tasks.episode import Episode


@runtime_checkable
class Agent(Protocol):
    """What the evaluation runner drives."""

    name: str

    def reset(self, slots: Sequence[int], episodes: Sequence[Episode]) -> None:
        """``episodes[i]`` starts in slot ``slots[i]``."""

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        """One action per slot (actions for done or empty slots are ignored)."""


def episode_seed(seed: int, episode_id: str) -> int:
    """A stable per-episode seed (CRC32 of the id, mixed with ``seed``)."""
    return (zlib.crc32(episode_id.encode("utf-8")) ^ (seed * 0x9E3779B1)) & 0xFFFFFFFF


class _PerSlotRng:
    def __init__(self, seed: int) -> None:
        self.seed = seed
        self.rngs: dict[int, np.random.Generator] = {}

    def reset(self, slots: Sequence[int], episodes: Sequence[Episode]) -> None:
        for s, e in zip(slots, episodes):
            self.rngs[int(s)] = np.random.default_rng(episode_seed(self.seed, e.episode_id))


class RandomAgent(_PerSlotRng):
    """Random actions, as the random baselines of the source benchmarks.

    Grid tasks: FORWARD, TURN_LEFT or TURN_RIGHT uniformly, and STOP with probability
    ``stop_prob`` per step (default 0.02, so about 50 steps on average). Graph tasks (R2R's
    random baseline, Anderson et al. 2018): a uniformly random candidate for ``moves`` steps
    (default 5), then STOP.
    """

    name = "random"

    def __init__(self, seed: int = 0, stop_prob: float = 0.02, moves: int = 5) -> None:
        super().__init__(seed)
        self.stop_prob = stop_prob
        self.moves = moves
        self.count: dict[int, int] = {}

    def reset(self, slots: Sequence[int], episodes: Sequence[Episode]) -> None:
        super().reset(slots, episodes)
        for s in slots:
            self.count[int(s)] = 0

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        out = np.zeros(batch.num_slots, dtype=np.int64)
        graph = hasattr(batch, "candidate_arrays")
        masks = batch.candidate_arrays()["mask"] if graph else None
        for b in range(batch.num_slots):
            if batch.done[b] or b not in self.rngs:
                out[b] = GraphSim.STOP if graph else int(GridAction.STOP)
                continue
            rng = self.rngs[b]
            if graph:
                k = int(masks[b].sum())  # type: ignore[index]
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
    the candidate closest to straight ahead, for ``moves`` steps, then STOP.
    """

    name = "forward"

    def __init__(self, seed: int = 0, moves: int = 5) -> None:
        super().__init__(seed)
        self.moves = moves
        self.count: dict[int, int] = {}

    def reset(self, slots: Sequence[int], episodes: Sequence[Episode]) -> None:
        super().reset(slots, episodes)
        for s in slots:
            self.count[int(s)] = 0

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        if not hasattr(batch, "candidate_arrays"):
            return np.full(batch.num_slots, int(GridAction.FORWARD), dtype=np.int64)
        c = batch.candidate_arrays()
        score = np.where(c["mask"], np.abs(c["heading"]), np.inf)
        out = np.argmin(score, axis=1).astype(np.int64)
        for b in range(batch.num_slots):
            n = self.count.get(b, 0)
            if n >= self.moves or not c["mask"][b].any():
                out[b] = GraphSim.STOP
            self.count[b] = n + 1
        return out


class ExpertAgent:
    """The task's shortest-path expert (privileged: it reads the batch's goal fields)."""

    name = "expert"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def reset(self, slots: Sequence[int], episodes: Sequence[Episode]) -> None:
        return None

    def act(self, observations: dict[str, np.ndarray], batch: Any) -> np.ndarray:
        return batch.expert_actions()


AGENTS: dict[str, Callable[..., Agent]] = {
    "random": RandomAgent,
    "forward": ForwardOnlyAgent,
    "expert": ExpertAgent,
}


def make_agent(name: str, seed: int = 0) -> Agent:
    """An agent from the registry by name; :class:`OptionError` listing the known names."""
    try:
        factory = AGENTS[name]
    except KeyError:
        raise OptionError("--agent", f"unknown agent {name!r}; choose one of: {', '.join(sorted(AGENTS))}") from None
    return factory(seed=seed)

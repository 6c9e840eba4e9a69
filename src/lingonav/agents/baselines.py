"""The baselines every table starts with: random, forward-only, and the (privileged) expert;
and the table of agents ``lingonav evaluate --agent NAME`` can run.

Agents follow :mod:`lingonav.tasks.loop`'s protocol: ``reset(mask, episode_ids)`` and
``act(observations)``. Random agents draw from a generator seeded per episode, so an
episode's actions do not depend on which other episodes share the batch, and a resumed
evaluation reproduces them. The expert is privileged (it reads the batch's goal fields) and
says so.

:data:`AGENT_TABLE` lists every agent that needs no training, with the observations it reads
(:attr:`AgentEntry.reads`): an agent applies to a task when the task's sensors
(:attr:`TaskSpec.sensors <lingonav.tasks.registry.TaskSpec.sensors>`) include all of them, so
the street route followers (:mod:`lingonav.agents.street_agents`: go-straight, random walk,
the directions program) are offered where their observations exist and refused elsewhere
with the list of agents that do apply (:func:`agent_names`, :func:`make_agent`). Agents
whose stop length is the mean route length of the training split (``calibrated``) get it
from ``train_episodes``, as the street bench sets them.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridAction
from lingonav.tasks.loop import Agent, PrivilegedAgent, is_privileged

__all__ = ["AGENTS", "AGENT_TABLE", "Agent", "AgentEntry", "ExpertAgent", "ForwardOnlyAgent", "PrivilegedAgent", "RandomAgent",
           "agent_applies", "agent_names", "episode_seed", "is_privileged", "make_agent"]  # fmt: skip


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


def mean_route_moves(episodes: Sequence[Any] | None) -> float | None:
    """Mean moves (``len(path) - 1``) of the reference paths of ``episodes``; ``None`` without any."""
    paths = [p for p in (getattr(e, "path", None) for e in episodes or ()) if p]
    return float(np.mean([len(p) - 1 for p in paths])) if paths else None


def _go_straight(seed: int = 0, *, train_episodes: Sequence[Any] | None = None) -> Agent:
    """:class:`~lingonav.agents.street_agents.GoStraightAgent` stopping after the mean moves of
    the training routes (39 without them: the mean of 1 km street regions)."""
    from lingonav.agents.street_agents import GoStraightAgent

    moves = mean_route_moves(train_episodes)
    agent = GoStraightAgent() if moves is None else GoStraightAgent(max(1, round(moves)))
    agent.settings = {"moves": agent.moves}  # type: ignore[attr-defined]
    return agent


def _random_walk(seed: int = 0, *, train_episodes: Sequence[Any] | None = None) -> Agent:
    """:class:`~lingonav.agents.street_agents.RandomWalkAgent` stopping with probability
    ``1 / mean moves`` of the training routes (``1 / 39`` without them)."""
    from lingonav.agents.street_agents import RandomWalkAgent

    moves = mean_route_moves(train_episodes)
    agent = RandomWalkAgent(seed) if moves is None else RandomWalkAgent(seed, 1.0 / max(1.0, moves))
    agent.settings = {"stop_probability": agent.stop_probability}  # type: ignore[attr-defined]
    return agent


def _directions_program(seed: int = 0, *, train_episodes: Sequence[Any] | None = None) -> Agent:
    """:class:`~lingonav.agents.street_agents.DirectionsProgramAgent` with its defaults (trained on nothing)."""
    from lingonav.agents.street_agents import DirectionsProgramAgent

    return DirectionsProgramAgent()


@dataclass(frozen=True)
class AgentEntry:
    """One agent of :data:`AGENT_TABLE`.

    Attributes:
        factory: ``factory(seed=..., [train_episodes=...])`` -> the agent.
        reads: observation keys the agent needs; it applies to the tasks whose sensors include them all.
        summary: one line for ``--help``.
        calibrated: the factory takes ``train_episodes`` (the training split) to set its stop length.
    """

    factory: Callable[..., Agent]
    reads: tuple[str, ...] = ()
    summary: str = ""
    calibrated: bool = False


_STREET_READS = ("instruction_text", "compass", "candidate_heading", "candidate_distance", "candidate_mask")

#: Every agent ``--agent NAME`` can run without a checkpoint.
AGENT_TABLE: dict[str, AgentEntry] = {
    "random": AgentEntry(RandomAgent, summary="random moves (graph: 5 random candidates, then STOP)"),
    "forward": AgentEntry(ForwardOnlyAgent, summary="always forward (graph: 5 moves nearest ahead, then STOP)"),
    "expert": AgentEntry(ExpertAgent, summary="the shortest-path expert (privileged)"),
    "go_straight": AgentEntry(_go_straight, ("candidate_heading", "candidate_mask"), calibrated=True,
                              summary="the candidate nearest ahead, STOP after the mean moves of the training routes"),
    "random_walk": AgentEntry(_random_walk, ("candidate_mask",), calibrated=True,
                              summary="random candidates, STOP with probability 1 / mean training route moves"),
    "directions_program": AgentEntry(_directions_program, _STREET_READS,
                                     summary="parses the route directions and executes them from observations"),
}  # fmt: skip

#: Name -> factory of :data:`AGENT_TABLE` (``factory(seed=0)`` builds the agent).
AGENTS: dict[str, Callable[..., Agent]] = {name: e.factory for name, e in AGENT_TABLE.items()}


def agent_applies(name: str, task: str) -> bool:
    """Whether agent ``name`` of :data:`AGENT_TABLE` can run on ``task``: the task observes all it reads."""
    from lingonav.tasks.registry import get_task

    return set(AGENT_TABLE[name].reads) <= set(get_task(task).sensors)


def agent_names(task: str | None = None) -> tuple[str, ...]:
    """Names of :data:`AGENT_TABLE`, or only those that apply to ``task``."""
    return tuple(n for n in AGENT_TABLE if task is None or agent_applies(n, task))


def agent_tasks(name: str) -> tuple[str, ...]:
    """The registered tasks agent ``name`` applies to."""
    from lingonav.tasks.registry import task_names

    return tuple(t for t in task_names() if agent_applies(name, t))


def make_agent(name: str, seed: int = 0, *, task: str | None = None, train_episodes: Sequence[Any] | None = None) -> Agent:
    """An agent of :data:`AGENT_TABLE` by name, or from a checkpoint file (``PATH.pt``, see
    :mod:`lingonav.agents.checkpoint`); :class:`OptionError` listing the known names.

    Args:
        task: the task it will run on: an agent reading observations the task does not have
            is an :class:`OptionError` naming them and the agents that do apply.
        train_episodes: the training split, for the agents whose stop length is the mean
            route length (``calibrated``; their ``settings`` attribute records what it gave).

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
    entry = AGENT_TABLE.get(name)
    if entry is None:
        raise OptionError(
            "--agent", f"unknown agent {name!r}; choose one of: {', '.join(sorted(AGENTS))}, or a checkpoint file PATH.pt"
        ) from None
    if task is not None and not agent_applies(name, task):
        from lingonav.tasks.registry import get_task

        missing = [k for k in entry.reads if k not in get_task(task).sensors]
        raise OptionError("--agent", f"agent {name!r} reads {', '.join(missing)}, which {task} does not observe (it is for "
                          f"{', '.join(agent_tasks(name)) or 'no registered task'}); for {task} choose one of: "
                          f"{', '.join(agent_names(task))}, or a checkpoint file PATH.pt")  # fmt: skip
    if entry.calibrated:
        return entry.factory(seed=seed, train_episodes=train_episodes)
    return entry.factory(seed=seed)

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

The NAV-NF agents (:mod:`lingonav.agents.navnf_agents`) read the NAV-NF sensors and apply
there alone: ``always_not_found``, ``llm_only`` (its offline rule planner, no LLM), ``roam`` and
``roam_oracle`` ("roam (oracle perception)", privileged); ``random`` where NAV-NF's observations
are is NAV-NF's own random baseline, answering STOP or NOT_FOUND (:attr:`AgentEntry.variants`).
ROAM's stage-1 room navigator is learned: an entry that ``trains`` is fitted when it is built,
on the :class:`TrainingData` given (``lingonav evaluate`` passes the dataset's train split,
val_seen picking the epoch; seeded), and its ``settings`` say what it was trained on. The fitted navigator is kept per process for the same data and seed
(:attr:`TrainingData.key`), so the shards of a run and ``roam`` beside ``roam_oracle`` share it.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.sim.graph_sim import GraphSim
from lingonav.sim.grid_sim import GridAction
from lingonav.tasks.loop import Agent, PrivilegedAgent, is_privileged

__all__ = ["AGENTS", "AGENT_TABLE", "Agent", "AgentEntry", "ExpertAgent", "ForwardOnlyAgent", "PrivilegedAgent", "RandomAgent",
           "TrainingData", "agent_applies", "agent_names", "episode_seed", "is_privileged", "make_agent"]  # fmt: skip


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
class TrainingData:
    """What an agent fitted when it is built learns from: a dataset's training split.

    Attributes:
        episodes: the training episodes.
        scenes: their scenes (and those of ``val_episodes``), by id.
        val_episodes: held-out episodes of the training houses (val_seen) that pick the checkpoint.
        key: identifies the data (the dataset's path and manifest fingerprint): a model fitted on
            the same key and seed is reused within a process; ``None`` fits every time.
    """

    episodes: Sequence[Any]
    scenes: Mapping[str, Any]
    val_episodes: Sequence[Any] = ()
    key: Hashable | None = None


_FITTED: dict[tuple[Hashable, int], tuple[Any, dict[str, Any]]] = {}


def _fitted_navigator(training: TrainingData | None, seed: int, name: str) -> tuple[Any, dict[str, Any]]:
    """ROAM's room navigator fitted on ``training`` (:func:`lingonav.agents.navnf_bc.fit_navigator`), reused per key and seed."""
    from lingonav.agents.navnf_bc import fit_navigator

    if training is None:
        raise OptionError("--agent", f"{name} learns its room navigator from a dataset's train split when it is built: "
                          "run it with `lingonav evaluate --data DIR --task navnf` (or give training=TrainingData(...))")  # fmt: skip
    cache_key = (training.key, int(seed))
    if training.key is not None and cache_key in _FITTED:
        return _FITTED[cache_key]
    try:
        fitted = fit_navigator(training.episodes, training.scenes, val=training.val_episodes, seed=seed)
    except ValueError as e:
        raise OptionError("--agent", f"{name}: cannot train its room navigator on the train split ({e})") from None
    if training.key is not None:
        _FITTED[cache_key] = fitted
    return fitted


def _random_navnf(seed: int = 0) -> Agent:
    """:class:`~lingonav.agents.navnf_agents.RandomNavNFAgent`: 8 random candidates, then STOP or NOT_FOUND at random."""
    from lingonav.agents.navnf_agents import RandomNavNFAgent

    return RandomNavNFAgent(seed)


def _always_not_found(seed: int = 0) -> Agent:
    """:class:`~lingonav.agents.navnf_agents.AlwaysNotFoundAgent`: NOT_FOUND at the first step."""
    from lingonav.agents.navnf_agents import AlwaysNotFoundAgent

    return AlwaysNotFoundAgent(seed)


def _llm_only(seed: int = 0) -> Agent:
    """:class:`~lingonav.agents.navnf_agents.LLMNavNFAgent` with its offline rule planner (no LLM is called)."""
    from lingonav.agents.navnf_agents import LLMNavNFAgent

    agent = LLMNavNFAgent(seed)
    agent.settings = {"planner": agent.llm}  # type: ignore[attr-defined]
    return agent


def _recognizer_note() -> str:
    from lingonav.tasks.navnf_sensors import DEFAULT_RECOGNIZER_SEEDS as S

    return (f"the task's sensor, trained on {len(S)} generated houses (generator seeds {S[0]}-{S[-1]}, 5-8 rooms), "
            "none of the dataset's")


def _roam(seed: int = 0, *, training: TrainingData | None = None) -> Agent:
    """:class:`~lingonav.agents.navnf_agents.ROAMAgent` (with FREE, the rule explorer as stage 2), its
    room navigator fitted on ``training`` (see :class:`TrainingData`)."""
    from lingonav.agents.navnf_agents import ROAMAgent

    navigator, info = _fitted_navigator(training, seed, "roam")
    agent = ROAMAgent(navigator, seed=seed)
    agent.settings = {"navigator": info, "stage2": agent.llm, "use_free": True,  # type: ignore[attr-defined]
                      "room_recognizer": _recognizer_note()}
    return agent


def _roam_oracle(seed: int = 0, *, training: TrainingData | None = None) -> Agent:
    """:class:`~lingonav.agents.navnf_agents.OracleROAMAgent` ("roam (oracle perception)", privileged) on
    ROAM's fitted navigator: ground-truth room types, the verifier's detector, global shortest paths."""
    from lingonav.agents.navnf_agents import OracleROAMAgent

    navigator, info = _fitted_navigator(training, seed, "roam_oracle")
    agent = OracleROAMAgent(navigator, seed=seed)
    agent.settings = {"navigator": info, "stage2": agent.llm, "use_free": True,  # type: ignore[attr-defined]
                      "perception": "ground-truth room types, the verifier's detector and shortest paths over the whole "
                                    "graph (privileged: the upper baseline of honest perception)"}
    return agent


@dataclass(frozen=True)
class AgentEntry:
    """One agent of :data:`AGENT_TABLE`.

    Attributes:
        factory: ``factory(seed=..., [train_episodes=...], [training=...])`` -> the agent.
        reads: observation keys the agent needs; it applies to the tasks whose sensors include them all.
        summary: one line for ``--help``.
        calibrated: the factory takes ``train_episodes`` (the training split) to set its stop length.
        trains: the factory takes ``training`` (:class:`TrainingData`) and fits a model on it when
            it is built (ROAM's room navigator).
        variants: ``(reads, factory)`` pairs: on a task that observes all of ``reads``, the first
            such ``factory`` is used instead (NAV-NF's own random baseline where its sensors are).
    """

    factory: Callable[..., Agent]
    reads: tuple[str, ...] = ()
    summary: str = ""
    calibrated: bool = False
    trains: bool = False
    variants: tuple[tuple[tuple[str, ...], Callable[..., Agent]], ...] = ()


_STREET_READS = ("instruction_text", "compass", "candidate_heading", "candidate_distance", "candidate_mask")
#: What the NAV-NF agents' memory reads (:func:`lingonav.agents.navnf_agents.slot_view`): NAV-NF's sensors alone have it.
_NAVNF_READS = ("active", "instruction", "viewpoint", "candidate_node", "candidate_heading", "candidate_distance",
                "candidate_free", "candidate_room_type", "candidate_room_probs", "candidate_mask", "room_probs", "room_type",
                "detection_name", "detection_score", "detection_depth", "detection_heading", "detection_mask")  # fmt: skip

#: Every agent ``--agent NAME`` can run without a checkpoint.
AGENT_TABLE: dict[str, AgentEntry] = {
    "random": AgentEntry(RandomAgent, variants=((_NAVNF_READS, _random_navnf),),
                         summary="random moves (graph: 5 random candidates, then STOP; navnf: 8, then STOP or NOT_FOUND)"),
    "forward": AgentEntry(ForwardOnlyAgent, summary="always forward (graph: 5 moves nearest ahead, then STOP)"),
    "expert": AgentEntry(ExpertAgent, summary="the shortest-path expert (privileged)"),
    "go_straight": AgentEntry(_go_straight, ("candidate_heading", "candidate_mask"), calibrated=True,
                              summary="the candidate nearest ahead, STOP after the mean moves of the training routes"),
    "random_walk": AgentEntry(_random_walk, ("candidate_mask",), calibrated=True,
                              summary="random candidates, STOP with probability 1 / mean training route moves"),
    "directions_program": AgentEntry(_directions_program, _STREET_READS,
                                     summary="parses the route directions and executes them from observations"),
    "always_not_found": AgentEntry(_always_not_found, _NAVNF_READS, summary="answers NOT_FOUND at the first step"),
    "llm_only": AgentEntry(_llm_only, _NAVNF_READS,
                           summary="the LLM-only agent's offline rule planner on text observations (no LLM is called)"),
    "roam": AgentEntry(_roam, _NAVNF_READS, trains=True,
                       summary="ROAM: a room navigator trained on the train split when built, then the rule room explorer"),
    "roam_oracle": AgentEntry(_roam_oracle, _NAVNF_READS, trains=True,
                              summary="roam (oracle perception): true rooms, the verifier's detector, global paths (privileged)"),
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


def make_agent(
    name: str, seed: int = 0, *, task: str | None = None, train_episodes: Sequence[Any] | None = None,
    training: TrainingData | None = None,
) -> Agent:
    """An agent of :data:`AGENT_TABLE` by name, or from a checkpoint file (``PATH.pt``, see
    :mod:`lingonav.agents.checkpoint`); :class:`OptionError` listing the known names.

    Args:
        task: the task it will run on: an agent reading observations the task does not have
            is an :class:`OptionError` naming them and the agents that do apply.
        train_episodes: the training split, for the agents whose stop length is the mean
            route length (``calibrated``; their ``settings`` attribute records what it gave).
        training: the training split and its scenes, for the agents fitted when they are built
            (``trains``; their ``settings`` say what they were trained on).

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
    factory = entry.factory
    if task is not None:
        from lingonav.tasks.registry import get_task

        sensors = set(get_task(task).sensors)
        factory = next((f for reads, f in entry.variants if set(reads) <= sensors), entry.factory)
    if entry.calibrated:
        return factory(seed=seed, train_episodes=train_episodes)
    if entry.trains:
        return factory(seed=seed, training=training)
    return factory(seed=seed)

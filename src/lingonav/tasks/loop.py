"""The agent protocol and the one episode loop every consumer shares.

An **agent is a function of its observations**::

    agent.reset(mask, episode_ids)      # slots where mask is True start a new episode
    actions = agent.act(observations)   # one action per slot, from the observations alone

``observations`` is what the task's ``observe()`` returns (a dict of ``(B, ...)`` arrays);
the simulator batch is never handed to such an agent. Agents that need privileged state
(the shortest-path expert, an oracle-pose planner, an agent reading ground-truth rooms) are a
separate, named kind: they set ``privileged`` to the names of what they read and receive the
batch as a second argument, ``act(observations, batch)``; every table marks them.

:func:`run_episodes` is the loop used by the evaluation runner, the demo, demonstration and
DAgger collection and the trainers' closed-loop evaluations: fill the slots, observe, act,
(optionally) let the caller choose the executed action, step, hand finished episodes back,
refill, until every episode has run. It is also the PPO trainers' rollout loop
(:mod:`lingonav.training.ppo`): their episodes come from an endless generator that draws the
next (curriculum) episode when a slot frees, the learner is the agent, and ``until`` ends the
loop after the last update.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lingonav.tasks.episode import Episode


@runtime_checkable
class Agent(Protocol):
    """An agent that sees only its observations (see the module docstring)."""

    name: str

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        """Slots where ``mask`` is True start episode ``episode_ids[slot]`` (recurrent state, per-episode seeds)."""

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """One action per slot, in the batch's action convention (ignored for finished slots)."""


@runtime_checkable
class PrivilegedAgent(Protocol):
    """An agent that reads state beyond the observations; ``privileged`` names what (non-empty)."""

    name: str
    privileged: tuple[str, ...]

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None: ...

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray: ...


def is_privileged(agent: Any) -> bool:
    """Whether ``agent`` declares privileged inputs (then it is driven with the batch)."""
    return bool(getattr(agent, "privileged", ()))


def agent_actions(agent: Any, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:
    """``agent``'s actions: observations only, unless it declares privileged inputs."""
    if is_privileged(agent):
        return np.asarray(agent.act(observations, batch), dtype=np.int64)
    return np.asarray(agent.act(observations), dtype=np.int64)


def describe_agent(agent: Any) -> dict[str, Any]:
    """What a report says of an agent: its name and whether (and what) it reads beyond observations."""
    priv = tuple(getattr(agent, "privileged", ()))
    return {"name": getattr(agent, "name", type(agent).__name__), "privileged": bool(priv), "privileged_inputs": list(priv)}


@dataclass
class Step:
    """One step of the loop, as :func:`run_episodes`'s ``on_step`` sees it."""

    observations: Mapping[str, np.ndarray]
    proposed: np.ndarray  # the agent's actions
    actions: np.ndarray  # the executed actions (``choose``'s, or the agent's)
    live: np.ndarray  # slots that were running before the step
    rewards: np.ndarray
    ended: np.ndarray  # slots whose episode ended on this step
    success: np.ndarray


def run_episodes(
    batch: Any,
    agent: Any,
    episodes: Iterable[Episode],
    *,
    choose: Callable[[Mapping[str, np.ndarray], np.ndarray, Any], np.ndarray] | None = None,
    on_step: Callable[[Step], Sequence[int] | None] | None = None,
    stop_after: int | None = None,
    until: Callable[[], bool] | None = None,
) -> Iterator[tuple[int, Episode, dict[str, Any] | None]]:
    """Run ``episodes`` on ``batch`` with ``agent``; yield ``(slot, episode, result)`` as each ends.

    Slots are filled in episode order and refilled as episodes end, so every episode runs
    exactly once. ``episodes`` is read lazily: the next episode is taken from it only when a
    slot is free (after ``on_step`` of the step that freed it), so a generator may choose it
    then (a curriculum on the steps so far) and may be endless. ``result`` is
    ``batch.result(slot)``, or ``None`` for an episode that ``on_step`` abandoned.

    Args:
        choose: ``choose(observations, proposed, batch) -> actions`` picks the executed
            actions (DAgger's expert/learner mix); default: the agent's. An agent with a
            ``record_taken(actions)`` method is told what was executed.
        on_step: called after every step with a :class:`Step`; may return slots to abandon
            now (e.g. a trajectory cap), which end with result ``None``.
        stop_after: end after this many episodes have ended (resumption tests).
        until: asked once per step, after the agent has chosen its actions and before they
            are executed; when it returns True the loop ends there: that step is not taken and
            the episodes in progress are not yielded. An agent that learns in ``act`` (PPO's
            update on the observations after a full rollout) thus ends the loop right after
            its last update, without a wasted step.
    """
    source = iter(episodes)
    b = batch.num_slots
    current: list[Episode | None] = [None] * b
    ended_count = 0

    def fill(slots: Sequence[int]) -> None:
        mask = np.zeros(b, dtype=bool)
        for s in slots:
            ep = next(source, None)
            if ep is None:
                break
            batch.load(s, ep)
            current[s] = ep
            mask[s] = True
        if mask.any():
            agent.reset(mask, [e.episode_id if e is not None and mask[i] else None for i, e in enumerate(current)])

    fill(range(b))
    while not bool(np.all(batch.done)):
        obs = batch.observe()
        proposed = agent_actions(agent, obs, batch)
        if until is not None and until():
            return
        actions = proposed if choose is None else np.asarray(choose(obs, proposed, batch), dtype=np.int64)
        if hasattr(agent, "record_taken"):
            agent.record_taken(actions)
        live = ~np.asarray(batch.done, dtype=bool)
        rewards, ended, success = batch.step(actions)
        finished = [int(s) for s in np.flatnonzero(ended)]
        abandoned: list[int] = []
        if on_step is not None:
            extra = on_step(Step(obs, proposed, actions, live, rewards, ended, success))
            for s in extra or ():
                s = int(s)
                if not ended[s] and not batch.done[s]:
                    batch.done[s] = True
                    abandoned.append(s)
        freed = []
        for s in finished + abandoned:
            ep = current[s]
            assert ep is not None
            yield s, ep, (batch.result(s) if s in finished else None)
            current[s] = None
            freed.append(s)
            ended_count += 1
            if stop_after is not None and ended_count >= stop_after:
                return
        fill(freed)

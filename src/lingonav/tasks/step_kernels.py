"""Compiled inner loops of the task batches (:mod:`lingonav.tasks.batch`).

A task step is the simulator's step plus a little bookkeeping per slot (the step counter,
the trajectory logs, the progress reward, success and the step limit). Done as a dozen
numpy calls per scene, that bookkeeping cost up to ten times the graph simulator's step
itself; one numba loop over the live slots costs about as much as the step
(``benchmarks/env_bench.py`` measures the ratio). The graph kernel also does the move itself,
with GraphSim's candidate-order helper; candidate rows come from GraphSim's own kernel.

Graph action codes (batch convention): ``k >= 0`` candidate ``k``, ``-1`` STOP, ``-2`` NOT_FOUND,
``-3`` NOOP (stay put for a step). With ``gym_actions`` the kernels read the Gymnasium
env's convention instead: ``0`` STOP, ``k + 1`` candidate ``k``, a candidate index beyond
the viewpoint's candidates NOOP.
"""

from __future__ import annotations

import math

import numpy as np

from lingonav.jit import helper, kernel
from lingonav.sim.graph_sim import GraphAction, _candidate_column

# Plain ints of GraphAction (numba folds module-level ints into the compiled code).
STOP = int(GraphAction.STOP)
NOT_FOUND = int(GraphAction.NOT_FOUND)
NOOP = int(GraphAction.NOOP)


# Not inline="always": numba's IR inliner warns on this helper ("NumbaIRAssumptionWarning:
# variable ... is not in scope", asking users to report it); LLVM inlines the call anyway.
@helper
def _batch_action(a: int, degree: int, gym_actions: bool) -> int:
    if not gym_actions:
        return a
    if a == 0:
        return STOP
    if a < 0:
        return -100  # invalid
    return a - 1 if a - 1 < degree else NOOP


@kernel
def graph_task_step_kernel(
    neighbors: np.ndarray,
    headings: np.ndarray,
    distances: np.ndarray,
    degree: np.ndarray,
    ranks: np.ndarray,
    allow_not_found: bool,
    slots: np.ndarray,
    mask: np.ndarray,
    actions: np.ndarray,
    gym_actions: bool,
    sim_nodes: np.ndarray,
    sim_headings: np.ndarray,
    sim_path_length: np.ndarray,
    sim_steps: np.ndarray,
    sim_done: np.ndarray,
    sim_outcome: np.ndarray,
    steps: np.ndarray,
    done: np.ndarray,
    success: np.ndarray,
    goal_dist: np.ndarray,
    is_goal: np.ndarray,
    path: np.ndarray,
    path_len: np.ndarray,
    action_log: np.ndarray,
    max_steps: int,
    success_bonus: float,
    rewards: np.ndarray,
    ended: np.ndarray,
    success_now: np.ndarray,
) -> int:
    """One step of the ``slots`` of one scene that are running and where ``mask``, in place
    (see the module docstring); ``rewards``, ``ended`` and ``success_now`` are this step's.

    Returns -1, or the first slot whose action is invalid (then nothing has changed).
    """
    for m in range(slots.shape[0]):
        i = slots[m]
        if done[i] or not mask[i]:
            continue
        a = _batch_action(actions[i], degree[sim_nodes[i]], gym_actions)
        if not (a == STOP or a == NOOP or (a == NOT_FOUND and allow_not_found) or (a >= 0 and a < degree[sim_nodes[i]])):
            return i
    width = neighbors.shape[1]
    cols = np.empty(width, dtype=np.int64)
    rels = np.empty(width)
    for m in range(slots.shape[0]):
        i = slots[m]
        if done[i] or not mask[i]:
            continue
        before = sim_nodes[i]
        a = _batch_action(actions[i], degree[before], gym_actions)
        if a >= 0:
            c = _candidate_column(headings, ranks, degree, before, sim_headings[i], a, cols, rels)
            sim_path_length[i] += distances[before, c]
            sim_headings[i] = headings[before, c]
            sim_nodes[i] = neighbors[before, c]
            sim_steps[i] += 1
        elif a == STOP or a == NOT_FOUND:
            sim_done[i] = True
            sim_outcome[i] = 1 if a == STOP else 2
            sim_steps[i] += 1
        after = sim_nodes[i]
        steps[i] += 1
        action_log[i, steps[i] - 1] = a
        if after != before:
            path[i, path_len[i]] = after
            path_len[i] += 1
        stopped = a == STOP or a == NOT_FOUND
        hit = stopped and is_goal[i, after]
        d0 = goal_dist[i, before]
        d1 = goal_dist[i, after]
        progress = d0 - d1 if (np.isfinite(d0) and np.isfinite(d1)) else 0.0
        rewards[i] = progress + (success_bonus if hit else 0.0)
        if stopped or steps[i] >= max_steps:
            done[i] = True
            success[i] = hit
            success_now[i] = hit
            ended[i] = True
    return -1


@kernel
def grid_task_record_kernel(
    live: np.ndarray,
    actions: np.ndarray,
    stop: int,
    xy: np.ndarray,
    heading: np.ndarray,
    d_new: np.ndarray,
    collided: np.ndarray,
    success_ok: np.ndarray,
    max_steps: int,
    progress_scale: float,
    slack: float,
    collision_penalty: float,
    success_bonus: float,
    steps: np.ndarray,
    traj: np.ndarray,
    dist_log: np.ndarray,
    action_log: np.ndarray,
    collisions: np.ndarray,
    distance: np.ndarray,
    total_rewards: np.ndarray,
    done: np.ndarray,
    success: np.ndarray,
    rewards: np.ndarray,
    ended: np.ndarray,
    success_now: np.ndarray,
) -> None:
    """Record one GridSim step of the ``live`` slots (row ``m`` of ``xy`` ... ``success_ok``
    belongs to slot ``live[m]``): reward (:func:`lingonav.tasks.rewards.step_reward`), logs,
    the end of episodes by STOP or the step limit."""
    for m in range(live.shape[0]):
        i = live[m]
        stopped = actions[i] == stop
        hit = stopped and success_ok[m]
        prev = distance[i]
        cur = d_new[m]
        # math.isfinite on the float64 scalars (np.isfinite's ufunc typing costs more to compile)
        progress = prev - cur if (math.isfinite(prev) and math.isfinite(cur)) else 0.0
        r = progress_scale * progress + slack + collision_penalty * collided[m] + (success_bonus if hit else 0.0)
        steps[i] += 1
        t = steps[i]
        traj[i, t, 0] = xy[m, 0]
        traj[i, t, 1] = xy[m, 1]
        traj[i, t, 2] = heading[m]
        dist_log[i, t] = cur
        action_log[i, t - 1] = actions[i]
        collisions[i] += collided[m]
        distance[i] = cur
        rewards[i] = r
        total_rewards[i] += r
        if stopped or t >= max_steps:
            done[i] = True
            success[i] = hit
            success_now[i] = hit
            ended[i] = True

"""The one episode loop: episodes read lazily (a generator may draw the next one when a slot
frees, and may be endless), and ``until`` ends the loop before a step is taken."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lingonav.agents.baselines import RandomAgent
from lingonav.tasks.loop import Step, run_episodes
from lingonav.tasks.pointnav import PointNavConfig
from lingonav.tasks.registry import get_task, make_batch
from lingonav.world.house import generate_house


@pytest.fixture(scope="module")
def world():
    scene = generate_house(11, rooms=(4, 6))
    return {scene.id: scene}, get_task("pointnav").sample(scene, 7, seed=0, split="val_unseen")


def _batch(scenes, width: int = 3):
    return make_batch("pointnav", scenes, width, config=PointNavConfig(max_steps=12))


def test_a_generator_gives_what_the_list_gives(world) -> None:
    scenes, eps = world
    from_list = [(s, e.episode_id, r["actions"]) for s, e, r in run_episodes(_batch(scenes), RandomAgent(seed=2), eps)]
    from_gen = [(s, e.episode_id, r["actions"]) for s, e, r in run_episodes(_batch(scenes), RandomAgent(seed=2), (e for e in eps))]
    assert from_gen == from_list and len(from_list) == len(eps)
    assert {e for _, e, _ in from_list} == {e.episode_id for e in eps}


def test_episodes_are_drawn_when_a_slot_frees(world) -> None:
    scenes, eps = world
    steps = 0
    ended_at: dict[int, int] = {}  # step number -> episodes it ended
    drawn_at: list[int] = []  # the step count at each draw

    def on_step(step: Step) -> None:
        nonlocal steps
        steps += 1
        ended_at[steps] = int(step.ended.sum())

    def draws():  # long enough to outlast stop_after (an eager loop would take them all at once)
        for k in range(60):
            drawn_at.append(steps)
            yield eps[k % len(eps)]

    results = list(run_episodes(_batch(scenes), RandomAgent(seed=1), draws(), on_step=on_step, stop_after=9))
    assert len(results) == 9 and len(drawn_at) < 20
    assert drawn_at[:3] == [0, 0, 0]  # one per slot to start
    # Every later draw comes right after a step that ended an episode, one draw per ended episode.
    later = drawn_at[3:]
    assert later and all(ended_at[s] >= 1 for s in later)
    for s in set(later):
        assert later.count(s) == ended_at[s]


def test_until_ends_the_loop_before_the_step(world) -> None:
    scenes, eps = world
    batch = _batch(scenes)
    real_step, executed, acted = batch.step, [], []
    agent = RandomAgent(seed=0)
    real_act = agent.act

    def step(actions, *a, **k):
        executed.append(np.array(actions))
        return real_step(actions, *a, **k)

    def act(observations):
        acted.append(1)
        return real_act(observations)

    batch.step, agent.act = step, act
    out = list(run_episodes(batch, agent, itertools.cycle(eps), until=lambda: len(executed) >= 20))
    assert len(executed) == 20 and len(acted) == 21  # the 21st actions were chosen, never executed
    assert all(r is not None for _, _, r in out) and len(out) >= 3  # only finished episodes are yielded (12-step cap)

"""Agents see observations only; privileged agents are a named kind that says what it reads."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import lingonav
from lingonav.agents.baselines import AGENT_TABLE, AGENTS, ExpertAgent, ForwardOnlyAgent, RandomAgent
from lingonav.tasks.loop import agent_actions, describe_agent, is_privileged, run_episodes
from lingonav.tasks.registry import get_task, make_batch
from lingonav.world.house import generate_house


def _agent_classes() -> list[type]:
    """Every class in the package that implements the agent protocol (``reset`` and ``act``)."""
    pytest.importorskip("torch")
    found = []
    for mod in pkgutil.walk_packages(lingonav.__path__, "lingonav."):
        if mod.name.endswith("__main__"):
            continue
        m = importlib.import_module(mod.name)
        for _, cls in inspect.getmembers(m, inspect.isclass):
            if cls.__module__ != m.__name__ or getattr(cls, "_is_protocol", False):
                continue
            reset = getattr(cls, "reset", None)
            act = getattr(cls, "act", None)
            if reset is None or act is None:
                continue
            params = list(inspect.signature(reset).parameters)
            if params[:3] == ["self", "mask", "episode_ids"]:
                found.append(cls)
    return found


def test_every_non_privileged_agent_takes_observations_only() -> None:
    classes = _agent_classes()
    names = {c.__name__ for c in classes}
    assert {"RandomAgent", "ForwardOnlyAgent", "ExpertAgent", "BCAgent", "PPOAgent", "ClassicalAgent", "ROAMAgent",
            "EstimatedPoseClassicalAgent", "ActiveNeuralSLAMAgent", "FrontierAgent"} <= names, names
    for cls in classes:
        params = [p for p in inspect.signature(cls.act).parameters if p != "self"]
        if getattr(cls, "privileged", ()):
            assert all(isinstance(x, str) and x for x in cls.privileged), cls
            assert len(params) == 2, f"{cls.__name__}: a privileged agent's act is act(observations, batch)"
        else:
            assert params == ["observations"], f"{cls.__name__}.act{params}: a non-privileged agent sees observations only"


class _NoBatch:
    """Stands in for the batch where an observation-only agent must never look."""

    def __getattr__(self, name: str):
        raise AssertionError(f"a non-privileged agent read batch.{name}")


@pytest.mark.parametrize("task", ["pointnav", "objectnav"])
@pytest.mark.parametrize("agent_cls", [RandomAgent, ForwardOnlyAgent])
def test_observation_agents_run_without_the_batch(task: str, agent_cls: type) -> None:
    scene = generate_house(11, rooms=(4, 6))
    eps = get_task(task).sample(scene, 3, seed=0, split="val_unseen")
    batch = make_batch(task, {scene.id: scene}, 2)
    agent = agent_cls(seed=1)
    assert not is_privileged(agent)
    seen = []
    real = agent.act

    def act(observations):  # the loop passes the observations, and nothing else
        assert isinstance(observations, dict) and all(isinstance(v, np.ndarray) for v in observations.values())
        seen.append(set(observations))
        return real(observations)

    agent.act = act
    results = [r for _, _, r in run_episodes(batch, agent, eps)]
    assert len(results) == 3 and seen
    # agent_actions never passes a batch to it either
    assert agent_actions(agent, batch.observe(), _NoBatch()).shape == (2,)


def test_privileged_agents_are_named_and_reported() -> None:
    assert describe_agent(ExpertAgent()) == {"name": "expert", "privileged": True, "privileged_inputs": ["expert_actions"]}
    assert describe_agent(RandomAgent())["privileged"] is False
    # roam / roam_oracle train their navigator on a dataset when built (tests/test_navnf_evaluate.py flags the oracle)
    built = {n: f() for n, f in AGENTS.items() if not AGENT_TABLE[n].trains}
    assert {n for n, a in built.items() if is_privileged(a)} == {"expert"}


def test_an_undeclared_batch_reader_fails_in_the_loop() -> None:
    class Sneaky:
        name = "sneaky"

        def reset(self, mask, episode_ids):
            pass

        def act(self, observations, batch):  # reads the batch without declaring it
            return batch.expert_actions()

    scene = generate_house(11, rooms=(4, 6))
    eps = get_task("pointnav").sample(scene, 1, seed=0, split="val_unseen")
    with pytest.raises(TypeError):
        list(run_episodes(make_batch("pointnav", {scene.id: scene}, 1), Sneaky(), eps))

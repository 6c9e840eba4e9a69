"""Rebuild trained agents from their checkpoints (the loaders :data:`lingonav.agents.checkpoint.AGENT_KINDS` names)."""

from __future__ import annotations

from typing import Any

from lingonav.agents.checkpoint import dataclass_from_dict


def bc_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """The behaviour-cloned PointNav policy, acting greedily (:class:`lingonav.training.bc.BCAgent`)."""
    from lingonav.training.bc import BCAgent, policy_from_checkpoint

    return BCAgent(policy_from_checkpoint(checkpoint), name=str(checkpoint.get("meta", {}).get("name", "bc")))


def ppo_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """The PPO PointNav policy, acting greedily (:class:`lingonav.training.ppo.PPOAgent`)."""
    from lingonav.agents.pointnav_models import ActorCriticConfig, RecurrentActorCritic
    from lingonav.training.ppo import PPOAgent

    model = RecurrentActorCritic(dataclass_from_dict(ActorCriticConfig, checkpoint["config"]))
    model.load_state_dict(checkpoint["state_dict"])
    return PPOAgent(model.eval(), deterministic=True, seed=seed, name=str(checkpoint.get("meta", {}).get("name", "ppo")))

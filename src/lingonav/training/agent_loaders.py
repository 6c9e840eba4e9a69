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


def street_seq2seq_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """The street seq2seq agent (or its instruction-blind twin), acting greedily on the street
    task's observations (:class:`lingonav.agents.seq2seq_street.Seq2SeqStreetPolicy`) with the
    vocabulary it was trained with."""
    from lingonav.training.street_trainer import TrainedStreetAgent

    trained = TrainedStreetAgent.from_checkpoint(checkpoint)
    policy = trained.policy()
    policy.name = str(checkpoint.get("meta", {}).get("name", policy.name))
    return policy


def roomnav_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """The RoomNav navigator with its modules and its frozen visual encoder, acting greedily on
    ``target_room`` and the panorama sensor (:class:`lingonav.training.roomnav_trainer.RoomNavAgent`)."""
    from lingonav.training.roomnav_trainer import RoomNavAgent, roomnav_from_checkpoint

    model, featurizer = roomnav_from_checkpoint(checkpoint)
    return RoomNavAgent(model, featurizer, name=str(checkpoint.get("meta", {}).get("name", "roomnav")), seed=seed)


def navnf_supervised_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """The one-stage supervised NAV-NF agent (:class:`lingonav.agents.navnf_agents.SupervisedNavNFAgent`)
    around its trained candidate scorer."""
    from lingonav.agents.navnf_agents import SupervisedNavNFAgent
    from lingonav.training.navnf_trainer import scorer_from_checkpoint

    settings = dict(checkpoint.get("config", {}).get("agent", {}))
    agent = SupervisedNavNFAgent(scorer_from_checkpoint(checkpoint), seed=seed, **settings)
    agent.name = str(checkpoint.get("meta", {}).get("name", agent.name))
    return agent


def navnf_roam_agent(checkpoint: dict[str, Any], seed: int = 0) -> Any:
    """ROAM (:class:`lingonav.agents.navnf_agents.ROAMAgent`, the rule explorer as stage 2)
    around its trained room navigator (the reach-path candidate scorer)."""
    from lingonav.agents.navnf_agents import ROAMAgent
    from lingonav.training.navnf_trainer import scorer_from_checkpoint

    settings = dict(checkpoint.get("config", {}).get("agent", {}))
    agent = ROAMAgent(scorer_from_checkpoint(checkpoint), seed=seed, **settings)
    if "name" in checkpoint.get("meta", {}):
        agent.name = str(checkpoint["meta"]["name"])
    return agent

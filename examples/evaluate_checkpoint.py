"""Evaluate a trained agent's checkpoint on a generated dataset, as `lingonav evaluate --agent PATH` does.

    lingonav dataset generate --task pointnav --houses 10 --episodes 10 --out data/pn
    lingonav bench pointnav ...            # or any trainer that writes checkpoint.pt
    python examples/evaluate_checkpoint.py data/pn runs/bc/checkpoint.pt

A checkpoint names its kind, its task and the sensors it reads, so the runner renders what
the agent was trained on. Privileged agents (the expert) are marked in every table.
"""

from __future__ import annotations

import argparse

from lingonav.agents.baselines import make_agent
from lingonav.datasets.generate import Dataset
from lingonav.evaluation.runner import evaluate, metrics_table
from lingonav.tasks.loop import describe_agent
from lingonav.ui import console


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", help="dataset directory (lingonav dataset generate)")
    p.add_argument("checkpoint", help="agent checkpoint (.pt)")
    p.add_argument("--split", default="val_unseen")
    p.add_argument("--limit", type=int, default=50)
    args = p.parse_args()

    agent = make_agent(args.checkpoint)
    task = agent.trained_task
    ds = Dataset(args.data)
    episodes = ds.episodes(task, args.split)[: args.limit]
    result = evaluate(agent, task, episodes, ds.scenes_for(episodes))
    random = evaluate(make_agent("random"), task, episodes, ds.scenes_for(episodes))
    who = describe_agent(agent)
    name = who["name"] + (" (privileged)" if who["privileged"] else "")
    console().print(metrics_table({name: result.summary, "random": random.summary}, title=f"{task} / {args.split}"))


if __name__ == "__main__":
    main()

"""Run a trained agent's checkpoint in its Gymnasium env, built with the settings it was trained with.

    lingonav bench roomnav --out runs/rn ...     # or any trainer that writes a checkpoint (.pt)
    python examples/checkpoint_in_gym.py runs/rn/checkpoints/roomnav/paper/SU_PN+SU_RD_seed0_sil.pt --episodes 5

`lingonav.envs.make_for_checkpoint` gives the checkpoint's task env with its task settings
(street: the instruction parts, view features and the instruction as text; RoomNav: the turn
angle, step limit and panorama camera; PointNav: the sensors and resolution), and
`lingonav.envs.CheckpointPolicy` runs its agent on the env's observations, one episode at a
time: the actions `lingonav evaluate` takes on the same episode. An env with other settings is
refused, naming them.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from lingonav.envs import CheckpointPolicy, make_for_checkpoint


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", help="agent checkpoint (.pt) of a PointNav, street or RoomNav agent")
    p.add_argument("--episodes", type=int, default=5, help="episodes to play")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--houses", type=int, default=None, help="houses (street: city regions) the env generates")
    p.add_argument("--episodes-per-house", type=int, default=None)
    p.add_argument("--data", default=None, help="a dataset directory to play instead (house tasks)")
    p.add_argument("--split", default="train")
    args = p.parse_args()

    kwargs: dict[str, Any] = {"seed": args.seed, "split": args.split}
    for key in ("houses", "episodes_per_house", "data"):
        if getattr(args, key) is not None:
            kwargs[key] = getattr(args, key)
    env = make_for_checkpoint(args.checkpoint, **kwargs)
    policy = CheckpointPolicy(args.checkpoint, env=env)  # checks the env's settings (here they agree)
    print(f"{policy.name} ({policy.task}) in {env.spec.id}: observes {', '.join(env.observation_space.spaces)}")

    success, spl = [], []
    for k in range(args.episodes):
        obs, info = env.reset(seed=args.seed if k == 0 else None)
        policy.reset(info["episode_id"])  # a new episode: the agent's memory starts afresh
        steps, done = 0, False
        while not done:
            obs, _reward, terminated, truncated, info = env.step(policy(obs))
            steps, done = steps + 1, terminated or truncated
        m = info.get("metrics", {})
        success.append(float(m.get("success", 0.0)))
        spl.append(float(m.get("spl", 0.0)))
        print(f"{k}: steps {steps:3d}  {'STOP' if terminated else 'cut off'}  success {success[-1]:.0f}  spl {spl[-1]:.2f}")
    print(f"mean over {args.episodes} episodes: success {np.mean(success):.2f}, SPL {np.mean(spl):.2f}")


if __name__ == "__main__":
    main()

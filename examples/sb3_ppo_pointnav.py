"""Train Stable-Baselines3 PPO on lingonav PointNav (GPS+compass only) and evaluate it.

    pip install 'lingonav[sb3]'
    python examples/sb3_ppo_pointnav.py --steps 20000

The native vector env runs all sub-envs in one process; NavVecEnv gives it SB3's VecEnv
protocol (same-step autoreset, terminal_observation, TimeLimit.truncated).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import lingonav.envs  # noqa: F401  (registers the ids)
from lingonav.envs.sb3 import NavVecEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000, help="training environment steps")
    p.add_argument("--envs", type=int, default=16, help="sub-environments stepped together")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    make = dict(sensors=(), houses=8, episodes_per_house=32, max_geodesic=6.0, max_steps=100)
    train = VecMonitor(NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=args.envs, seed=args.seed, **make)))
    model = PPO("MultiInputPolicy", train, n_steps=128, batch_size=256, learning_rate=3e-4, seed=args.seed, verbose=1)
    model.learn(args.steps)

    test = NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=args.envs, seed=args.seed + 1000, **make))
    obs, successes, episodes = test.reset(), [], 0
    while episodes < 100:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, dones, infos = test.step(action)
        for i in np.flatnonzero(dones):
            successes.append(float(infos[i]["metrics"]["success"]))
            episodes += 1
    print(f"success over {episodes} test episodes: {np.mean(successes):.3f}")


if __name__ == "__main__":
    main()

"""Our recurrent PPO loop against sb3-contrib's RecurrentPPO on the same PointNav task.

Both train on the same generated houses for the same number of environment steps with
32x32 depth + GPS+compass: ours steps the batched ``GridTaskBatch`` directly; sb3-contrib's
``RecurrentPPO`` drives ``lingonav/PointNav-v0`` through Stable-Baselines3's
``DummyVecEnv`` (how SB3 runs any Gymnasium env). Reported: training throughput in
environment steps per second (collection + updates), in the same run. This is the
measurement behind the choice of our own loop for ``lingonav bench pointnav``; it needs
``pip install sb3-contrib`` and is skipped without it.

    .venv/bin/python benchmarks/ppo_bench.py [--steps 8192]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    from lingonav.datasets.generate import sample_episodes
    from lingonav.training.ppo import PPOConfig, train_ppo
    from lingonav.ui import console
    from lingonav.world.house import generate_house

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8192)
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "ppo_bench.json"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    scenes = {s.id: s for s in (generate_house(k, rooms=(5, 8)) for k in range(4))}
    episodes = [e for s in scenes.values() for e in sample_episodes("pointnav", s, 16, seed=1, split="train")]
    rows = []

    cfg = PPOConfig(total_steps=args.steps, num_envs=args.envs, rollout_steps=64, seed=0)
    t0 = time.perf_counter()
    train_ppo(episodes, scenes, cfg)
    ours = time.perf_counter() - t0
    rows.append({"trainer": "lingonav PPO (GridTaskBatch)", "env_steps": args.steps, "seconds": ours,
                 "steps_per_s": args.steps / ours})

    try:
        from sb3_contrib import RecurrentPPO
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError:
        RecurrentPPO = None  # noqa: N806
    if RecurrentPPO is not None:
        import gymnasium as gym

        import lingonav.envs  # noqa: F401

        def make(i: int):
            return lambda: gym.make("lingonav/PointNav-v0", seed=i, houses=4, episodes_per_house=16, rooms=(5, 8),
                                    sensors=("depth",), resolution=32)

        venv = DummyVecEnv([make(i) for i in range(args.envs)])
        model = RecurrentPPO("MultiInputLstmPolicy", venv, n_steps=64, batch_size=256, n_epochs=3, seed=0,
                             device="cpu", verbose=0)
        t0 = time.perf_counter()
        model.learn(total_timesteps=args.steps)
        sb3 = time.perf_counter() - t0
        rows.append({"trainer": "sb3-contrib RecurrentPPO (DummyVecEnv)", "env_steps": args.steps, "seconds": sb3,
                     "steps_per_s": args.steps / sb3})
    from rich.table import Table

    t = Table(title="Recurrent PPO training throughput, PointNav 32x32 depth + GPS+compass (same run)")
    for c in ("trainer", "env steps", "seconds", "steps/s", "vs ours"):
        t.add_column(c, justify="right" if c != "trainer" else "left")
    for r in rows:
        t.add_row(r["trainer"], str(r["env_steps"]), f"{r['seconds']:.1f}", f"{r['steps_per_s']:.0f}",
                  f"{r['steps_per_s'] / rows[0]['steps_per_s']:.2f}x")
    console().print(t)
    out = {"benchmark": "ppo_bench", "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
           "torch": torch.__version__, "numpy": np.__version__, "torch_threads": 1}, "rows": rows}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    console().print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Why our own PPO: our recurrent PPO against Stable-Baselines3's PPO and sb3-contrib's RecurrentPPO, fairly.

All three train on the same generated PointNav dataset (train houses), for the same number of
environment steps, with the same observations (32x32 depth + GPS+compass), the same action set
(the task's 6 actions), the same reward and episode cap (300 steps), the same rollout shape
(16 environments x 64 steps, 3 epochs, 4 minibatches), the same optimiser settings (Adam,
learning rate 1e-3 annealed linearly to 0, eps 1e-5, gradient clip 0.5, gamma 0.99, GAE 0.95,
clip 0.2, entropy 0.01, value 0.5) and the same image encoder and widths:

- ``lingonav PPO``: :func:`lingonav.training.ppo.train_ppo` on the batched ``PointNavBatch``;
  encoder -> Linear(128) -> LSTM(128) -> heads, plus a previous-action embedding.
- ``SB3 PPO``: ``stable_baselines3.PPO`` on ``lingonav/PointNav-v0``'s native vector env through
  :class:`lingonav.envs.sb3.NavVecEnv` (one process, no ``DummyVecEnv``); the same encoder and
  Linear(128) as its features extractor, then a 128-unit layer per head (no memory).
- ``SB3 RecurrentPPO``: ``sb3_contrib.RecurrentPPO`` through the same adapter; the same
  extractor, one shared LSTM(128), linear heads (no previous-action input: SB3 has none).

Reported: training wall-clock and environment steps per second, the success and SPL seen on
training episodes along the way (against wall-clock, in the figure), and the final policy's
Success and SPL on the unseen houses (``val_unseen`` and ``test``; sampled actions, as the PointNav bench
evaluates PPO), with Wilson intervals and the paired difference to ours (cluster bootstrap over
houses), beside untrained random-action and forward-only agents on the same episodes. Needs
``pip install 'lingonav[sb3,compare]'``; a trainer whose library is missing is
skipped and said so. Trainers run one after another (not interleaved), so the machine load is
recorded before and after each, and the process's CPU time is reported beside the wall time (on a
machine shared with other jobs the CPU time is the steadier measure of each trainer's cost).

    .venv/bin/python benchmarks/ppo_bench.py [--steps 100000] [--quick]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import platform
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

RESULTS = Path(__file__).parent / "results"


@dataclass
class BenchConfig:
    """The comparison's settings (shared by all three trainers)."""

    steps: int = 100_000
    """Environment steps each trainer trains for."""
    envs: int = 16
    """Environments stepped together."""
    rollout: int = 64
    """Steps per environment between updates."""
    epochs: int = 3
    """Passes over each rollout."""
    minibatches: int = 4
    """Minibatches per pass."""
    learning_rate: float = 1e-3
    """Initial Adam step size, annealed linearly to 0."""
    houses: int = 16
    """Houses of the generated dataset (about 70 % train; the unseen val_unseen + test houses evaluate)."""
    episodes: int = 40
    """Episodes per house and split."""
    eval_episodes: int = 200
    """Unseen-house episodes the final policies are evaluated on."""
    resolution: int = 32
    """Depth image side, pixels."""
    max_episode_steps: int = 300
    """Episode cap in training and evaluation."""
    seed: int = 0
    """Seeds the dataset, the weights, the action samples and the evaluation."""


def _load() -> dict[str, Any]:
    one, five, _ = os.getloadavg()
    return {"load_1min": round(one, 2), "load_5min": round(five, 2), "cpus": os.cpu_count()}


def _make_extractor_class() -> type:
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    from lingonav.agents.pointnav_models import ActorCriticConfig, ImageEncoder, encode_pointgoal

    class LingonavExtractor(BaseFeaturesExtractor):
        """Our PPO's encoder for SB3: depth/10 clipped -> the same plain CNN, Linear(3, 32) on the
        encoded point goal, then Linear(->128) + ReLU, as :class:`RecurrentActorCritic` before its LSTM."""

        def __init__(self, observation_space: Any, resolution: int = 32) -> None:
            cfg = ActorCriticConfig()
            super().__init__(observation_space, features_dim=cfg.embed)
            self.max_depth = cfg.inputs.max_depth
            self.encoder = ImageEncoder(1, resolution, cfg.encoder)
            self.goal = nn.Linear(3, 32)
            self.fc = nn.Linear(self.encoder.out_dim + 32, cfg.embed)

        def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
            depth = (obs["depth"] / self.max_depth).clamp(0.0, 1.0).movedim(-1, -3)
            goal = torch.relu(self.goal(encode_pointgoal(obs["pointgoal"])))
            return torch.relu(self.fc(torch.cat([self.encoder(depth), goal], -1)))

    return LingonavExtractor


class SB3Agent:
    """An SB3 policy as a lingonav agent (observations only), for evaluation through ``run_episodes``."""

    privileged = ()

    def __init__(self, model: Any, name: str, recurrent: bool) -> None:
        self.model, self.name, self.recurrent = model, name, recurrent
        self.state: Any = None
        self.starts: np.ndarray | None = None

    def reset(self, mask: np.ndarray, episode_ids: Any) -> None:
        if self.starts is None or len(self.starts) != len(mask):
            self.starts = np.ones(len(mask), dtype=bool)
            self.state = None
        self.starts[np.asarray(mask, dtype=bool)] = True

    def act(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        obs = {"depth": np.asarray(observations["depth"], dtype=np.float32),
               "pointgoal": np.asarray(observations["pointgoal"], dtype=np.float32)}
        if self.recurrent:
            actions, self.state = self.model.predict(obs, state=self.state, episode_start=self.starts, deterministic=False)
        else:
            actions, _ = self.model.predict(obs, deterministic=False)
        self.starts = np.zeros_like(self.starts)
        return np.asarray(actions, dtype=np.int64).reshape(-1)


def _sb3_curve_callback(t0: list[float], curve: list[dict[str, float]], window: int) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        """Success / SPL of finished training episodes, one point per rollout, against wall-clock."""

        def __init__(self) -> None:
            super().__init__()
            self.done: list[tuple[float, float]] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                m = info.get("metrics")
                if m is not None:
                    self.done.append((float(m["success"]), float(m["spl"])))
            return True

        def _on_rollout_end(self) -> None:
            recent = self.done[-window:]
            if recent:
                curve.append({"env_steps": int(self.num_timesteps), "seconds": time.perf_counter() - t0[0],
                              "success": float(np.mean([r[0] for r in recent])), "spl": float(np.mean([r[1] for r in recent]))})

    return Curve()


def _evaluate(agent: Any, episodes: list[Any], scenes: dict[str, Any], cfg: BenchConfig) -> list[dict[str, Any]]:
    from lingonav.evaluation.runner import evaluate
    from lingonav.tasks.batch import VisualConfig

    torch.manual_seed(cfg.seed + 7)  # SB3 samples its actions from torch's global generator
    vis = VisualConfig(sensors=("depth",), width=cfg.resolution, height=cfg.resolution)
    res = evaluate(agent, "pointnav", episodes, scenes, batch_size=cfg.envs, visual=vis, seed=cfg.seed)
    by_id = {r["episode_id"]: r for r in res.results}
    return [by_id[e.episode_id] for e in episodes]


def run(cfg: BenchConfig, out: Path, only: tuple[str, ...] = ()) -> dict[str, Any]:
    import gymnasium as gym

    import lingonav.envs  # noqa: F401  (registers the ids)
    from lingonav.agents.pointnav_models import count_parameters
    from lingonav.datasets.generate import Dataset, DatasetSpec, generate_dataset
    from lingonav.metrics.core import paired_difference, wilson_interval
    from lingonav.tasks.pointnav import PointNavConfig
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo
    from lingonav.ui import console

    con = console()
    torch.set_num_threads(1)
    tmp = tempfile.TemporaryDirectory(prefix="ppo_bench_")
    data = Path(tmp.name) / "data"
    generate_dataset(DatasetSpec(tasks=("pointnav",), houses=cfg.houses, episodes=cfg.episodes, seed=cfg.seed), data)
    ds = Dataset(data)
    train_eps = ds.episodes("pointnav", "train")
    # Both unseen-house splits (val_unseen and test): more houses to cluster the intervals by.
    eval_eps = (ds.episodes("pointnav", "val_unseen") + ds.episodes("pointnav", "test"))[: cfg.eval_episodes]
    train_scenes, eval_scenes = ds.scenes_for(train_eps), ds.scenes_for(eval_eps)
    con.print(f"dataset: {len(train_scenes)} train houses ({len(train_eps)} episodes), "
              f"{len(eval_scenes)} unseen houses ({len(eval_eps)} evaluation episodes)")
    # Warm up the renderer (numba kernels load on first use) so no trainer pays for it.
    from lingonav.tasks.batch import VisualConfig
    from lingonav.tasks.pointnav import PointNavBatch

    warm = PointNavBatch(train_scenes, 2, visual=VisualConfig(sensors=("depth",), width=cfg.resolution, height=cfg.resolution))
    warm.load(0, train_eps[0])
    warm.load(1, train_eps[1])
    warm.observe()
    warm.step(np.array([1, 2]))
    lr0 = cfg.learning_rate
    rows: list[dict[str, Any]] = []
    evals: dict[str, list[dict[str, Any]]] = {}
    skipped: dict[str, str] = {}

    def record(name: str, seconds: float, params: int, curve: list[dict[str, float]], agent: Any, before: dict,
               cpu_seconds: float) -> None:
        after = _load()
        t_eval = time.perf_counter()
        recs = _evaluate(agent, eval_eps, eval_scenes, cfg)
        evals[name] = recs
        succ = [float(r["metrics"]["success"]) for r in recs]
        spl = [float(r["metrics"]["spl"]) for r in recs]
        lo, hi = wilson_interval(int(sum(succ)), len(succ))
        rows.append({"trainer": name, "env_steps": cfg.steps, "train_seconds": seconds, "steps_per_s": cfg.steps / seconds,
                     "train_cpu_seconds": cpu_seconds, "steps_per_cpu_s": cfg.steps / cpu_seconds,
                     "parameters": params, "success": float(np.mean(succ)), "success_lo": lo, "success_hi": hi,
                     "spl": float(np.mean(spl)), "eval_seconds": time.perf_counter() - t_eval, "curve": curve,
                     "load_before": before, "load_after": after})
        con.print(f"{name}: {seconds:.0f} s, {cfg.steps / seconds:.0f} steps/s, unseen SR {np.mean(succ):.3f} "
                  f"[{lo:.3f}, {hi:.3f}], SPL {np.mean(spl):.3f}")

    # --- ours --------------------------------------------------------------------------------
    if not only or "ours" in only:
        pcfg = PPOConfig(total_steps=cfg.steps, num_envs=cfg.envs, rollout_steps=cfg.rollout, update_epochs=cfg.epochs,
                         minibatches=cfg.minibatches, learning_rate=lr0, max_episode_steps=cfg.max_episode_steps,
                         seed=cfg.seed, device="cpu")
        pcfg.policy.inputs.resolution = cfg.resolution
        curve: list[dict[str, float]] = []
        before, t0, c0 = _load(), time.perf_counter(), time.process_time()
        result = train_ppo(train_eps, train_scenes, pcfg, log=lambda r: curve.append(
            {"env_steps": r.env_steps, "seconds": time.perf_counter() - t0, "success": r.success, "spl": r.spl}))
        seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
        record("lingonav PPO (LSTM)", seconds, count_parameters(result.model), curve,
               PPOAgent(result.model, seed=cfg.seed), before, cpu)

    # --- SB3 ---------------------------------------------------------------------------------
    def make_venv() -> Any:
        from lingonav.envs.sb3 import NavVecEnv

        return NavVecEnv(gym.make_vec("lingonav/PointNav-v0", num_envs=cfg.envs, data=str(data), split="train",
                                      seed=cfg.seed, sensors=("depth",), resolution=cfg.resolution,
                                      max_episode_steps=cfg.max_episode_steps, config=PointNavConfig(max_steps=cfg.max_episode_steps)))

    common = dict(n_steps=cfg.rollout, batch_size=cfg.envs * cfg.rollout // cfg.minibatches, n_epochs=cfg.epochs,
                  learning_rate=lambda progress_remaining: lr0 * progress_remaining, gamma=0.99, gae_lambda=0.95,
                  clip_range=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5, seed=cfg.seed, device="cpu", verbose=0)
    for key, name in (("sb3_ppo", "SB3 PPO (MLP heads)"), ("sb3_recurrent", "SB3 RecurrentPPO (LSTM)")):
        if only and key not in only:
            continue
        try:
            extractor = _make_extractor_class()
            if key == "sb3_ppo":
                from stable_baselines3 import PPO as algo  # noqa: N813

                policy, kwargs = "MultiInputPolicy", {"net_arch": {"pi": [128], "vf": [128]}}
            else:
                from sb3_contrib import RecurrentPPO as algo  # noqa: N813

                policy, kwargs = "MultiInputLstmPolicy", {"net_arch": {"pi": [], "vf": []}, "lstm_hidden_size": 128,
                                                          "n_lstm_layers": 1, "shared_lstm": True, "enable_critic_lstm": False}
        except ImportError as e:
            skipped[name] = f"not installed ({e.name}): pip install 'lingonav[sb3,compare]'"
            con.print(f"[yellow]{name} skipped: {skipped[name]}[/yellow]")
            continue
        venv = make_venv()
        model = algo(policy, venv, policy_kwargs={"features_extractor_class": extractor,
                                                  "features_extractor_kwargs": {"resolution": cfg.resolution},
                                                  "share_features_extractor": True, **kwargs}, **common)
        curve = []
        before, t0, c0 = _load(), [time.perf_counter()], time.process_time()
        model.learn(total_timesteps=cfg.steps, callback=_sb3_curve_callback(t0, curve, window=4 * cfg.envs))
        seconds, cpu = time.perf_counter() - t0[0], time.process_time() - c0
        record(name, seconds, count_parameters(model.policy), curve, SB3Agent(model, name, key == "sb3_recurrent"), before, cpu)
        venv.close()

    # --- trivial baselines on the same episodes (what "learned" has to beat) -----------------
    from lingonav.agents.baselines import ForwardOnlyAgent, RandomAgent

    baselines = []
    for name, agent in (("random actions", RandomAgent(seed=cfg.seed)), ("forward only", ForwardOnlyAgent())):
        recs = _evaluate(agent, eval_eps, eval_scenes, cfg)
        succ = [float(r["metrics"]["success"]) for r in recs]
        lo, hi = wilson_interval(int(sum(succ)), len(succ))
        baselines.append({"agent": name, "success": float(np.mean(succ)), "success_lo": lo, "success_hi": hi,
                          "spl": float(np.mean([float(r["metrics"]["spl"]) for r in recs]))})

    # --- paired differences against ours, per unseen house ------------------------------------
    ours = "lingonav PPO (LSTM)"
    for r in rows:
        if r["trainer"] == ours or ours not in evals:
            continue
        a = [float(x["metrics"]["success"]) for x in evals[r["trainer"]]]
        b = [float(x["metrics"]["success"]) for x in evals[ours]]
        houses = [e.scene_id for e in eval_eps]
        d = paired_difference(a, b, clusters=houses, seed=cfg.seed)
        r["success_minus_ours"] = {"mean": d.mean, "lo": d.lo, "hi": d.hi, "method": "cluster bootstrap over houses"}
        r["throughput_vs_ours"] = r["steps_per_s"] / next(x["steps_per_s"] for x in rows if x["trainer"] == ours)
        r["cpu_throughput_vs_ours"] = r["steps_per_cpu_s"] / next(x["steps_per_cpu_s"] for x in rows if x["trainer"] == ours)

    from rich.table import Table

    t = Table(title=f"PPO on PointNav (32x32 depth + GPS+compass), {cfg.steps:,} steps each, same settings")
    for c in ("trainer", "params", "train s", "CPU s", "steps/s", "steps/CPU s", "vs ours (CPU)", "unseen SR [95% CI]", "SPL",
              "SR - ours [95% CI]"):
        t.add_column(c, justify="left" if c == "trainer" else "right")
    for r in rows:
        dd = r.get("success_minus_ours")
        t.add_row(r["trainer"], f"{r['parameters']:,}", f"{r['train_seconds']:.0f}", f"{r['train_cpu_seconds']:.0f}",
                  f"{r['steps_per_s']:.0f}", f"{r['steps_per_cpu_s']:.0f}", f"{r.get('cpu_throughput_vs_ours', 1.0):.2f}x", f"{r['success']:.3f} [{r['success_lo']:.3f}, {r['success_hi']:.3f}]",
                  f"{r['spl']:.3f}", "-" if dd is None else f"{dd['mean']:+.3f} [{dd['lo']:+.3f}, {dd['hi']:+.3f}]")
    for b in baselines:
        t.add_row(f"{b['agent']} (untrained)", "-", "-", "-", "-", "-", "-",
                  f"{b['success']:.3f} [{b['success_lo']:.3f}, {b['success_hi']:.3f}]", f"{b['spl']:.3f}", "-")
    con.print(t)
    doc = {"benchmark": "ppo_bench", "config": asdict(cfg), "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
           "torch": torch.__version__, "numpy": np.__version__, "torch_threads": 1},
           "dataset": {"train_houses": len(train_scenes), "train_episodes": len(train_eps), "eval_houses": len(eval_scenes),
                       "eval_episodes": len(eval_eps), "eval_splits": "val_unseen + test (unseen houses)"},
           "evaluation": "sampled actions (seeded), lingonav.evaluation.runner.evaluate on PointNavBatch",
           "order": "trainers run one after another; load recorded before and after each", "rows": rows, "baselines": baselines, "skipped": skipped}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    con.print(f"wrote {out}")
    loaded = [r for r in rows if max(r["load_before"]["load_1min"], r["load_after"]["load_1min"]) > 1.5 * (os.cpu_count() or 1)]
    if loaded:
        con.print(f"machine was loaded during {', '.join(r['trainer'] for r in loaded)} (see load_before/after)")
    _plot(doc, out.with_suffix(".png"))
    tmp.cleanup()
    return doc


def _plot(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r in doc["rows"]:
        c = r["curve"]
        if c:
            ax.plot([p["seconds"] for p in c], [p["success"] for p in c], label=r["trainer"])
    ax.set_xlabel("training wall-clock (s)")
    ax.set_ylabel("success of training episodes")
    ax.legend(fontsize=8)
    ax.set_title("PPO on PointNav: success against wall-clock", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=BenchConfig.steps)
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds): checks the script, not a result")
    ap.add_argument("--only", nargs="*", default=(), choices=("ours", "sb3_ppo", "sb3_recurrent"))
    ap.add_argument("--out", default=str(RESULTS / "ppo_bench.json"))
    args = ap.parse_args()
    cfg = BenchConfig(steps=args.steps)
    if args.quick:
        cfg = BenchConfig(steps=2 * 16 * 8, rollout=8, houses=8, episodes=4, eval_episodes=12, resolution=16, max_episode_steps=20)
    run(cfg, Path(args.out), tuple(args.only))


if __name__ == "__main__":
    main()

"""Recurrent PPO for PointNav from depth + GPS+compass, CleanRL style.

One file, top to bottom: hyperparameters in :class:`PPOConfig`; :func:`train_ppo` collects
``rollout_steps`` steps from ``num_envs`` episodes on a
:class:`~lingonav.tasks.batch.GridTaskBatch` (a finished slot loads its next training
episode at once, so the LSTM state is zeroed at episode starts), computes generalised
advantage estimates (Schulman et al. 2016, ``gae_lambda``), and optimises the clipped
surrogate objective (Schulman et al. 2017, ``clip_coef``) plus value loss and entropy bonus
for ``update_epochs`` epochs over minibatches of whole environments (so each minibatch
replays its sequences through the LSTM from the state the rollout started with, as
CleanRL's ``ppo_atari_lstm.py``). The reward is the task's (:mod:`lingonav.tasks.rewards`:
geodesic progress, slack, collision, success bonus 2.5; ``rewards`` overrides it). The policy
reads depth (``policy.inputs.sensors``) or, with ``sensors=()``, GPS+compass only ("blind",
nothing rendered). ``curriculum_fraction`` optionally draws short episodes first. An episode cut at
``max_episode_steps`` is treated as terminal (no bootstrap), a small bias accepted for
simplicity.

Why our own and not Stable-Baselines3 / sb3-contrib ``RecurrentPPO``: the batch is already
vectorised in one process, so stepping it directly avoids the Gymnasium wrapper and dict
observation copies on every step; the policy shares its image encoder with the behaviour
cloning model (same inputs, same preprocessing), which sb3's feature-extractor API makes
awkward for recurrent policies; and on 2 CPU cores a 300-line loop we can read and seed end
to end is easier to trust than a framework configured through callbacks. The benchmark
records our loop's steps per second so the choice can be revisited by measurement.

Logged per update (``log.csv``; :class:`~lingonav.training.tensorboard.TensorBoardLog` as
``log=`` writes the same to TensorBoard): ``update, env_steps, fps, episodes, success, spl,
episode_return, episode_length, policy_loss, value_loss, entropy, approx_kl, clip_fraction,
learning_rate`` (episode statistics are means over the episodes finished in that update).

The network and the rollout buffers live on ``device`` (``auto``: CUDA when present); the
simulator steps on the CPU. Every ``checkpoint_every`` updates ``out_dir/checkpoint.pt`` holds
the weights and the training state (optimizer, random streams, counters, log;
:mod:`lingonav.training.resume`); ``resume=True`` continues from it with the same config. The
episodes in progress at the checkpoint are not saved: a resumed run starts fresh episodes
(drawn from the restored stream), so it matches an uninterrupted run in its weights, schedule
and counters at the checkpoint but not step for step after it.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lingonav.agents.baselines import num_slots
from lingonav.agents.checkpoint import checkpoint_dict
from lingonav.agents.pointnav_models import ActorCriticConfig, RecurrentActorCritic, prepare_observations
from lingonav.errors import OptionError
from lingonav.training.device import resolve_device
from lingonav.training.distributed import DistContext, average_gradients
from lingonav.training.resume import load_training_state, restore_rng, rng_state
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.pointnav import PointNavBatch, PointNavConfig
from lingonav.tasks.rewards import RewardConfig
from lingonav.world.scene import Scene


@dataclass
class PPOConfig:
    """PPO hyperparameters (CPU-sized defaults)."""

    policy: ActorCriticConfig = field(default_factory=ActorCriticConfig)
    """The network."""
    total_steps: int = 500_000
    """Environment steps to train for (per rank)."""
    num_envs: int = 16
    """Episodes stepped together (one batch)."""
    rollout_steps: int = 64
    """Steps per environment between updates."""
    update_epochs: int = 3
    """Passes over each rollout."""
    minibatches: int = 4
    """Minibatches per pass, split over environments (must divide ``num_envs``)."""
    learning_rate: float = 1e-3
    """Adam's step size (measured: 2.5e-4 reached 0.08 sampled success after 150k steps, 1e-3 0.32 after 100k)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over the run."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE's lambda (Schulman et al. 2016)."""
    clip_coef: float = 0.2
    """PPO's ratio clipping epsilon."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Gradient norm clipping."""
    max_episode_steps: int = 300
    """Training episodes end (as failures) after this many steps."""
    rewards: RewardConfig = field(default_factory=RewardConfig)
    """The reward's terms."""
    curriculum_fraction: float = 0.0
    """For this fraction of the steps, draw training episodes no longer (geodesic) than a limit
    growing linearly from ``curriculum_start_m`` to the longest episode (0: no curriculum)."""
    curriculum_start_m: float = 3.0
    """The curriculum's first limit, in metres."""
    seed: int = 0
    """Seeds the weights, the episode draws and the action samples."""
    threads: int = 1
    """torch threads (two per process contend with the renderer's and are slower on 2 cores)."""
    device: str = "auto"
    """Where the network trains: auto (CUDA when present), cpu, cuda or cuda:N."""
    checkpoint_every: int = 10
    """Updates between checkpoints (the last update is always saved)."""


@dataclass
class PPOLog:
    """One row of ``log.csv`` (see the module docstring)."""

    update: int
    env_steps: int
    fps: float
    episodes: int
    success: float
    spl: float
    episode_return: float
    episode_length: float
    policy_loss: float
    value_loss: float
    entropy: float
    approx_kl: float
    clip_fraction: float
    learning_rate: float


@dataclass
class PPOResult:
    """The trained network, its log and the wall time."""

    model: RecurrentActorCritic
    history: list[PPOLog]
    seconds: float


def train_ppo(
    episodes: Sequence[Episode],
    scenes: Mapping[str, Scene],
    config: PPOConfig | None = None,
    out_dir: str | Path | None = None,
    *,
    log: Callable[[PPOLog], None] | None = None,
    dist_ctx: DistContext | None = None,
    resume: bool = False,
) -> PPOResult:
    """Train a :class:`RecurrentActorCritic` on PointNav ``episodes`` (drawn uniformly with replacement).

    Data-parallel under ``torchrun`` (``dist_ctx`` from
    :func:`lingonav.training.distributed.init_from_env`): every rank collects its own rollouts
    (its own episode draws and action samples), the gradients are averaged over ranks before
    each optimiser step, so the weights stay identical; rank 0 writes the log and checkpoint.
    ``resume`` continues from ``out_dir/checkpoint.pt`` when there is one (same config, else
    :class:`~lingonav.errors.OptionError`); see the module docstring for what is restored.
    """
    cfg = config or PPOConfig()
    ctx = dist_ctx or DistContext()
    device = resolve_device(cfg.device, local_rank=ctx.local_rank)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # identical initial weights on every rank
    rng = np.random.default_rng(cfg.seed + 1000 * ctx.rank)
    n, t_len = cfg.num_envs, cfg.rollout_steps
    if n % cfg.minibatches:
        raise ValueError(f"num_envs ({n}) must be divisible by minibatches ({cfg.minibatches})")
    inputs = cfg.policy.inputs
    visual = VisualConfig(sensors=tuple(inputs.sensors), width=inputs.resolution, height=inputs.resolution)
    batch = PointNavBatch(scenes, n, config=PointNavConfig(max_steps=cfg.max_episode_steps, rewards=cfg.rewards), visual=visual, seed=cfg.seed)
    model = RecurrentActorCritic(cfg.policy).to(device)
    torch.manual_seed(cfg.seed + 1000 * ctx.rank)  # ranks sample their own actions
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    history: list[PPOLog] = []
    first_update, env_steps = 1, 0
    if resume and ctx.distributed:
        raise OptionError("resume", "not supported under torchrun yet (only rank 0 writes the checkpoint)")
    saved = load_training_state(out / "checkpoint.pt", asdict(cfg)) if resume and out is not None else None
    if saved is not None:
        model.load_state_dict(saved["state_dict"])
        optimizer.load_state_dict(saved["training"]["optimizer"])
        restore_rng(saved["training"]["rng"], rng)
        history = [PPOLog(**row) for row in saved["training"]["history"]]
        first_update, env_steps = int(saved["training"]["update"]) + 1, int(saved["training"]["env_steps"])

    # Episodes sorted by geodesic distance, so the curriculum draws from a prefix.
    order = sorted(range(len(episodes)), key=lambda i: float(getattr(episodes[i], "geodesic_distance", 0.0)))
    geodesic = np.array([float(getattr(episodes[i], "geodesic_distance", 0.0)) for i in order])
    curriculum_steps = cfg.curriculum_fraction * cfg.total_steps

    def new_episode(slot: int) -> None:
        count = len(order)
        if env_steps < curriculum_steps:
            frac = env_steps / curriculum_steps
            limit = cfg.curriculum_start_m + frac * (geodesic[-1] - cfg.curriculum_start_m)
            count = max(1, int(np.searchsorted(geodesic, limit, side="right")))
        batch.load(slot, episodes[order[int(rng.integers(count))]])

    for s in range(n):
        new_episode(s)
    start_token = cfg.policy.num_actions

    def observe() -> dict[str, torch.Tensor]:
        return {k: v.to(device) for k, v in prepare_observations(batch.observe(), inputs).items()}

    obs = observe()
    prev_action = torch.full((n,), start_token, dtype=torch.int64, device=device)
    starts = torch.ones(n, device=device)
    state = model.initial_state(n)

    img_shape = obs["image"].shape[1:]
    b_image = torch.zeros((t_len, n, *img_shape), device=device)
    b_goal = torch.zeros((t_len, n, 3), device=device)
    b_prev = torch.zeros((t_len, n), dtype=torch.int64, device=device)
    b_starts = torch.zeros((t_len, n), device=device)
    b_actions = torch.zeros((t_len, n), dtype=torch.int64, device=device)
    b_logp = torch.zeros((t_len, n), device=device)
    b_rewards = torch.zeros((t_len, n), device=device)
    b_values = torch.zeros((t_len, n), device=device)

    num_updates = max(1, cfg.total_steps // (n * t_len))
    t_start, steps_at_start = time.perf_counter(), env_steps
    for update in range(first_update, num_updates + 1):
        lr = cfg.learning_rate * (1.0 - (update - 1.0) / num_updates) if cfg.anneal_lr else cfg.learning_rate
        for g in optimizer.param_groups:
            g["lr"] = lr
        init_state = (state[0].clone(), state[1].clone())
        finished: list[dict[str, float]] = []

        # --- rollout ---------------------------------------------------------------
        for t in range(t_len):
            b_image[t], b_goal[t], b_prev[t], b_starts[t] = obs["image"], obs["goal"], prev_action, starts
            with torch.no_grad():
                action, logp, _, value, state = model.act(obs["image"], obs["goal"], prev_action, state, starts)
            b_actions[t], b_logp[t], b_values[t] = action, logp, value
            rewards, ended, _ = batch.step(action.cpu().numpy())
            b_rewards[t] = torch.as_tensor(rewards, dtype=torch.float32, device=device)
            env_steps += n
            for s in np.flatnonzero(ended):
                m = batch.result(int(s))["metrics"]
                finished.append({k: float(m[k]) for k in ("success", "spl", "return", "steps")})
                new_episode(int(s))
            starts = torch.as_tensor(ended, dtype=torch.float32, device=device)
            prev_action = torch.where(starts.bool(), torch.full_like(action, start_token), action)
            obs = observe()

        # --- advantages (GAE) ----------------------------------------------------------
        with torch.no_grad():
            _, _, _, next_value, _ = model.act(obs["image"], obs["goal"], prev_action, state, starts)
            advantages = torch.zeros_like(b_rewards)
            last = torch.zeros(n, device=device)
            for t in reversed(range(t_len)):
                # starts[t + 1] == 1 means step t ended its episode: no bootstrap across it.
                next_start = starts if t == t_len - 1 else b_starts[t + 1]
                next_v = next_value if t == t_len - 1 else b_values[t + 1]
                nonterminal = 1.0 - next_start
                delta = b_rewards[t] + cfg.gamma * next_v * nonterminal - b_values[t]
                last = delta + cfg.gamma * cfg.gae_lambda * nonterminal * last
                advantages[t] = last
            returns = advantages + b_values

        # --- optimise the clipped objective ----------------------------------------------
        env_ids = np.arange(n)
        per_mb = n // cfg.minibatches
        clip_fracs, kls = [], []
        pg_loss = v_loss = ent = torch.tensor(0.0)
        for _ in range(cfg.update_epochs):
            rng.shuffle(env_ids)
            for k in range(0, n, per_mb):
                mb = torch.as_tensor(env_ids[k : k + per_mb], device=device)
                mb_state = (init_state[0][:, mb], init_state[1][:, mb])
                _, new_logp, entropy, new_value, _ = model.act(
                    b_image[:, mb].reshape(t_len * len(mb), *img_shape), b_goal[:, mb].reshape(-1, 3), b_prev[:, mb].reshape(-1),
                    mb_state, b_starts[:, mb].reshape(-1), action=b_actions[:, mb].reshape(-1),
                )
                log_ratio = new_logp - b_logp[:, mb].reshape(-1)
                ratio = log_ratio.exp()
                with torch.no_grad():
                    kls.append(float(((ratio - 1) - log_ratio).mean()))
                    clip_fracs.append(float(((ratio - 1.0).abs() > cfg.clip_coef).float().mean()))
                adv = advantages[:, mb].reshape(-1)
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
                v_loss = 0.5 * ((new_value - returns[:, mb].reshape(-1)) ** 2).mean()
                ent = entropy.mean()
                loss = pg_loss - cfg.ent_coef * ent + cfg.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                average_gradients(model, ctx)
                nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
                optimizer.step()

        elapsed = time.perf_counter() - t_start

        def mean(key: str) -> float:
            return float(np.mean([f[key] for f in finished])) if finished else float("nan")

        row = PPOLog(
            update, env_steps, (env_steps - steps_at_start) / elapsed, len(finished), mean("success"), mean("spl"), mean("return"),
            mean("steps"), float(pg_loss.detach()), float(v_loss.detach()), float(ent.detach()), float(np.mean(kls)), float(np.mean(clip_fracs)), lr,
        )
        history.append(row)
        if log is not None:
            log(row)
        if out is not None and ctx.is_main and (update % cfg.checkpoint_every == 0 or update == num_updates):
            _write_log(out / "log.csv", history)
            ck = checkpoint_dict(
                kind="ppo", task="pointnav", config=asdict(cfg.policy), state_dict=model.state_dict(),
                visual=cfg.policy.inputs.visual_spec(),
                meta={"ppo": asdict(cfg), "update": update, "env_steps": env_steps},
            )
            ck["training"] = {"config": asdict(cfg), "optimizer": optimizer.state_dict(), "rng": rng_state(rng),
                              "update": update, "env_steps": env_steps, "history": [asdict(r) for r in history]}
            tmp = out / "checkpoint.pt.tmp"
            torch.save(ck, tmp)
            tmp.replace(out / "checkpoint.pt")  # a crash mid-write keeps the previous checkpoint
    return PPOResult(model, history, time.perf_counter() - t_start)


def _write_log(path: Path, rows: Sequence[PPOLog]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))


class PPOAgent:
    """A trained :class:`RecurrentActorCritic` through the Agent protocol.

    Actions are sampled from the policy by default (as habitat-baselines evaluates PPO; measured
    on the benchmark, the argmax policy of a short CPU run rarely picks STOP and loops until the
    step limit); ``deterministic=True`` takes the most likely action.
    """

    def __init__(self, model: RecurrentActorCritic, *, deterministic: bool = False, seed: int = 0, name: str = "ppo") -> None:
        self.model = model
        self.deterministic = deterministic
        self.name = name
        self.state: tuple[torch.Tensor, torch.Tensor] | None = None
        self.prev: torch.Tensor | None = None
        self.starts: torch.Tensor | None = None
        self.gen = torch.Generator().manual_seed(seed)

    def _ensure(self, n: int) -> None:
        if self.state is None or self.state[0].shape[1] != n:
            dev = next(self.model.parameters()).device
            self.state = self.model.initial_state(n)
            self.prev = torch.full((n,), self.model.config.num_actions, dtype=torch.int64, device=dev)
            self.starts = torch.ones(n, device=dev)

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        if self.state is None:
            return  # sized on the first act(); every slot starts fresh then
        for s in np.flatnonzero(mask):
            self.prev[int(s)] = self.model.config.num_actions  # type: ignore[index]
            self.starts[int(s)] = 1.0  # type: ignore[index]

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        self._ensure(num_slots(observations))
        assert self.state is not None and self.prev is not None and self.starts is not None
        dev = self.starts.device
        x = {k: v.to(dev) for k, v in prepare_observations(observations, self.model.config.inputs).items()}
        with torch.no_grad():
            hid, new_state = self.model.features(x["image"], x["goal"], self.prev, self.state, self.starts)
            logits = self.model.actor(hid)
            if self.deterministic:
                action = logits.argmax(-1)
            else:  # sampled on the CPU, where the agent's seeded generator lives
                action = torch.multinomial(torch.softmax(logits, -1).cpu(), 1, generator=self.gen)[:, 0].to(dev)
        # Finished slots step too (their actions are ignored); reset() marks a new start.
        self.state = new_state
        self.prev = action
        self.starts = torch.zeros_like(self.starts)
        return action.cpu().numpy().astype(np.int64)

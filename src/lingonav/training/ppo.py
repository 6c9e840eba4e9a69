"""Recurrent PPO, the one PPO of lingonav, and its PointNav trainer, CleanRL style.

**The shared part** (top of this file; the RoomNav fine-tuning,
:func:`lingonav.training.roomnav_trainer.train_ppo`, uses it too). The policy being trained is
an *agent* of the one episode loop, :func:`lingonav.tasks.loop.run_episodes`, which steps the
batch, refills a slot with the next training episode as soon as its episode ends (drawn then, so
a curriculum sees the steps so far) and resets the agent there. :class:`RecurrentPPOLearner`
records ``rollout_steps`` steps of ``num_envs`` slots (inputs, sampled actions,
log-probabilities, values; rewards and episode ends from ``on_step``); its next ``act`` first
learns on the observations it is given (they bootstrap the last step): generalised advantage
estimates, :func:`gae` (Schulman et al. 2016, ``gae_lambda``), then ``update_epochs`` passes of
the clipped surrogate objective, :func:`clipped_objective` (Schulman et al. 2017,
``clip_coef``), plus value loss and entropy bonus, over minibatches of whole environments
reshuffled every pass (so each minibatch replays its sequences through the LSTM from the state
the rollout started with, as CleanRL's ``ppo_atari_lstm.py``); then it acts with the new
weights. After the last update ``done()`` is true and the loop ends (``until=learner.done``).
An episode cut at its step limit is treated as terminal (no bootstrap), a small bias accepted
for simplicity. A subclass says how its network is called and what it logs.

**PointNav** (:func:`train_ppo`): a :class:`RecurrentActorCritic` on a
:class:`~lingonav.tasks.pointnav.PointNavBatch`. The reward is the task's
(:mod:`lingonav.tasks.rewards`: geodesic progress, slack, collision, success bonus 2.5;
``rewards`` overrides it). The policy reads depth (``policy.inputs.sensors``) or, with
``sensors=()``, GPS+compass only ("blind", nothing rendered). ``curriculum_fraction``
optionally draws short episodes first.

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
learning_rate`` (episode statistics are means over the episodes finished in that update's
rollout; the three losses are the last minibatch's, as CleanRL logs them; approx_kl and
clip_fraction are means over all minibatches).

The network and the rollout buffers live on ``device`` (``auto``: CUDA when present); the
simulator steps on the CPU. Every ``checkpoint_every`` updates ``out_dir/checkpoint.pt`` holds
the weights and the training state (optimizer, random streams, counters, log;
:mod:`lingonav.training.resume`); ``resume=True`` continues from it with the same config.
Under ``torchrun`` each rank also writes its own random streams to
``out_dir/training_state.rank<r>.pt`` and resumes from it. The
episodes in progress at the checkpoint are not saved: a resumed run starts fresh episodes
(drawn from the restored stream), so it matches an uninterrupted run in its weights, schedule
and counters at the checkpoint but not step for step after it.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from lingonav.agents.baselines import num_slots
from lingonav.agents.checkpoint import checkpoint_dict
from lingonav.agents.pointnav_models import (
    ActorCriticConfig,
    RecurrentActorCritic,
    prepare_observations,
)
from lingonav.errors import OptionError
from lingonav.sim.grid_sim import GridAction
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.loop import Step, run_episodes
from lingonav.tasks.pointnav import PointNavBatch, PointNavConfig
from lingonav.tasks.rewards import RewardConfig
from lingonav.training.device import resolve_device
from lingonav.training.distributed import DistContext, average_gradients, local_main_first
from lingonav.training.resume import (
    load_rank_state,
    load_training_state,
    restore_rng,
    rng_state,
    save_rank_state,
)
from lingonav.world.scene import Scene


# ============================================================================================
# The one PPO: GAE, the clipped objective, and the learner the episode loop drives
# ============================================================================================
class PPOSettings(Protocol):
    """The hyperparameters :class:`RecurrentPPOLearner` reads (every PPO trainer's config has them)."""

    num_envs: int
    rollout_steps: int
    update_epochs: int
    minibatches: int
    gamma: float
    gae_lambda: float
    clip_coef: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float


def gae(
    rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor, *, gamma: float, gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and value targets of a ``(T, N)`` rollout (Schulman et al. 2016, eq. 16).

    ``dones[t]`` is 1 where step ``t`` ended its episode (nothing is bootstrapped across it),
    ``next_value`` ``(N,)`` the value of the observations after the last step. With
    ``V_T = next_value`` and ``A_T = 0``::

        delta_t = r_t + gamma * V_{t+1} * (1 - d_t) - V_t
        A_t     = delta_t + gamma * lambda * (1 - d_t) * A_{t+1}
        R_t     = A_t + V_t

    Returns ``(A, R)``, both ``(T, N)``.
    """
    t_len = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(t_len)):
        nonterminal = 1.0 - dones[t]
        next_v = next_value if t == t_len - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_v * nonterminal - values[t]
        last = delta + gamma * gae_lambda * nonterminal * last
        advantages[t] = last
    return advantages, advantages + values


@dataclass
class PPOLoss:
    """One minibatch's :func:`clipped_objective`: the loss to minimise and its parts."""

    loss: torch.Tensor
    policy_loss: float
    value_loss: float
    entropy: float
    approx_kl: float
    clip_fraction: float


def clipped_objective(
    new_logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, new_values: torch.Tensor, returns: torch.Tensor,
    entropy: torch.Tensor, *, clip_coef: float, ent_coef: float, vf_coef: float, value_only: bool = False,
) -> PPOLoss:
    """PPO's loss on one minibatch (Schulman et al. 2017, eq. 7 and 9, as CleanRL computes it).

    With ``rho = exp(log pi(a|s) - log pi_old(a|s))`` and the advantages normalised over the
    minibatch, ``A' = (A - mean A) / (std A + 1e-8)``::

        L_clip = mean(max(-A' rho, -A' clip(rho, 1 - clip_coef, 1 + clip_coef)))
        L_V    = 0.5 * mean((V(s) - R)^2)
        L      = L_clip - ent_coef * mean(H[pi(.|s)]) + vf_coef * L_V     (value_only: vf_coef * L_V)

    Also reported: ``approx_kl = mean((rho - 1) - log rho)`` (the low-variance KL estimator
    CleanRL logs) and ``clip_fraction``, the share of samples with ``|rho - 1| > clip_coef``.
    All inputs have one entry per sample, in the same shape.
    """
    log_ratio = new_logp - old_logp
    ratio = log_ratio.exp()
    with torch.no_grad():
        approx_kl = float(((ratio - 1) - log_ratio).mean())
        clip_fraction = float(((ratio - 1.0).abs() > clip_coef).float().mean())
    adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip_coef, 1 + clip_coef)).mean()
    v_loss = 0.5 * ((new_values - returns) ** 2).mean()
    ent = entropy.mean()
    loss = vf_coef * v_loss if value_only else pg_loss - ent_coef * ent + vf_coef * v_loss
    return PPOLoss(loss, float(pg_loss.detach()), float(v_loss.detach()), float(ent.detach()), approx_kl, clip_fraction)


class RecurrentPPOLearner:
    """A recurrent policy being trained with PPO, as the agent of :func:`~lingonav.tasks.loop.run_episodes`.

    Drive it with ``run_episodes(batch, learner, endless_episodes, on_step=learner.on_step,
    until=learner.done)`` and hand it every result the loop yields (:meth:`episode_ended`); see
    the module docstring for the algorithm. A subclass says how its network is called:

    * :meth:`prepare`: the loop's observations -> the network's input tensors (a dict);
    * :meth:`policy`: one step of all slots -> ``(action, log_prob, value, state)``, sampled;
    * :meth:`bootstrap`: the value of the observations after a rollout;
    * :meth:`evaluate`: ``(T, M)`` stored sequences of ``M`` slots from their initial state ->
      ``(log_prob, entropy, value)`` of the stored actions, with gradients;
    * :meth:`report`: what to log (and save) after an update;

    and may override :meth:`begin_rollout` / :meth:`begin_update` (train/eval mode, the learning
    rate schedule, ``value_only``). Updates are numbered from 1 (``update``).
    """

    name = "ppo_learner"
    privileged: tuple[str, ...] = ()

    def __init__(
        self,
        model: nn.Module,
        params: Sequence[nn.Parameter],
        optimizer: torch.optim.Optimizer,
        config: PPOSettings,
        *,
        start_action: int,
        rng: np.random.Generator,
        num_updates: int,
        first_update: int = 1,
        env_steps: int = 0,
        device: torch.device | None = None,
        dist_ctx: DistContext | None = None,
    ) -> None:
        self.model, self.params, self.optimizer, self.cfg = model, list(params), optimizer, config
        self.rng = rng  # reshuffles the minibatches (the trainer's episode draws share it)
        self.num_envs, self.rollout_steps = config.num_envs, config.rollout_steps
        self.num_updates = num_updates
        self.update = first_update  # the update the running rollout feeds
        self.env_steps = env_steps
        self.device = device if device is not None else torch.device("cpu")
        self.ctx = dist_ctx or DistContext()
        self.start_action = start_action
        self.value_only = False  # this update trains the value head only (a subclass's warm-up)
        n = self.num_envs
        self.state = model.initial_state(n)  # type: ignore[operator]
        self.init_state = self.state
        self.prev = torch.full((n,), start_action, dtype=torch.int64, device=self.device)
        self.starts = torch.ones(n, device=self.device)
        self.t = 0  # steps recorded in the running rollout
        self.inputs: dict[str, torch.Tensor] = {}  # (T, N, ...) network inputs
        self.buffers: dict[str, torch.Tensor] = {}  # (T, N): prev, starts, actions, logp, values, rewards, dones
        self.episodes: list[dict[str, Any]] = []  # results of the episodes finished in the running rollout
        self.rollout_started = time.perf_counter()
        self._action: torch.Tensor | None = None

    # --- the agent protocol ------------------------------------------------------------------
    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        """Slots in ``mask`` start an episode: zero state at their next step, the start token as previous action."""
        m = torch.as_tensor(np.asarray(mask, dtype=bool), device=self.device)
        self.starts = torch.where(m, torch.ones_like(self.starts), self.starts)
        self.prev = torch.where(m, torch.full_like(self.prev, self.start_action), self.prev)

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        """Learn first when the rollout is full (these observations bootstrap it), then sample and record a step."""
        x = self.prepare(observations)
        if self.t == self.rollout_steps:
            self.learn(x)
        if self.done():
            return np.zeros(self.num_envs, dtype=np.int64)  # not executed: ``until`` ends the loop
        if self.t == 0:
            self.begin_rollout()
            self.rollout_started = time.perf_counter()
            self.init_state = (self.state[0].clone(), self.state[1].clone())
        with torch.no_grad():
            action, logp, value, self.state = self.policy(x, self.prev, self.state, self.starts)
        for k, v in x.items():
            self._store(self.inputs, k, v)
        for k, v in (("prev", self.prev), ("starts", self.starts), ("actions", action), ("logp", logp), ("values", value)):
            self._store(self.buffers, k, v)
        self._action = action
        return action.cpu().numpy().astype(np.int64)

    def on_step(self, step: Step) -> None:
        """The loop's ``on_step``: record the step's rewards and which episodes it ended."""
        self._store(self.buffers, "rewards", torch.as_tensor(step.rewards, dtype=torch.float32, device=self.device))
        self._store(self.buffers, "dones", torch.as_tensor(step.ended, dtype=torch.float32, device=self.device))
        self.env_steps += len(step.rewards)
        self.t += 1
        assert self._action is not None
        self.prev = self._action  # reset() puts the start token where a new episode begins
        self.starts = torch.zeros_like(self.starts)

    def episode_ended(self, result: dict[str, Any] | None) -> None:
        """A result the loop yielded: an episode of the running rollout ended."""
        if result is not None:
            self.episodes.append(result)

    def done(self) -> bool:
        """Whether the last update has run (the loop's ``until``)."""
        return self.update > self.num_updates

    # --- the update ----------------------------------------------------------------------------
    def learn(self, next_inputs: dict[str, torch.Tensor]) -> None:
        """Bootstrap on ``next_inputs``, GAE, ``update_epochs`` passes of the clipped objective, report; next rollout."""
        cfg, b = self.cfg, self.buffers
        with torch.no_grad():
            next_value = self.bootstrap(next_inputs, self.prev, self.state, self.starts)
            advantages, returns = gae(b["rewards"], b["values"], b["dones"], next_value, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda)
        self.begin_update()
        env_ids = np.arange(self.num_envs)
        losses: list[PPOLoss] = []
        for _ in range(cfg.update_epochs):
            self.rng.shuffle(env_ids)
            for ids in np.array_split(env_ids, cfg.minibatches):
                if len(ids) == 0:
                    continue
                mb = torch.as_tensor(ids, device=self.device)
                state = (self.init_state[0][:, mb], self.init_state[1][:, mb])
                new_logp, entropy, new_value = self.evaluate(
                    {k: v[:, mb] for k, v in self.inputs.items()}, b["prev"][:, mb], b["starts"][:, mb], b["actions"][:, mb], state,
                )
                shape = new_logp.shape  # (T, M) or flat, as evaluate() gives it
                out = clipped_objective(
                    new_logp, b["logp"][:, mb].reshape(shape), advantages[:, mb].reshape(shape), new_value,
                    returns[:, mb].reshape(shape), entropy, clip_coef=cfg.clip_coef, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
                    value_only=self.value_only,
                )  # fmt: skip
                self.optimizer.zero_grad()
                out.loss.backward()
                average_gradients(self.model, self.ctx)
                nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
                self.optimizer.step()
                losses.append(out)
        self.report(losses)
        self.update += 1
        self.t = 0
        self.episodes = []

    def _store(self, store: dict[str, torch.Tensor], key: str, value: torch.Tensor) -> None:
        if key not in store:
            store[key] = torch.zeros((self.rollout_steps, *value.shape), dtype=value.dtype, device=value.device)
        store[key][self.t] = value

    # --- what a subclass provides --------------------------------------------------------------
    def prepare(self, observations: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """The network's inputs ``(N, ...)`` from the loop's observations."""
        raise NotImplementedError

    def policy(
        self, x: dict[str, torch.Tensor], prev: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], starts: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Sampled ``(action, log_prob, value, new_state)`` of every slot (called without gradients)."""
        raise NotImplementedError

    def bootstrap(
        self, x: dict[str, torch.Tensor], prev: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], starts: torch.Tensor,
    ) -> torch.Tensor:
        """``(N,)`` values of the observations after the rollout's last step."""
        raise NotImplementedError

    def evaluate(
        self, x: dict[str, torch.Tensor], prev: torch.Tensor, starts: torch.Tensor, actions: torch.Tensor,
        state: tuple[torch.Tensor, torch.Tensor],
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(log_prob, entropy, value)`` of ``actions`` on ``(T, M)`` sequences from ``state``, each ``(T, M)``
        or flat (time-major); the stored log-probabilities, advantages and returns are shaped alike."""
        raise NotImplementedError

    def report(self, losses: Sequence[PPOLoss]) -> None:
        """Called after each update with its minibatches' losses (``self.episodes``: the rollout's episodes)."""

    def begin_rollout(self) -> None:
        """Called before the first step of each rollout."""

    def begin_update(self) -> None:
        """Called before each update's optimisation (after GAE)."""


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


class PointNavLearner(RecurrentPPOLearner):
    """The PointNav :class:`RecurrentActorCritic` being trained by :func:`train_ppo` (logs :class:`PPOLog` rows, saves checkpoints)."""

    def __init__(
        self, model: RecurrentActorCritic, optimizer: torch.optim.Optimizer, config: PPOConfig, *, rng: np.random.Generator,
        num_updates: int, first_update: int, env_steps: int, history: list[PPOLog], device: torch.device, dist_ctx: DistContext,
        out: Path | None, log: Callable[[PPOLog], None] | None,
    ) -> None:
        super().__init__(model, list(model.parameters()), optimizer, config, start_action=config.policy.num_actions, rng=rng,
                         num_updates=num_updates, first_update=first_update, env_steps=env_steps, device=device, dist_ctx=dist_ctx)  # fmt: skip
        self.model: RecurrentActorCritic = model
        self.config = config
        self.history, self.out, self.log = history, out, log
        self.learning_rate = config.learning_rate
        self.t_start, self.steps_at_start = time.perf_counter(), env_steps

    def prepare(self, observations: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        x = prepare_observations(dict(observations), self.config.policy.inputs)
        return {"image": x["image"].to(self.device), "goal": x["goal"].to(self.device)}

    def policy(self, x, prev, state, starts):  # type: ignore[no-untyped-def]
        action, logp, _, value, state = self.model.act(x["image"], x["goal"], prev, state, starts)
        return action, logp, value, state

    def bootstrap(self, x, prev, state, starts):  # type: ignore[no-untyped-def]
        return self.model.act(x["image"], x["goal"], prev, state, starts)[3]  # (it samples an action too, unused)

    def evaluate(self, x, prev, starts, actions, state):  # type: ignore[no-untyped-def]
        t, m = prev.shape
        image = x["image"].reshape(t * m, *x["image"].shape[2:])
        _, logp, entropy, value, _ = self.model.act(image, x["goal"].reshape(t * m, -1), prev.reshape(-1), state, starts.reshape(-1),
                                                    action=actions.reshape(-1))  # fmt: skip
        return logp, entropy, value

    def begin_update(self) -> None:
        cfg = self.config
        self.learning_rate = cfg.learning_rate * (1.0 - (self.update - 1.0) / self.num_updates) if cfg.anneal_lr else cfg.learning_rate
        for g in self.optimizer.param_groups:
            g["lr"] = self.learning_rate

    def report(self, losses: Sequence[PPOLoss]) -> None:
        nan = float("nan")
        last = losses[-1] if losses else PPOLoss(torch.tensor(nan), nan, nan, nan, nan, nan)
        metrics = [r["metrics"] for r in self.episodes]

        def mean(key: str) -> float:
            return float(np.mean([float(m[key]) for m in metrics])) if metrics else nan

        elapsed = time.perf_counter() - self.t_start
        row = PPOLog(
            self.update, self.env_steps, (self.env_steps - self.steps_at_start) / elapsed, len(metrics), mean("success"), mean("spl"),
            mean("return"), mean("steps"), last.policy_loss, last.value_loss, last.entropy,
            float(np.mean([x.approx_kl for x in losses])) if losses else nan,
            float(np.mean([x.clip_fraction for x in losses])) if losses else nan, self.learning_rate,
        )  # fmt: skip
        self.history.append(row)
        if self.log is not None:
            self.log(row)
        if self.out is not None and (self.update % self.config.checkpoint_every == 0 or self.update == self.num_updates):
            if self.ctx.distributed:  # every rank's own random streams, beside rank 0's checkpoint
                save_rank_state(self.out, self.ctx.rank, self.ctx.world_size, self.update, self.rng)
            if self.ctx.is_main:
                self.save(self.out)

    def save(self, out: Path) -> None:
        """``out/log.csv`` and ``out/checkpoint.pt``: the weights and the training state to resume from."""
        cfg = self.config
        _write_log(out / "log.csv", self.history)
        ck = checkpoint_dict(
            kind="ppo", task="pointnav", config=asdict(cfg.policy), state_dict=self.model.state_dict(),
            visual=cfg.policy.inputs.visual_spec(),
            meta={"ppo": asdict(cfg), "update": self.update, "env_steps": self.env_steps},
        )
        ck["training"] = {"config": asdict(cfg), "optimizer": self.optimizer.state_dict(), "rng": rng_state(self.rng),
                          "update": self.update, "env_steps": self.env_steps, "history": [asdict(r) for r in self.history],
                          "world_size": self.ctx.world_size}
        tmp = out / "checkpoint.pt.tmp"
        torch.save(ck, tmp)
        tmp.replace(out / "checkpoint.pt")  # a crash mid-write keeps the previous checkpoint


def _compile_kernels(
    scenes: Mapping[str, Scene], episodes: Sequence[Episode], num_envs: int, task: PointNavConfig, visual: VisualConfig
) -> None:
    """Compile (or load from numba's cache) the kernels that training will run, on a throwaway
    batch of the training batch's size: loads, observations, and a step of each kind of move
    (looking up renders through the tilted-camera kernels, which compile apart). The
    training batch and its random streams are untouched."""
    if not episodes:
        return
    probe = PointNavBatch(scenes, num_envs, config=task, visual=visual, seed=0)
    for slot in range(num_envs):
        probe.load(slot, episodes[slot % len(episodes)])
    probe.observe()
    for action in (GridAction.FORWARD, GridAction.TURN_LEFT, GridAction.LOOK_UP, GridAction.LOOK_DOWN):
        probe.step(np.full(num_envs, int(action), dtype=np.int64))
        probe.observe()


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
    each optimiser step, so the weights stay identical; rank 0 writes the log and checkpoint,
    and every rank given ``out_dir`` writes its own random streams beside it
    (``training_state.rank<r>.pt``). ``resume`` continues from ``out_dir/checkpoint.pt`` when
    there is one (same config and number of processes, else
    :class:`~lingonav.errors.OptionError`); under ``torchrun`` every rank must be given
    ``out_dir`` (a shared directory) and resumes its own streams. See the module docstring for
    what is restored.
    """
    cfg = config or PPOConfig()
    ctx = dist_ctx or DistContext()
    device = resolve_device(cfg.device, local_rank=ctx.local_rank)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)  # identical initial weights on every rank
    rng = np.random.default_rng(cfg.seed + 1000 * ctx.rank)
    if cfg.num_envs % cfg.minibatches:
        raise ValueError(f"num_envs ({cfg.num_envs}) must be divisible by minibatches ({cfg.minibatches})")
    inputs = cfg.policy.inputs
    visual = VisualConfig(sensors=tuple(inputs.sensors), width=inputs.resolution, height=inputs.resolution)
    task = PointNavConfig(max_steps=cfg.max_episode_steps, rewards=cfg.rewards)
    model = RecurrentActorCritic(cfg.policy).to(device)
    torch.manual_seed(cfg.seed + 1000 * ctx.rank)  # ranks sample their own actions
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate, eps=1e-5)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    history: list[PPOLog] = []
    first_update, env_steps = 1, 0
    if resume and ctx.distributed and out is None:
        raise OptionError("resume", f"rank {ctx.rank} has no output directory: under torchrun every rank needs it "
                          "(each resumes its own random streams from out_dir/training_state.rank<r>.pt)")
    saved = load_training_state(out / "checkpoint.pt", asdict(cfg)) if resume and out is not None else None
    if saved is not None:
        state = saved["training"]
        made_by = int(state.get("world_size", 1))
        if made_by != ctx.world_size:
            raise OptionError("resume", f"{out / 'checkpoint.pt'} was made by {made_by} process(es), this run has "
                              f"{ctx.world_size}: resume with the same number")
        model.load_state_dict(saved["state_dict"])
        optimizer.load_state_dict(state["optimizer"])
        streams = load_rank_state(out, ctx.rank, ctx.world_size, int(state["update"]))["rng"] if ctx.distributed else state["rng"]
        restore_rng(streams, rng)
        history = [PPOLog(**row) for row in state["history"]]
        first_update, env_steps = int(state["update"]) + 1, int(state["env_steps"])
    if ctx.distributed:  # compile once per machine, not once per rank at the same time
        with local_main_first(ctx):
            _compile_kernels(scenes, episodes, cfg.num_envs, task, visual)
    batch = PointNavBatch(scenes, cfg.num_envs, config=task, visual=visual, seed=cfg.seed)
    learner = PointNavLearner(
        model, optimizer, cfg, rng=rng, num_updates=max(1, cfg.total_steps // (cfg.num_envs * cfg.rollout_steps)),
        first_update=first_update, env_steps=env_steps, history=history, device=device, dist_ctx=ctx, out=out, log=log,
    )  # fmt: skip

    # Episodes sorted by geodesic distance, so the curriculum draws from a prefix.
    order = sorted(range(len(episodes)), key=lambda i: float(getattr(episodes[i], "geodesic_distance", 0.0)))
    geodesic = np.array([float(getattr(episodes[i], "geodesic_distance", 0.0)) for i in order])
    curriculum_steps = cfg.curriculum_fraction * cfg.total_steps

    def draws() -> Iterator[Episode]:
        """The next training episode, drawn when a slot frees (from the shortest ones while the curriculum runs)."""
        while True:
            count = len(order)
            if learner.env_steps < curriculum_steps:
                frac = learner.env_steps / curriculum_steps
                limit = cfg.curriculum_start_m + frac * (geodesic[-1] - cfg.curriculum_start_m)
                count = max(1, int(np.searchsorted(geodesic, limit, side="right")))
            yield episodes[order[int(rng.integers(count))]]

    for _slot, _episode, result in run_episodes(batch, learner, draws(), on_step=learner.on_step, until=learner.done):
        learner.episode_ended(result)
    return PPOResult(model, history, time.perf_counter() - learner.t_start)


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

"""Training the RoomNav navigator three ways: imitation (IL), PPO fine-tuning, self-supervised IL.

Data. :func:`rollout` runs RoomNav episodes on :class:`~lingonav.tasks.roomnav.RoomNavBatch`
through the one episode loop (:func:`lingonav.tasks.loop.run_episodes`) with a controller (the
shortest-path expert, a navigator, or DAgger's mixture of both, which picks the executed action
in the loop's ``choose=``) and records per step (the loop's ``on_step``) the features of the
task's panorama sensor (``panorama_rgb`` / ``panorama_depth`` observations through
:class:`~lingonav.agents.visual_encoder.PanoramaFeaturizer`: exactly what :class:`RoomNavAgent`
computes from its observations at test time), the ground-truth semantic labels (room type each
view faces, room the agent stands in; training targets only) and the action taken. The expert
and the labels read the batch: rollouts are training-time code and privileged; the features and
the navigator are not.
:func:`make_labels` turns a record into the six supervision signals:

* action: the expert's action at every step;
* CS_Nxt: type of the next room the route enters after the current one (the target type once
  the agent is in the target room);
* CS_RS: the route's rooms before the target, nearest first, then END (backward);
* SU_RD: room type to the left, front, current and right;
* SU_CR: the current room type;
* SU_PN: one positive and one negative "did you see a <room> on your way?" question per
  episode: a type among those seen on the way (any view or the room entered), and a type seen
  nowhere (drawn from the RoomNav target types), seeded per episode.

Several rooms of the target type (three bedrooms) stay in the data: the expert, the
distances and the rewards all use the nearest one (:func:`lingonav.tasks.roomnav.room_type_field`).

(i) IL, :func:`train_il`: teacher forcing on expert trajectories with
``L = w_a L_action + w_nxt L_CS_Nxt + w_rs L_CS_RS + w_rd L_SU_RD + w_cr L_SU_CR + w_pn L_SU_PN``
(terms of modules the model lacks are left out; weights in :class:`LossWeights`).

(i') DAgger, :func:`train_dagger` (Ross, Gordon & Bagnell 2011), an addition to IL: teacher
forcing never shows the navigator its own mistakes, and closed loop the clone drifts into states
the expert never visits (it turned in place). Round ``i = 1..N`` rolls out the mixture "expert
with probability ``beta_i = 0.5^i``, else the greedy navigator" (:class:`MixtureController`) on
training episodes, labels every visited state with ``GridTaskBatch.expert_actions()``, adds
those episodes to the data (route labels CS_Nxt / CS_RS left out: the route is not the
expert's; the semantic labels stay) and retrains with the IL losses on the aggregate.

(ii) PPO, :func:`train_ppo` (Schulman et al. 2017; the one PPO of :mod:`lingonav.training.ppo`:
CleanRL's ``ppo_atari_lstm.py`` with the rollouts through the one episode loop): after IL, CS
and SU modules and the shared room embedding are frozen;
the visual projection, LSTM, action and value heads are trained on the per-step reward
``r_t = (d_{t-1} - d_t) + 10 * success_t`` (progress in geodesic distance to the nearest target
room plus the success bonus; no slack or collision terms), ``gamma = 0.99``, GAE.

(iii) SIL, :func:`train_sil`: on houses the model never saw, roll out the navigator (optionally
only its first ``label_steps`` steps, 20 in the source paper), label its
own trajectories with SU_RD's predictions (its current-room head for SU_CR, everything it
detected on the way for SU_PN's questions), and train on ``w_cr L_SU_CR + w_pn L_SU_PN`` for
``rounds`` rounds; SU_RD is frozen (it makes the labels), and an IL batch from the training
houses is added each round (``anchor_weight``) so the action head keeps its supervision.

Configs (:class:`ILConfig`, :class:`DAggerConfig`, :class:`PPOConfig`, :class:`SILConfig`)
share the PointNav trainers' names: ``learning_rate`` (was ``lr``), PPO's length as
``total_steps`` environment steps (was ``updates``: ``updates=U`` is
``total_steps=U * num_envs * rollout_steps``), SIL's ``rounds`` (was ``steps``).

Logs: every trainer takes a callback called with each row (``log=`` for IL and SIL,
``progress=`` for DAgger and PPO); :class:`~lingonav.training.tensorboard.TensorBoardLog`
writes the rows to TensorBoard (``step_field="epoch"`` for IL, ``"iteration"`` for DAgger,
``"round"`` for SIL; PPO's rows carry ``env_steps``).

Checkpoints: :func:`save_roomnav_checkpoint` writes a trained navigator as a self-describing
agent checkpoint (kind ``roomnav``, :mod:`lingonav.agents.checkpoint`): the navigator's
weights and :class:`~lingonav.agents.roomnav_models.RoomNavModelConfig` (its modules and
sizes), the frozen encoder's weights and config, the featurizer's depth strips, and the task
settings it was trained on (``task_config``: the :class:`RoomNavConfig` with its panorama
sensor); :func:`roomnav_from_checkpoint` rebuilds the navigator and featurizer,
:func:`roomnav_task_config` the task settings.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import torch
from torch.nn import functional as F

from lingonav.agents.roomnav_models import (
    END_TOKEN,
    IGNORE,
    MODULES,
    NUM_ACTIONS,
    START_ACTION,
    RoomNavModelConfig,
    RoomNavNavigator,
    action_distribution,
    sequence_loss,
)
from lingonav.agents.visual_encoder import NO_ROOM, PanoramaFeaturizer, PanoramaObservation, current_room_types
from lingonav.errors import OptionError
from lingonav.evaluation.metrics import summarize_many
from lingonav.tasks.batch import GridTaskBatch
from lingonav.tasks.loop import Step, run_episodes
from lingonav.tasks.roomnav import RoomNavBatch
from lingonav.tasks.episode import RoomNavEpisode
from lingonav.tasks.rewards import RewardConfig
from lingonav.tasks.roomnav import DEFAULT_TARGET_TYPES, RoomNavConfig
from lingonav.training.dagger import dagger_mix
from lingonav.training.ppo import PPOLoss, RecurrentPPOLearner
from lingonav.world.scene import Scene
from lingonav.world.vocab import ROOM_TYPE_INDEX

#: Metrics reported per run (``GridTaskBatch.result`` names).
REPORT_METRICS = ("success", "spl", "non_stop_spl", "non_stop_success", "steps")


def ppo_task_config(base: RoomNavConfig | None = None, success_bonus: float = 10.0) -> RoomNavConfig:
    """``base`` with RoomNav's RL reward: progress + ``success_bonus`` on success, nothing else."""
    return replace(base or RoomNavConfig(), rewards=RewardConfig(progress_scale=1.0, slack=0.0, collision=0.0, success_bonus=success_bonus))


def sensor_task_config(base: RoomNavConfig | None, featurizer: PanoramaFeaturizer) -> RoomNavConfig:
    """``base`` with the panorama sensor ``featurizer`` reads (its camera, and depth if it uses it)."""
    return replace(base or RoomNavConfig(), panorama=featurizer.sensor())


# --------------------------------------------------------------------------------------------
# Rollouts
# --------------------------------------------------------------------------------------------
class Controller(Protocol):
    """What acts in a :func:`rollout`: it proposes actions and may pick the executed ones.

    ``act(obs, batch, live)`` proposes one action per slot (those of the ``live`` slots count)
    from the :class:`PanoramaObservation` of the live slots (their panorama features and
    ``target_room``); only a controller whose ``privileged`` is non-empty (the expert) is handed
    the batch, the others get ``batch=None``. Optional: ``choose(observations, proposed, batch)``
    picks the executed actions before each step (the loop's ``choose=``: DART noise, DAgger's
    expert/learner mix) and sets ``labels``, the expert's action per slot (what IL imitates);
    ``record_taken(actions)`` is told what was executed.
    """

    privileged: tuple[str, ...]

    def reset(self, slots: Sequence[int]) -> None: ...

    def act(self, obs: PanoramaObservation, batch: GridTaskBatch | None, live: np.ndarray) -> np.ndarray: ...


class ExpertController:
    """The batch's shortest-path follower to the nearest target room, with optional noise (privileged).

    It proposes the expert's action (``GridTaskBatch.expert_actions``). With ``noise > 0``,
    :meth:`choose` executes a random move (FORWARD / TURN_LEFT / TURN_RIGHT) instead with that
    probability per step (DART-style noise injection, Laskey et al. 2017), so the demonstrations
    visit off-route states; :attr:`labels` keeps the expert's action of the last step, which is
    what IL imitates.
    """

    privileged = ("expert_actions",)

    def __init__(self, noise: float = 0.0, seed: int = 0) -> None:
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.labels: np.ndarray | None = None

    def reset(self, slots: Sequence[int]) -> None:
        return None

    def act(self, obs: PanoramaObservation, batch: GridTaskBatch | None, live: np.ndarray) -> np.ndarray:
        assert batch is not None, "the expert reads the batch"
        return batch.expert_actions()

    def choose(self, observations: Mapping[str, np.ndarray], proposed: np.ndarray, batch: GridTaskBatch) -> np.ndarray:
        """The executed actions: the expert's, or (with probability ``noise``, never for STOP) a random move."""
        expert = np.asarray(proposed, dtype=np.int64)
        self.labels = expert
        if self.noise <= 0:
            return expert
        flip = self.rng.random(len(expert)) < self.noise
        return np.where(flip & (expert != 0), self.rng.integers(1, NUM_ACTIONS, len(expert)), expert)


class NavigatorController:
    """A :class:`RoomNavNavigator` acting closed loop (argmax, or sampling with ``seed``) on its observations."""

    privileged = ()

    def __init__(self, model: RoomNavNavigator, num_slots: int, *, deterministic: bool = True, seed: int = 0) -> None:
        self.model = model
        self.deterministic = deterministic
        self.state = model.initial_state(num_slots)
        self.prev = torch.full((num_slots,), START_ACTION, dtype=torch.long)
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, slots: Sequence[int]) -> None:
        idx = torch.as_tensor(list(slots), dtype=torch.long)
        self.state[0][:, idx] = 0.0
        self.state[1][:, idx] = 0.0
        self.prev[idx] = START_ACTION

    @torch.no_grad()
    def act(self, obs: PanoramaObservation, batch: GridTaskBatch | None, live: np.ndarray) -> np.ndarray:
        """Actions of the ``live`` slots from their features and target rooms (the observations)."""
        idx = torch.as_tensor(live, dtype=torch.long)
        out = np.zeros(len(self.prev), dtype=np.int64)
        if len(idx) == 0:
            return out
        assert obs.target_room is not None, "NavigatorController reads the target_room observation"
        feats = torch.from_numpy(obs.features[live])
        targets = torch.from_numpy(np.asarray(obs.target_room)[live].astype(np.int64))
        state = (self.state[0][:, idx], self.state[1][:, idx])
        res, (h, c) = self.model.step(feats, self.prev[idx], targets, state)
        if self.deterministic:
            a = res.action_logits.argmax(-1)
        else:
            a = torch.multinomial(res.action_logits.softmax(-1), 1, generator=self.generator)[:, 0]
        self.state[0][:, idx] = h
        self.state[1][:, idx] = c
        self.prev[idx] = a
        out[live] = a.numpy()
        return out


class RoomNavAgent:
    """A trained navigator as an agent: a function of its observations.

    It reads ``target_room`` and the task's panorama sensor (``panorama_rgb``, and
    ``panorama_depth`` when its featurizer appends depth profiles), encodes the views with its
    frozen encoder (:meth:`PanoramaFeaturizer.observation_features`) and steps its LSTM; run it
    on a RoomNav batch whose ``RoomNavConfig.panorama`` is ``featurizer.sensor()``
    (:func:`sensor_task_config`). Slots that are finished or empty still get an action (ignored
    by the batch).
    """

    privileged = ()

    def __init__(self, model: RoomNavNavigator, featurizer: PanoramaFeaturizer, *, name: str = "roomnav", deterministic: bool = True, seed: int = 0) -> None:
        self.model = model.eval()
        self.featurizer = featurizer
        self.name = name
        self.deterministic = deterministic
        self.seed = seed
        self._controller: NavigatorController | None = None

    def _ensure(self, width: int) -> NavigatorController:
        if self._controller is None or len(self._controller.prev) != width:
            self._controller = NavigatorController(self.model, width, deterministic=self.deterministic, seed=self.seed)
        return self._controller

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        self._ensure(len(mask)).reset(list(np.flatnonzero(mask)))

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        target = np.asarray(observations["target_room"], dtype=np.int64)
        ctrl = self._ensure(len(target))
        feats = self.featurizer.observation_features(observations)
        obs = PanoramaObservation(feats, np.zeros((0,)), np.zeros((0,)), target)
        return ctrl.act(obs, None, np.arange(len(target)))


def roomnav_checkpoint(
    model: RoomNavNavigator, featurizer: PanoramaFeaturizer, *, task_config: RoomNavConfig | None = None,
    name: str = "roomnav", meta: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The self-describing checkpoint dict of a trained navigator (see the module docstring)."""
    from dataclasses import asdict

    from lingonav.agents.checkpoint import checkpoint_dict
    from lingonav.agents.visual_encoder import RoomObjectCNN

    module = featurizer.encoder.module
    if not isinstance(module, RoomObjectCNN):
        raise OptionError("visual_encoder", f"checkpoints hold the RoomObjectCNN encoder; this featurizer's is {type(module).__name__}")
    task = sensor_task_config(task_config, featurizer)
    config = {"model": asdict(model.config), "encoder": asdict(module.config), "depth_bins": featurizer.depth_bins}
    weights = {"navigator": {k: v.detach().clone() for k, v in model.state_dict().items()},
               "encoder": {k: v.detach().clone() for k, v in module.state_dict().items()}}  # fmt: skip
    return checkpoint_dict(kind="roomnav", task="roomnav", config=config, state_dict=weights, visual={},
                           task_config=asdict(task), meta={"name": name, "trainer": "lingonav.training.roomnav_trainer", **dict(meta or {})})  # fmt: skip


def save_roomnav_checkpoint(
    path: Any, model: RoomNavNavigator, featurizer: PanoramaFeaturizer, *, task_config: RoomNavConfig | None = None,
    name: str = "roomnav", meta: Mapping[str, Any] | None = None,
) -> Any:
    """Write :func:`roomnav_checkpoint` to ``path`` (parents created); returns the path."""
    from lingonav.agents.checkpoint import save_checkpoint_file

    return save_checkpoint_file(path, roomnav_checkpoint(model, featurizer, task_config=task_config, name=name, meta=meta))


def roomnav_from_checkpoint(checkpoint: Mapping[str, Any]) -> tuple[RoomNavNavigator, PanoramaFeaturizer]:
    """The navigator (eval mode) and the featurizer (its frozen encoder) a ``roomnav`` checkpoint holds."""
    from lingonav.agents.checkpoint import dataclass_from_dict
    from lingonav.agents.visual_encoder import (
        FrozenVisualEncoder,
        RoomObjectCNN,
        VisualEncoderConfig,
    )

    cfg = checkpoint["config"]
    enc_cfg = dataclass_from_dict(VisualEncoderConfig, cfg["encoder"])
    with torch.random.fork_rng():  # building the modules draws initial weights: leave the caller's stream alone
        model = RoomNavNavigator(dataclass_from_dict(RoomNavModelConfig, cfg["model"]))
        net = RoomObjectCNN(enc_cfg)
    model.load_state_dict(checkpoint["state_dict"]["navigator"])
    net.load_state_dict(checkpoint["state_dict"]["encoder"])
    return model.eval(), PanoramaFeaturizer(FrozenVisualEncoder(net), enc_cfg, depth_bins=int(cfg.get("depth_bins", 0)))


def roomnav_task_config(checkpoint: Mapping[str, Any]) -> RoomNavConfig:
    """The :class:`RoomNavConfig` (with its panorama sensor) a ``roomnav`` checkpoint was trained on."""
    from lingonav.agents.checkpoint import task_config_from

    return task_config_from("roomnav", dict(checkpoint.get("task_config") or {}))


def panorama_features(featurizer: PanoramaFeaturizer, observations: Mapping[str, np.ndarray], live: np.ndarray) -> PanoramaObservation:
    """The :class:`PanoramaObservation` of a RoomNav observation dict: the panorama sensor's
    features of the ``live`` slots (zeros elsewhere) and ``target_room``; no labels
    (``view_rooms`` and ``current_room`` are :data:`NO_ROOM`)."""
    n = len(observations["target_room"])
    feats = np.zeros((n, featurizer.VIEWS, featurizer.dim), dtype=np.float32)
    live = np.asarray(live, dtype=np.int64)
    if len(live):
        depth = observations.get("panorama_depth")
        feats[live] = featurizer.features(observations["panorama_rgb"][live], None if depth is None else depth[live])
    rooms = np.full((n, featurizer.VIEWS), NO_ROOM, dtype=np.int64)
    return PanoramaObservation(feats, rooms, np.full(n, NO_ROOM, dtype=np.int64), observations["target_room"])


def semantic_labels(featurizer: PanoramaFeaturizer, batch: RoomNavBatch, live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth ``(B, V)`` room type each view of the live slots faces and ``(B,)`` room type
    they stand in (:meth:`PanoramaFeaturizer.labels`; :data:`NO_ROOM` elsewhere): training
    targets, read from the batch's poses (privileged)."""
    rooms = np.full((batch.num_slots, featurizer.VIEWS), NO_ROOM, dtype=np.int64)
    cur = np.full(batch.num_slots, NO_ROOM, dtype=np.int64)
    live = np.asarray(live, dtype=np.int64)
    if len(live):
        pos, hd, _ = batch.poses()
        for sid in sorted({batch.scene_of[b] for b in live}):  # type: ignore[type-var]
            idx = live[[batch.scene_of[b] == sid for b in live]]
            rooms[idx], cur[idx] = featurizer.labels(batch.scenes[sid], pos[idx], hd[idx])
    return rooms, cur


class _RolloutAgent:
    """The episode loop's agent in :func:`rollout` for an observation-only controller: encodes
    the live slots' panoramas once per step (what the controller acts on and what is recorded)
    and asks the controller (:class:`_PrivilegedRolloutAgent` for a privileged one).

    It knows which slots are running from the loop's resets and the ends ``on_step`` reports
    (:meth:`ended`), not from the batch.
    """

    name = "roomnav_rollout"
    privileged: tuple[str, ...] = ()

    def __init__(self, controller: Controller, featurizer: PanoramaFeaturizer, num_slots: int) -> None:
        self.controller, self.featurizer = controller, featurizer
        self.running = np.zeros(num_slots, dtype=bool)
        self.live = np.zeros(0, dtype=np.int64)  # the slots of the last act()
        self.obs: PanoramaObservation | None = None

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        mask = np.asarray(mask, dtype=bool)
        self.running |= mask
        self.controller.reset([int(s) for s in np.flatnonzero(mask)])

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        return self._act(observations, None)

    def _act(self, observations: Mapping[str, np.ndarray], batch: GridTaskBatch | None) -> np.ndarray:
        self.live = np.flatnonzero(self.running)
        self.obs = panorama_features(self.featurizer, observations, self.live)
        return self.controller.act(self.obs, batch, self.live)

    def record_taken(self, actions: np.ndarray) -> None:
        if hasattr(self.controller, "record_taken"):
            self.controller.record_taken(actions)

    def ended(self, slots: np.ndarray) -> None:
        self.running[np.asarray(slots, dtype=bool)] = False


class _PrivilegedRolloutAgent(_RolloutAgent):
    """:class:`_RolloutAgent` for a privileged controller (the expert): it is handed the batch
    and declares what its controller reads."""

    privileged: tuple[str, ...] = ("expert_actions",)

    def __init__(self, controller: Controller, featurizer: PanoramaFeaturizer, num_slots: int) -> None:
        super().__init__(controller, featurizer, num_slots)
        self.privileged = tuple(controller.privileged)

    def act(self, observations: Mapping[str, np.ndarray], batch: GridTaskBatch) -> np.ndarray:  # type: ignore[override]
        return self._act(observations, batch)


@dataclass
class EpisodeRecord:
    """One rolled-out episode: what the agent saw and did, step by step."""

    episode: RoomNavEpisode
    features: np.ndarray  # (T, V, D) float32, the observation before each action
    view_rooms: np.ndarray  # (T, V) room type each view faces
    current_room: np.ndarray  # (T,) room type the agent stands in
    room_ids: np.ndarray  # (T,) room id the agent stands in
    actions: np.ndarray  # (T,) actions taken
    result: dict[str, Any]  # GridTaskBatch.result: metrics and trajectory
    labels: np.ndarray | None = None  # (T,) the expert's actions, when the controller gives them

    def __len__(self) -> int:
        return len(self.actions)


def rollout(
    episodes: Sequence[RoomNavEpisode],
    scenes: Mapping[str, Scene],
    featurizer: PanoramaFeaturizer,
    controller: Controller,
    *,
    task_config: RoomNavConfig | None = None,
    num_slots: int = 32,
    record: bool = True,
    labels: bool = True,
) -> list[EpisodeRecord]:
    """Run ``episodes`` with ``controller``, ``num_slots`` at a time, in episode order; one record per episode, in order.

    The episodes run through the one episode loop (:func:`lingonav.tasks.loop.run_episodes`)
    on a batch observing the panorama ``featurizer`` reads (:func:`sensor_task_config`). Per
    step the loop's agent encodes the live slots' panoramas and asks ``controller``; before the
    step the loop's ``choose`` reads the ground-truth labels of the states (room type each view
    faces, the room stood in; privileged training targets) and lets the controller's ``choose``
    pick the executed actions (the expert/learner mix); ``on_step`` records features, labels,
    executed actions and the controller's expert ``labels``. With ``record=False`` only
    ``result`` is kept (evaluation), which saves the per-step arrays; with ``labels=False`` the
    per-view room labels are not rendered (``view_rooms`` is :data:`NO_ROOM`; the current room
    is always recorded).
    """
    n = min(num_slots, len(episodes))
    if n == 0:
        return []
    batch = RoomNavBatch(scenes, n, config=sensor_task_config(task_config, featurizer))
    actor = (_PrivilegedRolloutAgent if getattr(controller, "privileged", ()) else _RolloutAgent)(controller, featurizer, n)
    controller_choose = getattr(controller, "choose", None)

    def fresh() -> dict[str, list[Any]]:
        return {"f": [], "vr": [], "cr": [], "rid": [], "a": [], "y": []}

    bufs = [fresh() for _ in range(n)]
    state: dict[str, Any] = {}  # what choose() read of the states, for on_step

    def choose(observations: Mapping[str, np.ndarray], proposed: np.ndarray, b: RoomNavBatch) -> np.ndarray:
        if record:
            live = actor.live
            view_rooms = semantic_labels(featurizer, b, live)[0] if labels else np.full((n, featurizer.VIEWS), NO_ROOM, dtype=np.int64)
            pos, _, _ = b.poses()
            cur, rid = {}, {}
            for s in live:
                sc = b.scenes[b.scene_of[s]]
                cur[int(s)] = int(current_room_types(sc, pos[s : s + 1])[0])
                rid[int(s)] = sc.room_at(float(pos[s, 0]), float(pos[s, 1]))
            state.update(view_rooms=view_rooms, current=cur, room_ids=rid)
        return proposed if controller_choose is None else controller_choose(observations, proposed, b)

    def on_step(step: Step) -> None:
        if record:
            assert actor.obs is not None
            expert = getattr(controller, "labels", None)
            for s in np.flatnonzero(step.live):
                buf = bufs[s]
                buf["f"].append(actor.obs.features[s])
                buf["vr"].append(state["view_rooms"][s])
                buf["cr"].append(state["current"][int(s)])
                buf["rid"].append(state["room_ids"][int(s)])
                buf["a"].append(int(step.actions[s]))
                if expert is not None:
                    buf["y"].append(int(expert[s]))
        actor.ended(step.ended)

    done_records: dict[str, EpisodeRecord] = {}
    empty = np.zeros((0,))
    for s, ep, result in run_episodes(batch, actor, episodes, choose=choose, on_step=on_step):
        assert result is not None  # rollout abandons nothing
        buf, bufs[s] = bufs[s], fresh()
        done_records[ep.episode_id] = EpisodeRecord(
            episode=ep,  # type: ignore[arg-type]
            features=np.stack(buf["f"]) if record else empty,
            view_rooms=np.stack(buf["vr"]) if record else empty,
            current_room=np.asarray(buf["cr"], dtype=np.int64),
            room_ids=np.asarray(buf["rid"], dtype=np.int64),
            actions=np.asarray(buf["a"], dtype=np.int64),
            result=result,
            labels=np.asarray(buf["y"], dtype=np.int64) if buf["y"] else None,
        )
    return [done_records[e.episode_id] for e in episodes]

# --------------------------------------------------------------------------------------------
# Labels and batches
# --------------------------------------------------------------------------------------------
#: Room types that negative SU_PN questions are drawn from.
QUESTION_TYPES = tuple(ROOM_TYPE_INDEX[t] for t in DEFAULT_TARGET_TYPES)


def _episode_rng(seed: int, episode_id: str) -> np.random.Generator:
    return np.random.default_rng((zlib.crc32(episode_id.encode()) ^ (seed * 0x9E3779B1)) & 0xFFFFFFFF)


def route_rooms(room_ids: np.ndarray) -> list[int]:
    """Distinct consecutive room ids along a trajectory (cells of no room skipped)."""
    seq: list[int] = []
    for r in np.asarray(room_ids).tolist():
        if r >= 0 and (not seq or seq[-1] != r):
            seq.append(int(r))
    return seq


@dataclass
class Labels:
    """Supervision of one episode (see the module docstring)."""

    actions: np.ndarray  # (T,)
    next_room: np.ndarray  # (T,) CS_Nxt
    detection: np.ndarray  # (T, 4) SU_RD: left, front, current, right
    current_room: np.ndarray  # (T,) SU_CR
    sequence: np.ndarray  # (L,) CS_RS, backward from the target, END, then IGNORE
    questions: np.ndarray  # (2,) SU_PN room types (positive, negative)
    answers: np.ndarray  # (2,) 1.0 / 0.0
    target: int
    taken: np.ndarray | None = None  # (T,) actions actually taken (previous-action inputs); None: = actions


def make_labels(record: EpisodeRecord, scene: Scene, *, sequence_length: int = 4, seed: int = 0) -> Labels:
    """Ground-truth labels of an (expert) episode record."""
    ep = record.episode
    target = ROOM_TYPE_INDEX[ep.target_room_type]
    type_of = {r.id: ROOM_TYPE_INDEX.get(r.type, ROOM_TYPE_INDEX["other room"]) for r in scene.rooms}
    rid = record.room_ids
    t_len = len(rid)
    nxt = np.full(t_len, target, dtype=np.int64)
    upcoming = target
    for t in range(t_len - 1, -1, -1):  # walk backwards: the next different room seen so far
        if t + 1 < t_len and rid[t + 1] >= 0 and rid[t + 1] != rid[t]:
            upcoming = type_of.get(int(rid[t + 1]), target)
        nxt[t] = target if rid[t] in ep.target_rooms else upcoming
    route = route_rooms(rid)
    if route and route[-1] in ep.target_rooms:
        route = route[:-1]
    back = [type_of[r] for r in reversed(route)][: sequence_length - 1] + [END_TOKEN]
    seq = np.full(sequence_length, IGNORE, dtype=np.int64)
    seq[: len(back)] = back
    det = np.concatenate([record.view_rooms[:, :2], record.current_room[:, None], record.view_rooms[:, 2:]], axis=1)
    q, a = pn_questions(det, record.current_room, ep.episode_id, seed)
    expert = record.labels if record.labels is not None else record.actions
    return Labels(expert.copy(), nxt, det.astype(np.int64), record.current_room.copy(), seq, q, a, target, record.actions.copy())


def pn_questions(detected: np.ndarray, current: np.ndarray, episode_id: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One positive and one negative SU_PN question from the room types seen on the way."""
    seen = sorted({int(v) for v in np.concatenate([np.ravel(detected), np.ravel(current)]) if v >= 0})
    rng = _episode_rng(seed, episode_id)
    negatives = [t for t in QUESTION_TYPES if t not in seen]
    pos = seen[int(rng.integers(len(seen)))] if seen else IGNORE
    neg = negatives[int(rng.integers(len(negatives)))] if negatives else IGNORE
    return np.array([pos, neg], dtype=np.int64), np.array([1.0, 0.0], dtype=np.float32)


@dataclass
class Sample:
    """A record with its labels: one training item."""

    features: np.ndarray
    labels: Labels


def collate(samples: Sequence[Sample]) -> dict[str, torch.Tensor]:
    """Pad samples to ``(B, T_max, ...)``; labels are padded with :data:`IGNORE`."""
    lengths = torch.tensor([len(s.labels.actions) for s in samples], dtype=torch.long)
    b, t = len(samples), int(lengths.max())
    v, d = samples[0].features.shape[1:]
    feats = torch.zeros(b, t, v, d)
    prev = torch.full((b, t), START_ACTION, dtype=torch.long)
    out = {k: torch.full((b, t), IGNORE, dtype=torch.long) for k in ("actions", "next_room", "current_room")}
    det = torch.full((b, t, 4), IGNORE, dtype=torch.long)
    for i, s in enumerate(samples):
        n = len(s.labels.actions)
        feats[i, :n] = torch.from_numpy(s.features)
        a = torch.from_numpy(s.labels.actions)
        taken = a if s.labels.taken is None else torch.from_numpy(s.labels.taken)
        prev[i, 1:n] = taken[:-1]
        out["actions"][i, :n] = a
        out["next_room"][i, :n] = torch.from_numpy(s.labels.next_room)
        out["current_room"][i, :n] = torch.from_numpy(s.labels.current_room)
        det[i, :n] = torch.from_numpy(s.labels.detection)
    for k in ("current_room", "next_room"):
        out[k][out[k] < 0] = IGNORE
    det[det < 0] = IGNORE
    return {
        "features": feats,
        "prev_actions": prev,
        "lengths": lengths,
        "targets": torch.tensor([s.labels.target for s in samples], dtype=torch.long),
        "detection": det,
        "sequence": torch.from_numpy(np.stack([s.labels.sequence for s in samples])),
        "questions": torch.from_numpy(np.stack([s.labels.questions for s in samples])),
        "answers": torch.from_numpy(np.stack([s.labels.answers for s in samples])),
        **out,
    }


@dataclass
class LossWeights:
    """Weights of the six IL losses (a term is used only when the model has the module)."""

    action: float = 1.0
    """Weight of the action cross-entropy (the expert's action at every step)."""
    cs_nxt: float = 0.5
    """Weight of CS_Nxt, the next room type on the route."""
    cs_rs: float = 0.5
    """Weight of CS_RS, the route's room sequence (backward from the target)."""
    su_rd: float = 0.5
    """Weight of SU_RD, the room type to the left, front, current and right."""
    su_cr: float = 0.5
    """Weight of SU_CR, the current room type."""
    su_pn: float = 0.5
    """Weight of SU_PN, the "did you see a <room> on your way?" questions."""
    stop_weight: float = 2.0
    """Class weight of STOP in the action loss (one STOP per episode)."""
    forward_weight: float = 1.0
    """Class weight of FORWARD (the expert turns more often than it moves)."""


def roomnav_losses(model: RoomNavNavigator, batch: dict[str, torch.Tensor], weights: LossWeights, *, terms: Sequence[str] | None = None) -> dict[str, torch.Tensor]:
    """The losses of a collated batch: ``action``, ``cs_nxt``, ``cs_rs``, ``su_rd``, ``su_cr``,
    ``su_pn`` (those the model has; ``terms`` restricts them) and ``total`` (their weighted sum).

    Token losses are means over labelled (non-:data:`IGNORE`) steps; SU_PN is the mean BCE of
    its questions at each episode's last step.
    """
    return _losses_and_output(model, batch, weights, terms=terms)[0]


def _losses_and_output(
    model: RoomNavNavigator, batch: dict[str, torch.Tensor], weights: LossWeights, *, terms: Sequence[str] | None = None
) -> tuple[dict[str, torch.Tensor], Any]:
    """:func:`roomnav_losses` and the forward pass's :class:`NavigatorOutput` they were computed from."""
    cfg = model.config
    wanted = set(("action",) + cfg.modules) if terms is None else set(terms)
    out = model(batch["features"], batch["prev_actions"], batch["targets"], batch["lengths"],
                sequence_teacher=batch["sequence"] if "cs_rs" in wanted and cfg.has("cs_rs") else None)  # fmt: skip
    losses: dict[str, torch.Tensor] = {}
    if "action" in wanted:
        cw = torch.ones(NUM_ACTIONS)
        cw[0] = weights.stop_weight
        cw[1] = weights.forward_weight
        losses["action"] = F.cross_entropy(out.action_logits.flatten(0, 1), batch["actions"].flatten(), weight=cw, ignore_index=IGNORE)
    if "cs_nxt" in wanted and cfg.has("cs_nxt"):
        losses["cs_nxt"] = F.cross_entropy(out.next_room_logits.flatten(0, 1), batch["next_room"].flatten(), ignore_index=IGNORE)  # type: ignore[union-attr]
    if "cs_rs" in wanted and cfg.has("cs_rs"):
        losses["cs_rs"] = sequence_loss(out.sequence_logits, batch["sequence"])  # type: ignore[arg-type]
    if "su_rd" in wanted and cfg.has("su_rd"):
        losses["su_rd"] = F.cross_entropy(out.detection_logits.flatten(0, 2), batch["detection"].flatten(), ignore_index=IGNORE)  # type: ignore[union-attr]
    if "su_cr" in wanted and cfg.has("su_cr"):
        losses["su_cr"] = F.cross_entropy(out.current_room_logits.flatten(0, 1), batch["current_room"].flatten(), ignore_index=IGNORE)  # type: ignore[union-attr]
    if "su_pn" in wanted and cfg.has("su_pn"):
        last = out.hidden[torch.arange(len(batch["lengths"])), batch["lengths"] - 1]
        q = batch["questions"]
        valid = q >= 0
        logits = model.answer(last, q.clamp(min=0))
        bce = F.binary_cross_entropy_with_logits(logits, batch["answers"], reduction="none")
        losses["su_pn"] = (bce * valid).sum() / valid.sum().clamp(min=1)
    losses = {k: torch.nan_to_num(v) for k, v in losses.items()}  # a term with no labels in the batch
    losses["total"] = sum(getattr(weights, k) * v for k, v in losses.items())  # type: ignore[assignment]
    return losses, out


# --------------------------------------------------------------------------------------------
# (i) Imitation learning
# --------------------------------------------------------------------------------------------
@dataclass
class ILConfig:
    """Hyperparameters of imitation learning (names as :class:`lingonav.training.ppo.PPOConfig`'s)."""

    model: RoomNavModelConfig = field(default_factory=RoomNavModelConfig)
    """The navigator (its modules and sizes)."""
    weights: LossWeights = field(default_factory=LossWeights)
    """Weights of the IL losses."""
    epochs: int = 12
    """Passes over the samples."""
    batch_size: int = 32
    """Episodes per batch."""
    learning_rate: float = 2e-3
    """Adam's step size (``lr`` before the configs shared one naming scheme)."""
    grad_clip: float = 1.0
    """Gradient norm clipping."""
    prev_action_dropout: float = 0.5
    """Replace the previous-action input by START with this probability per step: expert actions
    come in runs, and a model that copies its last action turns in circles closed loop."""
    bucket_pool: int = 8
    """Batches drawn per length-sorted pool: each epoch shuffles the episodes, cuts them into pools
    of ``bucket_pool * batch_size``, sorts each pool by length and cuts it into batches (then
    shuffles the batches), so episodes of similar length share a batch and the LSTM runs fewer
    padded steps (its backward pass is most of IL's time); 1: plain random batches."""
    seed: int = 0
    """Seeds the weights, the batch order and the previous-action dropout."""
    threads: int = 1
    """torch threads; 1 is fastest for these small models on a shared CPU."""


@dataclass
class ILLog:
    """One epoch of IL: mean losses over batches, and the teacher-forced action accuracy and STOP
    recall / precision over the epoch's batches (each measured on the forward pass its update
    was computed from, i.e. before that update; ``stop_recall`` = steps labelled STOP that the
    argmax calls STOP, ``stop_precision`` = argmax STOPs that are labelled STOP)."""

    epoch: int
    total: float
    action: float
    cs_nxt: float
    cs_rs: float
    su_rd: float
    su_cr: float
    su_pn: float
    action_accuracy: float
    seconds: float
    stop_recall: float = math.nan
    stop_precision: float = math.nan


def make_samples(records: Sequence[EpisodeRecord], scenes: Mapping[str, Scene], *, sequence_length: int = 4, seed: int = 0) -> list[Sample]:
    """Labelled samples from expert records (episodes the expert failed are dropped)."""
    return [
        Sample(r.features, make_labels(r, scenes[r.episode.scene_id], sequence_length=sequence_length, seed=seed))
        for r in records
        if r.result["metrics"]["success"] > 0
    ]


def _epoch_batches(n: int, batch_size: int, gen: torch.Generator, lengths: Sequence[int] | None = None, pool: int = 1) -> list[list[int]]:
    """One epoch's batches of sample indices: a random permutation cut into batches; with
    ``lengths`` and ``pool > 1``, each pool of ``pool * batch_size`` shuffled samples is sorted by
    length before it is cut, and the batches are then shuffled (see ``ILConfig.bucket_pool``)."""
    perm = torch.randperm(n, generator=gen).tolist()
    if lengths is None or pool <= 1:
        return [perm[k : k + batch_size] for k in range(0, n, batch_size)]
    width = pool * batch_size
    batches: list[list[int]] = []
    for k in range(0, n, width):
        chunk = sorted(perm[k : k + width], key=lambda i: (lengths[i], i))
        batches += [chunk[j : j + batch_size] for j in range(0, len(chunk), batch_size)]
    order = torch.randperm(len(batches), generator=gen).tolist()
    return [batches[i] for i in order]


def train_il(
    samples: Sequence[Sample], config: ILConfig | None = None, model: RoomNavNavigator | None = None, *,
    log: Callable[[ILLog], None] | None = None,
) -> tuple[RoomNavNavigator, list[ILLog]]:
    """Imitation learning on expert samples; returns the model and one :class:`ILLog` per epoch
    (``log`` is called with each as it is made)."""
    cfg = config or ILConfig()
    if not samples:
        raise OptionError("samples", "imitation learning needs at least one successful expert episode")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    model = model or RoomNavNavigator(cfg.model)
    model.train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.learning_rate)
    gen = torch.Generator().manual_seed(cfg.seed)
    lengths = [len(s.labels.actions) for s in samples]
    logs: list[ILLog] = []
    for epoch in range(cfg.epochs):
        t0 = time.perf_counter()
        sums: dict[str, float] = {}
        nb = 0
        counts = np.zeros(4, dtype=np.int64)  # correct, labelled, STOP hits, STOP labels; + STOP calls below
        stop_calls = 0
        for idx in _epoch_batches(len(samples), cfg.batch_size, gen, lengths, cfg.bucket_pool):
            batch = collate([samples[i] for i in idx])
            if cfg.prev_action_dropout > 0:
                drop = torch.rand(batch["prev_actions"].shape, generator=gen) < cfg.prev_action_dropout
                batch["prev_actions"] = batch["prev_actions"].masked_fill(drop, START_ACTION)
            losses, out = _losses_and_output(model, batch, cfg.weights)
            opt.zero_grad()
            losses["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + v.item()
            nb += 1
            c, calls = _action_counts(out.action_logits.detach(), batch["actions"])
            counts += c
            stop_calls += calls
        mean = {k: sums.get(k, math.nan) / nb for k in ("total", "action", *MODULES)}
        logs.append(ILLog(epoch, action_accuracy=counts[0] / max(counts[1], 1), seconds=time.perf_counter() - t0,
                          stop_recall=counts[2] / counts[3] if counts[3] else math.nan,
                          stop_precision=counts[2] / stop_calls if stop_calls else math.nan, **mean))  # fmt: skip
        if log is not None:
            log(logs[-1])
    model.eval()
    return model, logs


def _action_counts(logits: torch.Tensor, actions: torch.Tensor) -> tuple[np.ndarray, int]:
    """``[correct, labelled, STOP labels called STOP, STOP labels]`` of argmax ``logits`` against
    ``actions`` (:data:`IGNORE` skipped), and the number of argmax STOP calls on labelled steps."""
    valid = actions != IGNORE
    pred = logits.argmax(-1)
    stop = (actions == 0) & valid
    out = np.array([int(((pred == actions) & valid).sum()), int(valid.sum()), int(((pred == 0) & stop).sum()), int(stop.sum())])
    return out, int(((pred == 0) & valid).sum())


def teacher_forced_actions(model: RoomNavNavigator, samples: Sequence[Sample]) -> list[np.ndarray]:
    """The argmax action at every step of each sample, teacher-forced (the sample's features and
    its taken previous actions, no dropout): what :class:`RoomNavAgent` would do at each of the
    episode's states had it reached them (IL's training fit, e.g. whether it calls STOP at the
    last step of its training episodes)."""
    if not samples:
        return []
    model.eval()
    batch = collate(samples)
    with torch.no_grad():
        out = model(batch["features"], batch["prev_actions"], batch["targets"], batch["lengths"])
    pred = out.action_logits.argmax(-1).numpy()
    return [pred[i, : len(s.labels.actions)].copy() for i, s in enumerate(samples)]


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------
def evaluate_navigator(
    model: RoomNavNavigator,
    featurizer: PanoramaFeaturizer,
    episodes: Sequence[RoomNavEpisode],
    scenes: Mapping[str, Scene],
    *,
    task_config: RoomNavConfig | None = None,
    num_slots: int = 50,
) -> list[dict[str, Any]]:
    """Greedy closed-loop results (``GridTaskBatch.result`` dicts, in episode order) of ``model`` on
    ``episodes``: :class:`RoomNavAgent` on its observations, through the one episode loop
    (:func:`lingonav.tasks.loop.run_episodes`), exactly as ``lingonav evaluate`` runs it."""
    model.eval()
    n = min(num_slots, len(episodes))
    if n == 0:
        return []
    batch = RoomNavBatch(scenes, n, config=sensor_task_config(task_config, featurizer))
    agent = RoomNavAgent(model, featurizer)
    by_id = {ep.episode_id: r for _, ep, r in run_episodes(batch, agent, episodes)}
    return [by_id[ep.episode_id] for ep in episodes]


def summarize_roomnav(results: Sequence[dict[str, Any]], seed: int = 0) -> dict[str, Any]:
    """Mean and 95% bootstrap interval of :data:`REPORT_METRICS`, overall and per difficulty."""

    def block(rs: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
        cols = {k: np.array([float(r["metrics"][k]) for r in rs]) for k in REPORT_METRICS}
        return {k: s.to_dict() | {"n": len(rs)} for k, s in summarize_many(cols, seed=seed).items()}

    out: dict[str, Any] = {"overall": block(results)}
    for level in ("easy", "medium", "hard"):
        rs = [r for r in results if r.get("difficulty") == level]
        if rs:
            out[level] = block(rs)
    return out


# --------------------------------------------------------------------------------------------
# (ii) PPO fine-tuning
# --------------------------------------------------------------------------------------------
@dataclass
class PPOConfig:
    """Hyperparameters of PPO fine-tuning (CleanRL's names, as :class:`lingonav.training.ppo.PPOConfig`'s).

    The run has ``num_updates = max(1, total_steps // (num_envs * rollout_steps))`` updates
    (:meth:`num_updates`), as the PointNav trainer's; the old ``updates=U`` is
    ``total_steps=U * num_envs * rollout_steps`` exactly.
    """

    total_steps: int = 20 * 16 * 64
    """Environment steps to train for (all slots together); a multiple of ``num_envs * rollout_steps`` is run exactly."""
    num_envs: int = 16
    """Episodes stepped together (one batch)."""
    rollout_steps: int = 64
    """Steps per environment between updates."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE's lambda (Schulman et al. 2016)."""
    update_epochs: int = 2
    """Passes over each rollout."""
    minibatches: int = 2
    """Minibatches per pass, split by environment (so each keeps its sequence)."""
    clip_coef: float = 0.2
    """PPO's ratio clipping epsilon."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    learning_rate: float = 3e-4
    """Adam's step size (constant)."""
    max_grad_norm: float = 0.5
    """Gradient norm clipping."""
    success_bonus: float = 10.0
    """Reward on success (beside the geodesic progress)."""
    value_warmup: int = 1
    """The first updates train only the value head (it starts untrained after IL)."""
    seed: int = 0
    """Seeds the episode draws, the action samples and the minibatch order."""
    threads: int = 1
    """torch threads; 1 is fastest for these small models on a shared CPU."""

    def num_updates(self) -> int:
        """Updates of the run: ``max(1, total_steps // (num_envs * rollout_steps))``."""
        return max(1, int(self.total_steps) // (self.num_envs * self.rollout_steps))


@dataclass
class PPOLog:
    """One PPO update: episodes finished during its rollout and the optimisation statistics."""

    update: int
    env_steps: int
    episodes: int
    episode_return: float  # mean over the episodes finished in this rollout (nan if none)
    success: float
    spl: float
    policy_loss: float
    value_loss: float
    entropy: float
    approx_kl: float
    clip_fraction: float
    seconds: float


def freeze_for_ppo(model: RoomNavNavigator) -> list[torch.nn.Parameter]:
    """Freeze the CS and SU modules and the shared room embedding; return the trainable rest."""
    frozen = {id(p) for p in model.module_parameters(MODULES)} | {id(model.room_embedding.weight)}
    for p in model.parameters():
        p.requires_grad_(id(p) not in frozen)
    return [p for p in model.parameters() if p.requires_grad]


class RoomNavLearner(RecurrentPPOLearner):
    """The navigator being fine-tuned by :func:`train_ppo`: the one PPO
    (:class:`~lingonav.training.ppo.RecurrentPPOLearner`) on what :class:`RoomNavAgent` reads,
    the panorama sensor's features and ``target_room``; it logs :class:`PPOLog` rows."""

    def __init__(
        self, model: RoomNavNavigator, featurizer: PanoramaFeaturizer, params: Sequence[torch.nn.Parameter],
        optimizer: torch.optim.Optimizer, config: PPOConfig, *, rng: np.random.Generator,
        progress: Callable[[PPOLog], None] | None = None,
    ) -> None:
        super().__init__(model, params, optimizer, config, start_action=START_ACTION, rng=rng, num_updates=config.num_updates())
        self.model: RoomNavNavigator = model
        self.featurizer, self.config, self.progress = featurizer, config, progress
        self.logs: list[PPOLog] = []

    def prepare(self, observations: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {"features": torch.from_numpy(self.featurizer.observation_features(observations)),
                "target": torch.from_numpy(np.asarray(observations["target_room"], dtype=np.int64))}  # fmt: skip

    def policy(self, x, prev, state, starts):  # type: ignore[no-untyped-def]
        out, state = self.model.step(x["features"], prev, x["target"], state, starts)
        dist = action_distribution(out.action_logits)
        action = dist.sample()
        return action, dist.log_prob(action), out.value, state

    def bootstrap(self, x, prev, state, starts):  # type: ignore[no-untyped-def]
        return self.model.step(x["features"], prev, x["target"], (state[0].clone(), state[1].clone()), starts)[0].value

    def evaluate(self, x, prev, starts, actions, state):  # type: ignore[no-untyped-def]
        logits, values = [], []
        for t in range(prev.shape[0]):
            o, state = self.model.step(x["features"][t], prev[t], x["target"][t], state, starts[t])
            logits.append(o.action_logits)
            values.append(o.value)
        dist = action_distribution(torch.stack(logits))
        return dist.log_prob(actions), dist.entropy(), torch.stack(values)  # (T, M)

    def begin_rollout(self) -> None:
        self.model.eval()

    def begin_update(self) -> None:
        self.model.train()
        self.value_only = self.update <= self.config.value_warmup

    def report(self, losses: Sequence[PPOLoss]) -> None:
        def mean(xs: Sequence[float]) -> float:
            return float(np.mean(xs)) if len(xs) else math.nan

        res = self.episodes
        log = PPOLog(
            update=self.update - 1, env_steps=self.env_steps, episodes=len(res),
            episode_return=mean([r["metrics"]["return"] for r in res]),
            success=mean([r["metrics"]["success"] for r in res]),
            spl=mean([r["metrics"]["spl"] for r in res]),
            policy_loss=mean([x.policy_loss for x in losses]), value_loss=mean([x.value_loss for x in losses]),
            entropy=mean([x.entropy for x in losses]), approx_kl=mean([x.approx_kl for x in losses]),
            clip_fraction=mean([x.clip_fraction for x in losses]), seconds=time.perf_counter() - self.rollout_started,
        )  # fmt: skip
        self.logs.append(log)
        if self.progress is not None:
            self.progress(log)


def train_ppo(
    model: RoomNavNavigator,
    featurizer: PanoramaFeaturizer,
    episodes: Sequence[RoomNavEpisode],
    scenes: Mapping[str, Scene],
    config: PPOConfig | None = None,
    *,
    task_config: RoomNavConfig | None = None,
    progress: Callable[[PPOLog], None] | None = None,
) -> list[PPOLog]:
    """Fine-tune ``model`` in place with recurrent PPO on ``episodes`` (drawn at random as slots free).

    The rollouts run through the one episode loop (:func:`lingonav.tasks.loop.run_episodes`)
    with :class:`RoomNavLearner` as the agent, and the update is the one PPO's
    (:class:`lingonav.training.ppo.RecurrentPPOLearner`: :func:`~lingonav.training.ppo.gae`,
    :func:`~lingonav.training.ppo.clipped_objective`, minibatches of whole environments
    reshuffled every epoch); the first ``value_warmup`` updates train the value head only.
    """
    cfg = config or PPOConfig()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    params = freeze_for_ppo(model)
    opt = torch.optim.Adam(params, lr=cfg.learning_rate, eps=1e-5)
    batch = RoomNavBatch(scenes, cfg.num_envs, config=sensor_task_config(ppo_task_config(task_config, cfg.success_bonus), featurizer), seed=cfg.seed)
    learner = RoomNavLearner(model, featurizer, params, opt, cfg, rng=rng, progress=progress)

    def draws() -> Iterator[RoomNavEpisode]:
        while True:
            yield episodes[int(rng.integers(len(episodes)))]

    for _slot, _episode, result in run_episodes(batch, learner, draws(), on_step=learner.on_step, until=learner.done):
        learner.episode_ended(result)
    for p in model.parameters():
        p.requires_grad_(True)
    model.eval()
    return learner.logs


# --------------------------------------------------------------------------------------------
# (iii) Self-supervised imitation on unseen houses
# --------------------------------------------------------------------------------------------
@dataclass
class SILConfig:
    """Hyperparameters of self-supervised imitation."""

    rounds: int = 6
    """Rounds of (roll out on unseen houses, pseudo-label, update) (``steps`` before the configs shared one naming scheme)."""
    episodes_per_round: int = 32
    """Unseen-house episodes rolled out per round."""
    updates_per_round: int = 4
    """Gradient steps on each round's pseudo-labelled episodes."""
    su_cr: float = 1.0
    """Weight of the SU_CR loss on the pseudo labels."""
    su_pn: float = 1.0
    """Weight of the SU_PN loss on the pseudo labels."""
    anchor_weight: float = 1.0
    """Weight of an IL batch from the training houses per update (0: none)."""
    anchor_batch: int = 32
    """Expert samples in that IL batch."""
    learning_rate: float = 5e-4
    """Adam's step size."""
    grad_clip: float = 1.0
    """Gradient norm clipping."""
    sample: bool = True
    """Sample actions during SIL rollouts (else argmax)."""
    label_steps: int | None = None
    """Pseudo-label only the first steps of each unseen-house rollout (rollouts stop there; None:
    the whole episode). The source paper's SIL uses the first 20 steps."""
    seed: int = 0
    """Seeds the episode picks, the action samples and the anchor batches."""
    threads: int = 1
    """torch threads; 1 is fastest for these small models on a shared CPU."""


@dataclass
class SILLog:
    """One SIL round."""

    round: int
    episodes: int
    su_cr: float
    su_pn: float
    anchor: float
    pseudo_label_agreement: float  # SU_RD's current-room label == the true room (diagnostic only)
    success: float  # of the SIL rollouts (diagnostic only)
    seconds: float


def pseudo_labels(model: RoomNavNavigator, record: EpisodeRecord, seed: int = 0) -> Labels:
    """SU_CR and SU_PN labels of an agent's own episode from SU_RD's predictions (no ground truth)."""
    with torch.no_grad():
        _, det_logits = model.su_rd(torch.from_numpy(record.features).flatten(-2))
    det = det_logits.argmax(-1).numpy().astype(np.int64)  # (T, 4)
    current = det[:, 2].copy()
    q, a = pn_questions(det, current, record.episode.episode_id, seed)
    t = len(record.actions)
    ignore = np.full(t, IGNORE, dtype=np.int64)
    return Labels(record.actions.copy(), ignore, np.full((t, 4), IGNORE, dtype=np.int64), current,
                  np.full(model.config.sequence_length, IGNORE, dtype=np.int64), q, a,
                  ROOM_TYPE_INDEX[record.episode.target_room_type], record.actions.copy())  # fmt: skip


def train_sil(
    model: RoomNavNavigator,
    featurizer: PanoramaFeaturizer,
    unseen_episodes: Sequence[RoomNavEpisode],
    scenes: Mapping[str, Scene],
    config: SILConfig | None = None,
    *,
    anchor_samples: Sequence[Sample] = (),
    il_weights: LossWeights | None = None,
    task_config: RoomNavConfig | None = None,
    log: Callable[[SILLog], None] | None = None,
) -> list[SILLog]:
    """Self-supervised imitation (in place) on ``unseen_episodes``; needs SU_RD and SU_CR or SU_PN
    (``log`` is called with each round's :class:`SILLog`)."""
    cfg = config or SILConfig()
    mc = model.config
    if not mc.has("su_rd") or not (mc.has("su_cr") or mc.has("su_pn")):
        raise OptionError("modules", f"SIL needs SU_RD and SU_CR or SU_PN, the model has {list(mc.modules) or 'none'}")
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    frozen = {id(p) for p in model.module_parameters(("su_rd",))}
    params = [p for p in model.parameters() if id(p) not in frozen]
    opt = torch.optim.Adam(params, lr=cfg.learning_rate)
    weights = il_weights or LossWeights()
    sil_weights = LossWeights(action=0.0, su_cr=cfg.su_cr, su_pn=cfg.su_pn)
    terms = [t for t in ("su_cr", "su_pn") if mc.has(t)]
    sil_task = task_config or RoomNavConfig()
    if cfg.label_steps is not None:
        sil_task = replace(sil_task, max_steps=min(sil_task.max_steps, int(cfg.label_steps)))
    logs: list[SILLog] = []
    for step in range(cfg.rounds):
        t0 = time.perf_counter()
        pick = rng.choice(len(unseen_episodes), size=min(cfg.episodes_per_round, len(unseen_episodes)), replace=False)
        eps = [unseen_episodes[int(i)] for i in pick]
        model.eval()
        ctrl = NavigatorController(model, len(eps), deterministic=not cfg.sample, seed=cfg.seed + step)
        records = rollout(eps, scenes, featurizer, ctrl, task_config=sil_task, num_slots=len(eps), labels=False)
        samples = [Sample(r.features, pseudo_labels(model, r, cfg.seed)) for r in records]
        agree = np.concatenate([s.labels.current_room == r.current_room for s, r in zip(samples, records)])
        model.train()
        sil_batch = collate(samples)
        for _ in range(cfg.updates_per_round):
            losses = roomnav_losses(model, sil_batch, sil_weights, terms=terms)
            total = losses["total"]
            anchor = torch.zeros(())
            if cfg.anchor_weight > 0 and anchor_samples:
                idx = rng.choice(len(anchor_samples), size=min(cfg.anchor_batch, len(anchor_samples)), replace=False)
                anchor = roomnav_losses(model, collate([anchor_samples[int(i)] for i in idx]), weights)["total"]
                total = total + cfg.anchor_weight * anchor
            opt.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
        logs.append(SILLog(
            step, len(records), losses.get("su_cr", torch.tensor(math.nan)).item(), losses.get("su_pn", torch.tensor(math.nan)).item(),
            anchor.item(), float(agree.mean()), float(np.mean([r.result["metrics"]["success"] for r in records])),
            time.perf_counter() - t0,
        ))  # fmt: skip
        if log is not None:
            log(logs[-1])
    model.eval()
    return logs


# --------------------------------------------------------------------------------------------
# (i') DAgger after imitation
# --------------------------------------------------------------------------------------------
class MixtureController:
    """DAgger's rollout policy: per step the expert's action with probability ``beta``, else the
    navigator's greedy action; :attr:`labels` always holds the expert's action (the DAgger label).

    The navigator acts on its observations (:meth:`act`, not privileged); the expert enters in
    :meth:`choose`, the loop's ``choose=`` (training-time, it reads the batch). The navigator's
    LSTM runs on every step and reads the action actually taken as its previous action
    (:meth:`record_taken`), as it will closed loop.
    """

    privileged = ()

    def __init__(self, model: RoomNavNavigator, num_slots: int, beta: float, seed: int = 0) -> None:
        self.learner = NavigatorController(model, num_slots, deterministic=True, seed=seed)
        self.beta = float(beta)
        self.rng = np.random.default_rng(seed)
        self.labels: np.ndarray | None = None
        self._live = np.zeros(0, dtype=np.int64)

    def reset(self, slots: Sequence[int]) -> None:
        self.learner.reset(slots)

    def act(self, obs: PanoramaObservation, batch: GridTaskBatch | None, live: np.ndarray) -> np.ndarray:
        self._live = np.asarray(live, dtype=np.int64)
        return self.learner.act(obs, None, live)

    def choose(self, observations: Mapping[str, np.ndarray], proposed: np.ndarray, batch: GridTaskBatch) -> np.ndarray:
        """The executed actions: per slot the expert's with probability ``beta``, else the navigator's ``proposed``."""
        expert = batch.expert_actions()
        self.labels = expert
        return dagger_mix(expert, proposed, self.beta, self.rng)

    def record_taken(self, actions: np.ndarray) -> None:
        """The navigator's next previous-action input is the executed action (of the live slots)."""
        live = self._live
        self.learner.prev[torch.as_tensor(live, dtype=torch.long)] = torch.from_numpy(np.asarray(actions, dtype=np.int64)[live])


@dataclass
class DAggerConfig:
    """Hyperparameters of DAgger (Ross et al. 2011) after IL."""

    iterations: int = 3
    """Rounds of (mixture rollouts, aggregate, retrain)."""
    beta_decay: float = 0.5
    """The expert acts with probability ``beta_i = beta_decay ** i`` in round ``i = 1 .. iterations``."""
    episodes_per_iteration: int = 120
    """Training episodes rolled out per round (drawn without replacement)."""
    epochs_per_iteration: int = 3
    """IL epochs on the aggregate per round."""
    seed: int = 0
    """Seeds the episode picks and the mixture draws."""


@dataclass
class DAggerLog:
    """One DAgger iteration: its mixture rollouts and the retraining on the aggregate."""

    iteration: int
    beta: float
    episodes: int
    steps: int
    rollout_success: float  # of the mixture policy on the training episodes (diagnostic)
    label_turn_fraction: float  # expert labels that are turns (diagnostic)
    aggregate_episodes: int
    action_accuracy: float  # last epoch's teacher-forced accuracy on the aggregate
    seconds: float


def dagger_samples(records: Sequence[EpisodeRecord], scenes: Mapping[str, Scene], *, sequence_length: int = 4, seed: int = 0) -> list[Sample]:
    """Samples from mixture rollouts: the expert's action labels every visited state; the
    route labels (CS_Nxt, CS_RS) are left out since the route is not the expert's; the
    semantic labels (SU_RD, SU_CR, SU_PN) are true labels of what the agent saw and stay."""
    out = []
    for r in records:
        lab = make_labels(r, scenes[r.episode.scene_id], sequence_length=sequence_length, seed=seed)
        lab.next_room = np.full_like(lab.next_room, IGNORE)
        lab.sequence = np.full_like(lab.sequence, IGNORE)
        out.append(Sample(r.features, lab))
    return out


def train_dagger(
    model: RoomNavNavigator,
    featurizer: PanoramaFeaturizer,
    samples: Sequence[Sample],
    episodes: Sequence[RoomNavEpisode],
    scenes: Mapping[str, Scene],
    config: DAggerConfig | None = None,
    *,
    il: ILConfig | None = None,
    task_config: RoomNavConfig | None = None,
    num_slots: int = 40,
    progress: Callable[[DAggerLog], None] | None = None,
) -> tuple[RoomNavNavigator, list[DAggerLog]]:
    """DAgger from an imitation-trained ``model`` (changed in place) and its expert ``samples``.

    Iteration ``i = 1..N``: roll out the mixture "expert with probability ``beta_i``, else the
    learner" (:class:`MixtureController`) on ``episodes_per_iteration`` training episodes,
    label every visited state with ``GridTaskBatch.expert_actions()``, add the episodes to the
    data set and train ``epochs_per_iteration`` epochs of :func:`train_il` (same losses) on the
    aggregate. Returns the model and one :class:`DAggerLog` per iteration.
    """
    cfg = config or DAggerConfig()
    il_cfg = il or ILConfig(model=model.config)
    rng = np.random.default_rng(cfg.seed)
    data = list(samples)
    logs: list[DAggerLog] = []
    for i in range(1, cfg.iterations + 1):
        t0 = time.perf_counter()
        beta = cfg.beta_decay**i
        pick = rng.choice(len(episodes), size=min(cfg.episodes_per_iteration, len(episodes)), replace=False)
        eps = [episodes[int(k)] for k in pick]
        model.eval()
        ctrl = MixtureController(model, min(num_slots, len(eps)), beta, seed=cfg.seed * 1000 + i)
        records = rollout(eps, scenes, featurizer, ctrl, task_config=task_config, num_slots=num_slots)
        new = dagger_samples(records, scenes, sequence_length=model.config.sequence_length, seed=cfg.seed)
        data += new
        labels = np.concatenate([s.labels.actions for s in new])
        model, ilog = train_il(data, replace(il_cfg, epochs=cfg.epochs_per_iteration, seed=il_cfg.seed * 1000 + i), model=model)
        logs.append(DAggerLog(
            i, beta, len(records), int(len(labels)), float(np.mean([r.result["metrics"]["success"] for r in records])),
            float(np.isin(labels, (2, 3)).mean()), len(data), ilog[-1].action_accuracy, time.perf_counter() - t0,
        ))  # fmt: skip
        if progress is not None:
            progress(logs[-1])
    model.eval()
    return model, logs

"""``lingonav bench roomnav``: the RoomNav ablation of common-sense and semantic modules.

Pipeline (per preset, one model per module combination and seed):

1. procedural houses split by house: ``train`` (IL, PPO, encoder pre-training) and
   ``val_unseen`` (evaluation, and the label-free SIL rollouts); RoomNav episodes per house,
   difficulty terciles over the evaluation episodes;
2. the **appearance probe** (:func:`appearance_probe`): a classifier of room type from the
   wall, floor and ceiling colour statistics alone, fitted on the training houses' rooms and
   scored on the unseen houses' rooms, beside the majority-class chance rate -- the renderer
   must not paint the room type on the walls, so it should sit near chance;
3. the shared visual encoder pre-trained on views of the training houses, then frozen, and a
   linear room-type probe of its features on unseen-house views (what the frozen features
   know about room type);
4. expert demonstrations (the shortest-path follower) on the training houses, and from their
   lengths the episode step limit (:func:`step_limit`: ``step_limit_factor`` x the expert's
   ``step_limit_quantile`` length, rounded up to 10; 2 x the 95th percentile by default -- with
   10-degree turns the expert needs ~9 steps per metre, so the former fixed 80 steps cut 7-17 %
   of the expert's own episodes short); the expert is also evaluated within that limit, as a
   privileged reference row;
5. per module combination and seed: IL (and DAgger rounds where the preset has them), then
   PPO fine-tuning (CS/SU frozen), evaluated greedily on val_unseen after IL and after PPO; SIL
   (on the val_unseen houses, from SU_RD's pseudo labels) for SU_CR+SU_RD and SU_PN+SU_RD.
   Every learned agent is evaluated as :class:`~lingonav.training.roomnav_trainer.RoomNavAgent`
   on its observations (``target_room`` and the task's panorama sensor) through
   :func:`lingonav.tasks.loop.run_episodes`;
6. random and forward-only agents on the same episodes, and one privileged diagnostic: the
   baseline model driven by :class:`PoseCameraAgent`, which renders its views from the batch's
   poses at the grid cell centre and 10-degree heading bin (what the RoomNav agent did before its
   panorama became a sensor), paired with the same model on the sensor;
7. the ablation table (mean over evaluation episodes, seed-averaged per episode; 95% interval
   by a cluster bootstrap over houses, seeds being repeated measures of one episode, not extra
   samples), the source paper's findings as paired per-episode differences with cluster
   bootstrap intervals and a verdict (holds / reversed / undecided), PPO curves and the
   room-embedding figure.

Presets (:data:`PRESETS`): ``paper`` -- the source paper's configuration: RGB only, 10-degree
turns, forward 0.25 m, the 27 Matterport3D target types, an encoder pre-trained without room or
object labels (free-space profile from RGB only), pure teacher-forced IL, PPO with progress +
10 x success (gamma 0.99), SIL from SU_RD labels on the first 20 steps; ``strong`` -- this
project's stronger settings: a depth free-space profile beside each view, an encoder pre-trained
on room, object and depth targets, 30-degree turns, 12 target types, DART noise and DAgger.

Outputs: ``<out>/roomnav.md``, ``roomnav.json``, ``roomnav_ppo.png``, ``roomnav_embeddings.png``.
No hyperparameter is chosen on the evaluation episodes.

Time. The presets run side by side in ``--jobs`` processes (default 2, one core each). Where it
goes (``timings_seconds`` per preset, ``model_seconds`` per model and stage): IL is dominated by
the LSTM's backward pass (batches are length-bucketed, ``ILConfig.bucket_pool``); PPO and
evaluation by rendering the panorama sensor, once per house and step, so all evaluation
episodes run in one wave (``BenchSize.eval_slots``).

Checkpoints: every trained navigator is saved after each stage as a self-describing agent
checkpoint (:func:`~lingonav.training.roomnav_trainer.save_roomnav_checkpoint`: the navigator,
its modules' configuration, the frozen encoder and the task settings with the panorama sensor)
in ``<out>/checkpoints/roomnav/<preset>/<combination>_seed<k>_{il,ppo,sil}.pt``, and each
preset's pre-trained encoder in ``encoder.pt`` there, each with the settings it was trained
with (``meta["settings"]``; ``threads`` aside). ``run_bench(reuse_checkpoints=DIR)``
(``--reuse-checkpoints DIR``: an earlier run's ``--out`` or its checkpoints folder) loads a
stage from there instead of training it when its settings are this run's, refuses (naming
every differing field) when they are not, and trains what is missing; the results are those of
the run that trained them (only timings differ; the expert demonstrations are still collected).
``tensorboard=DIR`` (``--tensorboard DIR``) writes the training logs to
``DIR/<preset>/<combination>_seed<k>/`` (``il/``, ``dagger/``, ``ppo/``, ``sil/`` tags) and the
encoder's pre-training log to ``DIR/<preset>/encoder/``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import OptionError

#: Module combinations of the source paper's ablation table, then SIL on two of them.
COMBINATIONS: tuple[str, ...] = (
    "baseline", "CS_Nxt", "CS_RS", "CS_Nxt+CS_RS", "SU_CR", "SU_RD", "SU_PN", "SU_CR+SU_RD", "SU_PN+SU_RD",
    "CS_Nxt+SU_PN", "CS_Nxt+SU_CR", "CS_Nxt+CS_RS+SU_CR",
)  # fmt: skip
SIL_COMBINATIONS: tuple[str, ...] = ("SU_CR+SU_RD", "SU_PN+SU_RD")
CS_ONLY = ("CS_Nxt", "CS_RS", "CS_Nxt+CS_RS")
SU_ONLY = ("SU_CR", "SU_RD", "SU_PN", "SU_CR+SU_RD", "SU_PN+SU_RD")
COMBINED = ("CS_Nxt+SU_PN", "CS_Nxt+SU_CR", "CS_Nxt+CS_RS+SU_CR")
#: Suffix of the rows evaluated before PPO (imitation, then DAgger where the preset has it).
IL_SUFFIX = " (IL)"
SIL_SUFFIX = " + SIL"
#: Row of the privileged diagnostic (the baseline model on the pre-sensor pose camera).
POSE_CAMERA_ROW = "baseline, pose camera (privileged)"
#: Row of the privileged reference: the shortest-path follower the demonstrations come from.
EXPERT_ROW = "shortest-path expert (privileged)"
PRIVILEGED_ROWS = (POSE_CAMERA_ROW, EXPERT_ROW)
TRIVIAL_ROWS = ("random", "forward-only")
#: Step cap of the expert's demonstrations when the step limit is derived from their lengths.
EXPERT_STEP_CAP = 2000
CI_METHOD = "cluster bootstrap over houses"
REPORT_METRICS = ("success", "spl", "non_stop_spl", "non_stop_success", "steps")


@dataclass(frozen=True)
class Preset:
    """One training configuration of the ablation (see the module docstring)."""

    name: str
    description: str
    turn_angle_deg: float
    target_types: str  # "mp3d27" (the 27 MP3D region labels) or "default12"
    depth_bins: int  # free-space strips appended to each view's RGB features (0: RGB only)
    pretrain_room_weight: float  # encoder pre-training loss weights
    pretrain_object_weight: float
    pretrain_depth_weight: float
    demo_noise: float  # DART noise of the expert demonstrations (0: pure teacher forcing on expert states)
    dagger: bool  # DAgger rounds after IL (the size says how many)
    sil_label_steps: int | None  # SIL pseudo-labels only the first steps of each rollout (None: all)
    ppo_success_bonus: float = 10.0
    ppo_gamma: float = 0.99

    def targets(self) -> tuple[str, ...]:
        from lingonav.tasks.roomnav import DEFAULT_TARGET_TYPES, MP3D_TARGET_TYPES

        return MP3D_TARGET_TYPES if self.target_types == "mp3d27" else DEFAULT_TARGET_TYPES


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        "paper",
        "the source paper's configuration: RGB only, 10-degree turns, forward 0.25 m, 27 MP3D target types, "
        "encoder pre-trained without room or object labels (RGB -> free-space profile), pure teacher-forced IL, "
        "PPO on progress + 10 x success (gamma 0.99), SIL from SU_RD labels on the first 20 steps",
        turn_angle_deg=10.0, target_types="mp3d27", depth_bins=0, pretrain_room_weight=0.0,
        pretrain_object_weight=0.0, pretrain_depth_weight=1.0, demo_noise=0.0, dagger=False, sil_label_steps=20,
    ),
    "strong": Preset(
        "strong",
        "this project's stronger settings: RGB + an 8-strip depth free-space profile per view, encoder pre-trained on "
        "room, object and depth targets, 30-degree turns, 12 target types, DART noise 0.1 and DAgger after IL, "
        "PPO as the paper, SIL on whole rollouts",
        turn_angle_deg=30.0, target_types="default12", depth_bins=8, pretrain_room_weight=1.0,
        pretrain_object_weight=1.0, pretrain_depth_weight=1.0, demo_noise=0.1, dagger=True, sil_label_steps=None,
    ),
}  # fmt: skip


@dataclass
class BenchSize:
    """How big a run is (``roomnav.json`` records it under ``config``).

    The PPO and SIL fields carry the trainers' config names (``ppo_total_steps`` is
    :class:`~lingonav.training.roomnav_trainer.PPOConfig`'s ``total_steps``; before the configs
    shared one naming scheme a size had ``ppo_updates``, ``ppo_envs``, ``ppo_steps`` and
    ``sil_steps``: ``ppo_total_steps = ppo_updates * ppo_envs * ppo_steps``).
    """

    train_houses: int
    """Procedural houses for IL, PPO and the encoder's pre-training."""
    unseen_houses: int
    """Held-out houses: the evaluation episodes (and the clusters of the bootstrap) and SIL's rollouts."""
    train_episodes_per_house: int
    """RoomNav episodes sampled per training house."""
    eval_episodes_per_house: int
    """Evaluation (and SIL) episodes sampled per unseen house."""
    rooms: tuple[int, int]
    """Range of rooms per house."""
    max_steps: int | None
    """Episode step limit; ``None``: derived per preset from the expert's episode lengths on the
    training episodes (:func:`step_limit`, with ``step_limit_factor`` and ``step_limit_quantile``)."""
    pretrain_views: int
    """Views per training house for the encoder's pre-training."""
    pretrain_epochs: int
    """Epochs of the encoder's pre-training."""
    il_epochs: int
    """IL epochs on the expert demonstrations."""
    ppo_total_steps: int
    """PPO fine-tuning's environment steps (a multiple of ``ppo_num_envs * ppo_rollout_steps``)."""
    ppo_num_envs: int
    """PPO's parallel episodes."""
    ppo_rollout_steps: int
    """PPO's steps per environment between updates."""
    sil_rounds: int
    """SIL rounds (roll out on unseen houses, pseudo-label, update)."""
    seeds: int
    """Training seeds per module combination."""
    hidden: int = 64
    """The navigator's hidden size (and visual projection)."""
    il_batch: int = 8
    """Episodes per IL batch (small: more gradient steps per epoch)."""
    dagger_iterations: int = 2
    """DAgger rounds after IL in presets that have DAgger."""
    dagger_episodes: int = 80
    """Training episodes rolled out per DAgger round."""
    dagger_epochs: int = 2
    """Epochs on the aggregate per DAgger round."""
    sil_episodes: int = 32
    """Unseen-house rollouts per SIL round."""
    probe_views: int = 40
    """Views per house for the encoder's room-type probe."""
    step_limit_factor: float = 2.0
    """With ``max_steps=None``: the step limit is this multiple of the expert's episode length at
    ``step_limit_quantile`` (over the training episodes), rounded up to a multiple of 10."""
    step_limit_quantile: float = 0.95
    """The quantile of the expert's training-episode lengths that ``step_limit_factor`` multiplies."""
    eval_slots: int = 600
    """Evaluation episodes run side by side (one wave: rendering is per house and step, so a wide
    wave costs little more than a narrow one)."""


SIZES: dict[str, BenchSize] = {
    "tiny": BenchSize(3, 2, 4, 2, (5, 6), None, 40, 1, 1, 1 * 4 * 8, 4, 8, 1, 1, hidden=16, dagger_iterations=1, dagger_episodes=4,
                      dagger_epochs=1, sil_episodes=4, probe_views=8, step_limit_factor=1.0),
    # <= 15 minutes for both presets: 20 unseen houses (the clusters of the bootstrap) x 4
    # episodes in one evaluation wave; 30 training houses x 11 = 330 demonstrations and 12 IL
    # epochs (~250 updates: with the former 6 epochs on 96 demonstrations, 36 updates, every model
    # stayed a majority-class predictor that never called STOP); the encoder sees 30 houses (8
    # houses x 100 views left its room-type probe at chance); PPO only checks the pipeline here.
    "small": BenchSize(30, 20, 11, 4, (5, 7), None, 150, 5, 12, 2 * 64 * 32, 64, 32, 2, 1, hidden=64, il_batch=16, dagger_iterations=1,
                       dagger_episodes=40, dagger_epochs=1, sil_episodes=16, probe_views=20),
    # 20 unseen houses x 30 episodes: the power the findings need (issue 19); 900 demonstrations,
    # 15 IL epochs (~850 updates); PPO 49 updates of 64 x 64 steps (200,704 environment steps) per
    # model; 2 seeds (repeated measures). Estimated from reduced runs (issue 19): ~43 CPU-minutes
    # per preset and seed (PPO ~55 %, evaluation 15-25 %, IL 20-25 %), so ~1.5 h on 2 free cores
    # with --jobs 2 (~2.9 h on one).
    "default": BenchSize(30, 20, 30, 30, (6, 10), None, 250, 6, 15, 49 * 64 * 64, 64, 64, 3, 2, hidden=64, il_batch=16, dagger_episodes=60),
    "large": BenchSize(40, 30, 50, 40, (6, 12), None, 400, 10, 20, 120 * 64 * 64, 64, 64, 10, 3, hidden=128),
}  # fmt: skip


def step_limit(expert_steps: Sequence[int], factor: float = 2.0, quantile: float = 0.95) -> int:
    """The episode step limit from the expert's episode lengths: ``ceil(factor * q / 10) * 10``
    with ``q`` the ``quantile`` of ``expert_steps`` (at least 10).

    The source paper's step limits leave the agent several times the shortest route; a limit
    tied to the expert's lengths keeps that slack whatever the turn angle and house size (with
    10-degree turns the expert needs ~9 steps per metre, with 30-degree turns ~6).
    """
    if len(expert_steps) == 0:
        raise OptionError("max_steps", "no expert episodes to derive the step limit from")
    q = float(np.quantile(np.asarray(expert_steps, dtype=float), quantile))
    return max(10, math.ceil(factor * q / 10.0) * 10)


def _length_stats(steps: Sequence[int]) -> dict[str, float]:
    """Mean and quantiles (50, 75, 90, 95, 99, max) of episode lengths."""
    v = np.asarray(steps, dtype=float)
    qs = {f"p{q}": float(np.quantile(v, q / 100)) for q in (50, 75, 90, 95, 99)}
    return {"episodes": len(v), "mean": float(v.mean()), **qs, "max": float(v.max())}


def configure(parser: argparse.ArgumentParser) -> None:
    """Options of ``lingonav bench roomnav``."""
    parser.add_argument("--size", choices=sorted(SIZES), default="default", help="run size (default: %(default)s)")
    parser.add_argument("--preset", choices=(*PRESETS, "both"), default="both",
                        help="training configuration: the source paper's, this project's stronger one, or both (default: %(default)s)")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=None, help="seeds per model (default: the size's)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of houses, episodes and training")
    parser.add_argument("--out", default="benchmarks/results", help="output directory (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="presets trained side by side in separate processes, one core each (default: %(default)s; 1: one after the other)")  # fmt: skip
    parser.add_argument("--only", default=None, help="comma-separated module combinations to run (default: all)")
    parser.add_argument("--reuse-checkpoints", default=None, metavar="DIR",
                        help="load trained stages from an earlier run's checkpoints (its --out, or OUT/checkpoints) instead of "
                             "training them; refused when their settings differ (default: train everything)")  # fmt: skip
    parser.add_argument("--tensorboard", default=None, metavar="DIR",
                        help="also log every training's numbers to TensorBoard under DIR (the tensorboard extra)")
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    _passive_openmp()  # before torch is imported
    from lingonav.ui import console

    con = console()
    size = SIZES[args.size]
    if args.seeds is not None:
        if args.seeds < 1:
            raise OptionError("--seeds", f"must be at least 1, got {args.seeds}")
        size = replace(size, seeds=args.seeds)
    only = None if args.only is None else tuple(s.strip() for s in args.only.split(",") if s.strip())
    presets = tuple(PRESETS) if args.preset == "both" else (args.preset,)
    if args.jobs < 1:
        raise OptionError("--jobs", f"must be at least 1, got {args.jobs}")
    report = run_bench(size, Path(args.out), presets=presets, seed=args.seed, threads=args.threads, only=only, log=con.print, size_name=args.size,
                       reuse_checkpoints=args.reuse_checkpoints, tensorboard=args.tensorboard, jobs=args.jobs)  # fmt: skip
    con.print(f"wrote {report['outputs']} in {report['wall_seconds']:.0f} s")
    return 0


def _passive_openmp() -> bool:
    """Make idle OpenMP threads sleep instead of spinning (``OMP_WAIT_POLICY=PASSIVE``), unless set.

    numba's parallel kernels share torch's OpenMP runtime; with the default policy their idle
    workers spin after every render and starve torch's encoder calls on a 2-core machine (the
    encoder then runs 10-50x slower). The runtime reads the variable when it loads, so this only
    takes effect before torch is imported; returns whether the policy is in force.
    """
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    return os.environ.get("OMP_WAIT_POLICY", "").upper() == "PASSIVE"


# --------------------------------------------------------------------------------------------
# The appearance probe
# --------------------------------------------------------------------------------------------
def appearance_statistics(scene: Any) -> tuple[np.ndarray, np.ndarray]:
    """Colour statistics of every room as the renderer paints it, and its room type.

    Per room (in ``scene.rooms`` order): mean and standard deviation per RGB channel of its wall
    texture and of its floor texture, and its ceiling colour -- 15 numbers that say everything
    about a room's colours and nothing about its objects or shape. Returns ``(X (R, 15), types
    (R,))`` with room-type indices of :data:`lingonav.world.vocab.ROOM_TYPES`.
    """
    from lingonav.sim.render import scene_tables

    t = scene_tables(scene)
    rows = []
    for i in range(len(scene.rooms)):
        w = t.wall_tex[i].reshape(-1, 3).astype(np.float64)
        f = t.floor_tex[i].reshape(-1, 3).astype(np.float64)
        rows.append(np.concatenate([w.mean(0), w.std(0), f.mean(0), f.std(0), np.asarray(t.ceil[i], dtype=np.float64)]))
    return np.asarray(rows).reshape(len(scene.rooms), 15), np.asarray(t.style_type[: len(scene.rooms)], dtype=np.int64)


def fit_softmax(x: np.ndarray, y: np.ndarray, classes: int, l2: float = 1.0) -> np.ndarray:
    """Multinomial logistic regression: weights ``(D + 1, classes)`` (last row: biases) minimising
    ``mean_i -log softmax(x_i W + b)[y_i] + l2 * |W|^2 / (2 n)`` (L-BFGS from zeros; deterministic)."""
    from scipy.optimize import minimize

    x = np.asarray(x, dtype=np.float64)
    n, d = x.shape
    onehot = np.eye(classes)[np.asarray(y, dtype=np.int64)]

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        wm = w.reshape(d + 1, classes)
        z = x @ wm[:-1] + wm[-1]
        z -= z.max(axis=1, keepdims=True)
        lse = np.log(np.exp(z).sum(axis=1, keepdims=True))
        p = np.exp(z - lse)
        value = -(onehot * (z - lse)).sum() / n + 0.5 * l2 * float((wm[:-1] ** 2).sum()) / n
        grad = np.vstack([x.T @ (p - onehot) / n + l2 * wm[:-1] / n, (p - onehot).sum(axis=0, keepdims=True) / n])
        return float(value), grad.ravel()

    res = minimize(loss, np.zeros((d + 1) * classes), jac=True, method="L-BFGS-B", options={"maxiter": 500})
    return res.x.reshape(d + 1, classes)


def probe_accuracy(x_train: np.ndarray, y_train: np.ndarray, x_test: np.ndarray, y_test: np.ndarray, *, l2: float = 1.0) -> dict[str, Any]:
    """A standardised linear softmax probe fitted on ``(x_train, y_train)`` and scored on the test set.

    ``accuracy`` = fraction of test items whose predicted class is right, with its 95% Wilson
    interval; ``chance`` = the accuracy of always answering the training set's most frequent
    class (the best answer that ignores ``x``). ``classes`` counts the distinct test labels.
    """
    from lingonav.evaluation.metrics import wilson_interval

    x_train, x_test = np.asarray(x_train, dtype=np.float64), np.asarray(x_test, dtype=np.float64)
    y_train, y_test = np.asarray(y_train, dtype=np.int64), np.asarray(y_test, dtype=np.int64)
    mu, sd = x_train.mean(axis=0), x_train.std(axis=0) + 1e-9
    k = int(max(y_train.max(), y_test.max())) + 1
    w = fit_softmax((x_train - mu) / sd, y_train, k, l2=l2)
    pred = (((x_test - mu) / sd) @ w[:-1] + w[-1]).argmax(axis=1)
    majority = int(np.bincount(y_train, minlength=k).argmax())
    correct = int((pred == y_test).sum())
    lo, hi = wilson_interval(correct, len(y_test))
    return {
        "accuracy": correct / len(y_test), "accuracy_lo": lo, "accuracy_hi": hi,
        "chance": float((y_test == majority).mean()), "chance_rule": "always the training set's most frequent class",
        "train_items": int(len(y_train)), "test_items": int(len(y_test)), "classes": int(len(np.unique(y_test))),
    }  # fmt: skip


def appearance_probe(train_scenes: Sequence[Any], test_scenes: Sequence[Any]) -> dict[str, Any]:
    """Room type from wall / floor / ceiling colour statistics alone (:func:`appearance_statistics`):
    fitted on the rooms of ``train_scenes``, scored on those of ``test_scenes`` (other houses);
    see :func:`probe_accuracy` for the fields. Near ``chance``: colours do not give the type away."""
    xs, ys = zip(*[appearance_statistics(s) for s in train_scenes])
    xt, yt = zip(*[appearance_statistics(s) for s in test_scenes])
    out = probe_accuracy(np.concatenate(xs), np.concatenate(ys), np.concatenate(xt), np.concatenate(yt))
    return out | {"features": "mean and std per RGB channel of each room's wall and floor texture, and its ceiling colour (15)",
                  "classifier": "multinomial logistic regression (standardised, L2 = 1), rooms of the training houses -> rooms of the unseen houses"}  # fmt: skip


def encoder_room_probe(encoder: Any, enc_cfg: Any, train_scenes: Sequence[Any], test_scenes: Sequence[Any], views: int, seed: int) -> dict[str, Any]:
    """What the frozen encoder's features know about room type: a linear probe from the features of
    views of the training houses to the room type each view faces, scored on views of the
    unseen houses (views facing no room are left out)."""
    from lingonav.agents.visual_encoder import NO_ROOM, render_training_views

    def feats(scenes: Sequence[Any], s: int) -> tuple[np.ndarray, np.ndarray]:
        v = render_training_views(scenes, views, enc_cfg, seed=s)
        keep = v.room != NO_ROOM
        return encoder.encode(v.rgb[keep]), v.room[keep]

    xtr, ytr = feats(train_scenes, seed + 17)
    xte, yte = feats(test_scenes, seed + 23)
    return probe_accuracy(xtr, ytr, xte, yte) | {"views_per_house": views}


# --------------------------------------------------------------------------------------------
# The privileged diagnostic agent
# --------------------------------------------------------------------------------------------
class PoseCameraAgent:
    """Diagnostic only, privileged: a trained RoomNav navigator that renders its own views from
    the batch's poses, snapped to the grid cell centre and a 10-degree heading bin -- what the
    RoomNav agent did before its panorama became a task sensor. Paired with the same model on
    the sensor it measures what the privileged camera was worth."""

    privileged = ("pose", "scene_render")

    def __init__(self, model: Any, featurizer: Any, *, heading_bins: int = 36, name: str = "roomnav-pose-camera") -> None:
        from lingonav.training.roomnav_trainer import RoomNavAgent

        self._inner = RoomNavAgent(model, featurizer)
        self.featurizer = featurizer
        self.heading_bins = int(heading_bins)
        self.name = name

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        self._inner.reset(mask, episode_ids)

    def act(self, observations: Mapping[str, np.ndarray], batch: Any) -> np.ndarray:
        pos, hd, _ = batch.poses()
        step = 2.0 * math.pi / self.heading_bins
        hq = np.round(hd / step) * step
        obs = dict(observations)
        frames: dict[str, np.ndarray] = {k: np.zeros_like(v) for k, v in observations.items() if k.startswith("panorama_")}
        for sid, idx in batch._groups().items():
            scene = batch.scenes[sid]
            r, c = scene.world_to_cell(pos[idx, 0], pos[idx, 1])
            centre = np.stack(scene.cell_to_world(r, c), axis=1)
            for k, v in self.featurizer.render_sensor(scene, centre, hq[idx]).items():
                frames[k][idx] = v
        obs.update(frames)
        return self._inner.act(obs)


# --------------------------------------------------------------------------------------------
# The bench
# --------------------------------------------------------------------------------------------
def run_bench(
    size: BenchSize,
    out: Path,
    *,
    presets: Sequence[str] = tuple(PRESETS),
    seed: int = 0,
    threads: int = 1,
    only: Sequence[str] | None = None,
    log: Callable[[str], None] = print,
    size_name: str = "custom",
    reuse_checkpoints: str | os.PathLike[str] | None = None,
    tensorboard: str | os.PathLike[str] | None = None,
    jobs: int = 1,
) -> dict[str, Any]:
    """Run the ablation for each of ``presets`` and write the tables, JSON and figures under
    ``out``; returns the JSON report. ``reuse_checkpoints`` and ``tensorboard``: see the module
    docstring (checkpoints). With ``jobs > 1`` the presets run side by side in that many spawned
    processes (each regenerates the same houses from ``seed``; their progress lines go to
    stdout, not ``log``); the results are those of a sequential run."""
    passive = _passive_openmp()
    import torch

    from lingonav.agents.roomnav_models import modules_label, parse_modules

    unknown = [p for p in presets if p not in PRESETS]
    if unknown or not presets:
        raise OptionError("--preset", f"unknown presets {unknown}; choose from {', '.join(PRESETS)}")
    t_start = time.perf_counter()
    torch.set_num_threads(threads)
    combos = list(COMBINATIONS) if only is None else [c for c in COMBINATIONS if c in only or modules_label(parse_modules(c)) in only]
    sil_combos = [c for c in SIL_COMBINATIONS if c in combos]
    out.mkdir(parents=True, exist_ok=True)
    from lingonav.agents.checkpoint import checkpoint_folder

    reuse_dir = None if reuse_checkpoints is None else checkpoint_folder(reuse_checkpoints, "roomnav")
    tb_dir = None if tensorboard is None else Path(tensorboard)
    if tb_dir is not None:
        from lingonav.training.tensorboard import TensorBoardLog  # noqa: F401  (fails now, not after an hour, without the extra)

    t0 = time.perf_counter()
    train_houses, unseen_houses = _houses(size, seed)
    probe = appearance_probe(train_houses, unseen_houses)
    log(f"appearance probe: accuracy {probe['accuracy']:.3f} [{probe['accuracy_lo']:.3f}, {probe['accuracy_hi']:.3f}] vs chance {probe['chance']:.3f} ({probe['test_items']} rooms)")
    houses_seconds = time.perf_counter() - t0

    per_preset: dict[str, dict[str, Any]] = {}
    jobs = max(1, min(int(jobs), len(presets)))
    args = [(name, size, seed, threads, tuple(combos), tuple(sil_combos), out, reuse_dir, tb_dir) for name in presets]
    if jobs > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        log(f"presets {', '.join(presets)} in {jobs} processes side by side")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            for name, r in zip(presets, pool.map(_preset_job, args)):
                per_preset[name] = r
    else:
        for a in args:
            per_preset[a[0]] = _preset_job(a, log=log, houses=(train_houses, unseen_houses))
    comparison = _preset_comparison(per_preset, seed)

    outputs = {"markdown": str(out / "roomnav.md"), "json": str(out / "roomnav.json")}
    curves = {f"{p}: {c}": runs for p, r in per_preset.items() for c, runs in r["ppo_curves"].items()}
    if curves:
        outputs["ppo_figure"] = str(_plot_ppo(curves, out / "roomnav_ppo.png"))
    emb_source = next(((p, r) for p, r in per_preset.items() if r["embedding_tables"]), None)
    if emb_source is not None:
        p, r = emb_source
        combo = "SU_PN+SU_RD" if "SU_PN+SU_RD" in r["embedding_tables"] else next(iter(r["embedding_tables"]))
        from lingonav.evaluation.embeddings import plot_embeddings

        outputs["embedding_figure"] = str(plot_embeddings(
            unseen_houses[0], r["embedding_tables"][combo], out / "roomnav_embeddings.png",
            title=f"{p} preset, {combo} (seed 0): room-type embeddings on unseen house {unseen_houses[0].id}",
        ))  # fmt: skip
    checkpoints = {}
    for n, r in per_preset.items():
        r.pop("embedding_tables")
        r.pop("results")
        checkpoints[n] = r.pop("checkpoints")
    wall = time.perf_counter() - t_start
    report = {
        "bench": "roomnav",
        "size": size_name,
        "config": asdict(size) | {"seed": seed, "threads": threads, "jobs": jobs, "omp_wait_policy_passive": passive},
        "presets": {n: asdict(PRESETS[n]) | {"target_type_count": len(PRESETS[n].targets())} for n in presets},
        "test_houses": len(unseen_houses),
        "train_houses": len(train_houses),
        "ci_method": CI_METHOD,
        "ci_details": "95% percentile cluster bootstrap (1000 resamples of the unseen houses, lingonav.evaluation.metrics."
                      "cluster_bootstrap_diff); per episode the metric is first averaged over seeds (repeated measures "
                      "of one episode, not extra samples); a finding holds when its interval is above 0, is reversed "
                      "when it is below 0, and is undecided otherwise",
        "appearance_probe": probe,
        "results": {n: r for n, r in per_preset.items()},
        "findings": {n: r["findings"] for n, r in per_preset.items()},
        "preset_comparison": comparison,
        "load_average_1_5_15min_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "timings_seconds": {"houses_and_probe": houses_seconds} | {f"{n}_{k}": v for n, r in per_preset.items() for k, v in r["timings_seconds"].items()} | {"wall": wall},
        "outputs": outputs,
        "checkpoints": checkpoints,
        "wall_seconds": wall,
    }  # fmt: skip
    Path(outputs["json"]).write_text(json.dumps(report, indent=1, default=float) + "\n")
    Path(outputs["markdown"]).write_text(_markdown(report))
    return report


def _houses(size: BenchSize, seed: int) -> tuple[list[Any], list[Any]]:
    """The training and unseen houses of a run (deterministic in ``seed``)."""
    from lingonav.world.house import generate_house

    train = [generate_house(seed * 1_000_003 + k, rooms=size.rooms) for k in range(size.train_houses)]
    unseen = [generate_house(seed * 1_000_003 + 10_000 + k, rooms=size.rooms) for k in range(size.unseen_houses)]
    return train, unseen


def _preset_job(
    args: tuple[Any, ...], log: Callable[[str], None] | None = None, houses: tuple[list[Any], list[Any]] | None = None
) -> dict[str, Any]:
    """One preset of :func:`run_bench` (in this process, or in a spawned one with ``jobs > 1``)."""
    name, size, seed, threads, combos, sil_combos, out, reuse_dir, tb_dir = args
    _passive_openmp()
    import torch

    torch.set_num_threads(threads)
    if log is None:
        def log(msg: str) -> None:
            print(msg, flush=True)
    train_houses, unseen_houses = houses if houses is not None else _houses(size, seed)
    store = _Checkpoints(out / "checkpoints" / "roomnav" / name, None if reuse_dir is None else reuse_dir / name, log)
    return _run_preset(PRESETS[name], size, train_houses, unseen_houses, combos, sil_combos, seed=seed, threads=threads, log=log,
                       checkpoints=store, tensorboard=None if tb_dir is None else tb_dir / name)  # fmt: skip


def _run_preset(
    preset: Preset,
    size: BenchSize,
    train_houses: Sequence[Any],
    unseen_houses: Sequence[Any],
    combos: Sequence[str],
    sil_combos: Sequence[str],
    *,
    seed: int,
    threads: int,
    log: Callable[[str], None],
    checkpoints: _Checkpoints | None = None,
    tensorboard: Path | None = None,
) -> dict[str, Any]:
    """Everything of one preset: data, encoder, demonstrations, baselines, models, summaries, findings.

    Each trained stage is saved to (and, when there with the same settings, loaded from)
    ``checkpoints``; ``tensorboard``: the folder of this preset's TensorBoard logs."""
    from lingonav.agents.baselines import ExpertAgent, ForwardOnlyAgent, RandomAgent
    from lingonav.agents.roomnav_models import RoomNavModelConfig, parse_modules
    from lingonav.agents.visual_encoder import PanoramaFeaturizer, PretrainConfig, VisualEncoderConfig, pretrain_visual_encoder
    from lingonav.datasets.generate import derived_seed
    from lingonav.evaluation.embeddings import embedding_report
    from lingonav.tasks.loop import run_episodes
    from lingonav.tasks.roomnav import RoomNavBatch, RoomNavConfig, assign_difficulty, sample_roomnav_episodes
    from lingonav.training import roomnav_trainer as RT

    store = checkpoints or _Checkpoints(None, None, log)
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}  # CPU seconds of this process (all threads) per stage: what a busy machine does not inflate
    t0 = time.perf_counter()
    c0 = time.process_time()
    # The episodes do not depend on the step limit; the demonstrations run to EXPERT_STEP_CAP when
    # the limit is to be derived from their lengths (below), else to the size's limit.
    task = RoomNavConfig(max_steps=size.max_steps or EXPERT_STEP_CAP, turn_angle_deg=preset.turn_angle_deg, target_types=preset.targets())
    scenes = {s.id: s for s in [*train_houses, *unseen_houses]}
    train_eps = [e for s in train_houses for e in sample_roomnav_episodes(s, size.train_episodes_per_house, seed=derived_seed(seed, "train", s.id), config=task)]
    eval_eps = [e for s in unseen_houses for e in sample_roomnav_episodes(s, size.eval_episodes_per_house, seed=derived_seed(seed, "val_unseen", s.id), config=task, split="val_unseen")]
    sil_eps = [e for s in unseen_houses for e in sample_roomnav_episodes(s, size.eval_episodes_per_house, seed=derived_seed(seed, "sil", s.id), config=task, split="val_unseen")]
    bounds = assign_difficulty(eval_eps)
    eval_slots = min(size.eval_slots, len(eval_eps))  # rendering is per house and step: wide waves are cheap
    timings["data"] = time.perf_counter() - t0
    cpu["data"] = time.process_time() - c0
    log(f"{preset.name}: houses: {len(train_houses)} train, {len(unseen_houses)} val_unseen; episodes: {len(train_eps)} train, {len(eval_eps)} eval")

    t0 = time.perf_counter()
    c0 = time.process_time()
    enc_cfg = VisualEncoderConfig()
    pre_cfg = PretrainConfig(
        encoder=enc_cfg, views_per_scene=size.pretrain_views, epochs=size.pretrain_epochs, seed=seed, threads=threads,
        room_weight=preset.pretrain_room_weight, object_weight=preset.pretrain_object_weight, depth_weight=preset.pretrain_depth_weight,
    )  # fmt: skip
    enc_settings = {"houses": {"train_houses": size.train_houses, "rooms": list(size.rooms), "seed": seed},
                    "pretrain": _without_threads(pre_cfg)}  # fmt: skip
    reused = store.reuse("encoder.pt", enc_settings, read=_read_encoder)
    if reused is not None:
        pre = _encoder_result(reused)
    else:
        pre = pretrain_visual_encoder(train_houses, pre_cfg)
        store.save("encoder.pt", _encoder_file(pre, enc_settings))
        if tensorboard is not None:
            _tensorboard_rows(tensorboard / "encoder", "encoder", "epoch", pre.log)
    featurizer = PanoramaFeaturizer(pre.encoder, enc_cfg, depth_bins=preset.depth_bins)
    enc_probe = encoder_room_probe(pre.encoder, enc_cfg, train_houses, unseen_houses, size.probe_views, seed)
    timings["encoder"] = time.perf_counter() - t0
    cpu["encoder"] = time.process_time() - c0
    log(f"{preset.name}: encoder: {pre.views} views; room-type probe on unseen views {enc_probe['accuracy']:.3f} vs chance {enc_probe['chance']:.3f} ({timings['encoder']:.0f} s)")

    t0 = time.perf_counter()
    c0 = time.process_time()
    demo_records = RT.rollout(train_eps, scenes, featurizer, RT.ExpertController(noise=preset.demo_noise, seed=seed), task_config=task, num_slots=40)
    expert_steps = [len(r) for r in demo_records if r.result["metrics"]["success"] > 0]
    limit = size.max_steps if size.max_steps is not None else step_limit(expert_steps, size.step_limit_factor, size.step_limit_quantile)
    task = replace(task, max_steps=limit)
    samples = RT.make_samples([r for r in demo_records if len(r) <= limit], scenes, seed=seed)
    data_settings = {k: v for k, v in asdict(size).items() if k in _DATA_FIELDS} | {"seed": seed, "task": asdict(task)}
    stop_share = float(np.mean(np.concatenate([s.labels.actions for s in samples]) == 0)) if samples else math.nan
    timings["demos"] = time.perf_counter() - t0
    cpu["demos"] = time.process_time() - c0
    log(f"{preset.name}: demos: {len(samples)} of {len(demo_records)} expert episodes, {sum(len(s.labels.actions) for s in samples)} steps "
        f"(STOP {stop_share:.3f} of the labels); step limit {limit} ({timings['demos']:.0f} s)")  # fmt: skip

    t0 = time.perf_counter()
    c0 = time.process_time()
    results: dict[str, list[list[dict[str, Any]]]] = {}
    for name, agent_cls in (("random", RandomAgent), ("forward-only", ForwardOnlyAgent)):
        runs = []
        for k in range(size.seeds):
            batch = RoomNavBatch(scenes, eval_slots, config=task)
            got = {ep.episode_id: r for _, ep, r in run_episodes(batch, agent_cls(seed=seed + k), eval_eps)}
            runs.append([got[e.episode_id] for e in eval_eps])
        results[name] = runs
    # The privileged reference: the shortest-path follower on the evaluation episodes, within the limit.
    got = {ep.episode_id: r for _, ep, r in run_episodes(RoomNavBatch(scenes, eval_slots, config=task), ExpertAgent(), eval_eps)}
    results[EXPERT_ROW] = [[got[e.episode_id] for e in eval_eps]]
    limit_record = {
        "max_steps": limit,
        "rule": "given by the size" if size.max_steps is not None else
                f"{size.step_limit_factor:g} x the expert's {100 * size.step_limit_quantile:g}th-percentile episode length on the "
                "training episodes, rounded up to a multiple of 10",
        "expert_steps_train": _length_stats(expert_steps) if expert_steps else None,
        "expert_success_train_within_limit": float(np.mean([r.result["metrics"]["success"] > 0 and len(r) <= limit for r in demo_records])),
        "expert_steps_eval": _length_stats([r["metrics"]["steps"] for r in results[EXPERT_ROW][0]]),
        "expert_success_eval": float(np.mean(_per_episode(results[EXPERT_ROW][0], "success"))),
        "stop_label_share": stop_share,
    }  # fmt: skip
    timings["baselines"] = time.perf_counter() - t0
    cpu["baselines"] = time.process_time() - c0

    ppo_curves: dict[str, list[list[dict[str, float]]]] = {}
    il_logs: dict[str, list[list[dict[str, float]]]] = {}
    sil_logs: dict[str, list[list[dict[str, float]]]] = {}
    dagger_logs: dict[str, list[list[dict[str, float]]]] = {}
    embedding_tables: dict[str, dict[str, np.ndarray]] = {}
    embedding_by_house: dict[str, list[dict[str, Any]]] = {}
    model_seconds: dict[str, dict[str, float]] = {}
    model_cpu_seconds: dict[str, dict[str, float]] = {}
    for combo in combos:
        mods = parse_modules(combo)
        for k in range(size.seeds):
            stage: dict[str, float] = {}
            stage_cpu: dict[str, float] = {}
            t0 = time.perf_counter()
            c0 = time.process_time()
            s = seed * 100 + k
            mcfg = RoomNavModelConfig(modules=mods, feature_dim=featurizer.dim, hidden=size.hidden, visual_dim=size.hidden)
            il_cfg = RT.ILConfig(model=mcfg, epochs=size.il_epochs, batch_size=size.il_batch, seed=s, threads=threads)
            dagger = preset.dagger and size.dagger_iterations > 0
            dcfg = RT.DAggerConfig(iterations=size.dagger_iterations, episodes_per_iteration=size.dagger_episodes,
                                   epochs_per_iteration=size.dagger_epochs, seed=s) if dagger else None  # fmt: skip
            prefix = f"{combo}_seed{k}"
            tb = None if tensorboard is None else tensorboard / prefix
            settings: dict[str, Any] = {
                "combination": combo, "seed_index": k, "preset": asdict(preset), "data": data_settings, "encoder": enc_settings,
                "il": _without_threads(il_cfg), "dagger": None if dcfg is None else asdict(dcfg),
            }  # fmt: skip
            reused = store.reuse(f"{prefix}_il.pt", settings)
            if reused is not None:
                model = RT.roomnav_from_checkpoint(reused)[0]
                il_rows, dagger_rows = reused["meta"]["il_log"], reused["meta"]["dagger_log"]
            else:
                with _tensorboard(tb, "il", "epoch") as tlog:
                    model, ilog = RT.train_il(samples, il_cfg, log=tlog)
                il_rows, dagger_rows = [asdict(x) for x in ilog], None
                if dcfg is not None:
                    with _tensorboard(tb, "dagger", "iteration") as tlog:
                        model, dlog = RT.train_dagger(model, featurizer, samples, train_eps, scenes, dcfg, il=il_cfg, task_config=task, progress=tlog)
                    dagger_rows = [asdict(x) for x in dlog]
                store.save(f"{prefix}_il.pt", RT.roomnav_checkpoint(model, featurizer, task_config=task, name=f"{combo}{IL_SUFFIX}",
                           meta={"settings": settings, "il_log": il_rows, "dagger_log": dagger_rows}))  # fmt: skip
            il_logs.setdefault(combo, []).append(il_rows)
            if dagger_rows is not None:
                dagger_logs.setdefault(combo, []).append(dagger_rows)
            stage["il"] = time.perf_counter() - t0
            stage_cpu["il"] = time.process_time() - c0
            t1 = time.perf_counter()
            c1 = time.process_time()
            results.setdefault(f"{combo}{IL_SUFFIX}", []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task, num_slots=eval_slots))
            stage["eval"] = time.perf_counter() - t1
            stage_cpu["eval"] = time.process_time() - c1
            t1 = time.perf_counter()
            c1 = time.process_time()
            pcfg = RT.PPOConfig(total_steps=size.ppo_total_steps, num_envs=size.ppo_num_envs, rollout_steps=size.ppo_rollout_steps, seed=s, threads=threads,
                                success_bonus=preset.ppo_success_bonus, gamma=preset.ppo_gamma)  # fmt: skip
            settings = {**settings, "ppo": _without_threads(pcfg)}
            reused = store.reuse(f"{prefix}_ppo.pt", settings)
            if reused is not None:
                model = RT.roomnav_from_checkpoint(reused)[0]
                ppo_rows = reused["meta"]["ppo_log"]
            else:
                with _tensorboard(tb, "ppo", None) as tlog:
                    ppo_rows = [asdict(x) for x in RT.train_ppo(model, featurizer, train_eps, scenes, pcfg, task_config=task, progress=tlog)]
                store.save(f"{prefix}_ppo.pt", RT.roomnav_checkpoint(model, featurizer, task_config=task, name=combo,
                                                                     meta={"settings": settings, "ppo_log": ppo_rows}))  # fmt: skip
            ppo_curves.setdefault(combo, []).append(ppo_rows)
            stage["ppo"] = time.perf_counter() - t1
            stage_cpu["ppo"] = time.process_time() - c1
            t1 = time.perf_counter()
            c1 = time.process_time()
            results.setdefault(combo, []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task, num_slots=eval_slots))
            if combo == "baseline" and k == 0:
                batch = RoomNavBatch(scenes, eval_slots, config=RT.sensor_task_config(task, featurizer))
                got = {ep.episode_id: r for _, ep, r in run_episodes(batch, PoseCameraAgent(model, featurizer), eval_eps)}
                results[POSE_CAMERA_ROW] = [[got[e.episode_id] for e in eval_eps]]
            stage["eval"] += time.perf_counter() - t1
            stage_cpu["eval"] += time.process_time() - c1
            if combo in sil_combos:
                t1 = time.perf_counter()
                c1 = time.process_time()
                before = model.room_embedding.weight.detach().numpy().copy()
                scfg = RT.SILConfig(rounds=size.sil_rounds, episodes_per_round=size.sil_episodes, seed=s, threads=threads, label_steps=preset.sil_label_steps)
                settings = {**settings, "sil": _without_threads(scfg)}
                reused = store.reuse(f"{prefix}_sil.pt", settings)
                if reused is not None:
                    model = RT.roomnav_from_checkpoint(reused)[0]
                    sil_rows = reused["meta"]["sil_log"]
                else:
                    with _tensorboard(tb, "sil", "round") as tlog:
                        slog = RT.train_sil(model, featurizer, sil_eps, scenes, scfg, anchor_samples=samples, task_config=task, log=tlog)
                    sil_rows = [asdict(x) for x in slog]
                    store.save(f"{prefix}_sil.pt", RT.roomnav_checkpoint(model, featurizer, task_config=task, name=f"{combo}{SIL_SUFFIX}",
                                                                         meta={"settings": settings, "sil_log": sil_rows}))  # fmt: skip
                sil_logs.setdefault(combo, []).append(sil_rows)
                stage["sil"] = time.perf_counter() - t1
                stage_cpu["sil"] = time.process_time() - c1
                t1 = time.perf_counter()
                c1 = time.process_time()
                results.setdefault(f"{combo}{SIL_SUFFIX}", []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task, num_slots=eval_slots))
                stage["eval"] += time.perf_counter() - t1
                stage_cpu["eval"] += time.process_time() - c1
                after = model.room_embedding.weight.detach().numpy().copy()
                if k == 0:
                    embedding_tables[combo] = {"before SIL": before, "after SIL": after}
                embedding_by_house.setdefault(combo, []).append(
                    {h.id: embedding_report(h, {"before": before, "after": after}) for h in unseen_houses})
            stage["total"] = time.perf_counter() - t0
            stage_cpu["total"] = time.process_time() - c0
            model_seconds[f"{combo}/seed{k}"] = stage
            model_cpu_seconds[f"{combo}/seed{k}"] = stage_cpu
            r = results[combo][-1]
            il_fit = il_rows[-1] if il_rows else {}
            log(f"{preset.name}: {combo:>18} seed {k}: SR {np.mean(_per_episode(r, 'success')):.3f}  non-stop SR "
                f"{np.mean(_per_episode(r, 'non_stop_success')):.3f}  steps {np.mean(_per_episode(r, 'steps')):.0f}; IL fit: accuracy "
                f"{il_fit.get('action_accuracy', math.nan):.3f}, STOP recall {il_fit.get('stop_recall', math.nan):.3f} "
                f"({stage['total']:.0f} s: " + ", ".join(f"{k2} {v:.0f}" for k2, v in stage.items() if k2 != "total") + ")")  # fmt: skip
    timings["models"] = float(sum(m["total"] for m in model_seconds.values()))
    cpu["models"] = float(sum(m["total"] for m in model_cpu_seconds.values()))
    for part in ("il", "ppo", "sil", "eval"):
        timings[f"models_{part}"] = float(sum(m.get(part, 0.0) for m in model_seconds.values()))
        cpu[f"models_{part}"] = float(sum(m.get(part, 0.0) for m in model_cpu_seconds.values()))
    timings["featurizer_cache_hit_rate"] = featurizer.hits / max(1, featurizer.hits + featurizer.misses)

    t0 = time.perf_counter()
    c0 = time.process_time()
    clusters = np.array([e.scene_id for e in eval_eps])
    summaries = {name: _summarize_runs(runs, clusters, seed) for name, runs in results.items()}
    findings = _findings(results, clusters, embedding_by_house, seed)
    timings["summaries"] = time.perf_counter() - t0
    cpu["summaries"] = time.process_time() - c0
    return {
        "task": {"turn_angle_deg": task.turn_angle_deg, "forward_step": task.forward_step, "max_steps": task.max_steps,
                 "target_types": list(task.target_types), "difficulty_bounds_m": list(bounds)},
        "step_limit": limit_record,
        "episodes": {"train": len(train_eps), "eval_val_unseen": len(eval_eps), "sil_val_unseen": len(sil_eps), "demos_kept": len(samples)},
        "encoder": {"views": pre.views, "log": [asdict(x) for x in pre.log], "room_probe": enc_probe,
                    "feature_dim": featurizer.dim, "depth_bins": preset.depth_bins},
        "summaries": summaries,
        "findings": findings,
        "embeddings": {"figure_house": unseen_houses[0].id,
                       "report": {c: {"by_house_seed0": runs[0]} for c, runs in embedding_by_house.items()}},
        "ppo_curves": ppo_curves,
        "il_logs": il_logs,
        "dagger_logs": dagger_logs,
        "sil_logs": sil_logs,
        "timings_seconds": timings,
        "timings_cpu_seconds": cpu,
        "model_seconds": model_seconds,
        "model_cpu_seconds": model_cpu_seconds,
        "results": results,
        "embedding_tables": embedding_tables,
        "ppo_curves_steps": _ppo_steps_run(size),
        "checkpoints": store.record(),
    }  # fmt: skip


#: The :class:`BenchSize` fields that decide a preset's houses, episodes and demonstrations
#: (the trainers' own sizes are in their configs).
_DATA_FIELDS = ("train_houses", "unseen_houses", "train_episodes_per_house", "eval_episodes_per_house", "rooms", "max_steps")


def _without_threads(config: Any) -> dict[str, Any]:
    """A trainer config as a dict without ``threads`` (it changes no setting of what is trained)."""
    return {k: v for k, v in asdict(config).items() if k != "threads"}


class _Checkpoints:
    """Where one preset's trained stages are saved (``folder``) and looked for (``reuse``; see
    :func:`lingonav.agents.checkpoint.reuse_checkpoint`), and which were trained or reused."""

    def __init__(self, folder: Path | None, reuse: Path | None, log: Callable[[str], None]) -> None:
        self.folder, self.reuse_from, self.log = folder, reuse, log
        self.trained: list[str] = []
        self.reused: list[str] = []

    def reuse(self, name: str, settings: Mapping[str, Any], read: Callable[[Path], dict[str, Any]] | None = None) -> dict[str, Any] | None:
        """The checkpoint ``name`` of the reuse folder when it has this run's ``settings`` (else ``None``, or the refusal)."""
        from lingonav.agents.checkpoint import reuse_checkpoint, save_checkpoint_file

        if self.reuse_from is None:
            return None
        ck = reuse_checkpoint(self.reuse_from / name, settings, read=read)
        if ck is None:
            return None
        self.reused.append(name)
        if self.folder is not None and (self.reuse_from / name).resolve() != (self.folder / name).resolve():
            save_checkpoint_file(self.folder / name, ck)
        self.log(f"reused {self.reuse_from / name} (trained with the same settings)")
        return ck

    def save(self, name: str, checkpoint: dict[str, Any]) -> None:
        from lingonav.agents.checkpoint import save_checkpoint_file

        self.trained.append(name)
        if self.folder is not None:
            save_checkpoint_file(self.folder / name, checkpoint)

    def record(self) -> dict[str, Any]:
        """What ``roomnav.json`` says of them."""
        return {"dir": None if self.folder is None else str(self.folder), "reused_from": None if self.reuse_from is None else str(self.reuse_from),
                "trained": list(self.trained), "reused": list(self.reused)}  # fmt: skip


ENCODER_FORMAT = "lingonav.visual_encoder"


def _encoder_file(pre: Any, settings: Mapping[str, Any]) -> dict[str, Any]:
    """A pre-trained encoder as a file: its config, weights, pre-training log and settings."""
    module = pre.encoder.module
    return {"format": ENCODER_FORMAT, "version": 1, "config": asdict(module.config),
            "state_dict": {k: v.detach().clone() for k, v in module.state_dict().items()},
            "meta": {"settings": dict(settings), "log": [asdict(x) for x in pre.log], "views": int(pre.views)}}  # fmt: skip


def _read_encoder(path: Path) -> dict[str, Any]:
    import torch

    from lingonav.errors import FormatError

    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001  (torch raises many types for a file that is not a checkpoint)
        raise FormatError(f"not a PyTorch checkpoint ({type(e).__name__}: {e})", path=path) from None
    if not isinstance(ck, dict) or ck.get("format") != ENCODER_FORMAT:
        raise FormatError(f"not a lingonav visual encoder file (expected format {ENCODER_FORMAT!r})", path=path, field="format")
    return ck


def _encoder_result(ck: Mapping[str, Any]) -> Any:
    """The :class:`~lingonav.agents.visual_encoder.PretrainResult` an encoder file holds."""
    import torch

    from lingonav.agents.checkpoint import dataclass_from_dict
    from lingonav.agents.visual_encoder import (
        FrozenVisualEncoder,
        PretrainLog,
        PretrainResult,
        RoomObjectCNN,
        VisualEncoderConfig,
    )

    with torch.random.fork_rng():
        net = RoomObjectCNN(dataclass_from_dict(VisualEncoderConfig, ck["config"]))
    net.load_state_dict(ck["state_dict"])
    meta = ck["meta"]
    return PretrainResult(FrozenVisualEncoder(net), [PretrainLog(**r) for r in meta["log"]], int(meta["views"]))


class _NoLog:
    """Stands in for a TensorBoard log when there is none."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def _tensorboard(folder: Path | None, prefix: str, step_field: str | None) -> Any:
    """A :class:`~lingonav.training.tensorboard.TensorBoardLog` context for one trainer (or none without ``folder``)."""
    if folder is None:
        return _NoLog()
    from lingonav.training.tensorboard import TensorBoardLog

    return TensorBoardLog(folder, prefix=prefix, step_field=step_field)


def _tensorboard_rows(folder: Path, prefix: str, step_field: str, rows: Sequence[Any]) -> None:
    with _tensorboard(folder, prefix, step_field) as tb:
        for r in rows:
            tb(r)


def _ppo_steps_run(size: BenchSize) -> int:
    """Environment steps a PPO fine-tuning of ``size`` runs (whole updates of ``ppo_num_envs * ppo_rollout_steps``)."""
    from lingonav.training.roomnav_trainer import PPOConfig

    cfg = PPOConfig(total_steps=size.ppo_total_steps, num_envs=size.ppo_num_envs, rollout_steps=size.ppo_rollout_steps)
    return cfg.num_updates() * cfg.num_envs * cfg.rollout_steps


def _per_episode(results: Sequence[dict[str, Any]], metric: str) -> np.ndarray:
    return np.array([float(r["metrics"][metric]) for r in results])


def _episode_means(runs: Sequence[Sequence[dict[str, Any]]], metric: str) -> np.ndarray:
    """Per evaluation episode, the metric averaged over seeds (runs share the episode order)."""
    return np.mean([[float(r["metrics"][metric]) for r in run] for run in runs], axis=0)


def _cluster_summary(values: np.ndarray, clusters: np.ndarray, seed: int) -> dict[str, float]:
    """Mean of ``values`` with the 95% cluster-bootstrap interval over ``clusters`` (NaN bounds
    with fewer than two clusters)."""
    from lingonav.evaluation.metrics import cluster_bootstrap_diff

    v = np.asarray(values, dtype=float)
    if len(v) == 0:
        return {"mean": math.nan, "lo": math.nan, "hi": math.nan, "n": 0, "clusters": 0}
    n_clusters = len(np.unique(clusters))
    if n_clusters < 2:
        return {"mean": float(v.mean()), "lo": math.nan, "hi": math.nan, "n": len(v), "clusters": n_clusters}
    s = cluster_bootstrap_diff(v, np.zeros_like(v), clusters, seed=seed)
    return {"mean": s.mean, "lo": s.lo, "hi": s.hi, "n": len(v), "clusters": n_clusters}


def _summarize_runs(runs: Sequence[Sequence[dict[str, Any]]], clusters: np.ndarray, seed: int) -> dict[str, Any]:
    """Per metric: mean over episodes (seed-averaged per episode) with the cluster-bootstrap
    interval over houses, overall and per difficulty."""
    difficulty = np.array([r.get("difficulty", "") for r in runs[0]])
    out: dict[str, Any] = {"seeds": len(runs)}
    for level in ("overall", "easy", "medium", "hard"):
        keep = np.ones(len(difficulty), dtype=bool) if level == "overall" else difficulty == level
        if not keep.any():
            continue
        out[level] = {m: _cluster_summary(_episode_means(runs, m)[keep], clusters[keep], seed) for m in REPORT_METRICS}
    return out


def _verdict(lo: float, hi: float) -> str:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "undecided"
    return "holds" if lo > 0 else ("reversed" if hi < 0 else "undecided")


def _paired(a: np.ndarray | None, b: np.ndarray | None, clusters: np.ndarray, seed: int) -> dict[str, Any] | None:
    """Paired per-episode difference ``a - b`` with its cluster-bootstrap interval and verdict."""
    if a is None or b is None:
        return None
    s = _cluster_summary(np.asarray(a) - np.asarray(b), clusters, seed)
    return s | {"verdict": _verdict(s["lo"], s["hi"])}


def _group(results: Mapping[str, Sequence[Sequence[dict[str, Any]]]], names: Sequence[str], metric: str,
           keep: np.ndarray | None = None) -> np.ndarray | None:  # fmt: skip
    """Per episode, ``metric`` averaged over seeds and over the models ``names`` that ran."""
    present = [n for n in names if n in results]
    if not present:
        return None
    v = np.mean([_episode_means(results[n], metric) for n in present], axis=0)
    return v if keep is None else v[keep]


def _findings(
    results: Mapping[str, Sequence[Sequence[dict[str, Any]]]],
    clusters: np.ndarray,
    embeddings_by_house: Mapping[str, Sequence[Mapping[str, Any]]],
    seed: int,
) -> dict[str, Any]:
    """The source paper's findings as paired per-episode differences, cluster-bootstrapped over houses."""
    base = ("baseline",)
    any_runs = next(iter(results.values()))
    difficulty = np.array([r.get("difficulty", "") for r in any_runs[0]])
    hard = difficulty == "hard"
    gap = {  # entered the target room but did not stop in it: non-stop success - success
        n: [[dict(r, metrics={"gap": r["metrics"]["non_stop_success"] - r["metrics"]["success"]}) for r in run] for run in runs]
        for n, runs in results.items()
    }

    def diff(a: np.ndarray | None, b: np.ndarray | None, on: np.ndarray | None = None) -> dict[str, Any] | None:
        if a is None or b is None:
            return None
        return _paired(a, b, clusters if on is None else clusters[on], seed)

    sil_rows = [c for c in SIL_COMBINATIONS if f"{c}{SIL_SUFFIX}" in results]
    f: dict[str, Any] = {
        "cs_helps_long_routes": {
            "claim": "CS modules raise success on hard (long) episodes over the baseline",
            "measure": "success on hard episodes: mean of the CS-only models (CS_Nxt, CS_RS, CS_Nxt+CS_RS) minus baseline",
            "difference": diff(_group(results, CS_ONLY, "success", hard), _group(results, base, "success", hard), hard),
        },
        "su_helps_stopping": {
            "claim": "SU modules make the agent stop once it is in the target room",
            "measure": "baseline minus the SU-only models in 'entered but did not stop there' (non-stop success - success)",
            "difference": diff(_group(gap, base, "gap"), _group(gap, SU_ONLY, "gap")),
        },
        "su_reduces_steps": {
            "claim": "SU modules reduce the steps an episode takes",
            "measure": "steps: baseline minus the mean of the SU-only models",
            "difference": diff(_group(results, base, "steps"), _group(results, SU_ONLY, "steps")),
        },
        "combined_generalises_best": {
            "claim": "CS+SU models beat single-family models on unseen houses",
            "measure": "success: mean of CS_Nxt+SU_PN, CS_Nxt+SU_CR, CS_Nxt+CS_RS+SU_CR minus mean of the CS-only and SU-only models",
            "difference": diff(_group(results, COMBINED, "success"), _group(results, CS_ONLY + SU_ONLY, "success")),
        },
        "sil_improves_unseen": {
            "claim": "self-supervised imitation on unseen houses raises success there",
            "measure": "success: SU_CR+SU_RD and SU_PN+SU_RD after SIL minus the same models before SIL (after PPO)",
            "difference": diff(_group(results, [f"{c}{SIL_SUFFIX}" for c in sil_rows], "success"), _group(results, sil_rows, "success")),
        },
        "embeddings_mimic_layout_after_sil": {
            "claim": "after SIL the room-type embeddings come to mimic the house layout",
            "measure": "per unseen house, Spearman correlation of embedding distances with walkable room distances: after SIL minus before "
                       "(mean over the SIL models and seeds; houses with too few room types left out)",
            "difference": _embedding_diff(embeddings_by_house, seed),
        },
        "baseline_vs_random": {
            "claim": "the LSTM baseline beats the random agent",
            "measure": "success: baseline minus random",
            "difference": diff(_group(results, base, "success"), _group(results, ("random",), "success")),
        },
        "baseline_vs_forward": {
            "claim": "the LSTM baseline beats the forward-only agent",
            "measure": "success: baseline minus forward-only",
            "difference": diff(_group(results, base, "success"), _group(results, ("forward-only",), "success")),
        },
        "privileged_camera_effect": {
            "claim": "(diagnostic) the pre-sensor privileged camera (poses snapped to cell centre and 10-degree bin) changes nothing",
            "measure": "success: the baseline model on the task's panorama sensor minus the same model on the privileged pose camera",
            "difference": diff(_group(results, base, "success"), _group(results, (POSE_CAMERA_ROW,), "success")),
        },
    }  # fmt: skip
    if POSE_CAMERA_ROW in results and "baseline" in results:
        # the diagnostic ran on seed 0 only: pair it with seed 0 of the baseline
        a, b = results["baseline"][0], results[POSE_CAMERA_ROW][0]
        f["privileged_camera_effect"]["difference"] = diff(_episode_means([a], "success"), _episode_means([b], "success"))
        f["privileged_camera_effect"]["identical_action_sequences"] = float(np.mean([x["actions"] == y["actions"] for x, y in zip(a, b)]))
    return f


def _embedding_diff(embeddings_by_house: Mapping[str, Sequence[Mapping[str, Any]]], seed: int) -> dict[str, Any] | None:
    per_house: dict[str, list[float]] = {}
    for runs in embeddings_by_house.values():
        for by_house in runs:
            for hid, rep in by_house.items():
                d = rep["after"]["spearman"] - rep["before"]["spearman"]
                if math.isfinite(d):
                    per_house.setdefault(hid, []).append(d)
    if len(per_house) < 2:
        return None
    ids = sorted(per_house)
    vals = np.array([np.mean(per_house[h]) for h in ids])
    return _paired(vals, np.zeros_like(vals), np.array(ids), seed) | {"unit": "house"}


def _preset_comparison(per_preset: Mapping[str, Mapping[str, Any]], seed: int) -> dict[str, Any]:
    """Strong minus paper, per unseen house (the presets' episodes differ; the houses are shared)."""
    if not {"paper", "strong"} <= set(per_preset):
        return {}
    out: dict[str, Any] = {}
    for row in ("baseline", "baseline (IL)"):
        per = {}
        for p in ("paper", "strong"):
            runs = per_preset[p]["results"].get(row)
            if runs is None:
                break
            ids = [r["scene_id"] for r in runs[0]]
            v = _episode_means(runs, "success")
            per[p] = {h: float(np.mean([x for x, i in zip(v, ids) if i == h])) for h in sorted(set(ids))}
        if len(per) == 2:
            houses = sorted(set(per["paper"]) & set(per["strong"]))
            a = np.array([per["strong"][h] for h in houses])
            b = np.array([per["paper"][h] for h in houses])
            out[row] = {"claim": f"the strong preset's {row} beats the paper preset's on unseen houses",
                        "measure": "per-house success rate: strong minus paper (house = cluster and unit)",
                        "difference": _paired(a, b, np.array(houses), seed)}  # fmt: skip
    return out


def _plot_ppo(curves: Mapping[str, list[list[dict[str, float]]]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    for name, runs in curves.items():
        steps = [row["env_steps"] for row in runs[0]]
        for ax, key in zip(axes, ("episode_return", "success")):
            vals = np.array([[row[key] for row in run] for run in runs], dtype=float)
            ax.plot(steps, np.nanmean(vals, axis=0) if np.isfinite(vals).any() else vals[0], marker="o", ms=3, label=name)
    axes[0].set_ylabel("mean episode return (progress + 10 x success)")
    axes[1].set_ylabel("training success rate")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, ncol=2)
    fig.suptitle("RoomNav PPO fine-tuning after IL (CS/SU frozen), mean over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------
def _cell(m: Mapping[str, float] | None, digits: int = 3) -> str:
    if m is None:
        return "-"
    if not (math.isfinite(m["lo"]) and math.isfinite(m["hi"])):
        return f"{m['mean']:.{digits}f}"
    return f"{m['mean']:.{digits}f} [{m['lo']:.{digits}f}, {m['hi']:.{digits}f}]"


def _row_order(summaries: Mapping[str, Any]) -> list[str]:
    order = ["random", "forward-only"]
    for c in COMBINATIONS:
        order += [f"{c}{IL_SUFFIX}", c] + ([f"{c}{SIL_SUFFIX}"] if c in SIL_COMBINATIONS else [])
    order += [POSE_CAMERA_ROW, EXPERT_ROW]
    return [n for n in order if n in summaries]


def _preset_table(name: str, r: Mapping[str, Any], size: Mapping[str, Any]) -> list[str]:
    p = PRESETS[name]
    s = r["summaries"]
    t = r["task"]
    lim = r.get("step_limit") or {}
    st = lim.get("expert_steps_train") or {}
    limit_line = (
        f"Step limit {t['max_steps']}: {lim['rule']} (expert on the {st.get('episodes', 0)} training episodes: median "
        f"{st.get('p50', math.nan):.0f}, 95th percentile {st.get('p95', math.nan):.0f}, longest {st.get('max', math.nan):.0f} steps; "
        f"within the limit it succeeds on {lim['expert_success_train_within_limit']:.3f} of them and on "
        f"{lim['expert_success_eval']:.3f} of the evaluation episodes). STOP is {lim['stop_label_share']:.3f} of the "
        "demonstrations' action labels (one per episode)."
    ) if lim else ""
    lines = [
        f"## Preset `{name}`", "",
        *([limit_line, ""] if limit_line else []),
        f"{p.description}. Turns {t['turn_angle_deg']:g} degrees, forward {t['forward_step']:g} m, step limit {t['max_steps']}, "
        f"{len(t['target_types'])} target types; features per view: {r['encoder']['feature_dim']} "
        f"({'RGB only' if not r['encoder']['depth_bins'] else 'RGB + ' + str(r['encoder']['depth_bins']) + ' depth strips'}); "
        f"{r['episodes']['eval_val_unseen']} evaluation episodes in {size['unseen_houses']} unseen houses x {size['seeds']} seed(s); "
        f"IL {size['il_epochs']} epochs on {r['episodes']['demos_kept']} expert episodes"
        + (f", DAgger {size['dagger_iterations']} round(s)" if p.dagger else "")
        + f"; PPO {r['ppo_curves_steps']} environment steps; SIL {size.get('sil_rounds', size.get('sil_steps'))} rounds"
        + (f" on the first {p.sil_label_steps} steps" if p.sil_label_steps else "") + ".",
        "",
        f"Frozen encoder, linear room-type probe on unseen-house views: {r['encoder']['room_probe']['accuracy']:.3f} "
        f"(chance {r['encoder']['room_probe']['chance']:.3f}, {r['encoder']['room_probe']['test_items']} views).",
        "",
        *_il_fit_line(r),
        "| agent | SR | SPL | non-stop SPL | non-stop SR | steps | SR easy | SR medium | SR hard |",
        "|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for row in _row_order(s):
        m = s[row]
        o = m["overall"]
        lines.append(
            f"| {row} | {_cell(o['success'])} | {_cell(o['spl'])} | {_cell(o['non_stop_spl'])} | {_cell(o['non_stop_success'])} "
            f"| {_cell(o['steps'], 1)} | {_cell(m.get('easy', {}).get('success'))} | {_cell(m.get('medium', {}).get('success'))} "
            f"| {_cell(m.get('hard', {}).get('success'))} |"
        )
    lines += ["", f"### Findings (`{name}`)", "", "| finding | measure | difference [95% CI] | verdict |", "|---|---|---|---|"]
    for fd in r["findings"].values():
        d = fd["difference"]
        lines.append(f"| {fd['claim']} | {fd['measure']} | {_cell(d)} | {d['verdict'] if d else 'not run'} |")
    tm = r["timings_seconds"]
    cp = r.get("timings_cpu_seconds") or {}

    def t(key: str) -> str:
        return f"{tm[key]:.0f}" + (f" ({cp[key]:.0f})" if key in cp else "")

    head = "Time in s, wall (CPU of this preset's process)" if cp else "Time in s (wall)"
    lines += ["", f"{head}: data {t('data')}, encoder {t('encoder')}, demonstrations {t('demos')}, "
              f"baselines {t('baselines')}, models {t('models')} (IL/DAgger {t('models_il')}, PPO {t('models_ppo')}, "
              f"SIL {t('models_sil')}, evaluation {t('models_eval')}); feature cache hit rate {tm['featurizer_cache_hit_rate']:.2f}.", ""]  # fmt: skip
    return lines


def _il_fit_line(r: Mapping[str, Any]) -> list[str]:
    """How well IL fitted its demonstrations (teacher-forced, last epoch, mean over models and seeds)."""
    last = [runs[-1] for seeds in r.get("il_logs", {}).values() for runs in seeds if runs]
    if not last:
        return []

    def mean(key: str) -> float:
        v = [float(x.get(key, math.nan)) for x in last]
        v = [x for x in v if math.isfinite(x)]
        return float(np.mean(v)) if v else math.nan

    return [f"IL fit on the demonstrations (teacher-forced, last epoch, mean over the {len(last)} models): action accuracy "
            f"{mean('action_accuracy'):.3f}, STOP recall {mean('stop_recall'):.3f}, STOP precision {mean('stop_precision'):.3f} "
            "(per model in `il_logs`).", ""]  # fmt: skip


def _checkpoint_lines(checkpoints: Mapping[str, Any]) -> list[str]:
    """The markdown's sentence on where the trained stages' checkpoints are (and which were reused)."""
    parts = []
    for name, ck in checkpoints.items():
        if ck["dir"] is None:
            continue
        text = f"{name}: `{ck['dir']}`, {len(ck['trained'])} trained in this run"
        if ck["reused"]:
            text += f", {len(ck['reused'])} loaded from `{ck['reused_from']}` (same settings, not retrained)"
        parts.append(text)
    if not parts:
        return []
    return ["Checkpoints of the trained stages and encoders (`lingonav.agents.checkpoint.load_agent`): " + "; ".join(parts) + ".", ""]


def _markdown(report: Mapping[str, Any]) -> str:
    cfg = report["config"]
    probe = report["appearance_probe"]
    lines = [
        f"# RoomNav: common sense and semantic understanding (`--size {report['size']}`, preset {' + '.join(report['results'])})",
        "",
        f"`lingonav bench roomnav --size {report['size']}` (size recorded in `roomnav.json`): {report['train_houses']} training houses, "
        f"{report['test_houses']} unseen test houses ({cfg['rooms'][0]}-{cfg['rooms'][1]} rooms), {cfg['seeds']} seed(s). "
        f"Wall time {report['wall_seconds'] / 60:.1f} min.",
        "",
        *_checkpoint_lines(report.get("checkpoints") or {}),
        f"Every cell: mean over evaluation episodes (seed-averaged per episode) [95% interval, {report['ci_method']}]. "
        "Rows marked (IL) stop after imitation (and DAgger in `strong`); unmarked rows continue with PPO; + SIL continues on "
        "the unseen houses without labels. Success = stopped in a room of the target type; non-stop = entered one at any step. "
        "Learned agents see only their observations (the target room and the task's panorama sensor); the privileged "
        f"rows are a diagnostic (*{POSE_CAMERA_ROW}*) and the reference the demonstrations come from (*{EXPERT_ROW}*, the "
        "shortest-path follower within the same step limit). The step limit of each preset is derived from the expert's episode "
        "lengths on the training episodes (see each preset); models are evaluated greedily (argmax).",
        "",
        "## Appearance probe",
        "",
        f"Room type from wall, floor and ceiling colour statistics alone ({probe['features']}; {probe['classifier']}): "
        f"accuracy **{probe['accuracy']:.3f}** [{probe['accuracy_lo']:.3f}, {probe['accuracy_hi']:.3f}] on {probe['test_items']} rooms "
        f"of the unseen houses, chance (majority class) **{probe['chance']:.3f}**. Materials are drawn per house from palettes "
        "every room type shares, with mild tendencies only (tiles likelier in wet rooms, concrete in garages, carpet in bedrooms). "
        "On the previous renderer (per-type patterns and palettes, commit ec5bfe5) the same probe on 30 training and 20 unseen "
        "houses scored 0.83 against a chance of 0.22, and the strong encoder's room-type accuracy was 0.90.",
        "",
    ]  # fmt: skip
    lines += _floor_note(report)
    for name, r in report["results"].items():
        lines += _preset_table(name, r, cfg)
    comp = report.get("preset_comparison") or {}
    if comp:
        lines += ["## Paper vs strong preset", "", "| comparison | measure | difference [95% CI] | verdict |", "|---|---|---|---|"]
        for fd in comp.values():
            d = fd["difference"]
            lines.append(f"| {fd['claim']} | {fd['measure']} | {_cell(d)} | {d['verdict'] if d else '-'} |")
        lines.append("")
    lines += _what_moved(report)
    lines += ["Figures: `roomnav_ppo.png` (PPO curves), `roomnav_embeddings.png` (embeddings before / after SIL).", ""]
    return "\n".join(lines)


def _floor_note(report: Mapping[str, Any]) -> list[str]:
    """A warning when no learned agent is told apart from the trivial baselines: no learned row's
    95% success interval lies above the better trivial agent's (a conservative, unpaired check;
    the paired findings are in each preset's table)."""
    notes = []
    for name, r in report["results"].items():
        s = r["summaries"]
        trivial = [s[n]["overall"]["success"] for n in TRIVIAL_ROWS if n in s]
        if not trivial:
            continue
        ceiling = max(t["hi"] if math.isfinite(t["hi"]) else t["mean"] for t in trivial)
        learned = [v["overall"]["success"] for k, v in s.items() if k not in (*TRIVIAL_ROWS, *PRIVILEGED_ROWS)]
        if learned and not any(math.isfinite(m["lo"]) and m["lo"] > ceiling for m in learned):
            best = max(learned, key=lambda m: m["mean"])
            notes.append(f"`{name}` (best learned row {_cell(best)}, trivial agents at most {max(t['mean'] for t in trivial):.3f})")
    if not notes:
        return []
    return [f"**At this size no learned agent is told apart from the random and forward-only agents** -- no learned row's 95% "
            f"interval lies above theirs: {'; '.join(notes)}. The run checks the pipeline, the appearance and the intervals; "
            "its findings compare agents at the trivial agents' level and say nothing yet about the source paper's claims.", ""]  # fmt: skip


def _what_moved(report: Mapping[str, Any]) -> list[str]:
    """Which numbers moved, and why (the agent lost its privileged camera; rooms lost their colour code)."""
    probe = report["appearance_probe"]
    lines = ["## What moved, and why", "",
             "Three changes separate this table from the previous ones (default size, 3 test houses, episode-level intervals):", "",
             "- **Step limit and imitation.** The step limit was a fixed 80 steps at `--size small` (150 at default); with "
             "10-degree turns the expert needs ~9 steps per metre and 7 % (small) to 17 % (default houses) of its own episodes "
             "ran past 80. It is now derived per preset from the expert's training-episode lengths (each preset's paragraph). "
             "The previous `--size small` ran 36 IL updates (6 epochs of 96 demonstrations in batches of 16): every model "
             "stayed a majority-class predictor (teacher-forced action accuracy = the share of FORWARD labels, 0.47 / 0.63) "
             "that never called STOP, since STOP is one label per episode (~2 %); IL now runs ~250 updates at small (the fit "
             "is in each preset's paragraph)."]
    for name, r in report["results"].items():
        d = r["findings"].get("privileged_camera_effect", {}).get("difference")
        if d:
            lines.append(
                f"- `{name}`, **the agent lost privileged input**: it used to render its own three views from the batch's poses "
                "(snapped to the grid cell centre and a 10-degree bin); it now reads the task's panorama sensor at its exact pose, "
                "and its training features are computed from the same sensor images. Measured directly, the same baseline model on "
                f"the sensor minus on the old pose camera: {_cell(d)} in success ({d['verdict']}, paired per episode); "
                f"{r['findings']['privileged_camera_effect'].get('identical_action_sequences', float('nan')):.2f} of the episodes "
                "take the very same actions on both cameras."
            )
    lines.append(
        f"- **Rooms are no longer coded by colour**: room type from wall/floor/ceiling colour statistics fell from 0.83 (chance 0.22, "
        f"previous renderer) to {probe['accuracy']:.3f} (chance {probe['chance']:.3f}). What the frozen encoder knows about room type "
        "now comes from objects and layout: its linear room-type probe on unseen-house views is "
        + ", ".join(f"{r['encoder']['room_probe']['accuracy']:.3f} (`{n}`, chance {r['encoder']['room_probe']['chance']:.3f})" for n, r in report["results"].items())
        + "; the previous strong encoder's room head scored 0.90 on held-out views with the colour code. Every row that leans on "
        "room recognition (the SU modules, SU_RD's pseudo-labels for SIL, the CS modules' room predictions) moved for this reason; "
        "SIL's pseudo-label agreement is in `sil_logs` (it was 0.92-0.98 with the colour code)."
    )
    lines.append("")
    return lines

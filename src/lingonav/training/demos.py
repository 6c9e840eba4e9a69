"""Expert demonstrations for PointNav: (observation, action) trajectories, cached to disk.

:func:`rollout_trajectories` runs episodes on a :class:`~lingonav.tasks.batch.GridTaskBatch`
and records, at every step, the observations the agent saw and the shortest-path expert's
action (:meth:`GridTaskBatch.expert_actions`). The action actually *taken* is the expert's,
or, for DAgger, a learner's with probability ``1 - beta`` (per step); both are stored, since
a recurrent student must be fed the actions that really happened while it learns the
expert's labels.

Trajectories longer than ``max_steps`` are not kept: with ``drop_over_cap`` (demonstrations)
the episode is abandoned at the cap, dropped and counted in :class:`CollectionStats`; without
it (DAgger rollouts, where a wandering learner is the point) the first ``max_steps`` labelled
steps are kept and counted as truncated.

Storage (:func:`collect_demonstrations`): a directory of chunked ``.npz`` shards
(``shard_00000.npz``, ...; each holds ``shard_size`` trajectories as step-concatenated arrays
with their ``lengths`` and ``episode_ids``) and ``index.json`` with the options, the counts
and a key of the inputs; a second call with the same key reads the cache instead of
re-rendering. Depth is stored as float16 (millimetre-level error at the 10 m scale that
matters), RGB as uint8.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lingonav.agents.baselines import ExpertAgent
from lingonav.errors import FormatError
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.loop import Step, run_episodes
from lingonav.tasks.pointnav import PointNavBatch, PointNavConfig
from lingonav.training.dagger import dagger_mix
from lingonav.world.scene import Scene

#: Observation keys a PointNav trajectory may hold.
OBS_KEYS = ("depth", "rgb", "pointgoal")
_STORE_DTYPES = {"depth": np.float16, "rgb": np.uint8, "pointgoal": np.float32}


@dataclass
class Trajectory:
    """One episode's steps: observations before each step, the expert's and the taken action."""

    episode_id: str
    observations: dict[str, np.ndarray]  # key -> (T, ...)
    expert_actions: np.ndarray  # (T,) int64: the labels
    taken_actions: np.ndarray  # (T,) int64: what the simulator executed
    success: bool = False

    def __len__(self) -> int:
        return len(self.expert_actions)


@dataclass
class CollectionStats:
    """Counts of a collection run."""

    episodes: int = 0
    kept: int = 0
    dropped_over_cap: int = 0
    truncated: int = 0
    steps: int = 0
    expert_steps: int = 0  # steps whose taken action equals the expert's (whoever chose it)
    successes: int = 0

    def to_dict(self) -> dict[str, int]:
        return asdict(self)


class StepActor(Protocol):
    """A learner that can drive DAgger rollouts: an observation-only agent
    (:class:`lingonav.tasks.loop.Agent`) that is also told which action was actually executed
    (so its recurrent input is right)."""

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None: ...

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray: ...

    def record_taken(self, actions: np.ndarray) -> None: ...


@dataclass
class DemoConfig:
    """Options of a demonstration collection."""

    sensors: tuple[str, ...] = ("depth",)
    """Observations recorded at every step (``depth`` and/or ``rgb``)."""
    resolution: int = 32
    """Side of the recorded images, in pixels."""
    num_slots: int = 16
    """Episodes rolled out together."""
    max_steps: int = 300
    """The cap on trajectory length (longer demonstrations are dropped)."""
    shard_size: int = 256
    """Trajectories per cache shard on disk."""
    seed: int = 0
    """Seeds the rollouts."""

    def visual(self) -> VisualConfig:
        return VisualConfig(sensors=tuple(self.sensors), width=self.resolution, height=self.resolution)


def rollout_trajectories(
    episodes: Sequence[Episode],
    scenes: Mapping[str, Scene],
    config: DemoConfig,
    *,
    learner: StepActor | None = None,
    beta: float = 1.0,
    drop_over_cap: bool = True,
    stats: CollectionStats | None = None,
    progress: Callable[[int], None] | None = None,
    task_config: PointNavConfig | None = None,
) -> Iterator[Trajectory]:
    """Run ``episodes`` (``config.num_slots`` at a time) and yield their labelled trajectories.

    At each step the expert's action is taken with probability ``beta`` (drawn per slot and
    step from ``numpy.random.default_rng(config.seed)``), else the learner's; with
    ``learner=None`` the expert always acts. ``progress`` is called with 1 per finished episode.
    """
    if learner is None and beta < 1.0:
        raise ValueError("beta < 1 needs a learner")
    stats = stats if stats is not None else CollectionStats()
    rng = np.random.default_rng(config.seed)
    keys = [k for k in OBS_KEYS if k == "pointgoal" or k in config.sensors]
    n = min(config.num_slots, len(episodes))
    if n == 0:
        return
    batch = PointNavBatch(scenes, n, config=task_config, visual=config.visual(), seed=config.seed)
    bufs: list[dict[str, list[Any]]] = [{"obs": [], "expert": [], "taken": []} for _ in range(n)]
    expert = np.zeros(n, dtype=np.int64)

    def choose(obs: Mapping[str, np.ndarray], proposed: np.ndarray, batch: Any) -> np.ndarray:
        if learner is None:  # the expert acts: its proposal is the label
            expert[:] = proposed
            return proposed
        expert[:] = batch.expert_actions()  # the label of this state, whoever acts
        return dagger_mix(expert, proposed, beta, rng)

    def record(step: Step) -> list[int]:
        over = []
        for s in np.flatnonzero(step.live):
            buf = bufs[s]
            buf["obs"].append({k: step.observations[k][s] for k in keys})
            buf["expert"].append(int(expert[s]))
            buf["taken"].append(int(step.actions[s]))
            if len(buf["expert"]) >= config.max_steps and not step.ended[s]:
                over.append(int(s))  # abandon the episode at the cap
        return over

    actor = learner if learner is not None else ExpertAgent()
    for s, ep, result in run_episodes(batch, actor, episodes, choose=choose, on_step=record):
        buf, bufs[s] = bufs[s], {"obs": [], "expert": [], "taken": []}
        stats.episodes += 1
        if progress is not None:
            progress(1)
        over = result is None
        if over and drop_over_cap:
            stats.dropped_over_cap += 1
            continue
        traj = Trajectory(
            episode_id=ep.episode_id,
            observations={k: np.stack([o[k] for o in buf["obs"]]) for k in keys},
            expert_actions=np.asarray(buf["expert"], dtype=np.int64),
            taken_actions=np.asarray(buf["taken"], dtype=np.int64),
            success=bool(result is not None and result["metrics"]["success"]),
        )
        stats.kept += 1
        stats.truncated += int(over)
        stats.steps += len(traj)
        stats.expert_steps += int(np.sum(traj.expert_actions == traj.taken_actions))
        stats.successes += int(traj.success)
        yield traj


def with_features(
    trajectories: Sequence[Trajectory], encode: Callable[[np.ndarray], np.ndarray], *, source: str = "rgb",
    key: str = "rgb_features", batch_steps: int = 2048,
) -> list[Trajectory]:
    """Copies of ``trajectories`` whose ``source`` images are replaced by ``encode(images)``
    under ``key`` (a frozen encoder's features, computed once per step instead of every epoch).

    ``encode`` maps ``(N, H, W, C)`` to ``(N, F)``; steps of consecutive trajectories are encoded
    together in chunks of about ``batch_steps``. The features are float32, in memory only.
    """
    out: list[Trajectory] = []
    pending: list[Trajectory] = []

    def flush() -> None:
        if not pending:
            return
        feats = encode(np.concatenate([t.observations[source] for t in pending]))
        k = 0
        for t in pending:
            n = len(t)
            obs = {kk: v for kk, v in t.observations.items() if kk != source}
            obs[key] = np.asarray(feats[k : k + n], dtype=np.float32)
            k += n
            out.append(Trajectory(t.episode_id, obs, t.expert_actions, t.taken_actions, t.success))
        pending.clear()

    steps = 0
    for t in trajectories:
        if source not in t.observations:
            raise ValueError(f"trajectory {t.episode_id!r} has no {source!r} observations (collect with sensors=({source!r},))")
        pending.append(t)
        steps += len(t)
        if steps >= batch_steps:
            flush()
            steps = 0
    flush()
    return out


def _key(episodes: Sequence[Episode], config: DemoConfig, task_config: PointNavConfig | None) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(asdict(config), sort_keys=True).encode())
    h.update(json.dumps(asdict(task_config or PointNavConfig()), sort_keys=True, default=str).encode())
    for e in episodes:
        h.update(json.dumps(e.to_dict(), sort_keys=True).encode())
    return h.hexdigest()[:16]


def write_shard(path: str | Path, trajs: Sequence[Trajectory], *, lossless: bool = False) -> None:
    """Write ``trajs`` (at least one) as one shard file (:func:`read_shard` reads it), atomically.

    Observations are stored as depth float16, RGB uint8 (see the module docstring), or with
    ``lossless`` in the dtypes they have (DAgger's aggregated rollouts: a resumed run must
    train on exactly the data of an uninterrupted one).
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "lengths": np.array([len(t) for t in trajs], dtype=np.int64),
        "episode_ids": np.array([t.episode_id for t in trajs]),
        "success": np.array([t.success for t in trajs]),
        "expert_actions": np.concatenate([t.expert_actions for t in trajs]).astype(np.int8),
        "taken_actions": np.concatenate([t.taken_actions for t in trajs]).astype(np.int8),
    }
    for k in trajs[0].observations:
        obs = np.concatenate([t.observations[k] for t in trajs])
        arrays[f"obs_{k}"] = obs if lossless else obs.astype(_STORE_DTYPES[k])
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)  # uncompressed: depth barely compresses and loading stays fast
    tmp.replace(path)


def read_shard(path: str | Path) -> list[Trajectory]:
    """The trajectories of one shard file."""
    p = Path(path)
    try:
        with np.load(p) as z:
            lengths = z["lengths"]
            ends = np.cumsum(lengths)
            starts = ends - lengths
            obs_keys = [k[4:] for k in z.files if k.startswith("obs_")]
            obs = {k: z[f"obs_{k}"] for k in obs_keys}
            exp, tak, ids, suc = z["expert_actions"], z["taken_actions"], z["episode_ids"], z["success"]
    except (OSError, KeyError, ValueError) as e:
        raise FormatError(f"not a demonstration shard ({e})", path=p) from None
    return [
        Trajectory(
            episode_id=str(ids[i]),
            observations={k: v[a:b] for k, v in obs.items()},
            expert_actions=exp[a:b].astype(np.int64),
            taken_actions=tak[a:b].astype(np.int64),
            success=bool(suc[i]),
        )
        for i, (a, b) in enumerate(zip(starts, ends))
    ]


@dataclass
class DemoSet:
    """Demonstrations in memory with the counts of their collection."""

    trajectories: list[Trajectory]
    stats: CollectionStats
    path: Path | None = None
    cached: bool = False
    meta: dict[str, Any] = field(default_factory=dict)


def load_demonstrations(directory: str | Path) -> DemoSet:
    """Read a demonstration directory written by :func:`collect_demonstrations`."""
    d = Path(directory)
    index_path = d / "index.json"
    try:
        index = json.loads(index_path.read_text())
    except FileNotFoundError:
        raise FormatError("no index.json: not a demonstration directory", path=index_path) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg})", path=index_path) from None
    trajs: list[Trajectory] = []
    for name in index["shards"]:
        trajs += read_shard(d / name)
    return DemoSet(trajs, CollectionStats(**index["stats"]), d, True, index)


def collect_demonstrations(
    episodes: Sequence[Episode],
    scenes: Mapping[str, Scene],
    out_dir: str | Path,
    config: DemoConfig | None = None,
    *,
    task_config: PointNavConfig | None = None,
    show_progress: bool = True,
) -> DemoSet:
    """Expert demonstrations of ``episodes``, cached as shards in ``out_dir`` (see the module docstring).

    Reuses the cache when ``index.json`` there has the same key (same episodes and options).
    """
    cfg = config or DemoConfig()
    d = Path(out_dir)
    key = _key(episodes, cfg, task_config)
    index_path = d / "index.json"
    if index_path.exists():
        try:
            if json.loads(index_path.read_text()).get("key") == key:
                return load_demonstrations(d)
        except json.JSONDecodeError:
            pass  # a broken index is rebuilt below
    d.mkdir(parents=True, exist_ok=True)
    for old in d.glob("shard_*.npz"):
        old.unlink()
    stats = CollectionStats()
    trajs: list[Trajectory] = []
    shards: list[str] = []
    pending: list[Trajectory] = []

    def flush() -> None:
        if pending:
            name = f"shard_{len(shards):05d}.npz"
            write_shard(d / name, pending)
            shards.append(name)
            pending.clear()

    def run(progress: Callable[[int], None] | None) -> None:
        for t in rollout_trajectories(episodes, scenes, cfg, stats=stats, progress=progress, task_config=task_config):
            trajs.append(t)
            pending.append(t)
            if len(pending) >= cfg.shard_size:
                flush()
        flush()

    if show_progress:
        from rich.progress import Progress

        from lingonav.ui import console

        with Progress(console=console(stderr=True), transient=True) as bar:
            task = bar.add_task(f"demonstrations -> {d}", total=len(episodes))
            run(lambda k: bar.advance(task, k))
    else:
        run(None)
    index = {"format": "lingonav.demos", "version": 1, "key": key, "config": asdict(cfg), "shards": shards, "stats": stats.to_dict()}
    index_path.write_text(json.dumps(index, indent=2) + "\n")
    return DemoSet(trajs, stats, d, False, index)

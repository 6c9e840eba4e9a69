"""The evaluation runner: run an agent on episodes in batches, log as it goes, resume after a crash.

Each finished episode's result (trajectory, actions, per-episode metrics) is appended to a
JSON Lines log and flushed at once. A rerun with the same log reads it, drops a last line
cut off by a crash, skips the episodes already finished, and runs only the rest, so no
episode is lost or counted twice. Summaries are means with 95% intervals (Wilson for rates,
percentile bootstrap otherwise: :func:`lingonav.evaluation.metrics.summarize_many`), overall
and per difficulty. Agents are driven by :func:`lingonav.tasks.loop.run_episodes`: they see
observations only, unless they declare privileged inputs.

A task whose headline metrics are not per-episode means adds them from the whole set of
episodes (its :attr:`TaskSpec.summarize <lingonav.tasks.registry.TaskSpec.summarize>`, see
:func:`summarize_task`): NAV-NF's Reach SR, Found SR, Reach&Found SR, Reach SPL, Reach&Found
SPL, F1 of NOT_FOUND, coverage and the reach and explore lengths
(:func:`lingonav.tasks.navnf.summarize_results`).
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.evaluation.metrics import summarize_many
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.episode import Episode
from lingonav.tasks.loop import Agent, run_episodes
from lingonav.tasks.registry import make_batch


def read_log(
    path: str | os.PathLike[str], *, repair: bool = True, notes: list[str] | None = None,
) -> list[dict[str, Any]]:
    """Results already in a JSON Lines log (:func:`lingonav.outdir.read_log`).

    A last line cut off by a crash (no final newline, not valid JSON) is dropped and, with
    ``repair``, cut from the file so that appending continues cleanly; ``notes`` (when given)
    gets one line saying so, for the command to print. A bad line anywhere else, or a record
    that is not an object with an ``episode_id``, is an error naming the line.
    """
    from lingonav.outdir import read_log as _read_log

    return _read_log(path, repair=repair, notes=notes)


def cut_off_tail(path: str | os.PathLike[str]) -> int:
    """Bytes of a last line cut off by a crash (no final newline, not valid JSON) at the end of a
    JSON Lines log, 0 if the log ends cleanly or does not exist. Reads only the end of the file."""
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError:
        return 0
    with open(p, "rb") as f:
        step = 1 << 16
        tail = b""
        pos = size
        while pos > 0:
            n = min(step, pos)
            pos -= n
            f.seek(pos)
            tail = f.read(n) + tail
            if b"\n" in tail:
                break
    last = tail.rpartition(b"\n")[2]
    if not last.strip():
        return 0
    try:
        json.loads(last)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return len(last)
    return 0


@dataclass
class EvalResult:
    """What an evaluation produced."""

    results: list[dict[str, Any]]
    summary: dict[str, dict[str, float]]
    by_difficulty: dict[str, dict[str, dict[str, float]]]
    skipped: int  # episodes found finished in the log
    notes: list[str] = field(default_factory=list)  # repairs made to the logs (a cut-off last line)
    #: The task sensor settings the batch was built with, as the agent's checkpoint records them
    #: (``required_sensors``); ``None``: the task's defaults (or sensors given to :func:`evaluate`).
    sensors: dict[str, Any] | None = None


def summarize_results(results: Sequence[dict[str, Any]], seed: int = 0) -> dict[str, dict[str, float]]:
    """Mean and 95% interval (Wilson for rates, bootstrap otherwise) of every numeric per-episode metric."""
    if not results:
        return {}
    names = [k for k, v in results[0]["metrics"].items() if isinstance(v, (int, float))]
    cols = {k: np.array([float(r["metrics"].get(k, np.nan)) for r in results]) for k in names}
    cols = {k: v for k, v in cols.items() if np.all(np.isfinite(v))}
    return {k: s.to_dict() | {"n": len(results)} for k, s in summarize_many(cols, seed=seed).items()}


def summarize_task(task: str, results: Sequence[dict[str, Any]], seed: int = 0) -> dict[str, dict[str, Any]]:
    """:func:`summarize_results`, with the task's own summary over it (:attr:`TaskSpec.summarize
    <lingonav.tasks.registry.TaskSpec.summarize>`: metrics over the set of episodes; its names win)."""
    from lingonav.tasks.registry import get_task

    out: dict[str, dict[str, Any]] = dict(summarize_results(results, seed))
    extra = get_task(task).summarize
    if extra is not None and results:
        out.update(extra(results, seed))
    return out


def _by_difficulty(task: str, results: Sequence[dict[str, Any]], seed: int) -> dict[str, dict[str, dict[str, Any]]]:
    return {level: summarize_task(task, [r for r in results if r.get("difficulty") == level], seed)
            for level in sorted({r.get("difficulty", "") for r in results} - {""})}  # fmt: skip


def _agent_source(agent: Any) -> str:
    """How errors name where an agent came from: its checkpoint file, else its name."""
    path = getattr(agent, "checkpoint_path", None)
    return str(path) if path else f"agent {getattr(agent, 'name', type(agent).__name__)!r}"


def task_sensors(task: str, settings: Mapping[str, Any], houses: Mapping[str, Any] | None, *, where: str) -> Any:
    """The ``sensors=`` of ``task``'s batch from the plain sensor settings a checkpoint records
    (its ``meta["sensors"]``: :attr:`TaskSpec.sensors_from <lingonav.tasks.registry.TaskSpec.sensors_from>`),
    a sensor trained on named houses trained again on ``houses``. Errors name ``where`` (the
    checkpoint file) and the field: settings that cannot be met (a room recogniser trained on
    houses that ``houses`` lacks) are an :class:`~lingonav.errors.OptionError`, malformed ones a
    :class:`~lingonav.errors.FormatError`."""
    from lingonav.errors import FormatError, OptionError
    from lingonav.tasks.registry import get_task

    spec = get_task(task)
    if spec.sensors_from is None:
        raise OptionError("--agent", f"{where} records the task sensors its agent was trained with (meta.sensors), but "
                          f"{task}'s batch takes no sensor settings")  # fmt: skip
    try:
        return spec.sensors_from(dict(settings), houses, where="meta.sensors")
    except OptionError as e:
        raise OptionError("--agent", f"{where}: {e.option}: {e.message}; or build the batch's sensors yourself "
                          "(evaluate(..., sensors=...))") from None  # fmt: skip
    except TypeError as e:
        raise FormatError(str(e), path=where, field="meta.sensors") from None


def evaluate(
    agent: Agent,
    task: str,
    episodes: Sequence[Episode],
    scenes: Mapping[str, Any],
    *,
    batch_size: int = 16,
    log_path: str | os.PathLike[str] | None = None,
    visual: VisualConfig | None = None,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    stop_after: int | None = None,
    sensors: Any = None,
) -> EvalResult:
    """Run ``agent`` on ``episodes`` and summarise.

    ``scenes`` are what the task's batch plays on, by id (:meth:`Dataset.scenes_for
    <lingonav.datasets.generate.Dataset.scenes_for>`: Scenes, or city regions for street).

    A checkpoint's agent is shown what it was trained on: its ``required_visual`` sensors, its
    ``required_task_config`` and its ``required_sensors`` (the task sensors it was trained with:
    NAV-NF's detector, camera, FREE view, candidate views and room recogniser), built as
    :func:`dataset_agent` built them (``agent.task_sensors``) or else by :func:`task_sensors`
    over ``scenes``; :attr:`EvalResult.sensors` records them.

    Args:
        batch_size: number of episodes run together.
        log_path: JSON Lines log; finished episodes found there are not run again.
        progress: called with the number of episodes just finished.
        stop_after: end after this many newly finished episodes (used to test resumption).
        sensors: the batch's sensors (its ``sensors=``, e.g. a
            :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`), in place of the agent's.
    """
    trained = getattr(agent, "trained_task", None)
    if trained is not None and trained != task:
        from lingonav.errors import OptionError

        raise OptionError("--agent", f"the checkpoint's agent was trained on {trained!r}, not {task!r}")
    recorded = None
    if sensors is None:
        required = getattr(agent, "required_sensors", None)
        sensors = getattr(agent, "task_sensors", None)
        if sensors is None and required is not None:
            sensors = task_sensors(task, required, scenes, where=_agent_source(agent))
        recorded = None if required is None else dict(required)
    if visual is None and getattr(agent, "required_visual", None):
        # A checkpoint says what its agent must be shown: render those sensors.
        visual = VisualConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in agent.required_visual.items()})
    notes: list[str] = []
    done_before = read_log(log_path, notes=notes) if log_path is not None else []
    finished = {r["episode_id"] for r in done_before}
    todo = [e for e in episodes if e.episode_id not in finished]
    results = list(done_before)
    if todo:
        config = None
        if getattr(agent, "required_task_config", None):
            # The task settings a checkpoint's agent was trained with (RoomNav's camera, street views).
            from lingonav.agents.checkpoint import task_config_from

            config = task_config_from(task, agent.required_task_config)
        batch = make_batch(task, scenes, min(batch_size, len(todo)), config=config, visual=visual, seed=seed, sensors=sensors)
        log = open(log_path, "a", encoding="utf-8") if log_path is not None else None
        try:
            for _slot, _ep, rec in run_episodes(batch, agent, todo, stop_after=stop_after):
                assert rec is not None
                results.append(rec)
                if log is not None:
                    log.write(json.dumps(rec, separators=(",", ":")) + "\n")
                    log.flush()
                if progress is not None:
                    progress(1)
        finally:
            if log is not None:
                log.close()
    order = {e.episode_id: k for k, e in enumerate(episodes)}
    results = sorted((r for r in results if r["episode_id"] in order), key=lambda r: order[r["episode_id"]])
    return EvalResult(results, summarize_task(task, results, seed), _by_difficulty(task, results, seed), len(done_before), notes,
                      recorded)  # fmt: skip


#: What a run directory holds (what ``--force`` removes before starting clean).
RUN_FILES = ("trajectories.jsonl", "shards", "metrics.json", "episodes.csv")


def dataset_fingerprint(data: str | os.PathLike[str]) -> str | None:
    """The first 16 hex digits of the SHA-256 of a dataset's manifest (``dataset.json``, or
    ``navnf.json`` in a NAV-NF directory without one); ``None`` without either."""
    import hashlib

    d = Path(data)
    for name in ("dataset.json", "navnf.json"):
        try:
            return hashlib.sha256((d / name).read_bytes()).hexdigest()[:16]
        except OSError:
            continue
    return None


def run_settings(data: str | os.PathLike[str], task: str, agent: str, split: str, seed: int) -> dict[str, Any]:
    """What decides a run directory's content: task, agent, split, seed and the dataset (its
    absolute path and a fingerprint of its manifest, so a regenerated dataset is not resumed)."""
    d = Path(data)
    return {"command": "evaluate", "task": task, "agent": agent, "split": split, "seed": int(seed),
            "data": str(d.resolve()), "dataset_sha256": dataset_fingerprint(d)}


def _legacy_run_settings(root: Path) -> dict[str, Any] | None:
    """The settings of a run directory written before ``settings.json`` existed (its metrics meta)."""
    mpath = root / "metrics.json"
    if mpath.exists():
        try:
            meta = json.loads(mpath.read_text(encoding="utf-8"))["meta"]
            return {"command": "evaluate", "task": meta["task"], "agent": meta["agent"], "split": meta["split"],
                    "seed": meta.get("seed", 0), "data": str(Path(meta["data"]).resolve()), "dataset_sha256": "unknown"}
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError):
            return {"command": "unknown (unreadable metrics.json)"}
    if (root / "trajectories.jsonl").exists() or (root / "shards").is_dir():
        return {"command": "unknown (a log without settings.json)"}
    return None


def claim_run_dir(root: Path, settings: dict[str, Any], *, force: bool = False) -> Any:
    """Record or check ``settings`` in run directory ``root`` (:func:`lingonav.outdir.claim`; hold its lock).

    A legacy run (no ``settings.json``) whose metrics meta names the same task, agent, split,
    seed and data is resumed and given a settings file.
    """
    from lingonav.outdir import claim

    legacy = _legacy_run_settings(root)
    if legacy is not None and legacy.get("dataset_sha256") == "unknown":
        legacy = {**legacy, "dataset_sha256": settings.get("dataset_sha256")}  # old runs did not record it
    return claim(root, "run", settings, force=force, owned=RUN_FILES, legacy=legacy, tmp_dirs=("shards",))


def write_outputs(result: EvalResult, out_dir: str | os.PathLike[str], meta: dict[str, Any]) -> dict[str, Path]:
    """Write ``metrics.json`` (summary, per difficulty, meta) and ``episodes.csv`` (one row per episode).

    ``meta`` gains ``sensors``, the task sensor settings the run was built with
    (:attr:`EvalResult.sensors`), when a checkpoint named them."""
    if result.sensors is not None:
        meta = {**meta, "sensors": result.sensors}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mj = out / "metrics.json"
    from lingonav.parallel import atomic_write_bytes

    atomic_write_bytes(
        mj, (json.dumps({"meta": meta, "summary": result.summary, "by_difficulty": result.by_difficulty}, indent=2) + "\n").encode()
    )
    csv_path = out / "episodes.csv"
    names = sorted({k for r in result.results for k in r["metrics"]})
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode_id", "scene_id", "difficulty", *names])
        for r in result.results:
            w.writerow([r["episode_id"], r["scene_id"], r.get("difficulty", ""), *[r["metrics"].get(k, "") for k in names]])
    return {"metrics": mj, "episodes": csv_path}


#: Metrics shown in the console table, in this order (everything is in metrics.json).
TABLE_METRICS = ("success", "spl", "soft_spl", "non_stop_spl", "oracle_success", "ndtw", "spd", "distance_to_goal", "path_length",
                 "steps")  # fmt: skip


def metrics_table(
    summaries: Mapping[str, Mapping[str, Mapping[str, float]]], title: str = "Metrics", task: str | None = None,
) -> Any:
    """A Rich table: one row per run, one column per headline metric (``task``'s
    :attr:`~lingonav.tasks.registry.TaskSpec.table_metrics`, else :data:`TABLE_METRICS`), ``mean [lo, hi]`` (95% CI)."""
    from rich.table import Table

    from lingonav.tasks.registry import get_task

    present = {k for s in summaries.values() for k in s}
    columns = (get_task(task).table_metrics if task is not None else ()) or TABLE_METRICS
    names = [k for k in columns if k in present]
    table = Table(title=title, caption="mean [95% interval: Wilson for rates, bootstrap otherwise]")
    # Wide tables (NAV-NF's eleven metrics) are squeezed to the console: keep the run and n whole.
    table.add_column("run", no_wrap=True, min_width=max([len(r) for r in summaries] + [3]))
    table.add_column("n", justify="right", no_wrap=True, min_width=7)
    for k in names:
        table.add_column(k.replace("_", " "), justify="right", no_wrap=True)
    for run, s in summaries.items():
        n = next(iter(s.values()))["n"] if s else 0
        cells = []
        for k in names:
            if k in s:
                m = s[k]
                digits = 2 if abs(m["mean"]) < 10 else 1
                cells.append(f"{m['mean']:.{digits}f} [{m['lo']:.{digits}f}, {m['hi']:.{digits}f}]")
            else:
                cells.append("-")
        table.add_row(run, str(int(n)), *cells)
    return table


@dataclass(frozen=True)
class SceneJob:
    """Evaluate one scene's episodes (a shard) with a named agent; results go to ``log_path``."""

    data: str
    task: str
    agent: str
    split: str
    scene_id: str
    episode_ids: tuple[str, ...]
    log_path: str
    batch_size: int = 16
    seed: int = 0


def dataset_agent(name: str, task: str, dataset: Any, seed: int = 0) -> Agent:
    """Agent ``name`` (a registered name or a checkpoint) for ``task`` on a :class:`~lingonav.datasets.generate.Dataset`:
    an agent that does not apply to ``task`` is an :class:`~lingonav.errors.OptionError`; one
    whose stop length is the mean training route length gets the dataset's train split; one
    fitted when it is built (ROAM's room navigator) is trained on the train split, val_seen
    picking its epoch, seeded by ``seed`` (:class:`~lingonav.agents.baselines.TrainingData`). A
    checkpoint's agent that records the task sensors it was trained with (``required_sensors``)
    gets them built, as ``agent.task_sensors``, over the dataset's houses (:func:`task_sensors`:
    NAV-NF's room recogniser trained on named houses is trained again on them, once per process
    and dataset; houses the dataset lacks are an :class:`~lingonav.errors.OptionError`)."""
    from lingonav.agents.baselines import (
        AGENT_TABLE,
        TrainingData,
        agent_applies,
        make_agent,
    )

    entry = AGENT_TABLE.get(name)
    train = dataset.episodes(task, "train") if entry is not None and entry.calibrated else None
    training = None
    if entry is not None and entry.trains and agent_applies(name, task):
        from lingonav.errors import OptionError

        if "train" not in dataset.splits:
            raise OptionError("--agent", f"{name} is trained on the dataset's train split, and {dataset.root} has none "
                              f"(it has {', '.join(dataset.splits)})")  # fmt: skip
        eps = dataset.episodes(task, "train")
        val = dataset.episodes(task, "val_seen") if "val_seen" in dataset.splits else []
        training = TrainingData(eps, dataset.scenes_for([*eps, *val]), val,
                                key=(str(Path(dataset.root).resolve()), dataset_fingerprint(dataset.root), task))
    agent = make_agent(name, seed=seed, task=task, train_episodes=train, training=training)
    required = getattr(agent, "required_sensors", None)
    if required is not None and getattr(agent, "trained_task", task) == task:
        agent.task_sensors = _dataset_sensors(task, required, dataset, where=_agent_source(agent))
    return agent


class _DatasetHouses(Mapping[str, Any]):
    """A dataset's scenes by id, every split's, each loaded when first read."""

    def __init__(self, dataset: Any) -> None:
        self._dataset = dataset
        self._ids = sorted({s for ids in dataset.manifest["scenes"].values() for s in ids})
        self._known = set(self._ids)

    def __contains__(self, key: object) -> bool:
        return key in self._known

    def __getitem__(self, key: str) -> Any:
        if key not in self._known:
            raise KeyError(key)
        return self._dataset.scene(key)

    def __iter__(self) -> Any:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)


#: Task sensors built from a checkpoint's settings over a dataset, per (dataset, fingerprint, task, settings).
_DATASET_SENSORS: dict[tuple[str, str, str, str], Any] = {}


def _dataset_sensors(task: str, settings: Mapping[str, Any], dataset: Any, *, where: str) -> Any:
    fingerprint = dataset_fingerprint(dataset.root)
    key = (str(Path(dataset.root).resolve()), fingerprint or "", task, json.dumps(settings, sort_keys=True, default=str))
    if fingerprint is not None and key in _DATASET_SENSORS:
        return _DATASET_SENSORS[key]
    built = task_sensors(task, settings, _DatasetHouses(dataset), where=where)
    if fingerprint is not None:
        _DATASET_SENSORS[key] = built
    return built


def run_scene_job(job: SceneJob) -> int:
    """Run a :class:`SceneJob`; returns the number of episodes in its shard log."""
    from lingonav.datasets.generate import Dataset

    ds = Dataset(job.data)
    wanted = set(job.episode_ids)
    episodes = [e for e in ds.episodes(job.task, job.split) if e.episode_id in wanted]
    res = evaluate(
        dataset_agent(job.agent, job.task, ds, seed=job.seed), job.task, episodes, {job.scene_id: ds.scene(job.scene_id)},
        batch_size=job.batch_size, log_path=job.log_path, seed=job.seed,
    )
    return len(res.results)


def evaluate_sharded(
    data: str | os.PathLike[str],
    task: str,
    agent: str,
    split: str,
    episodes: Sequence[Episode],
    run_dir: str | os.PathLike[str],
    executor: Any,
    *,
    batch_size: int = 16,
    seed: int = 0,
    on_shard: Callable[[int], None] | None = None,
) -> EvalResult:
    """Evaluate with one shard per scene spread by ``executor``; merge into ``trajectories.jsonl``.

    Each shard keeps its own resumable log under ``run_dir/shards/``, so a crash or a lost
    worker costs at most the episodes in flight, and a rerun finishes only what is missing.
    Results are the same as :func:`evaluate` in one process (agents are seeded per episode).
    """
    run = Path(run_dir)
    (run / "shards").mkdir(parents=True, exist_ok=True)
    by_scene: dict[str, list[str]] = {}
    for e in episodes:
        by_scene.setdefault(e.scene_id, []).append(e.episode_id)
    jobs = [
        SceneJob(str(data), task, agent, split, sid, tuple(ids), str(run / "shards" / f"{sid}.jsonl"), batch_size, seed)
        for sid, ids in by_scene.items()
    ]
    notes: list[str] = []
    before = sum(len(read_log(j.log_path, notes=notes)) for j in jobs)  # repairs cut-off lines before the workers start
    executor.map(run_scene_job, jobs, on_done=(lambda _i, n: on_shard(n)) if on_shard else None)
    from lingonav.agents.checkpoint import (
        is_checkpoint_path,
        read_checkpoint,
        required_sensors,
    )

    sensors = required_sensors(read_checkpoint(agent), agent) if is_checkpoint_path(agent) else None  # what each shard built
    order = {e.episode_id: k for k, e in enumerate(episodes)}
    results = sorted(
        (r for j in jobs for r in read_log(j.log_path) if r["episode_id"] in order), key=lambda r: order[r["episode_id"]]
    )
    from lingonav.parallel import atomic_write_bytes

    atomic_write_bytes(
        run / "trajectories.jsonl", "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in results).encode()
    )
    return EvalResult(results, summarize_task(task, results, seed), _by_difficulty(task, results, seed), before, notes, sensors)

"""The task registry: one :class:`TaskSpec` per task, the single source of truth about tasks.

Each task module (``lingonav.tasks.<name>``) builds its spec and calls :func:`register_task`
when it is imported; :data:`TASK_MODULES` is the one list of those modules, and every reader
here imports them on first use, so ``episode_from_dict({"task": "navnf", ...})`` works
whatever the caller imported before. Gymnasium registration, dataset generation, the
evaluation runner and the tests all read this registry instead of lists of task names.

Adding a task means one module that defines its episode, config, sampler and batch hooks
and registers a spec, plus its test (and one line in :data:`TASK_MODULES`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from lingonav.tasks.episode import EPISODE_TYPES, Episode

#: The modules that register tasks, imported (in this order) the first time the registry is read.
TASK_MODULES: tuple[str, ...] = (
    "lingonav.tasks.pointnav",
    "lingonav.tasks.roomnav",
    "lingonav.tasks.vln",
    "lingonav.tasks.navnf",
    "lingonav.tasks.street",
    "lingonav.tasks.imagenav",
)


@dataclass(frozen=True)
class TaskSpec:
    """Everything the rest of lingonav needs to know about one task.

    Attributes:
        name: the task's name in episode files (``Episode.task``), on the command line and in
            run directories.
        episode_type: the :class:`~lingonav.tasks.episode.Episode` subclass of its episodes.
        config_type: its config dataclass (constructible with no arguments).
        make_batch: ``make_batch(scenes, num_slots, *, config=None, visual=None, seed=0)`` ->
            the task's batch (a :class:`~lingonav.tasks.batch.GridTaskBatch` or
            :class:`~lingonav.tasks.batch.GraphTaskBatch` subclass with the task's hooks);
            ``None`` for a task that has no batch yet (asking for one is then an error). A task
            with :attr:`sensors_from` also takes ``sensors=`` (what that hook returns).
        sample: ``sample(scene, count, *, seed, split, config=None)`` -> episodes in ``scene``
            (dataset generation; ``config`` is the task's config, whose sampling fields apply):
            a house :class:`~lingonav.world.scene.Scene` for ``world="house"``, a
            :class:`~lingonav.world.city.CityRegion` for ``world="city"`` (whose samplers also
            take ``style``, the route-instruction style); ``None`` for tasks whose episodes
            come from their own pipeline.
        kind: ``"grid"`` (continuous poses on GridSim) or ``"graph"`` (viewpoints on GraphSim).
        world: the procedural world its scenes come from: ``"house"`` or ``"city"``.
        actions: the names of the batch's actions, in the batch's convention.
        success: the success rule, in one sentence (reports print it).
        sensors: the observations a non-privileged agent may read (keys of ``observe()``).
        env_id: its Gymnasium id (``None`` if it has no env yet).
        env_entry_point / vector_entry_point: ``"module:Class"`` of the single and vector env.
        version: the env's version (the ``-vN`` of ``env_id``).
        in_datasets: part of ``lingonav dataset generate --task all``.
        finalize: optional ``finalize(episodes)`` run over each split of a generated dataset
            once all houses are sampled (e.g. RoomNav's difficulty terciles).
        reference_route: optional ``reference_route(scene, episode)`` -> ``(points, goal)``: the
            reference route a report or demo draws, an ``(N, 2)`` array of ``(x, y)`` points,
            and the goal point (or ``None`` where the goal is a region).
        env_kwargs: extra keyword arguments the Gymnasium registration passes.
        summarize: optional ``summarize(results, seed)`` -> ``{metric: {mean, lo, hi, n, ...}}``: the
            task's metrics that are computed over a set of episodes rather than averaged per
            episode (NAV-NF's F1-weighted R&F SPL, Found SR over the infeasible episodes), from the
            result records of its batch; the evaluation runner merges them over the per-episode means.
        table_metrics: the metrics a console table shows for the task, in order (empty: the
            runner's default columns).
        sampling: optional ``sampling()`` -> a JSON object saying how the sampler builds episodes
            beyond its arguments (NAV-NF: the rewriter, the verifier, the pipeline's settings);
            ``lingonav dataset generate`` records it in the manifest under ``"sampling"``.
        sensors_from: optional ``sensors_from(settings, houses=None, *, where)`` -> the ``sensors=``
            of the task's batch from the plain sensor settings a checkpoint records (its
            ``meta["sensors"]``, a loaded agent's ``required_sensors``; NAV-NF: a
            :class:`~lingonav.tasks.navnf_sensors.NavNFSensorConfig`). ``houses`` (scenes by id,
            e.g. a dataset's) are what a sensor trained on named houses is trained on again
            (NAV-NF's room recogniser); ``where`` names the settings in errors. ``None``: the
            task's batch takes no sensor settings.
    """

    name: str
    episode_type: type[Episode]
    config_type: type
    make_batch: Callable[..., Any] | None
    sample: Callable[..., list[Episode]] | None
    kind: str
    world: str = "house"
    actions: tuple[str, ...] = ()
    success: str = ""
    sensors: tuple[str, ...] = ()
    env_id: str | None = None
    env_entry_point: str = "lingonav.envs.nav_env:NavEnv"
    vector_entry_point: str = "lingonav.envs.nav_env:NavVectorEnv"
    version: int = 0
    in_datasets: bool = False
    finalize: Callable[[list[Episode]], None] | None = None
    reference_route: Callable[[Any, Episode], Any] | None = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    summarize: Callable[..., dict[str, dict[str, Any]]] | None = None
    table_metrics: tuple[str, ...] = ()
    sampling: Callable[[], dict[str, Any]] | None = None
    sensors_from: Callable[..., Any] | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("grid", "graph"):
            raise ValueError(f"task {self.name!r}: kind must be 'grid' or 'graph', not {self.kind!r}")
        if self.episode_type.task != self.name:
            raise ValueError(
                f"task {self.name!r}: its episode type {self.episode_type.__name__} says task={self.episode_type.task!r}"
            )
        if self.env_id is not None and not self.env_id.endswith(f"-v{self.version}"):
            raise ValueError(f"task {self.name!r}: env id {self.env_id!r} does not end in -v{self.version}")


_TASKS: dict[str, TaskSpec] = {}
_loaded = False


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to the registry (and its episode type to ``EPISODE_TYPES``); returns it.

    Registering the same name twice with another episode type is an error; re-registering
    an identical spec (a module reloaded) replaces it.
    """
    old = _TASKS.get(spec.name)
    if old is not None and old.episode_type.__qualname__ != spec.episode_type.__qualname__:
        raise ValueError(f"task {spec.name!r} is already registered with {old.episode_type.__name__}")
    _TASKS[spec.name] = spec
    EPISODE_TYPES[spec.name] = spec.episode_type
    return spec


def load_all() -> None:
    """Import every module of :data:`TASK_MODULES` (once), registering their tasks."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for name in TASK_MODULES:
        importlib.import_module(name)


def _home(spec: TaskSpec) -> str:
    """The module a spec comes from: where its batch factory (else its episode type) is defined."""
    return getattr(spec.make_batch, "__module__", None) or spec.episode_type.__module__


def tasks() -> dict[str, TaskSpec]:
    """Every registered task, by name: those of :data:`TASK_MODULES` in its order, then any others
    in registration order (so the order does not depend on which module was imported first)."""
    load_all()
    rank = {m: k for k, m in enumerate(TASK_MODULES)}
    order = sorted(_TASKS.values(), key=lambda s: rank.get(_home(s), len(rank)))
    return {s.name: s for s in order}


def task_names(
    *, in_datasets: bool | None = None, kind: str | None = None, sampled: bool | None = None
) -> tuple[str, ...]:
    """Names of the registered tasks, optionally only those in ``--task all`` datasets, of one
    kind, or with (``sampled=True``) a per-scene sampler (a house, or a city region)."""
    return tuple(
        n for n, s in tasks().items()
        if (in_datasets is None or s.in_datasets == in_datasets) and (kind is None or s.kind == kind)
        and (sampled is None or (s.sample is not None) == sampled)
    )  # fmt: skip


def get_task(name: str) -> TaskSpec:
    """The spec of task ``name``; ``KeyError`` naming the known tasks otherwise."""
    specs = tasks()
    if name not in specs:
        raise KeyError(f"unknown task {name!r}; registered tasks: {', '.join(specs)}")
    return specs[name]


def episode_types() -> dict[str, type[Episode]]:
    """Episode class of every registered task (what ``episode_from_dict`` dispatches on)."""
    load_all()
    return EPISODE_TYPES


def make_batch(
    task: str, scenes: Mapping[str, Any], num_slots: int, *, config: Any = None, visual: Any = None, seed: int = 0,
    sensors: Any = None,
) -> Any:
    """The batch of ``task`` over ``scenes`` with ``num_slots`` slots (see :attr:`TaskSpec.make_batch`);
    ``sensors`` (passed on when given) is the batch's sensor config (see :attr:`TaskSpec.sensors_from`)."""
    spec = get_task(task)
    if spec.make_batch is None:
        raise ValueError(f"task {task!r} has no task batch; see its module, {spec.episode_type.__module__}")
    if sensors is not None:
        if spec.sensors_from is None:
            raise ValueError(f"task {task!r} takes no sensor settings (its TaskSpec has no sensors_from)")
        return spec.make_batch(scenes, num_slots, config=config, visual=visual, seed=seed, sensors=sensors)
    return spec.make_batch(scenes, num_slots, config=config, visual=visual, seed=seed)

"""Self-describing agent checkpoints: one file that ``lingonav evaluate --agent PATH`` can run.

A checkpoint is a ``torch.save`` dict::

    {"format": "lingonav.agent", "version": 1,
     "kind": "bc",                      # which loader rebuilds the agent (AGENT_KINDS)
     "task": "pointnav",                # the task it was trained on
     "visual": {"sensors": ["depth"], "width": 32, "height": 32},   # what it must be shown
     "config": {...},                   # the model's config (dataclass as a dict)
     "state_dict": {...},               # the weights
     "task_config": {...},              # optional: the task's config it must be run with, as
                                        # dataclasses.asdict (street's instruction parts and view
                                        # features, RoomNav's camera and turns); task_config_from
     "meta": {...}}                     # anything else: trainer, steps, metrics, "settings"

``AGENT_KINDS`` maps a kind to ``"module:function"``; the function takes the loaded dict
and a seed and returns an agent (:mod:`lingonav.tasks.loop`'s protocol). It is resolved at
run time, like a Gymnasium entry point, so trainers above this layer can register kinds.

Kinds: ``bc`` and ``ppo`` (PointNav), ``street_seq2seq`` (the street seq2seq agent, with its
vocabulary and view-feature settings), ``roomnav`` (the RoomNav navigator with its modules'
configuration and its frozen visual encoder), ``navnf_supervised`` and ``navnf_roam`` (the
NAV-NF candidate scorers: the one-stage supervised agent, ROAM's room navigator).

``meta["settings"]`` is what a benchmark trained the agent with; :func:`reuse_checkpoint`
compares it with the settings of a new run (``--reuse-checkpoints``) and names every field
that differs.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.errors import FormatError

FORMAT = "lingonav.agent"
VERSION = 1

#: kind -> "module:function(checkpoint: dict, seed: int) -> agent".
AGENT_KINDS: dict[str, str] = {
    "bc": "lingonav.training.agent_loaders:bc_agent",
    "ppo": "lingonav.training.agent_loaders:ppo_agent",
    "street_seq2seq": "lingonav.training.agent_loaders:street_seq2seq_agent",
    "roomnav": "lingonav.training.agent_loaders:roomnav_agent",
    "navnf_supervised": "lingonav.training.agent_loaders:navnf_supervised_agent",
    "navnf_roam": "lingonav.training.agent_loaders:navnf_roam_agent",
}


@dataclass(frozen=True)
class LoadedAgent:
    """An agent rebuilt from a checkpoint, with what it must be run on."""

    agent: Any
    kind: str
    task: str
    visual: dict[str, Any]
    meta: dict[str, Any]
    task_config: dict[str, Any] = field(default_factory=dict)
    #: The task sensor settings it was trained with (:func:`required_sensors`; ``None``: the task's defaults).
    sensors: dict[str, Any] | None = None


def is_checkpoint_path(name: str) -> bool:
    """Whether an ``--agent`` value names a checkpoint file rather than a registered agent."""
    return name.endswith((".pt", ".pth")) or Path(name).is_file()


def checkpoint_dict(
    *, kind: str, task: str, config: dict[str, Any], state_dict: dict[str, Any], visual: dict[str, Any],
    meta: dict[str, Any] | None = None, task_config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The dict a trainer passes to ``torch.save`` (see the module docstring)."""
    if kind not in AGENT_KINDS:
        raise ValueError(f"unknown agent kind {kind!r}; known kinds: {', '.join(AGENT_KINDS)}")
    return {
        "format": FORMAT, "version": VERSION, "kind": kind, "task": task, "visual": dict(visual),
        "config": config, "state_dict": state_dict, "meta": dict(meta or {}), "task_config": dict(task_config or {}),
    }  # fmt: skip


def save_checkpoint_file(path: str | PathLike[str], checkpoint: dict[str, Any]) -> Path:
    """``torch.save`` ``checkpoint`` to ``path`` (parents created) through a temporary file, so
    an interrupted write never leaves a half checkpoint that a later run would reuse."""
    import torch

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    torch.save(checkpoint, tmp)
    tmp.replace(p)
    return p


def read_checkpoint(path: str | PathLike[str]) -> dict[str, Any]:
    """Load and check a checkpoint file; :class:`FormatError` names the file and the field."""
    import torch

    p = Path(path)
    if not p.is_file():
        raise FormatError("agent checkpoint not found", path=p, hint="train one (lingonav bench ...) or pass a registered agent name")
    try:
        ck = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for a file that is not a checkpoint
        raise FormatError(f"not a PyTorch checkpoint ({type(e).__name__}: {e})", path=p) from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise FormatError(f"not a lingonav agent checkpoint (expected format {FORMAT!r})", path=p, field="format",
                          hint="checkpoints from lingonav's trainers carry it; an older file needs retraining")  # fmt: skip
    for key in ("kind", "task", "config", "state_dict", "visual"):
        if key not in ck:
            raise FormatError(f"missing {key!r}", path=p, field=key)
    if ck["kind"] not in AGENT_KINDS:
        raise FormatError(f"unknown agent kind {ck['kind']!r}; known: {', '.join(AGENT_KINDS)}", path=p, field="kind")
    if int(ck.get("version", 0)) > VERSION:
        raise FormatError(f"checkpoint version {ck['version']} is newer than this lingonav reads ({VERSION})", path=p, field="version")
    return ck


def required_sensors(checkpoint: Mapping[str, Any], path: str | PathLike[str] | None = None) -> dict[str, Any] | None:
    """The task sensor settings a checkpoint's agent was trained with: its ``meta["sensors"]``
    (NAV-NF's scorers: detector, camera, FREE view, candidate views, room recogniser), for a task
    whose batch takes sensor settings (:attr:`~lingonav.tasks.registry.TaskSpec.sensors_from`);
    ``None`` when it records none (the task's defaults). Settings that are not an object are a
    :class:`FormatError` naming ``path`` and the field."""
    from lingonav.tasks.registry import get_task

    saved = (checkpoint.get("meta") or {}).get("sensors")
    if saved is None or get_task(checkpoint["task"]).sensors_from is None:
        return None
    if not isinstance(saved, Mapping):
        raise FormatError(f"sensor settings must be an object, not {type(saved).__name__}", path=path, field="meta.sensors")
    return _plain(dict(saved))


def load_agent(path: str | PathLike[str], *, seed: int = 0) -> LoadedAgent:
    """The agent saved in ``path``, ready for :func:`lingonav.tasks.loop.run_episodes`.

    What the task must be set up with rides on the agent, for a runner to build its batch from:
    ``required_task_config`` (the checkpoint's ``task_config``), ``required_sensors`` (the task
    sensors it was trained with, :func:`required_sensors`; built by the task's
    :attr:`~lingonav.tasks.registry.TaskSpec.sensors_from`) and ``checkpoint_path`` (to name
    the file in errors)."""
    ck = read_checkpoint(path)
    module, _, fn = AGENT_KINDS[ck["kind"]].partition(":")
    agent = getattr(importlib.import_module(module), fn)(ck, seed)
    task_config = dict(ck.get("task_config") or {})
    if task_config:
        # What the task must be set up with (a runner builds its batch from it).
        agent.required_task_config = task_config
    sensors = required_sensors(ck, path)
    if sensors is not None:
        agent.required_sensors = sensors
    agent.checkpoint_path = str(path)
    return LoadedAgent(agent, ck["kind"], ck["task"], dict(ck["visual"]), dict(ck.get("meta", {})), task_config, sensors)


def _plain(value: Any) -> Any:
    """``value`` as JSON would store it (tuples as lists, keys as strings), for comparing settings."""
    return json.loads(json.dumps(value, default=str))


def settings_differences(saved: Mapping[str, Any], wanted: Mapping[str, Any], prefix: str = "") -> list[str]:
    """``"field: checkpoint X, this run Y"`` for every (nested, dotted) field where two settings
    dicts differ, in sorted order; a field only one of them has counts as differing."""
    a, b = _plain(dict(saved)), _plain(dict(wanted))
    out: list[str] = []
    for key in sorted(set(a) | set(b)):
        name = f"{prefix}{key}"
        if key not in a or key not in b:
            out.append(f"{name}: checkpoint {a.get(key, '(absent)')!r}, this run {b.get(key, '(absent)')!r}")
        elif isinstance(a[key], dict) and isinstance(b[key], dict):
            out += settings_differences(a[key], b[key], f"{name}.")
        elif a[key] != b[key]:
            out.append(f"{name}: checkpoint {a[key]!r}, this run {b[key]!r}")
    return out


def checkpoint_folder(path: str | PathLike[str], bench: str, *, option: str = "--reuse-checkpoints") -> Path:
    """Where ``bench``'s checkpoints are in ``path``: an earlier run's ``--out``
    (``path/checkpoints/<bench>``), its ``checkpoints`` folder (``path/<bench>``), or the folder
    of checkpoint files itself; :class:`~lingonav.errors.OptionError` when ``path`` is no folder."""
    from lingonav.errors import OptionError

    p = Path(path)
    if not p.is_dir():
        raise OptionError(option, f"{p} is not a folder (give an earlier run's --out, or its checkpoints folder)")
    for candidate in (p / "checkpoints" / bench, p / bench):
        if candidate.is_dir():
            return candidate
    return p


def reuse_checkpoint(
    path: str | PathLike[str], settings: Mapping[str, Any], *, option: str = "--reuse-checkpoints",
    read: Callable[[Path], dict[str, Any]] | None = None,
) -> dict[str, Any] | None:
    """The checkpoint at ``path`` when it was trained with ``settings`` (its ``meta["settings"]``),
    ``None`` when there is no such file (train it), and an :class:`~lingonav.errors.OptionError`
    naming ``option``, the file and every differing field when its settings differ.

    ``read`` loads the file (default :func:`read_checkpoint`; a file that is not a checkpoint
    is a :class:`FormatError`)."""
    from lingonav.errors import OptionError

    p = Path(path)
    if not p.is_file():
        return None
    ck = (read or read_checkpoint)(p)
    saved = ck.get("meta", {}).get("settings")
    if not isinstance(saved, dict):
        raise FormatError("the checkpoint records no training settings (meta.settings), so it cannot be reused", path=p,
                          field="meta.settings", hint="retrain it, or remove it from the folder")  # fmt: skip
    diffs = settings_differences(saved, settings)
    if diffs:
        raise OptionError(option, f"{p} was trained with other settings: " + "; ".join(diffs)
                          + " (use the same options, or another folder)")  # fmt: skip
    return ck


def dataclass_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild dataclass ``cls`` from its ``dataclasses.asdict`` form (nested dataclasses, also
    optional ones (``X | None``), and lists back to tuples where the field is a tuple); unknown
    keys are a ``TypeError``."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {', '.join(unknown)}")
    return cls(**{k: field_from_plain(cls, k, v) for k, v in data.items()})


def field_from_plain(cls: type, name: str, value: Any) -> Any:
    """Field ``name`` of dataclass ``cls`` from its ``dataclasses.asdict`` / JSON form: a dict
    becomes the field's dataclass (also of an optional ``X | None`` field), a list a tuple where
    the field is a tuple; anything else is returned as it is. (What lets a checkpoint's
    ``task_config`` entries be passed as keywords: ``gym.make(id, **task_config)``.)"""
    import dataclasses
    import types
    import typing

    if not isinstance(value, (dict, list)):
        return value
    t = typing.get_type_hints(cls).get(name)
    origin = typing.get_origin(t)
    if origin in (typing.Union, types.UnionType) and isinstance(value, dict):
        t = next((a for a in typing.get_args(t) if dataclasses.is_dataclass(a)), t)
        origin = typing.get_origin(t)
    if dataclasses.is_dataclass(t) and isinstance(value, dict):
        return dataclass_from_dict(t, value)  # type: ignore[arg-type]
    if (t is tuple or origin is tuple) and isinstance(value, list):
        return tuple(value)
    return value


def task_config_from(task: str, data: dict[str, Any]) -> Any:
    """The config of ``task`` (its :attr:`~lingonav.tasks.registry.TaskSpec.config_type`, e.g.
    :class:`~lingonav.tasks.street.StreetConfig`) from a checkpoint's ``task_config`` dict: what a
    runner builds the task's batch with so the agent sees what it was trained on."""
    from lingonav.tasks.registry import get_task

    return dataclass_from_dict(get_task(task).config_type, dict(data))

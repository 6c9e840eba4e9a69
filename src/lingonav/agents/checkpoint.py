"""Self-describing agent checkpoints: one file that ``lingonav evaluate --agent PATH`` can run.

A checkpoint is a ``torch.save`` dict::

    {"format": "lingonav.agent", "version": 1,
     "kind": "bc",                      # which loader rebuilds the agent (AGENT_KINDS)
     "task": "pointnav",                # the task it was trained on
     "visual": {"sensors": ["depth"], "width": 32, "height": 32},   # what it must be shown
     "config": {...},                   # the model's config (dataclass as a dict)
     "state_dict": {...},               # the weights
     "meta": {...}}                     # anything else: trainer, steps, metrics

``AGENT_KINDS`` maps a kind to ``"module:function"``; the function takes the loaded dict
and a seed and returns an agent (:mod:`lingonav.tasks.loop`'s protocol). It is resolved at
run time, like a Gymnasium entry point, so trainers above this layer can register kinds.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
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
}


@dataclass(frozen=True)
class LoadedAgent:
    """An agent rebuilt from a checkpoint, with what it must be run on."""

    agent: Any
    kind: str
    task: str
    visual: dict[str, Any]
    meta: dict[str, Any]


def is_checkpoint_path(name: str) -> bool:
    """Whether an ``--agent`` value names a checkpoint file rather than a registered agent."""
    return name.endswith((".pt", ".pth")) or Path(name).is_file()


def checkpoint_dict(
    *, kind: str, task: str, config: dict[str, Any], state_dict: dict[str, Any], visual: dict[str, Any],
    meta: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The dict a trainer passes to ``torch.save`` (see the module docstring)."""
    if kind not in AGENT_KINDS:
        raise ValueError(f"unknown agent kind {kind!r}; known kinds: {', '.join(AGENT_KINDS)}")
    return {
        "format": FORMAT, "version": VERSION, "kind": kind, "task": task, "visual": dict(visual),
        "config": config, "state_dict": state_dict, "meta": dict(meta or {}),
    }  # fmt: skip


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


def load_agent(path: str | PathLike[str], *, seed: int = 0) -> LoadedAgent:
    """The agent saved in ``path``, ready for :func:`lingonav.tasks.loop.run_episodes`."""
    ck = read_checkpoint(path)
    module, _, fn = AGENT_KINDS[ck["kind"]].partition(":")
    agent = getattr(importlib.import_module(module), fn)(ck, seed)
    return LoadedAgent(agent, ck["kind"], ck["task"], dict(ck["visual"]), dict(ck.get("meta", {})))


def dataclass_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild dataclass ``cls`` from its ``dataclasses.asdict`` form (nested dataclasses, and
    lists back to tuples where the field is a tuple); unknown keys are a ``TypeError``."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise TypeError(f"{cls.__name__} has no field(s) {', '.join(unknown)}")
    kwargs = {}
    for k, v in data.items():
        t = hints.get(k)
        origin = typing.get_origin(t)
        if dataclasses.is_dataclass(t) and isinstance(v, dict):
            v = dataclass_from_dict(t, v)  # type: ignore[arg-type]
        elif (t is tuple or origin is tuple) and isinstance(v, list):
            v = tuple(v)
        kwargs[k] = v
    return cls(**kwargs)

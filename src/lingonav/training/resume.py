"""Resumable training: what a checkpoint must hold besides the weights, and the rule for reusing it.

A trainer's ``checkpoint.pt`` is an agent checkpoint (:mod:`lingonav.agents.checkpoint`) with
one more key, ``"training"``: the optimizer's state, the random streams (NumPy generator,
torch's global and the trainer's own generators), the progress counters (epoch or update and
environment steps), the log rows so far, and the trainer's full config. ``--resume`` (a
trainer's ``resume=True``) continues from it when the config matches; a checkpoint made with
another config is refused, naming the fields that differ, so two runs are never mixed.

Data-parallel runs (``torchrun``): rank 0 writes ``checkpoint.pt``; every rank also writes its
own random streams to ``training_state.rank<r>.pt`` beside it (:func:`save_rank_state`), and on
resume every rank reads the checkpoint and its own file (:func:`load_rank_state`), so each
continues its own episode draws and action samples.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lingonav.errors import FormatError, OptionError


def rng_state(np_rng: np.random.Generator | None = None, generator: torch.Generator | None = None) -> dict[str, Any]:
    """The random streams to save: the NumPy generator's, torch's global CPU (and CUDA) and ``generator``'s."""
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    if np_rng is not None:
        state["numpy"] = np_rng.bit_generator.state
    if generator is not None:
        state["generator"] = generator.get_state()
    return state


def restore_rng(state: Mapping[str, Any], np_rng: np.random.Generator | None = None,
                generator: torch.Generator | None = None) -> None:
    """Put back what :func:`rng_state` saved (into the same kinds of objects)."""
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    if np_rng is not None:
        np_rng.bit_generator.state = state["numpy"]
    if generator is not None:
        generator.set_state(state["generator"])


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out = []
        for k in dict.fromkeys([*old, *new]):
            out += _differences(old.get(k), new.get(k), f"{prefix}{k}.")
        return out
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} in the checkpoint, {new!r} asked"]


def config_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """The fields (dotted paths) where two config dicts differ, each as ``"field: OLD in the checkpoint, NEW asked"``."""
    return _differences(old, new)


def load_training_state(
    path: str | PathLike[str], config: Mapping[str, Any], *, ignore: tuple[str, ...] = ("device", "threads"),
    renamed: Mapping[str, str] | None = None,
) -> dict[str, Any] | None:
    """The checkpoint at ``path`` (weights in ``"state_dict"``, the rest in ``"training"``), or ``None`` when there is no file.

    ``config`` (the trainer config as a dict) must equal the one the checkpoint was made with,
    except for ``ignore`` (where the run happens, not what it computes). ``renamed`` maps a
    config field's old name to its new one (top level): a checkpoint made before the rename
    is read as if it had the new name (the returned ``training.config`` has the new names).

    Raises:
        FormatError: the file is not a resumable training checkpoint.
        OptionError: it was made with another config (the differing fields are named).
    """
    from lingonav.agents.checkpoint import read_checkpoint

    p = Path(path)
    if not p.is_file():
        return None
    ck = read_checkpoint(p)
    state = ck.get("training")
    if not isinstance(state, dict) or "config" not in state:
        raise FormatError("no training state to resume from (an agent-only checkpoint)", path=p, field="training",
                          hint="start without --resume, or give --out another directory")
    if renamed:
        state["config"] = {renamed.get(k, k) if renamed.get(k, k) not in state["config"] else k: v
                           for k, v in state["config"].items()}
    old = {k: v for k, v in state["config"].items() if k not in ignore}
    new = {k: v for k, v in dict(config).items() if k not in ignore}
    diff = _differences(old, new)
    if diff:
        raise OptionError("resume", f"{p} was made with another config ({'; '.join(diff[:4])}"
                          f"{f'; and {len(diff) - 4} more' if len(diff) > 4 else ''}): rerun with the same settings, "
                          "or give --out another directory")
    return ck


def rank_state_path(out_dir: str | PathLike[str], rank: int) -> Path:
    """``out_dir/training_state.rank<rank>.pt``: what a data-parallel rank keeps of its own (its random streams)."""
    return Path(out_dir) / f"training_state.rank{int(rank)}.pt"


def save_rank_state(out_dir: str | PathLike[str], rank: int, world_size: int, update: int,
                    np_rng: np.random.Generator | None = None, generator: torch.Generator | None = None) -> Path:
    """Write this rank's random streams (:func:`rng_state`) at ``update``, atomically, beside the checkpoint.

    Under ``torchrun`` every rank draws its own episodes and actions, so the one checkpoint that
    rank 0 writes cannot hold them all: each rank writes this file at every checkpoint.
    """
    path = rank_state_path(out_dir, rank)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"rank": int(rank), "world_size": int(world_size), "update": int(update),
                "rng": rng_state(np_rng, generator)}, tmp)  # fmt: skip
    tmp.replace(path)  # a crash mid-write keeps the previous one
    return path


def load_rank_state(out_dir: str | PathLike[str], rank: int, world_size: int, update: int) -> dict[str, Any]:
    """This rank's state from :func:`save_rank_state`, which must be of the checkpoint's ``update`` and ``world_size``.

    Raises:
        OptionError: the file is missing (this rank was given no output directory, or the run
            was not data-parallel), or it is of another update (a crash between the ranks'
            writes) or another number of processes.
    """
    path = rank_state_path(out_dir, rank)
    if not path.is_file():
        raise OptionError("resume", f"no {path}: under torchrun every rank must be given the output directory "
                          "(each resumes its own random streams from it)")
    state = torch.load(path, weights_only=False)
    if int(state.get("world_size", -1)) != int(world_size):
        raise OptionError("resume", f"{path} was written by a run of {state.get('world_size')} processes, "
                          f"this one has {world_size}: resume with the same number")
    if int(state.get("update", -1)) != int(update):
        raise OptionError("resume", f"{path} is of update {state.get('update')} and the checkpoint of update {update} "
                          "(the run stopped between the ranks' writes): start again with another --out")
    return state

"""Variable-length batching of trajectories for sequence models.

:class:`TrajectoryDataset` serves one trajectory per item; :func:`pad_collate` pads a list of
them to the batch's longest: observations with 0, action labels with -1 (the "ignore" value
of :func:`lingonav.agents.pointnav_models.masked_nll`), and returns a boolean ``mask``
(``True`` at real steps) and the ``lengths``. The previous-action input of step ``t`` is the
action taken at ``t - 1``, and ``start_token`` at ``t = 0``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from lingonav.agents.pointnav_models import NUM_POINTNAV_ACTIONS
from lingonav.training.demos import Trajectory

#: Padding values by field.
PAD_OBSERVATION = 0
PAD_ACTION = -1


class TrajectoryDataset(Dataset):
    """Trajectories as dicts of tensors: observation keys ``(T, ...)``, ``actions`` (expert
    labels), ``prev_actions`` (taken actions shifted right by one, ``start_token`` first)."""

    def __init__(self, trajectories: Sequence[Trajectory], start_token: int = NUM_POINTNAV_ACTIONS) -> None:
        self.trajectories = list(trajectories)
        self.start_token = start_token

    def __len__(self) -> int:
        return len(self.trajectories)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        t = self.trajectories[i]
        item = {k: torch.from_numpy(np.asarray(v, dtype=np.float32 if v.dtype == np.float16 else v.dtype)) for k, v in t.observations.items()}
        item["actions"] = torch.from_numpy(t.expert_actions.astype(np.int64))
        prev = np.concatenate([[self.start_token], t.taken_actions[:-1]]).astype(np.int64)
        item["prev_actions"] = torch.from_numpy(prev)
        return item


def pad_collate(items: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Pad a list of :class:`TrajectoryDataset` items to ``(B, T_max, ...)``.

    Returns every input key padded (``actions`` with -1, everything else with 0) plus
    ``mask`` ``(B, T_max)`` bool and ``lengths`` ``(B,)`` int64.
    """
    if not items:
        raise ValueError("cannot collate an empty batch")
    lengths = torch.tensor([len(it["actions"]) for it in items], dtype=torch.int64)
    t_max = int(lengths.max())
    out: dict[str, torch.Tensor] = {}
    for key in items[0]:
        first = items[0][key]
        pad = PAD_ACTION if key == "actions" else PAD_OBSERVATION
        buf = torch.full((len(items), t_max, *first.shape[1:]), pad, dtype=first.dtype)
        for b, it in enumerate(items):
            buf[b, : len(it[key])] = it[key]
        out[key] = buf
    out["mask"] = torch.arange(t_max)[None, :] < lengths[:, None]
    out["lengths"] = lengths
    return out

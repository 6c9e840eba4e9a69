"""TensorBoard logging of a trainer's log rows (the ``tensorboard`` extra: ``pip install 'lingonav[tensorboard]'``).

Every trainer logs one dataclass row per update or epoch (``log.csv``). :class:`TensorBoardLog`
is a ``log=`` callback that writes every numeric field of each row as a scalar named
``<prefix>/<field>`` (e.g. ``ppo/success``, ``ppo/spl``, ``ppo/policy_loss``) at the row's step
(``env_steps`` when the row has it, else its ``update``, else the row's index: behaviour
cloning's epochs counted across DAgger's phases), so runs are compared in
``tensorboard --logdir DIR`` on the same axis the paper plots.
"""

from __future__ import annotations

import math
from dataclasses import asdict, is_dataclass
from os import PathLike
from typing import Any

from lingonav.errors import OptionError

#: Fields used as the x axis, first one present wins (not logged as scalars).
STEP_FIELDS = ("env_steps", "update")


class TensorBoardLog:
    """A ``log=`` callback writing each row's numbers to a TensorBoard event file under ``log_dir``."""

    def __init__(self, log_dir: str | PathLike[str], prefix: str = "train") -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise OptionError("tensorboard", "needs the tensorboard package: pip install 'lingonav[tensorboard]'") from None
        self.writer = SummaryWriter(log_dir=str(log_dir))
        self.prefix = prefix
        self._rows = 0

    def __call__(self, row: Any) -> None:
        values = asdict(row) if is_dataclass(row) else dict(row)
        step = next((int(values[k]) for k in STEP_FIELDS if k in values), self._rows)
        self._rows += 1
        for key, v in values.items():
            if key in STEP_FIELDS or isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                continue
            self.writer.add_scalar(f"{self.prefix}/{key}", float(v), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

"""TensorBoard logging of a trainer's log rows (the ``tensorboard`` extra: ``pip install 'lingonav[tensorboard]'``).

Every trainer logs one dataclass row per update or epoch (``log.csv``). :class:`TensorBoardLog`
is a ``log=`` callback that writes every numeric field of each row as a scalar named
``<prefix>/<field>`` (e.g. ``ppo/success``, ``ppo/spl``, ``ppo/policy_loss``) at the row's step
(``env_steps`` when the row has it, else its ``update``, else the row's index: behaviour
cloning's epochs counted across DAgger's phases), so runs are compared in
``tensorboard --logdir DIR`` on the same axis the paper plots. ``step_field`` names the
counter explicitly for trainers whose rows count otherwise: ``"epoch"`` (the street seq2seq,
RoomNav IL, NAV-NF's scorers), ``"iteration"`` (RoomNav DAgger), ``"round"`` (RoomNav SIL).
Rows may be dataclasses or dicts.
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
    """A ``log=`` callback writing each row's numbers to a TensorBoard event file under ``log_dir``.

    Args:
        log_dir: the run's folder of event files.
        prefix: tag prefix (``<prefix>/<field>``).
        step_field: the row field that is the x axis (not logged as a scalar); ``None``: the
            first of :data:`STEP_FIELDS` the row has, else the row's index.
    """

    def __init__(self, log_dir: str | PathLike[str], prefix: str = "train", *, step_field: str | None = None) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise OptionError("tensorboard", "needs the tensorboard package: pip install 'lingonav[tensorboard]'") from None
        self.writer = SummaryWriter(log_dir=str(log_dir))
        self.prefix = prefix
        self.step_fields = STEP_FIELDS if step_field is None else (step_field,)
        self._rows = 0

    def __call__(self, row: Any) -> None:
        values = asdict(row) if is_dataclass(row) else dict(row)
        step = next((int(values[k]) for k in self.step_fields if k in values), self._rows)
        self._rows += 1
        for key, v in values.items():
            if key in self.step_fields or isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                continue
            self.writer.add_scalar(f"{self.prefix}/{key}", float(v), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> TensorBoardLog:  # noqa: PYI034  (typing.Self needs Python 3.11)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Where a trainer's tensors live: ``auto`` (CUDA when present, else CPU), ``cpu`` or ``cuda[:N]``.

Every trainer config has a ``device`` field read through :func:`resolve_device`; the
simulator always runs on the CPU, so observations are moved to the device once per step and
actions back once per step. :func:`process_group_backend` picks the ``torch.distributed``
backend from the device, not from what the machine has: NCCL needs CUDA tensors, so a CPU run
on a GPU machine must use gloo.
"""

from __future__ import annotations

import torch

from lingonav.errors import OptionError

DEVICES = ("auto", "cpu", "cuda")


def resolve_device(spec: str | torch.device = "auto", *, local_rank: int = 0) -> torch.device:
    """The :class:`torch.device` that ``spec`` names.

    ``"auto"`` is ``cuda:<local_rank>`` when CUDA is available, else ``cpu``; ``"cuda"``
    (without an index) is ``cuda:<local_rank>``, so each ``torchrun`` process takes its own GPU.

    Raises:
        OptionError: an unknown spec, or CUDA asked for on a machine without it.
    """
    if isinstance(spec, torch.device):
        spec = str(spec)
    text = str(spec).strip().lower()
    if text == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    if text == "cpu":
        return torch.device("cpu")
    if text == "cuda" or text.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise OptionError("device", f"{spec!r} asked for, but this torch has no CUDA device "
                              f"(torch {torch.__version__}, built {'with' if torch.backends.cuda.is_built() else 'without'} CUDA); "
                              "use --device cpu (or auto)")
        index = local_rank if text == "cuda" else text.split(":", 1)[1]
        if not str(index).isdigit() or int(index) >= torch.cuda.device_count():
            raise OptionError("device", f"{spec!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
        return torch.device(f"cuda:{int(index)}")
    raise OptionError("device", f"unknown device {spec!r}; use auto, cpu, cuda or cuda:N")


def process_group_backend(device: torch.device) -> str:
    """``"nccl"`` for CUDA tensors, ``"gloo"`` for CPU ones."""
    return "nccl" if device.type == "cuda" else "gloo"

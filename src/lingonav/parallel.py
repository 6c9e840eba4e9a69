"""One way to spread work: an executor with three backends.

- ``inprocess``: runs the tasks one after another in this process (debugging, tests).
- ``local``: a pool of worker processes on this machine (default: one per core).
- ``ray``: a Ray cluster (``address="auto"`` or ``"ray://host:10001"``), or a local Ray
  started for the run when no address is given. Ray is an optional extra:
  ``pip install lingonav[distributed]``.

Work is a list of independent tasks (in lingonav: one per scene). Every task writes its
own output atomically (write to a temporary name, then rename), so a crash or a lost
worker loses at most the tasks in flight; callers skip tasks whose output exists, so a
rerun does only what is missing. Results come back in task order whatever the backend,
which is what makes outputs identical across backends.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from lingonav.errors import OptionError

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("inprocess", "local", "ray")


def default_workers() -> int:
    """Cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class Executor:
    """Runs ``fn(task)`` for each task; see the module docstring for the backends.

    Args:
        backend: ``"inprocess"``, ``"local"`` or ``"ray"``.
        workers: processes (local) or concurrent tasks (ray); default: the number of cores.
        address: Ray cluster address; None starts a local Ray for the run.
    """

    def __init__(self, backend: str = "local", workers: int | None = None, address: str | None = None) -> None:
        if backend not in BACKENDS:
            raise OptionError("--backend", f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
        if workers is not None and workers < 1:
            raise OptionError("--workers", f"must be at least 1, got {workers}")
        self.backend = backend
        self.workers = workers or default_workers()
        self.address = address
        self._pool: ProcessPoolExecutor | None = None
        self._ray_started = False

    def __repr__(self) -> str:
        return f"Executor({self.backend!r}, workers={self.workers})"

    def __enter__(self) -> Executor:
        """Keep the worker pool (or the local Ray) alive across :meth:`map` calls until exit."""
        if self.backend == "local" and self.workers > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.workers)
        elif self.backend == "ray":
            self._ray_started = self._init_ray()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._ray_started:
            import_ray().shutdown()
            self._ray_started = False

    def _init_ray(self) -> bool:
        ray = import_ray()
        if ray.is_initialized():
            return False
        if self.address is None:
            ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=self.address, log_to_driver=False)
        return True

    def map(self, fn: Callable[[T], R], tasks: Sequence[T], on_done: Callable[[int, R], None] | None = None) -> list[R]:
        """``[fn(t) for t in tasks]``, in task order; ``on_done(i, result)`` as each finishes."""
        if not tasks:
            return []
        if self.backend == "inprocess" or (self.backend == "local" and self.workers == 1):
            out = []
            for i, t in enumerate(tasks):
                r = fn(t)
                if on_done is not None:
                    on_done(i, r)
                out.append(r)
            return out
        if self.backend == "local":
            return self._map_local(fn, tasks, on_done)
        return self._map_ray(fn, tasks, on_done)

    def _map_local(self, fn: Callable[[T], R], tasks: Sequence[T], on_done: Callable[[int, R], None] | None) -> list[R]:
        results: list[Any] = [None] * len(tasks)
        pool = self._pool or ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)))
        try:
            futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    i = futures[f]
                    results[i] = f.result()
                    if on_done is not None:
                        on_done(i, results[i])
        finally:
            if pool is not self._pool:
                pool.shutdown()
        return results

    def _map_ray(self, fn: Callable[[T], R], tasks: Sequence[T], on_done: Callable[[int, R], None] | None) -> list[R]:
        ray = import_ray()
        started_here = self._init_ray()
        try:
            remote = ray.remote(num_cpus=1)(fn)
            refs = [remote.remote(t) for t in tasks]
            index = {r: i for i, r in enumerate(refs)}
            results: list[Any] = [None] * len(tasks)
            pending = list(refs)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    i = index[ref]
                    results[i] = ray.get(ref)
                    if on_done is not None:
                        on_done(i, results[i])
            return results
        finally:
            if started_here:
                ray.shutdown()


def import_ray() -> Any:
    """Import Ray, or explain how to install it."""
    try:
        import ray
    except ImportError:
        raise OptionError(
            "--backend", "the ray backend needs Ray: pip install 'lingonav[distributed]' (or pip install ray)"
        ) from None
    return ray


def atomic_write_bytes(path: os.PathLike[str] | str, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename (readers never see half a file)."""
    from pathlib import Path

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    tmp.replace(p)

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

Failure: an error raised by a task (a :class:`~lingonav.errors.LingonavError` survives
pickling) is re-raised in the caller as the same error it gives in-process, and the tasks
not yet started are cancelled. Local workers watch their parent and exit when it dies (a
``kill -9`` of the command leaves no orphans). A Ray ``address`` where nothing listens fails
within seconds (:func:`check_ray_address`), one that listens but does not connect within
:data:`RAY_CONNECT_TIMEOUT_S` seconds, both with an :class:`~lingonav.errors.OptionError`.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from lingonav.errors import OptionError

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("inprocess", "local", "ray")
#: Seconds a Ray cluster address has to answer before the run fails.
RAY_CONNECT_TIMEOUT_S = 20.0
#: Seconds between a local worker's checks that its parent is alive.
PARENT_POLL_S = 1.0


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)  # the parent died (kill -9): do not keep writing shards or idling


def _worker_init(parent: int) -> None:
    """Initializer of local workers: exit as soon as the parent process is gone; leave Ctrl-C to
    the parent (which cancels what has not started), so a worker prints no traceback of its own;
    one torch thread when the parent had imported PyTorch (see below)."""
    import signal

    if os.getppid() != parent:  # pragma: no cover - the parent died before we started
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="lingonav-parent-watch").start()
    # A worker forked from a process that already ran PyTorch inherits its OpenMP thread pool
    # without the threads, and its first parallel op waits for them forever (e.g. a NAV-NF run
    # whose parent trained ROAM's navigator). One intra-op thread needs no pool (the workers are
    # the parallelism); a worker that imports PyTorch itself is left alone.
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _new_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=workers, initializer=_worker_init, initargs=(os.getpid(),))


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
            self._pool = _new_pool(self.workers)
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
        if self.address is not None:
            check_ray_address(self.address)  # before importing Ray: fail in seconds, not after its retries
        ray = import_ray()
        if ray.is_initialized():
            return False
        if self.address is None:
            ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=False)
        else:
            _call_with_timeout(
                lambda: ray.init(address=self.address, log_to_driver=False), RAY_CONNECT_TIMEOUT_S,
                OptionError("--address", f"the Ray cluster at {self.address!r} did not accept a connection within "
                            f"{RAY_CONNECT_TIMEOUT_S:.0f} s (is it running? `ray status` on the head node)"),
            )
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
        pool = self._pool or _new_pool(min(self.workers, len(tasks)))
        futures: dict[Any, int] = {}
        try:
            futures = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(finished, key=futures.__getitem__):
                    i = futures[f]
                    results[i] = f.result()
                    if on_done is not None:
                        on_done(i, results[i])
        except BaseException:
            for f in futures:  # a failed task (or Ctrl-C): do not start the rest
                f.cancel()
            raise
        finally:
            if pool is not self._pool:
                pool.shutdown(cancel_futures=True)
        return results

    def _map_ray(self, fn: Callable[[T], R], tasks: Sequence[T], on_done: Callable[[int, R], None] | None) -> list[R]:
        started_here = self._init_ray()
        ray = import_ray()
        try:
            remote = ray.remote(num_cpus=1)(fn)
            refs = [remote.remote(t) for t in tasks]
            index = {r: i for i, r in enumerate(refs)}
            results: list[Any] = [None] * len(tasks)
            pending = list(refs)
            try:
                while pending:
                    ready, pending = ray.wait(pending, num_returns=1)
                    for ref in ready:
                        i = index[ref]
                        try:
                            results[i] = ray.get(ref)
                        except ray.exceptions.RayTaskError as e:
                            cause = getattr(e, "cause", None)
                            if isinstance(cause, Exception):
                                raise cause from None  # the task's own error, as in-process
                            raise
                        if on_done is not None:
                            on_done(i, results[i])
            except BaseException:
                for ref in pending:
                    ray.cancel(ref)
                raise
            return results
        finally:
            if started_here:
                ray.shutdown()


def _call_with_timeout(fn: Callable[[], Any], timeout: float, error: Exception) -> Any:
    """``fn()`` in a daemon thread; ``error`` is raised when it has not returned within ``timeout`` s."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            box["error"] = e

    t = threading.Thread(target=run, daemon=True, name="lingonav-timeout")
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise error
    if "error" in box:
        raise box["error"]
    return box.get("value")


def check_ray_address(address: str, timeout: float = 3.0) -> None:
    """Fail fast (:class:`OptionError` naming ``--address``) when nothing listens at a Ray address.

    ``"auto"`` / ``"local"`` are left to Ray; ``"host:port"`` and ``"ray://host:port"`` must
    accept a TCP connection within ``timeout`` seconds.
    """
    import socket

    if address in ("auto", "local"):
        return
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = rest.rstrip("/").rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise OptionError("--address", f"expected host:port, ray://host:port or auto, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port_text)), timeout=timeout):
            pass
    except OSError as e:
        raise OptionError(
            "--address", f"no Ray cluster answers at {address!r} ({e.strerror or type(e).__name__}); "
            "start one with `ray start --head`, or leave --address out to start a local Ray"
        ) from None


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

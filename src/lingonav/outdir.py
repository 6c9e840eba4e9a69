"""Output directories that are never mixed, never written by two runs at once, and resumable.

Every command that writes a directory of results (``dataset generate``, ``evaluate``) uses
:func:`claim`:

* **Settings.** The directory records the settings it was made with in a small JSON file
  (``settings.json``: the command and what decides its content, e.g. task, agent, split, data,
  seed). A rerun with the same settings resumes; with other settings it refuses, naming what
  is there and what differs, or, with ``force=True`` (``--force``), removes what the earlier
  run wrote and starts clean. Nothing is ever mixed.
* **Lock.** ``.lingonav.lock`` is held (``flock``) for the whole run: a second run into the
  same directory fails at once, naming the process that holds it. The lock goes away with
  its process, also after ``kill -9``, so a crashed run never blocks the next one.
* **Logs.** :func:`read_log` reads a JSON Lines log of results, repairing (and reporting) a
  last line cut off by a crash.
* **Temporary files.** Files written atomically (``.<name>.<pid>.tmp``, ``<name>.tmp``) that
  a crash left behind are removed by the next run.

This module imports only :mod:`lingonav.errors`, so any layer may use it.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.errors import FormatError, OutputError

SETTINGS_FILE = "settings.json"
SETTINGS_FORMAT = "lingonav.settings"
LOCK_FILE = ".lingonav.lock"


def check_output_dir(path: str | PathLike[str], option: str = "--out") -> Path:
    """``path`` as a directory to write into: created if missing; :class:`OutputError` if it cannot be.

    Refuses an existing file, a parent that is a file, and a directory that is not writable
    (naming which), instead of the traceback ``mkdir`` would give.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(p, "is a file, not a directory", hint=f"give {option} a directory")
    q = p
    while not q.exists() and q != q.parent:
        q = q.parent
    if q.exists() and not q.is_dir():
        raise OutputError(p, f"cannot be created: {q} is a file", hint=f"give {option} another directory")
    if q.exists() and not os.access(q, os.W_OK | os.X_OK):
        raise OutputError(p, f"cannot write into {q} (permission denied)", hint=f"give {option} a writable directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(p, f"cannot be created ({e.strerror or e})", hint=f"give {option} another directory") from None
    return p


def read_settings(root: str | PathLike[str]) -> dict[str, Any] | None:
    """The settings recorded in ``root/settings.json`` (``None`` if there are none)."""
    p = Path(root) / SETTINGS_FILE
    if not p.exists():
        return None
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FormatError(f"not valid JSON ({e})", path=p, hint="delete it, or rerun with --force to start clean") from None
    if not isinstance(d, dict) or d.get("format") != SETTINGS_FORMAT:
        raise FormatError(f"not a lingonav settings file (expected \"format\": \"{SETTINGS_FORMAT}\")", path=p, field="format",
                          hint="delete it, or rerun with --force to start clean")
    for key, typ in (("kind", str), ("settings", dict)):
        if not isinstance(d.get(key), typ):
            raise FormatError(f"expected {'a string' if typ is str else 'an object'}", path=p, field=key,
                              hint="delete it, or rerun with --force to start clean")
    return d


def _show(v: Any) -> str:
    return json.dumps(v, sort_keys=True) if not isinstance(v, str) else repr(v)


def describe_difference(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """``"agent: 'random' here, 'expert' asked; seed: 0 here, 1 asked"`` for the keys that differ."""
    keys = [k for k in dict.fromkeys([*old, *new]) if old.get(k) != new.get(k)]
    return "; ".join(f"{k}: {_show(old.get(k))} here, {_show(new.get(k))} asked" for k in keys)


def _clean_tmp(root: Path, dirs: Iterable[str]) -> list[Path]:
    removed = []
    for d in (root, *(root / x for x in dirs)):
        if not d.is_dir():
            continue
        for p in d.iterdir():
            if p.is_file() and (p.name.endswith(".tmp")) and p.name != LOCK_FILE:
                try:
                    p.unlink()
                    removed.append(p)
                except OSError:
                    pass
    return removed


class Claim:
    """What :func:`claim` found: whether the run resumes, what was removed, what was cleaned."""

    def __init__(self, root: Path, resumed: bool, removed: list[str], cleaned: list[Path]) -> None:
        self.root = root
        self.resumed = resumed  # the directory already held this run's settings
        self.removed = removed  # what --force deleted
        self.cleaned = cleaned  # stale temporary files deleted


def try_lock(path: str | PathLike[str]) -> int | None:
    """Take an exclusive ``flock`` on ``path`` (created if missing) without waiting: the open
    descriptor that holds it, or ``None`` when another process holds it. The kernel drops the
    lock when the holder's descriptor closes, its process exits or is killed, so a lock is never
    stale. Give it back with :func:`unlock`; the file stays (removing a lock file while another
    process may be opening it would let two processes hold "the" lock)."""
    import fcntl

    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def unlock(fd: int) -> None:
    """Give back a lock taken by :func:`try_lock`."""
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


@contextmanager
def lock_dir(root: str | PathLike[str]) -> Iterator[Path]:
    """Hold ``root/.lingonav.lock`` (exclusive, non-blocking) while the block runs.

    Raises:
        OutputError: another process holds it (its pid and command are named).
    """
    p = Path(root) / LOCK_FILE
    fd = try_lock(p)
    if fd is None:
        try:
            holder = p.read_text(encoding="utf-8", errors="replace").strip()
        except OSError:
            holder = ""
        raise OutputError(
            root, f"another lingonav run is writing here ({holder or 'another process'})",
            hint="wait for it to finish, or give --out another directory",
        )
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}".encode(), 0)
        yield p
    finally:
        os.ftruncate(fd, 0)  # an idle lock file is empty (a finished directory's bytes do not name a pid)
        unlock(fd)


def claim(
    root: Path,
    kind: str,
    settings: Mapping[str, Any],
    *,
    force: bool = False,
    owned: Iterable[str] = (),
    legacy: Mapping[str, Any] | None = None,
    tmp_dirs: Iterable[str] = (),
) -> Claim:
    """Check (or record) that ``root`` holds a ``kind`` run made with ``settings``; call under :func:`lock_dir`.

    Args:
        kind: ``"dataset"`` or ``"run"`` (a directory of one kind is never reused as the other).
        settings: what decides the directory's content (JSON values).
        force: on a mismatch, delete ``owned`` (the files and folders this kind of run
            writes, relative to ``root``) and start clean instead of refusing.
        owned: see ``force``.
        legacy: the settings of a directory written before settings files existed (read from
            its other files by the caller), or ``None``.
        tmp_dirs: sub-folders whose stale ``*.tmp`` files are removed.

    Raises:
        OutputError: the directory holds another kind of run or other settings (without ``force``).
    """
    settings = json.loads(json.dumps(dict(settings)))  # plain JSON values, as they will be read back
    have = read_settings(root)
    old_kind, old = (have["kind"], have["settings"]) if have is not None else (kind, legacy)
    removed: list[str] = []
    resumed = old is not None
    if old is not None and (old_kind != kind or old != settings):
        what = (f"a lingonav {old_kind} directory" if old_kind != kind else
                f"a {kind} made with other settings ({describe_difference(old, settings)})")
        if not force:
            raise OutputError(root, f"already holds {what}",
                              hint="rerun with the same settings to resume, give --out another directory, "
                              "or add --force to delete it and start clean")
        for name in owned:
            p = root / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
                removed.append(name + "/")
            elif p.exists() or p.is_symlink():
                p.unlink()
                removed.append(name)
        resumed = False
    if have is None or removed or old != settings:
        from lingonav import __version__

        doc = {"format": SETTINGS_FORMAT, "version": 1, "kind": kind, "lingonav": __version__, "settings": settings}
        tmp = root / f".{SETTINGS_FILE}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        tmp.replace(root / SETTINGS_FILE)
    cleaned = _clean_tmp(root, tmp_dirs)
    return Claim(root, resumed and not removed, removed, cleaned)


def read_log(
    path: str | os.PathLike[str], *, repair: bool = True, notes: list[str] | None = None,
) -> list[dict[str, Any]]:
    """Results already in a JSON Lines log.

    A last line cut off by a crash (no final newline, not valid JSON) is dropped and, with
    ``repair``, cut from the file so that appending continues cleanly; ``notes`` (when given)
    gets one line saying so, for the command to print. A bad line anywhere else, or a record
    that is not an object with an ``episode_id``, is an error naming the line.
    """
    p = Path(path)
    if not p.exists():
        return []
    raw = p.read_bytes()
    complete, sep, tail = raw.rpartition(b"\n")
    body = complete.split(b"\n") if complete else []
    out: list[dict[str, Any]] = []

    def check(rec: Any, k: int) -> dict[str, Any]:
        if not isinstance(rec, dict) or not isinstance(rec.get("episode_id"), str):
            raise FormatError(f"line {k} is not a result record (an object with an 'episode_id')", path=p,
                              record=len(out), field="episode_id")
        return rec

    for k, line in enumerate(body):
        if line.strip():
            try:
                rec = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise FormatError(f"line {k + 1} is not valid JSON", path=p, record=len(out),
                                  hint="only a cut-off last line is repaired; fix or delete this file") from None
            out.append(check(rec, k + 1))
    if tail.strip():
        try:
            out.append(check(json.loads(tail), len(body) + 1))
            if repair:
                with open(p, "ab") as f:
                    f.write(b"\n")
        except (json.JSONDecodeError, UnicodeDecodeError):
            if notes is not None:
                done = "cut it off; that episode runs again" if repair else "left it out (the file is unchanged)"
                notes.append(f"{p}: the last line ({len(tail)} bytes) was cut off by an interrupted run; {done}")
            if repair:
                with open(p, "r+b") as f:
                    f.truncate(len(complete) + len(sep))
    return out

"""Error types that say what went wrong, where, and how to fix it.

Every error lingonav raises on purpose is a :class:`LingonavError`. They all survive
:mod:`pickle` with their message and fields (a worker process's error reaches the parent,
and the user, as the same clean message it gives in-process): :class:`LingonavError`
remembers the arguments it was constructed with and rebuilds itself from them, whatever
``__init__`` signature a subclass defines.
"""

from __future__ import annotations

from os import PathLike
from typing import Any


def _rebuild(cls: type[BaseException], args: tuple[Any, ...], kwargs: dict[str, Any]) -> BaseException:
    """Unpickling helper: ``cls(*args, **kwargs)`` (the state is restored by pickle afterwards)."""
    return cls(*args, **kwargs)


class LingonavError(Exception):
    """Base class of every error lingonav raises on purpose.

    Subclasses may take any ``__init__`` arguments: the ones given at construction are
    kept (``_init_args``) so that :meth:`__reduce__` can rebuild the error in another
    process (``pickle``, ``ProcessPoolExecutor``, Ray). Attributes set later are carried
    too (the instance ``__dict__`` is the pickled state).
    """

    def __new__(cls, *args: Any, **kwargs: Any) -> LingonavError:
        self = super().__new__(cls, *args)
        self._init_args = (args, kwargs)
        return self

    def __reduce__(self) -> tuple[Any, ...]:
        args, kwargs = getattr(self, "_init_args", (self.args, {}))
        state = {k: v for k, v in self.__dict__.items() if k != "_init_args"}
        return (_rebuild, (type(self), tuple(args), dict(kwargs)), state or None)


class FormatError(LingonavError, ValueError):
    """A file that cannot be read as the format it claims to be.

    The message names the file, the record (index or id) and the field when known,
    and, where there is one, the fix.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        record: int | str | None = None,
        field: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.record = record
        self.field = field
        self.hint = hint
        where = []
        if self.path is not None:
            where.append(self.path)
        if record is not None:
            where.append(f"record {record}")
        if field is not None:
            where.append(f"field {field!r}")
        text = (": ".join([", ".join(where), message]) if where else message)
        if hint:
            text += f" ({hint})"
        super().__init__(text)


class OptionError(LingonavError, ValueError):
    """Options that cannot be satisfied (the message names the option)."""

    def __init__(self, option: str, message: str) -> None:
        self.option = option
        self.message = message
        super().__init__(f"option {option!r}: {message}")


class OutputError(LingonavError):
    """An output location (``--out``) that cannot be used as asked: it holds something else,
    another run is writing it, or it is not a writable directory. The message says what is
    there and how to go on (``--force``, another ``--out``)."""

    def __init__(self, path: str | PathLike[str], message: str, *, hint: str | None = None) -> None:
        self.path = str(path)
        self.message = message
        self.hint = hint
        super().__init__(f"{self.path}: {message}" + (f" ({hint})" if hint else ""))


class RunAborted(LingonavError):
    """A run stopped on purpose before it finished (too many failures in a row, a limit)."""

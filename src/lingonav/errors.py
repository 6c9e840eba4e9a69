"""Error types that say what went wrong, where, and how to fix it."""

from __future__ import annotations

from os import PathLike


class LingonavError(Exception):
    """Base class of every error lingonav raises on purpose."""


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
        super().__init__(f"option {option!r}: {message}")

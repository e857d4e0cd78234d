"""``DataError``: invalid trial data or frame configuration, naming the file, trial, row and field."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DataError"]


class DataError(ValueError):
    """Invalid trial data or frame configuration.

    The message reads ``"<file>, trial '<id>', row <n>, field '<name>': <what is wrong>"`` with the parts
    that apply; they are also attributes ``file``, ``trial``, ``row`` (1-based line number in a CSV, 1-based
    sample index elsewhere) and ``field``.
    """

    def __init__(
        self,
        file: str | Path,
        reason: str,
        *,
        trial: str | None = None,
        row: int | None = None,
        field: str | None = None,
    ):
        self.file, self.reason, self.trial, self.row, self.field = str(file), reason, trial, row, field
        where = [self.file]
        if trial is not None:
            where.append(f"trial {trial!r}")
        if row is not None:
            where.append(f"row {row}")
        if field is not None:
            where.append(f"field {field!r}")
        super().__init__(f"{', '.join(where)}: {reason}")

    def __reduce__(self):
        return _rebuild_error, (self.file, self.reason, self.trial, self.row, self.field)


def _rebuild_error(file, reason, trial, row, field) -> DataError:
    return DataError(file, reason, trial=trial, row=row, field=field)

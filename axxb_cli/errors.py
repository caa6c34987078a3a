"""User-facing errors, by kind, under one base class :class:`AxxbError`.

Each error is one line that names the source (file, row, topic or frame where it
applies), says what is wrong and, where possible, what to do. What to do often means
an option: a hint names it as a ``{field}`` of :class:`~axxb_cli.calibration.CalibrationOptions`
(``"pass {time_offset}"``), which ``str(err)`` renders as the keyword (``time_offset``)
and the CLI as its flag (``--time-offset``, :meth:`AxxbError.render`). Messages speak of
quantities; only the hint names options.

The CLI prints an error without a traceback and exits with status 1
(:class:`UsageError`: 2).
"""

from __future__ import annotations

import string
from collections.abc import Callable

#: The hint fields of an error: option names of ``CalibrationOptions`` and the CLI.
_FORMATTER = string.Formatter()


def _keyword(name: str) -> str:
    return name


class AxxbError(Exception):
    """A problem with the user's input or data that the user can act on.

    Attributes:
        message: what is wrong, one line, without the hint.
        source: the file (and topic / frames / row) it is about, when known.
        hint: what to do, possibly naming options as ``{name}`` fields (see the module
            docstring); None when there is nothing to suggest.
    """

    def __init__(self, message: str, *, source: str | None = None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.source = source
        self.hint = hint

    @property
    def options(self) -> list[str]:
        """The options the hint names (``CalibrationOptions`` field names)."""
        if not self.hint:
            return []
        return [field for _, field, _, _ in _FORMATTER.parse(self.hint) if field]

    def render(self, option_name: Callable[[str], str] = _keyword) -> str:
        """The message with its hint, the hint's options spelled by ``option_name``.

        ``str(err)`` uses the keyword names; the CLI passes a function that returns flags.
        """
        if not self.hint:
            return self.message
        names = {field: option_name(field) for field in self.options}
        return f"{self.message}; {self.hint.format_map(names)}"

    def __str__(self) -> str:
        return self.render()


class ReadError(AxxbError):
    """A file or log cannot be read as asked (missing, damaged, wrong topic or frames)."""


class DegenerateMotionError(AxxbError):
    """The motions cannot determine X (too few, single-axis, coinciding eigenvalues)."""


class SyncError(AxxbError):
    """The two streams cannot be put on one clock (no overlap, no usable offset)."""


class UsageError(AxxbError):
    """An option value that makes no sense (unknown method, a bad combination)."""


__all__ = ["AxxbError", "DegenerateMotionError", "ReadError", "SyncError", "UsageError"]

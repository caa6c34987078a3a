"""User-facing errors, by kind, under one base class :class:`AxxbError`.

Each error is one line that names the source (file, row, topic or frame where it
applies), says what is wrong and, where possible, what to do. What to do often means
an option: a message names it by :func:`option` (``f"pass {option('time_offset')}"``),
which ``str(err)`` renders as the keyword (``time_offset``, ``sync='auto'``) and the CLI
as its flag (``--time-offset``, ``--sync auto``; :meth:`AxxbError.render`).

The CLI prints an error on one line without a traceback and exits with status 1.
"""

from __future__ import annotations

from collections.abc import Callable

#: Delimits an option reference inside a message (never part of a path or a name).
_MARK = "\x1f"


def option(name: str, value: object = "") -> str:
    """A reference to option ``name`` (a ``CalibrationOptions`` field or a reader
    keyword), optionally with a value, for use inside an error message or hint:
    ``f"pass {option('time_offset')}"``. Rendered by :meth:`AxxbError.render`."""
    return f"{_MARK}{name}={value}{_MARK}"


def keyword_option(name: str, value: str) -> str:
    """An option as a Python keyword: ``time_offset``, ``sync='auto'``, ``start=5000``."""
    if not value:
        return name
    try:
        float(value)
    except ValueError:
        return f"{name}={value}" if value in ("True", "False") else f"{name}={value!r}"
    return f"{name}={value}"


def flag_option(name: str, value: str = "") -> str:
    """An option as the CLI's flag: ``--time-offset``, ``--sync auto``, ``--invert-b``
    (boolean flags without their value), ``--no-robust``."""
    spelled = "--" + name.replace("_", "-")
    if value == "False":
        return "--no-" + name.replace("_", "-") if name == "robust" else f"without {spelled}"
    if value and value != "True":
        return f"{spelled} {value}"
    return spelled


def both_spellings(name: str, value: str = "") -> str:
    """An option for text both the CLI and the library show (warnings): the flag, then
    the keyword: ``--bootstrap-scheme independent (bootstrap_scheme='independent')``."""
    return f"{flag_option(name, value)} ({keyword_option(name, value)})"


#: The two inversion options, as warnings name them (both spellings).
INVERSIONS = "--invert-a/--invert-b (invert_a/invert_b)"


def render_options(text: str, spell: Callable[[str, str], str] = keyword_option) -> str:
    """``text`` with every :func:`option` reference spelled by ``spell(name, value)``."""
    if _MARK not in text:
        return text
    parts = text.split(_MARK)
    for k in range(1, len(parts), 2):
        name, _, value = parts[k].partition("=")
        parts[k] = spell(name, value)
    return "".join(parts)


class AxxbError(Exception):
    """A problem with the user's input or data that the user can act on.

    Attributes:
        message: what is wrong, one line, without the hint.
        source: the file (and topic / frames / row) it is about, when known.
        hint: what to do, or None when there is nothing to suggest.

    Message and hint may name options by :func:`option`; ``str(err)`` spells them as
    Python keywords, the CLI as flags (:meth:`render`).
    """

    def __init__(self, message: str, *, source: str | None = None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.source = source
        self.hint = hint

    @property
    def options(self) -> list[str]:
        """The options the message and hint name."""
        text = f"{self.message}{self.hint or ''}"
        return [part.partition("=")[0] for part in text.split(_MARK)[1::2]]

    def render(self, spell: Callable[[str, str], str] = keyword_option) -> str:
        """The message with its hint, each option spelled by ``spell(name, value)``.

        ``str(err)`` uses :func:`keyword_option` (``time_offset``, ``sync='auto'``); the
        CLI passes a function that spells flags (``--time-offset``, ``--sync auto``).
        """
        text = self.message if not self.hint else f"{self.message}; {self.hint}"
        return render_options(text, spell)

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


__all__ = [
    "AxxbError",
    "DegenerateMotionError",
    "ReadError",
    "SyncError",
    "UsageError",
    "option",
]

"""The one exception type for user-facing errors."""

from __future__ import annotations


class AxxbError(Exception):
    """A problem with the user's input or data that the user can act on.

    The message is a single line that names the file (and row, topic or frame
    where it applies), says what is wrong and, where possible, what to do.
    The CLI prints it without a traceback and exits with status 1.
    """

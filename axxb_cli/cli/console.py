"""Small helpers for what the commands print and write, and the guarded stdout.

:func:`guard_stdout` (called by the command group for every run) puts a thin wrapper in
``sys.stdout``: a write or flush that fails because stdout is closed (``>&-``), full
(``> /dev/full``) or broken by an I/O error raises :class:`StdoutError`, which the group
reports as one ``axxb: error:`` line with exit code 1, instead of an internal error or a
silently lost result. A broken pipe (``| head``) stays a BrokenPipeError (a quiet exit).
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Iterable
from typing import Any

import click

from axxb_cli.errors import AxxbError
from axxb_cli.io import stdstreams


class StdoutError(AxxbError):
    """The result could not be written to stdout (closed, full, I/O error)."""


def _stdout_message(err: OSError | None) -> str:
    if err is None or err.errno == errno.EBADF:
        return (
            "cannot write the result to stdout: it is closed; redirect stdout to a file or "
            "give -o FILE"
        )
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return (
            "cannot write the result to stdout: no space left on the device it goes to; "
            "free some space, redirect stdout elsewhere or give -o FILE"
        )
    return f"cannot write the result to stdout: {err.strerror or err}; give -o FILE"


class GuardedStdout:
    """``sys.stdout`` whose write / flush failures raise :class:`StdoutError`.

    ``stream`` None (Python found descriptor 1 closed at start-up) makes every write fail.
    Everything else is delegated to the wrapped stream.
    """

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        if self._stream is None:
            if not text:
                return 0
            raise StdoutError(_stdout_message(None))
        try:
            return int(self._stream.write(text))
        except BrokenPipeError:
            raise
        except OSError as err:
            raise StdoutError(_stdout_message(err)) from None

    def flush(self) -> None:
        if self._stream is None:
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as err:
            raise StdoutError(_stdout_message(err)) from None
        except ValueError:  # flushed after close: nothing left to write
            pass

    def isatty(self) -> bool:
        return bool(self._stream is not None and self._stream.isatty())

    @property
    def wrapped(self) -> Any:
        return self._stream

    def __getattr__(self, name: str) -> Any:
        if self._stream is None:
            raise AttributeError(name)
        return getattr(self._stream, name)


def guard_stdout() -> None:
    """Occupy closed standard descriptors and wrap ``sys.stdout`` (see the module doc)."""
    closed = stdstreams.guard_standard_streams()
    if isinstance(sys.stdout, GuardedStdout):
        return
    stream = None if sys.stdout is None or 1 in closed else sys.stdout
    sys.stdout = GuardedStdout(stream)


def flush_stdout() -> None:
    """Flush stdout now, so that a failure is reported rather than lost at exit."""
    stream = sys.stdout
    if stream is not None:
        stream.flush()


def warn(messages: Iterable[str]) -> None:
    """Print each warning on stderr as ``axxb: warning: ...``."""
    for message in messages:
        click.echo(f"axxb: warning: {message}", err=True)


def note(message: str) -> None:
    """An informational line on stderr (what was written where)."""
    click.echo(f"axxb: {message}", err=True)


def result_format(output: str | None, fmt: str | None) -> str:
    """yaml / json from an explicit --format, else from -o's extension, else yaml.

    An output without a known extension is a usage error, except a character device, a
    FIFO or ``/dev/stdout`` (written through, as stdout): yaml.
    """
    from axxb_cli.io.writers import format_from_path, resolve_output

    if fmt:
        return fmt
    if output and output != "-":
        detected = format_from_path(output)
        if detected is None and _is_stream_target(output, resolve_output):
            return "yaml"  # /dev/stdout, /dev/null, a FIFO: as for stdout
        if detected is None:
            raise click.BadParameter(
                f"cannot tell the format of {output!r} from its extension; use .yaml, .yml "
                "or .json, or pass --format",
                param_hint="'-o' / '--output'",
            )
        return detected
    return "yaml"


def _is_stream_target(output: str, resolve: Any) -> bool:
    try:
        return bool(resolve(output).kind != "file")
    except AxxbError:
        return False


def emit(text: str | bytes, output: str | None) -> None:
    """Write ``text`` (or bytes) atomically to ``output``, or to stdout when it is None or '-'."""
    if output and output != "-":
        from axxb_cli.io.writers import write_atomic

        written = write_atomic(output, text)
        followed = os.path.abspath(output) != os.path.abspath(written)
        note(f"wrote {output} (the link's target {written})" if followed else f"wrote {output}")
    else:
        click.echo(text, nl=False)

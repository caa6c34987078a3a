"""Progress on stderr, only when stderr is a terminal (nothing in pipes, logs and tests).

* :func:`status`: a one-line status ("reading run.bag ...") erased when the step ends;
* :class:`Counter`: a callable progress sink ``progress(done)`` (the bootstrap's) drawn as
  ``label k/N`` on one line.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import TextIO


def interactive(stream: TextIO | None = None) -> bool:
    """True when ``stream`` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def status(text: str, enabled: bool = True) -> Iterator[None]:
    """Show ``axxb: TEXT ...`` on stderr while the block runs (terminals only)."""
    if not (enabled and interactive()):
        yield
        return
    line = f"axxb: {text} ..."
    sys.stderr.write(line)
    sys.stderr.flush()
    try:
        yield
    finally:
        sys.stderr.write("\r" + " " * len(line) + "\r")
        sys.stderr.flush()


class Counter:
    """``progress(done)`` sink drawing ``axxb: LABEL k/N`` on one stderr line."""

    def __init__(self, label: str, total: int | None, stream: TextIO | None = None) -> None:
        self.label = label
        self.total = total
        self.done = 0
        self.stream = sys.stderr if stream is None else stream
        self.width = 0

    def __call__(self, done: int) -> None:
        self.done += int(done)
        of = f"/{self.total}" if self.total else ""
        line = f"axxb: {self.label} {self.done}{of}"
        self.width = max(self.width, len(line))
        self.stream.write("\r" + line.ljust(self.width))
        self.stream.flush()

    def close(self) -> None:
        if self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()


@contextlib.contextmanager
def counter(label: str, total: int | None, enabled: bool = True) -> Iterator[Counter | None]:
    """A :class:`Counter` on terminals (None otherwise), erased at the end."""
    if not (enabled and interactive()):
        yield None
        return
    sink = Counter(label, total)
    try:
        yield sink
    finally:
        sink.close()

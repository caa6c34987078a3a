"""The standard descriptors a run started with, and which of them were closed.

Imports only the standard library (the entry point calls it before anything slow loads).
A process started with stdout closed (``axxb ... >&-``) would hand out descriptor 1 to the
next file it opens (an input, a temporary file), and anything written to "stdout" would
land in that file. :func:`guard_standard_streams` fills closed standard descriptors with
``/dev/null`` and remembers them, so that a write to stdout (the result, or
``-o /dev/stdout``) fails with a clear message instead (:mod:`axxb_cli.cli.console`,
:func:`axxb_cli.io.writers.write_atomic`).
"""

from __future__ import annotations

import os

_CLOSED: set[int] = set()
NAMES = {0: "stdin", 1: "stdout", 2: "stderr"}


def guard_standard_streams() -> frozenset[int]:
    """Occupy closed standard descriptors (0, 1, 2) with /dev/null; return all found closed."""
    for fd in (0, 1, 2):
        if fd in _CLOSED:
            continue
        try:
            os.fstat(fd)
        except OSError:
            try:
                opened = os.open(os.devnull, os.O_RDWR)
            except OSError:  # pragma: no cover - no /dev/null
                continue
            if opened != fd:
                os.dup2(opened, fd)
                os.close(opened)
            _CLOSED.add(fd)
    return frozenset(_CLOSED)


def closed_standard_fds() -> frozenset[int]:
    """The standard descriptors :func:`guard_standard_streams` found closed."""
    return frozenset(_CLOSED)

"""The ``axxb`` console-script entry point (``axxb = axxb_cli.cli.main:main``).

Exit codes: 0 success; 1 a data, solver or output error (one line ``axxb: error: ...`` on
stderr, no traceback unless ``--debug``); 2 a usage error (reported by click); 3 ``solve``:
an answer written in full whose verdict ``--fail-on`` refuses (default: unusable); 130 when
interrupted (Ctrl-C), with no partial output. An unexpected exception is reported as an
internal error on one line with a hint to rerun with ``--debug``.

The SIGINT handler that exits at once with 130 and the line ``axxb: interrupted`` is
installed by the first line of ``axxb_cli/__init__.py`` when the program is the console
script (Ctrl-C while the package, typing, click and the commands
were being imported gave a Python traceback), and again by :func:`main` for other entry
points. This module imports only the standard library's ``os``, ``signal`` and ``sys``
before :func:`main` imports the command group (:mod:`axxb_cli.cli.app`), which hands
SIGINT back to Python's KeyboardInterrupt while a command runs, so that temporary files
are cleaned up. A SIGINT that is ignored when axxb starts (a background job of a
non-interactive shell) stays ignored. ``from axxb_cli.cli.main import cli`` still gives
the click group (imported on first use).
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from axxb_cli import _install_sigint
from axxb_cli import _interrupted_at_startup as interrupted_at_startup

EXIT_INTERRUPTED = 130

__all__ = ["EXIT_INTERRUPTED", "install_interrupt_handler", "interrupted_at_startup", "main"]


def install_interrupt_handler() -> bool:
    """Install :func:`interrupted_at_startup` unless SIGINT is ignored or taken.

    Usually already done by ``import axxb_cli`` (the first lines of its ``__init__``,
    the earliest code of axxb that runs); called here for an entry point that is not the
    console script. Only replaces Python's own default handler (KeyboardInterrupt): a process
    started with SIGINT ignored keeps ignoring it, and an embedding program's handler is
    kept. Returns True when it is the handler.
    """
    return _install_sigint(force=True)


#: Thread-count variables of the BLAS/LAPACK builds numpy and scipy may load.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> None:
    """One BLAS thread for the command, unless the user set a count (or numpy is loaded).

    axxb's linear algebra is on stacks of small matrices and on tall, narrow Jacobians
    (scipy's ``least_squares`` takes the SVD of a 9000 x 14 matrix per step); there a
    multi-threaded OpenBLAS only synchronises its threads. Measured on a 2-core machine
    under load: 15 such SVDs 2.0 s with the default threads, 0.05 s with one; ``axxb
    solve`` on the 1-hour benchmark recording 11.9 s CPU -> 8.6 s, the same output byte
    for byte (docs/performance.md). The variables are read when the BLAS library loads,
    so this must run before numpy is imported.
    """
    if "numpy" in sys.modules:
        return
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")


def main(argv: Sequence[str] | None = None) -> None:
    """Console-script entry point (``axxb``)."""
    installed = install_interrupt_handler()
    single_threaded_blas()
    try:
        from axxb_cli.cli.app import run

        run(argv)
    except KeyboardInterrupt:
        # only reachable without our handler (e.g. a host program's own); never a traceback
        if installed:
            signal.signal(signal.SIGINT, interrupted_at_startup)
        try:
            os.write(2, b"\naxxb: interrupted\n")
        except OSError:
            pass
        sys.exit(EXIT_INTERRUPTED)


def __getattr__(name: str) -> Any:
    """``cli`` and the other names of :mod:`axxb_cli.cli.app`, imported on first use."""
    if name.startswith("__"):
        raise AttributeError(name)
    from axxb_cli.cli import app

    try:
        return getattr(app, name)
    except AttributeError:
        raise AttributeError(f"module 'axxb_cli.cli.main' has no attribute {name!r}") from None

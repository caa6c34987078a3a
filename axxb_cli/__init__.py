"""axxb: hand-eye calibration AX = XB without correspondence (Ma, Li, Chirikjian).

The public API (imported lazily so that ``axxb --help`` stays fast)::

    axxb_cli.read_stream(path, topic=None, frames=None, ...) -> PoseStream
    axxb_cli.calibrate(a, b, **options) -> Calibration      # the pipeline of `axxb solve`
    axxb_cli.compare_recordings(a, b, methods=None, **options) -> Comparison
    axxb_cli.solve(A, B, method="batch") -> Result          # one solver on motion stacks
    axxb_cli.CalibrationOptions, axxb_cli.SOLVERS
    axxb_cli.AxxbError and its kinds: ReadError, DegenerateMotionError, SyncError,
    UsageError

docs/python-api.md has a worked example.
"""

from __future__ import annotations

# First of all, with modules already loaded (no file is looked up): Ctrl-C while the rest
# of axxb starts up exits with 130 and one line, no traceback (the console script only).
import _signal  # type: ignore[import-not-found]  # the C module behind signal
import os as _os
import sys as _sys

#: The console script's file name (``bin/axxb``; ``axxb-script.py`` / ``axxb.exe`` on Windows).
_SCRIPT_NAMES = ("axxb", "axxb-script.py", "axxb.exe")


def _interrupted_at_startup(signum: int, frame: object) -> None:
    """SIGINT before (and after) a command runs: one line on stderr, exit 130 at once."""
    try:
        _os.write(2, b"axxb: interrupted\n")
    except OSError:
        pass
    _os._exit(130)


def _install_sigint(force: bool = False) -> bool:
    """Install :func:`_interrupted_at_startup` when SIGINT has Python's default handler
    and (unless ``force``) the program is the ``axxb`` console script (``__main__`` is its
    file): ``import axxb_cli`` elsewhere changes no handler, and a SIGINT ignored at start
    (a background job) stays ignored. True when it is (now or already) the handler."""
    try:
        current = _signal.getsignal(_signal.SIGINT)
        if current is _interrupted_at_startup:
            return True
        if current is not _signal.default_int_handler:
            return False
        if not force:
            path = getattr(_sys.modules.get("__main__"), "__file__", None)
            if not (isinstance(path, str) and _os.path.basename(path) in _SCRIPT_NAMES):
                return False
        _signal.signal(_signal.SIGINT, _interrupted_at_startup)
    except (ValueError, OSError, AttributeError):  # not the main thread
        return False
    return True


_install_sigint()

import importlib  # noqa: E402
import typing  # noqa: E402

from axxb_cli.errors import (  # noqa: E402
    AxxbError,
    DegenerateMotionError,
    ReadError,
    SyncError,
    UsageError,
)

__version__ = "0.1.0"

_LAZY = {
    "calibrate": "axxb_cli.calibration",
    "Calibration": "axxb_cli.calibration",
    "CalibrationOptions": "axxb_cli.options",
    "compare_recordings": "axxb_cli.comparison",
    "Comparison": "axxb_cli.comparison",
    "solve": "axxb_cli.core.solvers",
    "Result": "axxb_cli.core.solvers",
    "SOLVERS": "axxb_cli.core.solvers",
    "PoseStream": "axxb_cli.core.stream",
    "read_stream": "axxb_cli.io.reader",
}

__all__ = [
    "SOLVERS",
    "AxxbError",
    "Calibration",
    "CalibrationOptions",
    "Comparison",
    "DegenerateMotionError",
    "PoseStream",
    "ReadError",
    "Result",
    "SyncError",
    "UsageError",
    "__version__",
    "calibrate",
    "compare_recordings",
    "read_stream",
    "solve",
]

if typing.TYPE_CHECKING:
    from axxb_cli.calibration import Calibration, calibrate
    from axxb_cli.comparison import Comparison, compare_recordings
    from axxb_cli.core.solvers import SOLVERS, Result, solve
    from axxb_cli.core.stream import PoseStream
    from axxb_cli.io.reader import read_stream
    from axxb_cli.options import CalibrationOptions


def __getattr__(name: str) -> object:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'axxb_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)

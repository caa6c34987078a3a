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

import importlib
import typing

from axxb_cli.errors import AxxbError, DegenerateMotionError, ReadError, SyncError, UsageError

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

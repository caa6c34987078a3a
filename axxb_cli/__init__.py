"""axxb: hand-eye calibration AX = XB without correspondence.

Public API (imported lazily so that ``axxb --help`` stays fast)::

    axxb_cli.solve(A, B, method="batch") -> Result
    axxb_cli.read_stream(path, topic=None, frames=None) -> PoseStream
    axxb_cli.AxxbError
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from axxb_cli.errors import AxxbError

__version__ = "0.1.0"

__all__ = ["SOLVERS", "AxxbError", "PoseStream", "Result", "read_stream", "solve"]

_LAZY = {
    "solve": ("axxb_cli.core.solvers", "solve"),
    "Result": ("axxb_cli.core.solvers", "Result"),
    "SOLVERS": ("axxb_cli.core.solvers", "SOLVERS"),
    "PoseStream": ("axxb_cli.core.stream", "PoseStream"),
    "read_stream": ("axxb_cli.io.reader", "read_stream"),
}

if TYPE_CHECKING:
    from axxb_cli.core.solvers import SOLVERS, Result, solve
    from axxb_cli.core.stream import PoseStream
    from axxb_cli.io.reader import read_stream


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module_name, attr = _LAZY[name]
        value = getattr(importlib.import_module(module_name), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'axxb_cli' has no attribute {name!r}")

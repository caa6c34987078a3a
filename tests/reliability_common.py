"""Shared helpers for the reliability tests (tests/test_reliability_*.py, issue 5).

Every bad input must end, through the CLI, with: the documented exit code (1 data error,
2 usage error, 130 interrupt), exactly one message on stderr naming the file (and row,
topic or frame) and the problem, no Python traceback, and no output file created or
changed. :class:`OutputGuard` and :func:`assert_clean_error` check exactly that.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from click.testing import CliRunner, Result
from scipy.spatial.transform import Rotation

from axxb_cli.cli.main import cli
from axxb_cli.core.stream import PoseStream
from axxb_cli.io.writers import write_stream_csv

#: The installed console script (same virtualenv as the running interpreter).
CONSOLE_SCRIPT = Path(sys.executable).with_name("axxb")

#: What an existing output file holds before a failing run.
PREVIOUS_OUTPUT = b'{"previous": "result"}\n'


def run_cli(*args: object) -> Result:
    """``axxb ARGS`` through click's runner (stdout and stderr kept apart)."""
    return CliRunner().invoke(cli, [str(a) for a in args])


def stderr_lines(text: str) -> list[str]:
    """The non-blank lines of a stderr text."""
    return [line for line in text.splitlines() if line.strip()]


def assert_clean_error(
    code: int, exit_code: int, stderr: str, *needles: str, stdout: str = ""
) -> str:
    """Exit ``code``, one ``axxb: error:`` line holding every needle, no traceback.

    For usage errors (``code == 2``) click prints its usage block; then the last line is
    ``Error: ...`` and must hold the needles. Returns the message line.
    """
    assert exit_code == code, (exit_code, stderr)
    assert "Traceback" not in stderr, stderr
    assert "Traceback" not in stdout, stdout
    assert "internal error" not in stderr, stderr
    lines = stderr_lines(stderr)
    if code == 2:
        message = lines[-1]
        assert message.startswith("Error: "), lines
    else:
        assert len(lines) == 1, lines
        message = lines[0]
        assert message.startswith("axxb: error: "), message
    for needle in needles:
        assert needle in message, (needle, message)
    assert stdout == "", stdout
    return message


def assert_cli_error(result: Result, code: int, *needles: str) -> str:
    """:func:`assert_clean_error` for a CliRunner result."""
    return assert_clean_error(code, result.exit_code, result.stderr, *needles, stdout=result.stdout)


class OutputGuard:
    """An ``-o`` target, optionally pre-existing, checked to be untouched after a failure.

    The target lives alone in its own directory, so that any temporary file left behind
    by a failing write shows up in :meth:`assert_untouched`.
    """

    def __init__(self, directory: Path, name: str = "out.json", existing: bool = True) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        self.path = directory / name
        self.existing = existing
        if existing:
            self.path.write_bytes(PREVIOUS_OUTPUT)
        self.listing = sorted(p.name for p in directory.iterdir())

    def assert_untouched(self) -> None:
        """Byte-identical (or still absent), and nothing else in the directory."""
        if self.existing:
            assert self.path.read_bytes() == PREVIOUS_OUTPUT
        else:
            assert not self.path.exists()
        assert sorted(p.name for p in self.directory.iterdir()) == self.listing


# --------------------------------------------------------------------------- inputs


def pose_rows(n: int, seed: int = 0, t0: float = 0.0, dt: float = 0.1) -> np.ndarray:
    """(n, 8) rows ``t x y z qx qy qz qw`` of random poses at a fixed rate."""
    rng = np.random.default_rng(seed)
    t = t0 + dt * np.arange(n)
    q = Rotation.random(n, random_state=seed).as_quat()
    return np.column_stack([t, rng.normal(size=(n, 3)), q])


def write_rows(path: Path, rows: np.ndarray, header: str | None = "t,x,y,z,qx,qy,qz,qw") -> Path:
    """Rows as comma-separated text at full precision (optionally with a header line)."""
    lines = [header] if header else []
    lines += [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_lines(path: Path, lines: Sequence[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def write_motions(path: Path, motions: np.ndarray) -> Path:
    """A motion file as ``axxb simulate`` writes it (``# axxb kind: motions``)."""
    t = np.arange(1, motions.shape[0] + 1, dtype=np.float64)
    write_stream_csv(path, PoseStream(t, motions, kind="motions"))
    return path


def write_poses(path: Path, poses: np.ndarray, t: np.ndarray) -> Path:
    """An absolute pose stream as ``t,x,y,z,qx,qy,qz,qw`` CSV."""
    write_stream_csv(path, PoseStream(t, poses))
    return path


def json_output(result: Result) -> dict[str, Any]:
    """The JSON document a successful ``solve --format json`` printed."""
    import json

    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def assert_rigid(X: Any, tolerance: float = 1e-9) -> np.ndarray:
    """X from the output is a finite rigid 4x4 (no None from NaN, orthonormal, det +1)."""
    assert all(v is not None for row in X for v in row), X
    M = np.asarray(X, dtype=np.float64)
    assert M.shape == (4, 4)
    assert np.all(np.isfinite(M))
    R = M[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=tolerance)
    assert abs(np.linalg.det(R) - 1.0) < tolerance
    np.testing.assert_array_equal(M[3], [0.0, 0.0, 0.0, 1.0])
    return M


def environment_without_color() -> dict[str, str]:
    """The environment for console-script runs (no terminal niceties)."""
    env = dict(os.environ)
    env.pop("FORCE_COLOR", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _default_sigint() -> None:
    """In the child, before exec: SIGINT back to its default.

    A test run started in the background (``pytest &`` in a non-interactive shell) has
    SIGINT ignored, and an ignored signal stays ignored across exec: the console script
    would never see the test's Ctrl-C.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@contextlib.contextmanager
def interruptible(args: Sequence[str], **kwargs: Any) -> Iterator[subprocess.Popen]:
    """``subprocess.Popen(args)`` with SIGINT reset in the child, killed on the way out.

    However the test ends (a failed assertion, a timeout), the child does not outlive it.
    """
    kwargs.setdefault("stdout", subprocess.PIPE)
    kwargs.setdefault("stderr", subprocess.PIPE)
    process = subprocess.Popen(list(args), preexec_fn=_default_sigint, **kwargs)
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
        try:
            process.communicate(timeout=30)
        except (subprocess.TimeoutExpired, ValueError, OSError):
            pass

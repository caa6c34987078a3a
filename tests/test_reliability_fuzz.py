"""Issue 5, property tests: garbage never crashes, damaged logs never hang.

* `axxb solve` on arbitrary text or bytes (as the A file) exits 0 or 1; on 1 it prints
  exactly one ``axxb: error:`` line naming the file, never a traceback or an internal
  error.
* :func:`axxb_cli.io.reader.read_stream` on truncated and bit-flipped copies of valid logs
  of every format returns a valid stream or raises AxxbError, never another exception,
  and each call finishes within a time bound (SIGALRM guard).
* Noisy data (Gaussian noise in the Lie algebra at several levels) through the CLI never
  gives a non-rigid or NaN X; every warning says why, with the number it measured; and a
  badly wrong X (more than 0.5 rad from the truth) is never printed without a warning.
"""

from __future__ import annotations

import contextlib
import re
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from logfixtures import FORMATS, log_name, storage_file, tf_tree_log
from reliability_common import (
    assert_rigid,
    json_output,
    pose_rows,
    run_cli,
    stderr_lines,
    write_rows,
)

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError
from axxb_cli.io.reader import read_stream

#: The paper's methods (the paired classical methods: test_paired_pipeline.py).
PAPER_METHODS = ["batch", "batch1", "batch2", "kronecker"]

#: Seconds one damaged-log read may take (they take milliseconds; a hang is caught).
READ_TIME_LIMIT = 10

FUZZ = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)


class TimeLimitExceeded(BaseException):
    """Raised by the alarm guard; a BaseException so that `except Exception` cannot hide it."""


@contextlib.contextmanager
def time_limit(seconds: int) -> Iterator[None]:
    def expire(signum, frame):
        raise TimeLimitExceeded(f"took longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def good_b(workdir: Path) -> Path:
    return write_rows(workdir / "good_b.csv", pose_rows(30, seed=1))


# --------------------------------------------------------------------------- CLI garbage


def _assert_garbage_handled(path: Path, good_b: Path) -> None:
    result = run_cli("solve", path, good_b, "--format", "json")
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert result.exit_code in (0, 1), (result.exit_code, result.stderr)
    if result.exit_code == 1:
        lines = stderr_lines(result.stderr)
        assert len(lines) == 1 and lines[0].startswith("axxb: error: "), lines
        assert str(path) in lines[0], lines[0]
        assert result.stdout == ""
    else:
        assert_rigid(json_output(result)["X"])


@FUZZ
@given(text=st.text(max_size=400))
def test_solve_on_arbitrary_text(workdir: Path, good_b: Path, text: str) -> None:
    path = workdir / "garbage.csv"
    path.write_text(text, encoding="utf-8")
    _assert_garbage_handled(path, good_b)


@FUZZ
@given(data=st.binary(max_size=400))
def test_solve_on_arbitrary_bytes(workdir: Path, good_b: Path, data: bytes) -> None:
    path = workdir / "garbage.txt"
    path.write_bytes(data)
    _assert_garbage_handled(path, good_b)


_cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", " ", "nan", "inf", "-", "1e", "0x1", "#", "t", "1,5", '"1"', "\t"]),
)
_row = st.lists(_cell, min_size=1, max_size=18)


@FUZZ
@given(
    rows=st.lists(_row, min_size=1, max_size=8),
    separator=st.sampled_from([",", " ", "\t", ", "]),
    header=st.booleans(),
)
def test_solve_on_near_csv_rows(
    workdir: Path, good_b: Path, rows: list[list[str]], separator: str, header: bool
) -> None:
    lines = ["t,x,y,z,qx,qy,qz,qw"] if header else []
    lines += [separator.join(row) for row in rows]
    path = workdir / "near.csv"
    path.write_text("\n".join(lines) + "\n")
    _assert_garbage_handled(path, good_b)


@FUZZ
@given(
    values=st.lists(
        st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=8, max_size=8),
        min_size=1,
        max_size=12,
    )
)
def test_solve_on_random_numeric_pose_rows(
    workdir: Path, good_b: Path, values: list[list[float]]
) -> None:
    """Eight numbers a row: quaternions of any norm, repeated or reversed times."""
    path = write_rows(workdir / "numeric.csv", np.asarray(values))
    _assert_garbage_handled(path, good_b)


@FUZZ
@given(
    n=st.integers(3, 10),
    axes=st.integers(0, 3),
    angle=st.sampled_from([0.0, 1e-9, 1e-3, 0.5, 3.1]),
    shift=st.sampled_from([0.0, 1e-9, 1.0, 1e6]),
    seed=st.integers(0, 2**16),
    method=st.sampled_from(PAPER_METHODS),
)
def test_solve_on_degenerate_motion_sets(
    workdir: Path, n: int, axes: int, angle: float, shift: float, seed: int, method: str
) -> None:
    """Valid rigid motions that span 0-3 rotation axes, tiny to huge: a result or one
    clean error, never an internal error (a singular matrix, a NaN)."""
    from reliability_common import write_motions

    from axxb_cli.core import se3
    from axxb_cli.core.simulate import random_transform

    rng = np.random.default_rng(seed)
    xi = np.zeros((n, 6))
    xi[:, :axes] = angle * rng.uniform(-1.0, 1.0, size=(n, axes))
    xi[:, 3:] = shift * rng.normal(size=(n, 3))
    B = se3.exp(xi)
    X = random_transform(rng)
    A = X @ B @ se3.inverse(X)
    a = write_motions(workdir / "deg_A.csv", A)
    b = write_motions(workdir / "deg_B.csv", B)
    result = run_cli("solve", a, b, "--method", method, "--format", "json")
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    assert result.exit_code in (0, 1), result.stderr
    if result.exit_code == 0:
        assert_rigid(json_output(result)["X"])
    else:
        assert len(stderr_lines(result.stderr)) == 1, result.stderr


# --------------------------------------------------------------------------- damaged logs


@pytest.fixture(scope="module")
def valid_logs(workdir: Path) -> dict[str, tuple[Path, bytes]]:
    """fmt -> (valid log path, bytes of its storage file)."""
    out = {}
    for fmt in FORMATS:
        path = workdir / log_name(fmt, "valid_" + fmt.replace("-", "_"))
        tf_tree_log(path, fmt)
        out[fmt] = (path, storage_file(path).read_bytes())
    return out


def _write_damaged(good: Path, data: bytes, into: Path) -> Path:
    if good.is_dir():
        bad = into / good.name
        shutil.copytree(good, bad)
        (bad / storage_file(good).name).write_bytes(data)
        return bad
    bad = into / good.name
    bad.write_bytes(data)
    return bad


def _check_stream(stream: PoseStream) -> None:
    assert len(stream) > 0
    assert np.all(np.isfinite(stream.t)) and np.all(np.diff(stream.t) > 0)
    assert np.all(np.isfinite(stream.poses))
    R = stream.poses[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-6
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-6)


def _read_damaged(good: Path, data: bytes) -> None:
    with tempfile.TemporaryDirectory(prefix="axxb-fuzz-") as tmp:
        bad = _write_damaged(good, data, Path(tmp))
        for query in ({"topic": "/pose"}, {"frames": "world:tool"}, {"topic": "/tf_static"}):
            try:
                with time_limit(READ_TIME_LIMIT):
                    stream = read_stream(bad, **query)
            except AxxbError as err:
                message = str(err)
                assert "\n" not in message and str(bad) in message, message
            else:
                _check_stream(stream)


@pytest.mark.parametrize("fmt", FORMATS)
@settings(FUZZ, max_examples=25)
@given(cut=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_logs_read_or_raise_axxb_error(
    valid_logs: dict[str, tuple[Path, bytes]], fmt: str, cut: float
) -> None:
    good, data = valid_logs[fmt]
    _read_damaged(good, data[: int(cut * len(data))])


@pytest.mark.parametrize("fmt", FORMATS)
@settings(FUZZ, max_examples=25)
@given(
    flips=st.lists(
        st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 7)),
        min_size=1,
        max_size=8,
    )
)
def test_bit_flipped_logs_read_or_raise_axxb_error(
    valid_logs: dict[str, tuple[Path, bytes]], fmt: str, flips: list[tuple[float, int]]
) -> None:
    good, data = valid_logs[fmt]
    damaged = bytearray(data)
    for where, bit in flips:
        damaged[int(where * len(damaged))] ^= 1 << bit
    _read_damaged(good, bytes(damaged))


@pytest.mark.parametrize("fmt", FORMATS)
@settings(FUZZ, max_examples=15)
@given(
    start=st.floats(0.0, 1.0, exclude_max=True),
    junk=st.binary(min_size=1, max_size=64),
)
def test_overwritten_log_spans_read_or_raise_axxb_error(
    valid_logs: dict[str, tuple[Path, bytes]], fmt: str, start: float, junk: bytes
) -> None:
    """A run of junk bytes over the log (a bad sector, a partial overwrite)."""
    good, data = valid_logs[fmt]
    at = int(start * len(data))
    _read_damaged(good, data[:at] + junk + data[at + len(junk) :])


# --------------------------------------------------------------------------- noisy solves

#: Each warning the solvers can print, as (pattern, measured number it must give).
WARNING_FAMILIES = [
    r"relative eigen-gap \d",
    r"spectra of A and B differ by \d+%",
    r"rotation residual (is )?\d+(\.\d+)? deg",
    r"covariance residual (is )?\d",
    r"cost ratio \d+(\.\d+)? and differ by \d+ deg",
    r"did not converge \(residual \d",
    r"Eq\. \(39\) has no root .*residual \d",
]


def _says_why(warning: str) -> bool:
    """A warning names what it measured (a number) and matches a known family."""
    return bool(re.search(r"\d", warning)) and any(
        re.search(pattern, warning) for pattern in WARNING_FAMILIES
    )


@pytest.fixture(scope="module")
def noisy_sets(workdir: Path) -> dict[tuple[str, float], Path]:
    out = {}
    for generator in ("eq44", "eq45"):
        for level in (0.0, 1e-3, 1e-2, 5e-2, 0.3):
            target = workdir / f"noisy_{generator}_{level:g}"
            done = run_cli(
                "simulate",
                "--generator",
                generator,
                "--seed",
                "17",
                "--n",
                "50",
                "--noise-rot",
                level,
                "--noise-trans",
                level,
                "--out",
                target,
            )
            assert done.exit_code == 0, done.stderr
            out[(generator, level)] = target
    return out


@pytest.mark.parametrize("method", PAPER_METHODS)
@pytest.mark.parametrize("generator", ["eq44", "eq45"])
@pytest.mark.parametrize("level", [0.0, 1e-3, 1e-2, 5e-2, 0.3])
def test_noisy_data_gives_a_rigid_x_and_warnings_that_say_why(
    noisy_sets: dict[tuple[str, float], Path], method: str, generator: str, level: float
) -> None:
    sim = noisy_sets[(generator, level)]
    result = run_cli(
        "solve",
        sim / "A.csv",
        sim / "B.csv",
        "--method",
        method,
        "--truth",
        sim / "truth.yaml",
        "--format",
        "json",
    )
    out = json_output(result)
    assert_rigid(out["X"])
    for key, value in out["metrics"].items():
        assert value is None or np.isfinite(value), (key, value)
    for warning in out["warnings"]:
        assert _says_why(warning), warning
        assert f"axxb: warning: {warning}" in stderr_lines(result.stderr)
    if level == 0.0 and method != "kronecker":
        assert out["errors"]["rotation_rad"] < 1e-6  # exact data, no correspondence needed


_BADLY_WRONG_CASES = [
    pytest.param(
        level,
        generator,
        method,
        id=f"{level:g}-{generator}-{method}",
    )
    for level in (0.0, 5e-2, 0.3)
    for generator in ("eq44", "eq45")
    for method in PAPER_METHODS
]


@pytest.mark.parametrize(("level", "generator", "method"), _BADLY_WRONG_CASES)
def test_a_badly_wrong_x_is_never_silent(
    noisy_sets: dict[tuple[str, float], Path], method: str, generator: str, level: float
) -> None:
    """X more than 0.5 rad (29 deg) from the truth must come with at least one warning.

    The simulated B is scrambled at the default rate (30 % lose their partner), which the
    batch methods tolerate and kronecker does not: its X is then far off, and its pair
    residual shows it.
    """
    sim = noisy_sets[(generator, level)]
    out = json_output(
        run_cli(
            "solve",
            sim / "A.csv",
            sim / "B.csv",
            "--method",
            method,
            "--truth",
            sim / "truth.yaml",
            "--format",
            "json",
        )
    )
    if out["errors"]["rotation_rad"] > 0.5:
        assert out["warnings"], (out["errors"], out["metrics"])

"""The vectorised ``%.17g`` row formatter against Python's own ``%`` formatting (the oracle)."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core.stream import PoseStream
from axxb_cli.io import floattext
from axxb_cli.io.floattext import format_rows
from axxb_cli.io.writers import stream_csv_bytes, stream_csv_text


def python_rows(table: np.ndarray) -> bytes:
    return "".join(",".join(format(v, ".17g") for v in row) + "\n" for row in table).encode()


def _rows(values: np.ndarray, width: int = 8) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    n = values.size // width * width
    return values[:n].reshape(-1, width)


def _first_difference(got: bytes, expected: bytes) -> str:
    for line_got, line_expected in zip(got.split(b"\n"), expected.split(b"\n"), strict=False):
        if line_got != line_expected:
            return f"{line_got!r} != {line_expected!r}"
    return f"lengths {len(got)} != {len(expected)}"


def _check(table: np.ndarray, chunk_rows: int = floattext.CHUNK_ROWS) -> None:
    got = format_rows(table, chunk_rows)
    expected = python_rows(table)
    assert got == expected, _first_difference(got, expected)


RNG = np.random.default_rng(20261216)


@pytest.mark.parametrize(
    "name",
    ["bit patterns", "uniform", "log-uniform", "integers", "stamps", "dyadic ties", "tiny steps"],
)
def test_random_values_match_python(name: str) -> None:
    n = 80_000
    if name == "bit patterns":  # every magnitude, subnormals, NaN and infinities included
        values = RNG.integers(0, 2**64, size=n, dtype=np.uint64).view(np.float64)
    elif name == "uniform":
        values = RNG.uniform(-1.0, 1.0, n)
    elif name == "log-uniform":
        values = np.exp(RNG.uniform(-700.0, 700.0, n)) * RNG.choice([-1.0, 1.0], n)
    elif name == "integers":
        values = RNG.integers(-(10**7), 10**7, n).astype(np.float64)
    elif name == "stamps":
        values = 1.7e9 + RNG.integers(0, 10**9, n) * 1e-9 + np.arange(n) * 0.005
    elif name == "dyadic ties":  # M + 0.25 / 0.75 with 16 integer digits: 18 digits, a tie
        whole = RNG.integers(10**15, 2 * 10**15, n).astype(np.float64)
        values = whole + RNG.choice([0.25, 0.75, 0.5, 0.125], n)
    else:  # neighbours of powers of ten and of the 1e16 / 1e17 rounding boundaries
        centres = 10.0 ** RNG.integers(-30, 30, n)
        values = np.nextafter(centres, centres * RNG.choice([0.0, 2.0], n))
    _check(_rows(values))


def test_edge_values_match_python() -> None:
    special = [0.0, -0.0, 0.5, 2.5e-5, 0.1, 1 / 3, -2 / 3, 1e-4, 9.9999999999999999e-5, 1e-5]
    special += [1e16, 1e17, 99999999999999999.0, 12345678901234567.0, 9.9999999999999999e22]
    special += [5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 1e-200, 1e200]
    special += [np.nextafter(1e-200, 0), np.nextafter(1e200, np.inf), 1e300, -1e-300]
    special += [float("nan"), float("inf"), float("-inf"), 1.0, -1.0, 100.0, 123.456]
    special += [10.0**p for p in range(-320, 309)]
    special += [-(10.0**p) * 3.0 for p in range(-30, 30)]
    values = np.array(special)
    _check(values.reshape(-1, 1))
    _check(_rows(values, 7))


def test_every_exponent_and_digit_count() -> None:
    """Fixed and exponential notation at each exponent, with 1 to 17 significant digits."""
    digits = np.array([float(f"1.{'2' * k}") for k in range(17)])
    values = (digits[:, None] * 10.0 ** np.arange(-25, 25)[None, :]).reshape(-1)
    _check(_rows(values, 5))


@pytest.mark.parametrize("chunk_rows", [1, 3, 4096])
def test_chunking_and_shapes_do_not_change_the_text(chunk_rows: int) -> None:
    table = RNG.normal(size=(1001, 3)) * 10.0 ** RNG.integers(-8, 8, (1001, 3))
    _check(table, chunk_rows)
    assert format_rows(np.zeros((0, 8))) == b""
    assert format_rows(np.zeros((2, 0))) == b"\n\n"
    with pytest.raises(ValueError, match="2-D"):
        format_rows(np.zeros(3))


def test_undecided_values_go_through_python() -> None:
    """A near tie is left to Python's formatting: the vectorised path says so."""
    tie = np.array([1234567890123456.25, 0.1, 1e-250, 5.0])
    n, d, decided = floattext._decimal(np.abs(tie))
    assert decided.tolist() == [False, True, False, True]
    assert n[1] == 10000000000000001 and d[1] == -1  # 0.1 -> 0.10000000000000001
    assert n[3] == 50000000000000000 and d[3] == 0
    _check(tie.reshape(1, -1))


def test_stream_csv_is_the_per_value_formatting() -> None:
    """The CSV writer's text equals the former per-value f-string formatting."""
    from scipy.spatial.transform import Rotation

    n = 3000
    poses = np.zeros((n, 4, 4))
    poses[:, 3, 3] = 1.0
    poses[:, :3, :3] = Rotation.random(n, random_state=RNG).as_matrix()
    poses[:, :3, 3] = RNG.normal(size=(n, 3))
    t = 1.7e9 + np.cumsum(RNG.uniform(0.001, 0.01, n))
    stream = PoseStream(t, poses, kind="motions")
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    table = np.column_stack([t, poses[:, :3, 3], quats])
    lines = ["# axxb kind: motions", "t,x,y,z,qx,qy,qz,qw"]
    lines += [",".join(f"{v:.17g}" for v in row) for row in table]
    expected = "\n".join(lines) + "\n"
    assert stream_csv_text(stream) == expected
    assert stream_csv_bytes(stream, kind_line=False) == expected.split("\n", 1)[1].encode()

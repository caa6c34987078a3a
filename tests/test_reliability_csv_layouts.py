"""Issue 14, debatable CSV cases: semicolons, decimal commas, quoted cells, UTF-16, NaN in
a position, huge values; all-equal stamps and a single pose.

Unambiguous layouts are read exactly as the plain comma-separated file; the ambiguous one
(semicolons with both decimal points and commas) is refused with a message about the
separator.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reliability_common import assert_cli_error, pose_rows, run_cli

from axxb_cli.core.stream import PoseStream, require_distinct_stamps
from axxb_cli.errors import AxxbError
from axxb_cli.io.csvfile import read_csv_stream

HEADER = "t,x,y,z,qx,qy,qz,qw"


@pytest.fixture()
def rows() -> np.ndarray:
    rows = pose_rows(30, seed=11, t0=100.0)
    return np.round(rows, 6)  # six decimals, as spreadsheets show them


def cells(rows: np.ndarray) -> list[list[str]]:
    return [[f"{v:.6f}" for v in row] for row in rows]


def write(path: Path, lines: list[str], encoding: str = "utf-8") -> Path:
    path.write_text("\n".join(lines) + "\n", encoding=encoding)
    return path


def reference(tmp_path: Path, rows: np.ndarray) -> PoseStream:
    plain = write(tmp_path / "plain.csv", [HEADER] + [",".join(c) for c in cells(rows)])
    return read_csv_stream(plain)


def assert_same_stream(got: PoseStream, expected: PoseStream) -> None:
    np.testing.assert_array_equal(got.t, expected.t)
    np.testing.assert_array_equal(got.poses, expected.poses)


@pytest.mark.parametrize("header", [True, False])
def test_semicolon_separated(tmp_path: Path, rows: np.ndarray, header: bool) -> None:
    lines = [HEADER.replace(",", ";")] if header else []
    lines += [";".join(c) for c in cells(rows)]
    got = read_csv_stream(write(tmp_path / "semi.csv", lines))
    assert_same_stream(got, reference(tmp_path, rows))


def test_semicolons_with_decimal_commas(tmp_path: Path, rows: np.ndarray) -> None:
    lines = [HEADER.replace(",", ";")]
    lines += [";".join(v.replace(".", ",") for v in c) for c in cells(rows)]
    got = read_csv_stream(write(tmp_path / "de.csv", lines))
    assert_same_stream(got, reference(tmp_path, rows))
    assert any("decimal commas" in w and "separated" in w for w in got.warnings), got.warnings


def test_whitespace_with_decimal_commas(tmp_path: Path, rows: np.ndarray) -> None:
    lines = [" ".join(v.replace(".", ",") for v in c) for c in cells(rows)]
    got = read_csv_stream(write(tmp_path / "de.txt", lines))
    assert_same_stream(got, reference(tmp_path, rows))
    assert any("decimal commas" in w for w in got.warnings), got.warnings


def test_semicolons_with_points_and_commas_are_refused(tmp_path: Path, rows: np.ndarray) -> None:
    lines = [HEADER.replace(",", ";")]
    table = cells(rows)
    lines += [";".join(c) for c in table[:5]]
    lines += [";".join(v.replace(".", ",") for v in c) for c in table[5:]]
    path = write(tmp_path / "mixed.csv", lines)
    good = write(tmp_path / "good.csv", [HEADER] + [",".join(c) for c in table])
    result = run_cli("solve", path, good)
    assert_cli_error(result, 1, str(path), "semicolon", "separator")


@pytest.mark.parametrize("header", [True, False])
def test_quoted_cells(tmp_path: Path, rows: np.ndarray, header: bool) -> None:
    lines = [",".join(f'"{name}"' for name in HEADER.split(","))] if header else []
    lines += [",".join(f'"{v}"' for v in c) for c in cells(rows)]
    got = read_csv_stream(write(tmp_path / "quoted.csv", lines))
    assert_same_stream(got, reference(tmp_path, rows))
    assert len(got) == len(rows)  # the first row is data, not a header


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_utf16_is_read(tmp_path: Path, rows: np.ndarray, encoding: str) -> None:
    lines = [HEADER] + [",".join(c) for c in cells(rows)]
    got = read_csv_stream(write(tmp_path / "unicode.csv", lines, encoding=encoding))
    assert_same_stream(got, reference(tmp_path, rows))
    assert any("UTF-16" in w for w in got.warnings)


def test_utf16_through_the_cli_is_not_called_binary(tmp_path: Path, rows: np.ndarray) -> None:
    lines = [HEADER] + [",".join(c) for c in cells(rows)]
    path = write(tmp_path / "unicode.csv", lines, encoding="utf-16")
    result = run_cli("inspect", path)
    assert result.exit_code == 0, result.stderr
    assert "binary" not in result.stderr and "30 rows" in result.stdout


def test_nan_in_a_position_is_blamed_on_the_position(tmp_path: Path, rows: np.ndarray) -> None:
    table = cells(rows)
    table[4][2] = "nan"
    path = write(tmp_path / "lost.csv", [HEADER] + [",".join(c) for c in table])
    good = write(tmp_path / "good.csv", [HEADER] + [",".join(c) for c in cells(rows)])
    message = assert_cli_error(run_cli("solve", path, good), 1, "line 6", "position y", "NaN")
    assert "quaternion" not in message


def test_nan_in_a_quaternion_is_blamed_on_the_quaternion(tmp_path: Path, rows: np.ndarray) -> None:
    table = cells(rows)
    table[4][7] = "NaN"
    path = write(tmp_path / "lost.csv", [HEADER] + [",".join(c) for c in table])
    with pytest.raises(AxxbError, match=r"line 6, column 8 \(quaternion w\)"):
        read_csv_stream(path)


def test_huge_position_in_a_matrix_row_names_the_translation(tmp_path: Path) -> None:
    row = ["1.0", "1", "0", "0", "5e20", "0", "1", "0", "0", "0", "0", "1", "0"]
    second = ["2.0", "1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"]
    path = write(tmp_path / "m.csv", [",".join(row), ",".join(second)])
    with pytest.raises(AxxbError, match=r"line 1, column 5 \(translation x\): 5e\+20 is beyond"):
        read_csv_stream(path)


def test_time_beyond_the_bound_asks_for_the_unit(tmp_path: Path) -> None:
    path = write(tmp_path / "t.csv", ["t [s],x,y,z,qx,qy,qz,qw", "1e13,0,0,0,0,0,0,1"])
    with pytest.raises(AxxbError, match=r"\(time\).*check the time column and its unit"):
        read_csv_stream(path)


# --------------------------------------------------------------------------- stamps


def test_all_equal_stamps_give_the_documented_message_and_the_dropped_rows(
    tmp_path: Path, rows: np.ndarray
) -> None:
    table = cells(rows)
    for c in table:
        c[0] = "100.000000"
    stream = read_csv_stream(write(tmp_path / "same.csv", [HEADER] + [",".join(c) for c in table]))
    with pytest.raises(AxxbError) as caught:
        require_distinct_stamps(stream)
    message = str(caught.value)
    assert "at least two poses with distinct stamps are needed" in message
    assert "29 row(s) repeating an earlier timestamp dropped" in message
    assert "first dropped: line 3" in message


def test_a_single_pose_gives_the_documented_message(tmp_path: Path, rows: np.ndarray) -> None:
    stream = read_csv_stream(write(tmp_path / "one.csv", [HEADER, ",".join(cells(rows)[0])]))
    with pytest.raises(AxxbError, match=r"at least two poses with distinct stamps.*1 pose"):
        require_distinct_stamps(stream)
    require_distinct_stamps(stream.replace(kind="motions"))  # motions: counted by the solvers
    with pytest.raises(AxxbError, match="has no poses"):
        require_distinct_stamps(stream.window(start=1e9))


def test_all_equal_stamps_through_solve(tmp_path: Path, rows: np.ndarray) -> None:
    table = cells(rows)
    for c in table:
        c[0] = "100.000000"
    same = write(tmp_path / "same.csv", [HEADER] + [",".join(c) for c in table])
    good = write(tmp_path / "good.csv", [HEADER] + [",".join(c) for c in cells(rows)])
    assert_cli_error(
        run_cli("solve", good, same), 1, "at least two poses with distinct stamps", "dropped"
    )


def test_check_magnitudes_for_the_log_readers() -> None:
    """core.stream.check_magnitudes: the bounds of the CSV reader for any stream."""
    from axxb_cli.core.stream import check_magnitudes

    poses = np.tile(np.eye(4), (3, 1, 1))
    check_magnitudes(PoseStream(np.arange(3.0), poses, source="run.bag", topic="/p"))
    far = poses.copy()
    far[1, 0, 3] = 1e300
    with pytest.raises(AxxbError, match=r"run.bag \[/p\]: message 2: position \(1e\+300"):
        check_magnitudes(PoseStream(np.arange(3.0), far, source="run.bag", topic="/p"), "message")
    with pytest.raises(AxxbError, match="message 3: time nan"):
        check_magnitudes(PoseStream([0.0, 1.0, np.nan], poses, source="x"), "message")

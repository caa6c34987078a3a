"""Issue 5, files: every bad input file ends in one clear error through `axxb solve`.

Each test runs the CLI with the bad file as A (a good pose file as B) and ``-o`` pointing
at an existing result file, and checks: exit code 1, one ``axxb: error:`` line naming the
file (and line where it applies) and the problem, no traceback, the result file
byte-identical and no other file created. A few run the installed console script to see
the real stderr and exit code.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reliability_common import (
    CONSOLE_SCRIPT,
    OutputGuard,
    assert_clean_error,
    assert_cli_error,
    json_output,
    pose_rows,
    run_cli,
    stderr_lines,
    write_lines,
    write_rows,
)
from scipy.spatial.transform import Rotation


@pytest.fixture
def good(tmp_path: Path) -> Path:
    """A valid pose stream (B), overlapping in time with every bad A below."""
    return write_rows(tmp_path / "good.csv", pose_rows(40, seed=1))


@pytest.fixture
def guard(tmp_path: Path) -> OutputGuard:
    return OutputGuard(tmp_path / "results")


@pytest.fixture
def rows() -> list[str]:
    """The lines of a valid pose file (header first), to be damaged by each test."""
    lines = ["t,x,y,z,qx,qy,qz,qw"]
    lines += [",".join(repr(float(v)) for v in row) for row in pose_rows(40, seed=2)]
    return lines


def solve_bad(bad: Path, good: Path, guard: OutputGuard, *needles: str) -> str:
    result = run_cli("solve", bad, good, "-o", guard.path)
    message = assert_cli_error(result, 1, str(bad), *needles)
    guard.assert_untouched()
    return message


def replace_cell(lines: list[str], line_number: int, column: int, value: str) -> list[str]:
    """Lines with cell ``column`` (0-based) of 1-based file line ``line_number`` replaced."""
    out = list(lines)
    cells = out[line_number - 1].split(",")
    cells[column] = value
    out[line_number - 1] = ",".join(cells)
    return out


def test_missing_file(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    solve_bad(tmp_path / "no_such.csv", good, guard, "no such file")


def test_missing_file_as_b_through_the_console_script(
    tmp_path: Path, good: Path, guard: OutputGuard
) -> None:
    missing = tmp_path / "nope" / "eye.csv"
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(good), str(missing), "-o", str(guard.path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert_clean_error(
        1, done.returncode, done.stderr, str(missing), "no such file", stdout=done.stdout
    )
    guard.assert_untouched()


def test_directory_instead_of_a_file(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    (folder / "inside.txt").write_text("not a bag\n")
    solve_bad(folder, good, guard, "is a directory")


def _unprivileged_prefix() -> list[str]:
    """A command prefix under which file permissions are enforced.

    Root reads a mode-000 file anyway (CAP_DAC_OVERRIDE). As root, setpriv (util-linux)
    drops that capability and CAP_DAC_READ_SEARCH from the bounding set, so the console
    script runs as root but subject to permission bits; without setpriv the test skips.
    """
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip(
            "running as root, where chmod 000 does not stop reads, and setpriv is not "
            "installed to drop CAP_DAC_OVERRIDE"
        )
    return [setpriv, "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search", "--"]


def test_unreadable_file(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    locked = write_rows(tmp_path / "locked.csv", pose_rows(10))
    locked.chmod(0o000)
    prefix = _unprivileged_prefix()
    probe = subprocess.run(
        [*prefix, sys.executable, "-c", f"open({str(locked)!r}).read()"],
        capture_output=True,
        timeout=30,
    )
    if probe.returncode == 0:
        pytest.skip("this environment lets the process read a mode-000 file anyway")
    done = subprocess.run(
        [*prefix, str(CONSOLE_SCRIPT), "solve", str(locked), str(good), "-o", str(guard.path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    locked.chmod(0o600)
    assert_clean_error(
        1, done.returncode, done.stderr, str(locked), "permission denied", stdout=done.stdout
    )
    guard.assert_untouched()


def test_empty_file(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_bytes(b"")
    solve_bad(empty, good, guard, "empty")


def test_whitespace_and_comments_only(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    blank = write_lines(tmp_path / "blank.csv", ["# nothing here", "", "   ", "# still nothing"])
    solve_bad(blank, good, guard, "no data rows")


def test_header_only(tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str]) -> None:
    header = write_lines(tmp_path / "header.csv", rows[:1])
    solve_bad(header, good, guard, "only a header on line 1", "no data rows")


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("zeros.csv", bytes(64), "binary content"),
        ("png.csv", b"\x89PNG\r\n\x1a\n" + bytes(range(256)), "binary content"),
        ("latin1.csv", "t,x\n1,caf\xe9\n".encode("latin-1"), "not UTF-8 text"),
        ("random.csv", np.random.default_rng(5).bytes(4096), "line"),
    ],
)
def test_binary_file_given_as_csv(
    tmp_path: Path, good: Path, guard: OutputGuard, name: str, content: bytes, needle: str
) -> None:
    binary = tmp_path / name
    binary.write_bytes(content)
    solve_bad(binary, good, guard, needle)


def test_log_signature_in_a_csv_name_is_read_as_a_log(
    tmp_path: Path, good: Path, guard: OutputGuard
) -> None:
    """A truncated ROS 1 bag saved as .csv: recognised by its magic, reported as damaged."""
    fake = tmp_path / "run.csv"
    fake.write_bytes(b"#ROSBAG V2.0\n" + bytes(50))
    solve_bad(fake, good, guard, "damaged")


def test_wrong_number_of_columns(
    tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str]
) -> None:
    lines = list(rows)
    lines[5] += ",42"
    bad = write_lines(tmp_path / "columns.csv", lines)
    solve_bad(bad, good, guard, "line 6", "expected 8", "found 9")


def test_unknown_row_width(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    bad = write_lines(tmp_path / "width.csv", ["1 2 3 4 5", "2 3 4 5 6", "3 4 5 6 7"])
    solve_bad(bad, good, guard, "line 1 has 5 values", "--columns")


def test_non_numeric_cell(tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str]) -> None:
    bad = write_lines(tmp_path / "text.csv", replace_cell(rows, 8, 2, "twelve"))
    solve_bad(bad, good, guard, "line 8, column 3", "'twelve'", "not a number")


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf", "1e999"])
def test_nan_and_inf(
    tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str], value: str
) -> None:
    bad = write_lines(tmp_path / "nan.csv", replace_cell(rows, 11, 4, value))
    message = solve_bad(bad, good, guard, "line 11, column 5")
    assert "NaN" in message or "not finite" in message


def test_nan_timestamp(tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str]) -> None:
    bad = write_lines(tmp_path / "nan_t.csv", replace_cell(rows, 4, 0, "nan"))
    solve_bad(bad, good, guard, "line 4, column 1")


def test_quaternion_norm_far_from_one(
    tmp_path: Path, good: Path, guard: OutputGuard, rows: list[str]
) -> None:
    bad = write_lines(tmp_path / "quat.csv", replace_cell(rows, 7, 7, "3.0"))
    solve_bad(bad, good, guard, "line 7", "quaternion norm", "far from 1")


def test_quaternion_slightly_off_is_normalised_with_a_warning(
    tmp_path: Path, good: Path, rows: list[str]
) -> None:
    data = pose_rows(40, seed=2)
    data[3, 4:] *= 1.005  # | |q| - 1 | = 5e-3: between the silent and the reject tolerance
    slightly = write_rows(tmp_path / "slightly.csv", data)
    # about the reader's warning: the unrelated random streams' verdict is not the point
    result = run_cli("solve", slightly, good, "--format", "json", "--fail-on", "never")
    out = json_output(result)
    note = [w for w in out["warnings"] if "quaternion(s)" in w]
    assert len(note) == 1 and "line 5" in note[0] and str(slightly) in note[0], out["warnings"]
    assert any(note[0] in line for line in stderr_lines(result.stderr))


def _matrix_lines(count: int, damage: dict[int, tuple[int, int, float]]) -> list[str]:
    """``t`` + row-major 4x4 lines; ``damage[line] = (row, col, value)``."""
    out = []
    for k in range(count):
        M = np.eye(4)
        M[:3, :3] = Rotation.random(random_state=k).as_matrix()
        M[:3, 3] = [k, 0.5 * k, -k]
        if k + 1 in damage:
            r, c, value = damage[k + 1]
            M[r, c] = value
        out.append(" ".join(repr(float(v)) for v in [0.1 * k, *M.ravel()]))
    return out


def test_4x4_row_with_a_scaled_rotation(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    bad = write_lines(tmp_path / "scaled.txt", _matrix_lines(12, {5: (0, 0, 2.0)}))
    solve_bad(bad, good, guard, "line 5", "not a rotation", "not a rigid transform")


def test_4x4_row_with_a_bad_last_row(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    bad = write_lines(tmp_path / "last_row.txt", _matrix_lines(12, {9: (3, 0, 0.5)}))
    solve_bad(bad, good, guard, "line 9", "last row", "not a rigid transform")


def test_4x4_row_that_is_a_reflection(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    lines = _matrix_lines(12, {})
    values = lines[2].split()
    values[1:4] = [repr(-float(v)) for v in values[1:4]]  # flip the first row: det -1
    lines[2] = " ".join(values)
    bad = write_lines(tmp_path / "mirror.txt", lines)
    solve_bad(bad, good, guard, "line 3", "det -1")


def test_timestamps_going_backwards_are_sorted_with_a_warning(tmp_path: Path, good: Path) -> None:
    """Documented rule (docs/troubleshooting.md, csvfile.py): sort stably, warn, go on."""
    data = pose_rows(40, seed=2)
    shuffled = data.copy()
    shuffled[[9, 14]] = data[[14, 9]]  # rows at file lines 11 and 16 swapped:
    # time goes back after line 11
    back = write_rows(tmp_path / "back.csv", shuffled)
    ordered = write_rows(tmp_path / "ordered.csv", data)
    result = run_cli("solve", back, good, "--format", "json", "--fail-on", "never")
    out = json_output(result)
    sorted_note = [w for w in out["warnings"] if "backwards" in w]
    assert len(sorted_note) == 1, out["warnings"]
    assert str(back) in sorted_note[0] and "first on line 12" in sorted_note[0]
    assert "sorted" in sorted_note[0]
    assert f"axxb: warning: {sorted_note[0]}" in stderr_lines(result.stderr)
    reference = json_output(
        run_cli("solve", ordered, good, "--format", "json", "--fail-on", "never")
    )
    np.testing.assert_array_equal(out["X"], reference["X"])  # sorting restores the data


def test_duplicate_timestamps_are_dropped_with_a_warning(tmp_path: Path, good: Path) -> None:
    data = pose_rows(40, seed=2)
    data[6, 0] = data[5, 0]
    dup = write_rows(tmp_path / "dup.csv", data)
    out = json_output(run_cli("solve", dup, good, "--format", "json", "--fail-on", "never"))
    note = [w for w in out["warnings"] if "repeating an earlier timestamp" in w]
    assert len(note) == 1 and "line 8" in note[0], out["warnings"]
    assert out["inputs"]["a"]["samples"] == 39


def test_bad_column_override_is_reported(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    plain = write_rows(tmp_path / "plain.csv", pose_rows(10), header=None)
    result = run_cli("solve", plain, good, "--columns", "0,1,2,3,4,5,6,9", "-o", guard.path)
    assert_cli_error(result, 1, str(plain), "--columns index 9 is out of range")
    guard.assert_untouched()


def test_missing_truth_file(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    truth = tmp_path / "truth.yaml"
    result = run_cli("solve", good, good, "--truth", truth, "-o", guard.path)
    assert_cli_error(result, 1, str(truth), "no such file")
    guard.assert_untouched()


def test_truth_file_without_x(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    truth = tmp_path / "truth.yaml"
    truth.write_text("Y: 1\n")
    result = run_cli("solve", good, good, "--truth", truth, "-o", guard.path)
    assert_cli_error(result, 1, str(truth), "no key 'X'")
    guard.assert_untouched()


def test_unknown_method_is_a_usage_error(good: Path, guard: OutputGuard) -> None:
    result = run_cli("solve", good, good, "--method", "tsia", "-o", guard.path)
    assert_cli_error(result, 2, "unknown method 'tsia'")
    guard.assert_untouched()


def test_missing_argument_is_a_usage_error_in_the_console_script(good: Path) -> None:
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(good)], capture_output=True, text=True, timeout=60
    )
    assert_clean_error(2, done.returncode, done.stderr, "Missing argument", stdout=done.stdout)


def _limited_memory() -> None:
    """preexec_fn: at most 2 GiB of address space, so a runaway read fails fast."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "/dev/urandom"])
def test_pipe_or_device_instead_of_a_file(
    tmp_path: Path, good: Path, guard: OutputGuard, special: str
) -> None:
    """A FIFO nobody writes to would block forever, /dev/zero never ends: both refused.

    Run in a subprocess with a time and memory bound, so a regression fails, not hangs.
    """
    if special == "fifo":
        path = tmp_path / "hand.csv"
        os.mkfifo(path)
    else:
        path = Path(special)
        if not path.exists():
            pytest.skip(f"{special} does not exist here")
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(path), str(good), "-o", str(guard.path)],
        capture_output=True,
        text=True,
        timeout=30,
        preexec_fn=_limited_memory,
    )
    assert_clean_error(
        1, done.returncode, done.stderr, str(path), "not a regular file", stdout=done.stdout
    )
    guard.assert_untouched()


def test_broken_symbolic_link(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    link = tmp_path / "hand.csv"
    link.symlink_to(tmp_path / "moved_away.csv")
    solve_bad(link, good, guard, "broken symbolic link", "moved_away.csv")


def test_old_bag_version_given_as_csv(tmp_path: Path, good: Path, guard: OutputGuard) -> None:
    """A ROS 1 bag of format 1.2 (not read by rosbags) named .csv: not parsed as text."""
    old = tmp_path / "old.csv"
    old.write_bytes(b"#ROSBAG V1.2\n" + b"op=\x03" * 20)
    solve_bad(old, good, guard, "starts like a ROS 1 bag", "unsupported version")

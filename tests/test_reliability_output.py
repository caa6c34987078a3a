"""Issue 5, output: `-o` that cannot be written gives one clear error, and never a
truncated or half-written file: an existing result stays byte-identical and no
temporary file is left behind (axxb_cli.io.writers.write_atomic)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from reliability_common import (
    CONSOLE_SCRIPT,
    PREVIOUS_OUTPUT,
    OutputGuard,
    assert_clean_error,
    assert_cli_error,
    run_cli,
)


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    done = run_cli("simulate", "--seed", "21", "--n", "20", "--out", out)
    assert done.exit_code == 0, done.stderr
    return out


def solve_to(sim: Path, target: Path | str, *extra: str):
    return run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", target, *extra)


def test_output_into_a_missing_directory(sim: Path, tmp_path: Path) -> None:
    target = tmp_path / "missing" / "deeper" / "X.yaml"
    result = solve_to(sim, target)
    assert_cli_error(result, 1, str(target), "does not exist", "create it first")
    assert not (tmp_path / "missing").exists()


def test_output_under_a_regular_file(sim: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "notes.txt"
    blocker.write_bytes(b"keep me\n")
    target = blocker / "X.json"
    result = solve_to(sim, target)
    assert_cli_error(result, 1, str(target), "not a directory")
    assert blocker.read_bytes() == b"keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux procfs")
def test_output_into_proc(sim: Path) -> None:
    """/proc accepts no new files (even for root)."""
    target = Path("/proc") / "axxb_X.yaml"
    result = solve_to(sim, target)
    message = assert_cli_error(result, 1, str(target))
    assert "cannot create a file in /proc" in message or "permission denied" in message, message
    assert not target.exists()


def test_output_is_an_existing_directory(sim: Path, tmp_path: Path) -> None:
    target = tmp_path / "X.yaml"
    target.mkdir()
    result = solve_to(sim, target)
    assert_cli_error(result, 1, str(target), "is a directory")
    assert target.is_dir() and list(target.iterdir()) == []


def test_unknown_output_extension_is_a_usage_error(sim: Path, tmp_path: Path) -> None:
    guard = OutputGuard(tmp_path / "results", "X.txt")
    result = solve_to(sim, guard.path)
    assert_cli_error(result, 2, "cannot tell the format")
    guard.assert_untouched()


class _FullDiskFile:
    """A file object whose write stores half the data and then fails with ENOSPC."""

    def __init__(self, handle) -> None:
        self._handle = handle

    def write(self, data: bytes) -> int:
        self._handle.write(data[: len(data) // 2])
        self._handle.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name: str):
        return getattr(self._handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self._handle.close()


@pytest.mark.parametrize("existing", [True, False])
def test_full_disk_keeps_the_old_file_and_leaves_no_temp_file(
    sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, existing: bool
) -> None:
    """ENOSPC from the file object's write used by writers.write_atomic (half written)."""
    from axxb_cli.io import writers

    guard = OutputGuard(tmp_path / "results", "X.json", existing=existing)
    real_fdopen = os.fdopen
    monkeypatch.setattr(
        writers.os, "fdopen", lambda fd, *a, **k: _FullDiskFile(real_fdopen(fd, *a, **k))
    )
    result = solve_to(sim, guard.path)
    assert_cli_error(result, 1, str(guard.path), "disk is full", "free some space")
    guard.assert_untouched()


def test_full_disk_on_a_real_file_system(sim: Path, tmp_path: Path) -> None:
    """A real ENOSPC: a 16 KiB tmpfs, filled up, in a private mount namespace."""
    unshare = shutil.which("unshare")
    if unshare is None:
        pytest.skip("unshare (util-linux) is not installed")
    mount_point = tmp_path / "small"
    mount_point.mkdir()
    script = (
        'mount -t tmpfs -o size=16k tmpfs "$1" || exit 77; '
        'printf \'%s\' "$5" > "$1/X.json"; '
        'dd if=/dev/zero of="$1/fill" bs=1k count=64 2>/dev/null; '
        '"$2" solve "$3" "$4" -o "$1/X.json"; code=$?; '
        'printf "\\n--after--\\n" >&2; cat "$1/X.json" >&2; printf "\\n--ls--\\n" >&2; '
        'ls -A "$1" >&2; exit $code'
    )
    done = subprocess.run(
        [
            unshare,
            "--mount",
            "sh",
            "-c",
            script,
            "sh",
            str(mount_point),
            str(CONSOLE_SCRIPT),
            str(sim / "A.csv"),
            str(sim / "B.csv"),
            PREVIOUS_OUTPUT.decode(),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if done.returncode == 77 or "unshare failed" in done.stderr:
        pytest.skip(f"cannot mount a private tmpfs here: {done.stderr.strip()[:200]}")
    axxb_stderr, after = done.stderr.split("\n--after--\n", 1)
    content, listing = after.split("\n--ls--\n", 1)
    target = mount_point / "X.json"
    assert_clean_error(
        1, done.returncode, axxb_stderr, str(target), "disk is full", stdout=done.stdout
    )
    assert content == PREVIOUS_OUTPUT.decode()
    assert sorted(listing.split()) == ["X.json", "fill"]  # no temporary file left


def test_other_write_errors_are_one_line(
    sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """EIO at fsync: 'cannot write' with the reason, old file kept."""
    guard = OutputGuard(tmp_path / "results", "X.yaml")

    def broken(fd: int) -> None:
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, "fsync", broken)
    result = solve_to(sim, guard.path)
    assert_cli_error(result, 1, str(guard.path), "cannot write", "Input/output error")
    guard.assert_untouched()


def test_read_only_directory(sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """EROFS / EACCES when creating the temporary file (as on a read-only mount)."""
    import tempfile

    guard = OutputGuard(tmp_path / "results", "X.yaml")

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    result = solve_to(sim, guard.path)
    assert_cli_error(result, 1, str(guard.path), "permission denied")
    guard.assert_untouched()


# --------------------------------------------------------------------------- other commands


def test_compare_out_into_a_missing_directory(tmp_path: Path) -> None:
    target = tmp_path / "nope" / "raw.json"
    result = run_cli("compare", "--trials", "1", "--rates", "0", "--out", target)
    assert_cli_error(result, 1, str(target), "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_compare_plot_into_a_missing_directory(tmp_path: Path) -> None:
    target = tmp_path / "nope" / "fig.png"
    result = run_cli("compare", "--trials", "1", "--rates", "0", "--plot", target)
    assert_cli_error(result, 1, str(target), "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_export_into_a_missing_directory(sim: Path, tmp_path: Path) -> None:
    from logfixtures import random_stream

    from axxb_cli.io.logwriters import write_log

    log = write_log(tmp_path / "run.mcap", {"/pose": random_stream(20)}, "mcap")
    target = tmp_path / "nope" / "pose.csv"
    result = run_cli("export", log, "--topic", "/pose", "-o", target)
    assert_cli_error(result, 1, str(target), "does not exist")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_simulate_out_is_a_regular_file(tmp_path: Path) -> None:
    blocker = tmp_path / "sim"
    blocker.write_bytes(b"keep me\n")
    result = run_cli("simulate", "--seed", "1", "--out", blocker)
    message = assert_cli_error(result, 1, str(blocker))
    assert "exists and is not a directory" in message, message
    assert blocker.read_bytes() == b"keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]


def test_failing_solve_never_touches_the_output(sim: Path, tmp_path: Path) -> None:
    """A data error after a successful read (kind mismatch): the old result stays."""
    guard = OutputGuard(tmp_path / "results", "X.yaml")
    poses = tmp_path / "poses.csv"
    poses.write_text("\n".join((sim / "B.csv").read_text().splitlines()[1:]) + "\n")
    result = run_cli("solve", sim / "A.csv", poses, "-o", guard.path)
    assert_cli_error(result, 1, "--kind")
    guard.assert_untouched()

"""Exit codes, one-line messages, atomic output and interrupts of the `axxb` command line."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from reliability_common import interruptible

from axxb_cli import pipeline
from axxb_cli.cli.main import cli

CONSOLE_SCRIPT = Path(sys.executable).with_name("axxb")


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    result = CliRunner().invoke(cli, ["simulate", "--seed", "7", "--n", "20", "--out", str(out)])
    assert result.exit_code == 0, result.stderr
    return out


def run(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_one_line_error(result, code: int, *needles: str) -> str:
    assert result.exit_code == code, (result.exit_code, result.stderr)
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("axxb: error: ")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def test_missing_file(sim: Path, tmp_path: Path) -> None:
    missing = tmp_path / "nope.csv"
    result = run("solve", missing, sim / "B.csv")
    assert_one_line_error(result, 1, str(missing))
    assert result.stdout == ""


def test_unknown_method_is_a_usage_error(sim: Path) -> None:
    result = run("solve", sim / "A.csv", sim / "B.csv", "--method", "tsia")
    assert result.exit_code == 2
    assert "unknown method 'tsia'" in result.stderr
    assert "auto, batch, batch1, batch2, kronecker, tsai" in result.stderr
    assert "Traceback" not in result.stderr


def test_malformed_row_names_file_and_line(sim: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    good = (sim / "A.csv").read_text().splitlines()
    good[5] = good[5].replace(",", ",oops,", 1)
    bad.write_text("\n".join(good) + "\n")
    result = run("solve", bad, sim / "B.csv")
    assert_one_line_error(result, 1, str(bad), "line 6")


def test_kinds_must_agree(sim: Path, tmp_path: Path) -> None:
    poses = tmp_path / "poses.csv"
    poses.write_text("\n".join((sim / "B.csv").read_text().splitlines()[1:]) + "\n")
    result = run("solve", sim / "A.csv", poses)
    assert_one_line_error(result, 1, "--kind")


def test_empty_time_window(sim: Path) -> None:
    result = run("solve", sim / "A.csv", sim / "B.csv", "--start", "100", "--end", "200")
    assert_one_line_error(result, 1, "no poses between --start 100")


def test_debug_shows_the_traceback(tmp_path: Path, sim: Path) -> None:
    result = run("--debug", "solve", tmp_path / "nope.csv", sim / "B.csv")
    assert result.exit_code == 1
    assert "Traceback" in result.stderr
    assert result.stderr.rstrip().splitlines()[-1].startswith("axxb: error: ")


def test_internal_errors_are_one_line_with_a_hint(
    sim: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("something\nunexpected")

    monkeypatch.setattr(pipeline, "solve_prepared", broken)
    result = run("solve", sim / "A.csv", sim / "B.csv")
    assert result.exit_code == 1
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("axxb: internal error: RuntimeError: something unexpected")
    assert "--debug" in lines[0]
    debug = run("--debug", "solve", sim / "A.csv", sim / "B.csv")
    assert "Traceback" in debug.stderr


# --------------------------------------------------------------------------- atomic -o


def _existing(tmp_path: Path) -> tuple[Path, bytes]:
    out = tmp_path / "X.yaml"
    content = b"previous: result\n"
    out.write_bytes(content)
    return out, content


def test_failing_run_leaves_existing_output_untouched(sim: Path, tmp_path: Path) -> None:
    out, content = _existing(tmp_path)
    result = run("solve", tmp_path / "missing.csv", sim / "B.csv", "-o", out)
    assert result.exit_code == 1
    assert out.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.yaml"]


@pytest.mark.parametrize(
    ("target", "code", "message"),
    [
        ("fsync", errno.ENOSPC, "the disk is full"),
        ("fsync", errno.EIO, "cannot write"),
        ("replace", errno.EACCES, "permission denied"),
    ],
)
def test_failing_write_keeps_old_file_and_leaves_no_temp_file(
    sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, target: str, code: int, message: str
) -> None:
    out, content = _existing(tmp_path)

    def fail(*args, **kwargs):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(os, target, fail)
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", out)
    assert_one_line_error(result, 1, str(out), message)
    assert out.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.yaml"]


def test_unwritable_directory(sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import tempfile

    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", tmp_path / "X.json")
    assert_one_line_error(result, 1, "permission denied")
    assert list(tmp_path.iterdir()) == []


def test_output_into_missing_directory(sim: Path, tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "X.yaml"
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", out)
    assert_one_line_error(result, 1, "does not exist")
    assert not (tmp_path / "no").exists()


def test_successful_write_replaces_and_keeps_mode(sim: Path, tmp_path: Path) -> None:
    out, content = _existing(tmp_path)
    out.chmod(0o640)
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", out)
    assert result.exit_code == 0
    assert out.read_bytes() != content
    assert out.read_text().startswith("method: batch\n")
    assert out.stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X.yaml"]


def test_unknown_output_extension_is_a_usage_error(sim: Path, tmp_path: Path) -> None:
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", tmp_path / "X.txt")
    assert result.exit_code == 2
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- interrupts


def test_keyboard_interrupt_exits_130_without_output(
    sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "solve_prepared", interrupted)
    out = tmp_path / "X.yaml"
    result = run("solve", sim / "A.csv", sim / "B.csv", "-o", out)
    assert result.exit_code == 130
    assert "Traceback" not in result.stderr
    assert "interrupted" in result.stderr
    assert result.stdout == ""
    assert not out.exists()


def test_console_script_ctrl_c_during_compare(tmp_path: Path) -> None:
    """The installed `axxb`: SIGINT during a long compare -> 130, no partial files."""
    out = tmp_path / "raw.csv"
    with interruptible(
        [str(CONSOLE_SCRIPT), "compare", "--trials", "5000", "--out", str(out)], cwd=tmp_path
    ) as process:
        time.sleep(2.0)
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert b"Traceback" not in stderr
    assert stdout == b""
    assert list(tmp_path.iterdir()) == []


def test_console_script_help_version_and_solve(sim: Path) -> None:
    help_run = subprocess.run([str(CONSOLE_SCRIPT), "--help"], capture_output=True, text=True)
    assert help_run.returncode == 0
    for command in ("solve", "simulate", "compare", "inspect", "export"):
        assert command in help_run.stdout
    version = subprocess.run([str(CONSOLE_SCRIPT), "--version"], capture_output=True, text=True)
    assert version.stdout.strip() == "axxb 0.1.0"
    solved = subprocess.run(
        [
            str(CONSOLE_SCRIPT),
            "solve",
            str(sim / "A.csv"),
            str(sim / "B.csv"),
            "--truth",
            str(sim / "truth.yaml"),
        ],
        capture_output=True,
        text=True,
    )
    assert solved.returncode == 0, solved.stderr
    assert "rotation_rad:" in solved.stdout
    missing = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", "nope.csv", "nope.csv"], capture_output=True, text=True
    )
    assert missing.returncode == 1
    assert missing.stderr.startswith("axxb: error: nope.csv")


def test_help_does_not_import_the_numerical_stack() -> None:
    code = (
        "import sys\n"
        "from axxb_cli.cli.main import cli\n"
        "code = cli.main(['--help'], standalone_mode=False)\n"
        "names = ('numpy', 'scipy', 'pandas', 'rosbags', 'yaml', 'matplotlib')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "print(code, heavy)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "0 []"


@pytest.mark.parametrize("command", ["solve", "simulate", "compare", "inspect", "export"])
def test_every_command_has_help_with_examples(command: str) -> None:
    result = run(command, "--help")
    assert result.exit_code == 0
    assert "Examples:" in result.stdout
    assert f"axxb {command}" in result.stdout

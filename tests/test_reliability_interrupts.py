"""Issue 5, interrupts: Ctrl-C (SIGINT) during a long compare, a long read or the final
write ends with exit code 130, one 'interrupted' line, no traceback and no partial output:
an existing output file stays byte-identical and no temporary file is left."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from reliability_common import (
    CONSOLE_SCRIPT,
    OutputGuard,
    interruptible,
    pose_rows,
    run_cli,
    stderr_lines,
    write_rows,
)

EXIT_INTERRUPTED = 130


def _rchar(pid: int) -> int:
    """Bytes the process has read so far (/proc/PID/io), 0 when unavailable."""
    try:
        with open(f"/proc/{pid}/io") as handle:
            for line in handle:
                if line.startswith("rchar:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _assert_interrupted(process: subprocess.Popen, guard: OutputGuard) -> None:
    stdout, stderr = process.communicate(timeout=60)
    text = stderr.decode(errors="replace")
    assert process.returncode == EXIT_INTERRUPTED, (process.returncode, text)
    assert "Traceback" not in text, text
    assert stderr_lines(text) == ["axxb: interrupted"], text
    assert stdout == b""
    guard.assert_untouched()


@pytest.mark.parametrize("existing", [True, False])
def test_ctrl_c_during_a_long_compare(tmp_path: Path, existing: bool) -> None:
    guard = OutputGuard(tmp_path / "results", "out.json", existing=existing)
    with interruptible(
        [str(CONSOLE_SCRIPT), "compare", "--trials", "100000", "-o", str(guard.path)],
        cwd=guard.directory,
    ) as process:
        time.sleep(1.5)
        assert process.poll() is None, "compare finished before it could be interrupted"
        process.send_signal(signal.SIGINT)
        _assert_interrupted(process, guard)


def test_ctrl_c_during_a_long_read(tmp_path: Path) -> None:
    """SIGINT once the big CSV has been read into memory, while it is being parsed."""
    if _rchar(os.getpid()) == 0:
        pytest.skip("/proc/PID/io is not available to see when the read starts")
    block = pose_rows(1000, seed=3)
    small = write_rows(tmp_path / "block.csv", block, header=None).read_bytes()
    big = tmp_path / "big.csv"
    with big.open("wb") as handle:
        handle.write(b"t,x,y,z,qx,qy,qz,qw\n")
        for _ in range(max(1, (60 << 20) // len(small))):  # ~60 MB, ~700k rows
            handle.write(small)
    size = big.stat().st_size
    eye = write_rows(tmp_path / "eye.csv", block)
    guard = OutputGuard(tmp_path / "results", "X.yaml")
    with interruptible(
        [str(CONSOLE_SCRIPT), "solve", str(big), str(eye), "-o", str(guard.path)]
    ) as process:
        # Start-up reads ~20 MB (modules); once rchar passes the file's size the reader
        # has the file's bytes and is parsing them.
        deadline = time.monotonic() + 30
        while _rchar(process.pid) < size and process.poll() is None:
            if time.monotonic() > deadline:
                pytest.fail("the reader never read the big file")
            time.sleep(0.002)
        assert process.poll() is None, "the read finished before it could be interrupted"
        process.send_signal(signal.SIGINT)
        _assert_interrupted(process, guard)


def test_interrupt_while_writing_the_output_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """KeyboardInterrupt inside write_atomic, half the bytes written: old file kept."""
    from axxb_cli.io import writers

    sim = tmp_path / "sim"
    assert run_cli("simulate", "--seed", "4", "--n", "10", "--out", sim).exit_code == 0
    guard = OutputGuard(tmp_path / "results", "X.yaml")
    real_fdopen = os.fdopen

    class Interrupted:
        def __init__(self, handle) -> None:
            self.handle = handle

        def write(self, data: bytes) -> int:
            self.handle.write(data[: len(data) // 2])
            self.handle.flush()
            raise KeyboardInterrupt

        def __enter__(self):
            return self

        def __exit__(self, *exc) -> None:
            self.handle.close()

    monkeypatch.setattr(
        writers.os, "fdopen", lambda fd, *a, **k: Interrupted(real_fdopen(fd, *a, **k))
    )
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", "-o", guard.path)
    assert result.exit_code == EXIT_INTERRUPTED
    assert "Traceback" not in result.stderr
    assert "interrupted" in result.stderr
    guard.assert_untouched()

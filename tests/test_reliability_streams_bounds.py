"""Issue 14, no internal errors: stdout failures, count bounds, finite options, numpy
warnings and Ctrl-C at start-up.

* stdout full (/dev/full) or closed (``>&-``): exit 1 and one line on stderr; with ``-o
  FILE`` a closed stdout does not matter; ``-o /dev/stdout`` with stdout closed never
  writes into the file that inherited descriptor 1.
* ``--bootstrap``, ``simulate --n``, ``compare --n`` / ``--trials``: refused with the
  memory estimate (exit 2) within a second, before anything is allocated.
* ``--time-offset``, ``--max-dt``, ``--start``, ``--end`` (and the generators' spreads):
  finite and bounded, else exit 2.
* no numpy RuntimeWarning on stderr: the console script runs with warnings as errors.
* SIGINT at any moment of start-up: exit 130 with ``axxb: interrupted`` (or death by the
  signal before Python runs any axxb code), never a traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from reliability_common import (
    CONSOLE_SCRIPT,
    assert_clean_error,
    assert_cli_error,
    interruptible,
    pose_rows,
    run_cli,
    stderr_lines,
    write_rows,
)

from axxb_cli.core import limits

EXCERPT = Path(__file__).parent / "data"
HAND = EXCERPT / "primesense_excerpt_hand.csv"
EYE = EXCERPT / "primesense_excerpt_eye.csv"


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    done = run_cli("simulate", "--seed", "3", "--n", "15", "--out", out)
    assert done.exit_code == 0, done.stderr
    return out


def console(*args: object, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(CONSOLE_SCRIPT), *map(str, args)],
        capture_output=kwargs.pop("capture", True),
        timeout=120,
        **kwargs,
    )


def _close_stdout() -> None:
    os.close(1)


# --------------------------------------------------------------------------- stdout


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_stdout_full_is_exit_1_with_a_message(sim: Path) -> None:
    with open("/dev/full", "wb") as full:
        done = subprocess.run(
            [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv")],
            stdout=full,
            stderr=subprocess.PIPE,
            timeout=120,
        )
    assert_clean_error(1, done.returncode, done.stderr.decode(), "stdout", "no space left")


def test_stdout_closed_is_exit_1_with_a_message(sim: Path) -> None:
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv")],
        stderr=subprocess.PIPE,
        preexec_fn=_close_stdout,
        timeout=120,
    )
    assert_clean_error(1, done.returncode, done.stderr.decode(), "stdout", "closed")


def test_stdout_closed_does_not_matter_with_an_output_file(sim: Path, tmp_path: Path) -> None:
    target = tmp_path / "X.yaml"
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv"), "-o", str(target)],
        stderr=subprocess.PIPE,
        preexec_fn=_close_stdout,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert target.read_text().startswith("method: batch")


def test_output_to_dev_stdout_with_stdout_closed_touches_no_input(sim: Path) -> None:
    """fd 1 is free: the first file opened gets it. Writing 'stdout' must not go there."""
    before = {p: p.read_bytes() for p in sim.iterdir()}
    done = subprocess.run(
        [
            str(CONSOLE_SCRIPT),
            "solve",
            str(sim / "A.csv"),
            str(sim / "B.csv"),
            "-o",
            "/dev/stdout",
        ],
        stderr=subprocess.PIPE,
        preexec_fn=_close_stdout,
        timeout=120,
    )
    assert_clean_error(1, done.returncode, done.stderr.decode(), "stdout is closed")
    assert {p: p.read_bytes() for p in sim.iterdir()} == before


def test_compare_table_to_a_closed_stdout(tmp_path: Path) -> None:
    done = subprocess.run(
        [str(CONSOLE_SCRIPT), "compare", "--trials", "1", "--rates", "0"],
        stderr=subprocess.PIPE,
        preexec_fn=_close_stdout,
        timeout=120,
        cwd=tmp_path,
    )
    assert_clean_error(1, done.returncode, done.stderr.decode(), "stdout", "closed")


# --------------------------------------------------------------------------- bounds


def refused_quickly(*args: object) -> str:
    """Run the CLI; exit 2 within a second; the usage message line."""
    start = time.monotonic()
    result = run_cli(*args)
    elapsed = time.monotonic() - start
    message = assert_cli_error(result, 2, "of memory", "are available", "give at most")
    assert elapsed < 1.0, elapsed
    return message


def test_bootstrap_2_to_the_63_is_a_usage_error(sim: Path) -> None:
    refused_quickly("solve", sim / "A.csv", sim / "B.csv", "--bootstrap", str(2**63))


def test_bootstrap_beyond_memory_is_a_usage_error(sim: Path) -> None:
    refused_quickly("solve", sim / "A.csv", sim / "B.csv", "--bootstrap", "10000000000")


def test_simulate_n_beyond_memory_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    message = refused_quickly("simulate", "--n", "100000000000", "--out", tmp_path / "big")
    assert "'--n'" in message and "per motion" in message
    assert not (tmp_path / "big").exists()


def test_compare_n_beyond_memory_is_refused() -> None:
    refused_quickly("compare", "--n", "1000000000000")


def test_compare_trials_beyond_memory_is_refused_by_its_option_type() -> None:
    """options.trials_type() (compare_cmd.py is to use it for --trials)."""
    import click

    from axxb_cli.cli.options import trials_type

    with pytest.raises(click.BadParameter, match="of memory"):
        trials_type().convert(str(10**12), None, None)
    assert trials_type().convert("70", None, None) == 70


def test_compare_trials_beyond_memory_is_a_usage_error(monkeypatch: pytest.MonkeyPatch) -> None:
    from axxb_cli.core import experiment

    def must_not_run(**kwargs: object) -> None:
        raise AssertionError("the experiment ran: --trials was not refused")

    monkeypatch.setattr(experiment, "run_paper_experiment", must_not_run)
    refused_quickly("compare", "--trials", "1000000000000")


def test_the_estimates_scale_and_name_the_largest_value_that_fits() -> None:
    gigabyte = 2**30
    with pytest.raises(limits.LimitError) as caught:
        limits.check_bootstrap(10**7, 3372, 1014, available=8 * gigabyte)
    message = str(caught.value)
    assert caught.value.option == "--bootstrap"
    assert "3372 A and 1014 B motions" in message and "8 GB are available" in message
    largest = int(message.rsplit("give at most ", 1)[1])
    assert limits.bootstrap_bytes(largest, 3372, 1014) <= 8 * gigabyte
    assert limits.bootstrap_bytes(largest + 1, 3372, 1014) > 8 * gigabyte
    limits.check_bootstrap(200, 3372, 1014, available=8 * gigabyte)  # the default fits
    # per-replicate solving (batch2, kronecker) keeps the resampled motions: costlier
    base = limits.BASE_BYTES
    kronecker = limits.bootstrap_bytes(100, 1000, 1000, "kronecker") - base
    assert kronecker > 10 * (limits.bootstrap_bytes(100, 1000, 1000, "batch") - base)
    with pytest.raises(limits.LimitError, match="--n 100000000 would need about 143 GB"):
        limits.check_simulate(10**8, available=8 * gigabyte)
    limits.check_simulate(10**6, available=8 * gigabyte)
    with pytest.raises(limits.LimitError, match="--trials"):
        limits.check_experiment(10**6, 50, methods=4, cells=22, available=8 * gigabyte)
    limits.check_experiment(70, 50, methods=4, cells=22, available=gigabyte)  # the default


def test_available_memory_is_known_and_positive() -> None:
    free = limits.available_memory()
    assert free is None or free > 0


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--time-offset", "nan"),
        ("--time-offset", "inf"),
        ("--time-offset", "-inf"),
        ("--time-offset", "1e15"),
        ("--max-dt", "nan"),
        ("--max-dt", "inf"),
        ("--max-dt", "-1"),
        ("--start", "nan"),
        ("--end", "inf"),
        ("--start", "-inf"),
    ],
)
def test_time_options_must_be_finite(sim: Path, option: str, value: str) -> None:
    result = run_cli("solve", sim / "A.csv", sim / "B.csv", option, value)
    assert_cli_error(result, 2, option, value)


@pytest.mark.parametrize(
    ("option", "value"),
    [("--sigma", "1e300"), ("--sigma", "nan"), ("--noise-rot", "inf"), ("--noise-trans", "1e9")],
)
def test_simulate_spreads_must_be_finite_and_bounded(
    tmp_path: Path, option: str, value: str
) -> None:
    result = run_cli("simulate", option, value, "--out", tmp_path / "s")
    assert_cli_error(result, 2, option)
    assert not (tmp_path / "s").exists()


def test_export_window_must_be_finite(sim: Path, tmp_path: Path) -> None:
    result = run_cli("export", sim / "A.csv", "--start", "nan", "-o", tmp_path / "x.csv")
    assert_cli_error(result, 2, "--start", "finite")


def test_the_largest_time_offset_is_accepted() -> None:
    """1e10 s passes the option check (and then the streams do not overlap)."""
    result = run_cli("solve", HAND, EYE, "--time-offset", "-1e10", "--sync", "off")
    assert_cli_error(result, 1, "do not overlap")


# --------------------------------------------------------------------------- warnings


def warnings_as_errors(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONWARNINGS="error::RuntimeWarning")
    return subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", str(CONSOLE_SCRIPT), *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
        cwd=cwd,
    )


def test_huge_positions_are_refused_without_numpy_warnings(tmp_path: Path) -> None:
    rows = pose_rows(60, seed=2)
    rows[10, 1] = 1e300
    big = write_rows(tmp_path / "big.csv", rows)
    good = write_rows(tmp_path / "good.csv", pose_rows(60, seed=3))
    done = warnings_as_errors("solve", big, good)
    assert_clean_error(1, done.returncode, done.stderr, "line 12", "position x", "1e+300")
    assert "Warning" not in done.stderr


def test_large_but_accepted_values_give_no_numpy_warnings(tmp_path: Path) -> None:
    """Spreads and positions at the documented limits: solved, no RuntimeWarning."""
    out = tmp_path / "wide"
    done = warnings_as_errors("simulate", "--sigma", "1e6", "--seed", "5", "--out", out)
    assert done.returncode == 0, done.stderr
    done = warnings_as_errors("solve", out / "A.csv", out / "B.csv")
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr and "Traceback" not in done.stderr
    rows_a, rows_b = pose_rows(80, seed=6), pose_rows(80, seed=7)
    rows_a[:, 1:4] *= 1e12 / np.abs(rows_a[:, 1:4]).max()
    rows_b[:, 1:4] *= 1e12 / np.abs(rows_b[:, 1:4]).max()
    a = write_rows(tmp_path / "a.csv", rows_a)
    b = write_rows(tmp_path / "b.csv", rows_b)
    done = warnings_as_errors("solve", a, b, "--bootstrap", "0")
    assert "Warning" not in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert "internal error" not in done.stderr, done.stderr


def test_non_finite_time_offset_gives_no_numpy_warnings() -> None:
    done = warnings_as_errors("solve", HAND, EYE, "--time-offset", "nan")
    assert_clean_error(2, done.returncode, done.stderr, "--time-offset")
    assert "Warning" not in done.stderr


# --------------------------------------------------------------------------- Ctrl-C


def _interpreter_start_seconds() -> float:
    """How long the interpreter takes to start with this virtualenv's site (no axxb).

    A SIGINT before that (while Python imports ``site``) is Python's, not axxb's: it may
    print a KeyboardInterrupt traceback from site.py, which no program can prevent. The
    slower of two runs, so that a busy machine does not shorten it.
    """
    spans = []
    for _ in range(2):
        start = time.monotonic()
        subprocess.run([sys.executable, "-c", "pass"], check=True, timeout=60)
        spans.append(time.monotonic() - start)
    return max(spans)


def test_ctrl_c_during_start_up_prints_no_traceback(sim: Path) -> None:
    """SIGINT at steps through the first 0.3 s after the interpreter is up (the console
    script then imports axxb_cli, click and the commands: 0.15 s and more)."""
    ready = _interpreter_start_seconds()
    # a job of several seconds (batch's bootstrap re-solves every replicate), so that each
    # signal below arrives while axxb still runs, even on a loaded machine
    args = [str(CONSOLE_SCRIPT), "solve", str(HAND), str(EYE)]
    args += ["--method", "batch", "--bootstrap", "3000"]
    outcomes = []
    for delay in (0.02, 0.04, 0.07, 0.1, 0.15, 0.2, 0.3):
        with interruptible(args) as process:
            time.sleep(ready + delay)
            assert process.poll() is None, "the job ended before the signal: make it longer"
            process.send_signal(signal.SIGINT)
            stdout, stderr = process.communicate(timeout=60)
        text = stderr.decode(errors="replace")
        assert "Traceback" not in text, (delay, text)
        if process.returncode == -signal.SIGINT:  # before Python's own handler existed
            assert text == ""
        else:
            assert process.returncode == 130, (delay, process.returncode, text)
            assert stderr_lines(text) == ["axxb: interrupted"], (delay, text)
        assert stdout == b""
        outcomes.append(process.returncode)
    assert 130 in outcomes


def test_sigint_ignored_at_start_stays_ignored(sim: Path) -> None:
    """A background job of a non-interactive shell: Ctrl-C is not for it."""

    def ignore() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    process = subprocess.Popen(
        [str(CONSOLE_SCRIPT), "solve", str(sim / "A.csv"), str(sim / "B.csv")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=ignore,
    )
    try:
        time.sleep(0.2)
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert stdout.startswith(b"method: batch")


def test_bootstrap_beyond_memory_on_a_recording(monkeypatch: pytest.MonkeyPatch) -> None:
    """10^7 resamples pass the option's check (3 + 3 motions) but not the data's."""
    from axxb_cli.core import uncertainty

    def must_not_run(*args: object, **kwargs: object) -> None:
        raise AssertionError("the bootstrap ran: --bootstrap was not refused")

    monkeypatch.setattr(uncertainty, "bootstrap", must_not_run)
    result = run_cli("solve", HAND, EYE, "--bootstrap", "10000000")
    assert_cli_error(result, 2, "'--bootstrap'", "A and", "B motions", "give at most")


def test_bootstrap_beyond_memory_in_the_library_names_the_keyword() -> None:
    """calibrate(..., bootstrap=N) is refused before any work, naming the keyword beside
    the option (the library user typed no --bootstrap)."""
    from axxb_cli import calibrate
    from axxb_cli.core import limits
    from axxb_cli.io.reader import read_stream

    a, b = read_stream(HAND), read_stream(EYE)
    with pytest.raises(limits.LimitError, match=r"--bootstrap \(bootstrap\) 1000000000000 would"):
        calibrate(a, b, bootstrap=10**12)


def test_ctrl_c_inside_an_import_wrapped_by_python_is_an_interrupt(
    sim: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Python 3.11 wraps a KeyboardInterrupt raised while a class is created (numpy's
    finfo, on import) into a RuntimeError: still 'interrupted', exit 130."""
    from axxb_cli.cli import pipeline

    def interrupted_import(*args: object, **kwargs: object) -> None:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:
            raise RuntimeError("Error calling __set_name__ on 'cached_property'") from err

    monkeypatch.setattr(pipeline, "read_streams", interrupted_import)
    result = run_cli("solve", sim / "A.csv", sim / "B.csv")
    assert result.exit_code == 130
    assert stderr_lines(result.stderr) == ["axxb: interrupted"]

"""Issue 5, logs: damaged logs, missing topics, unsupported types, TF and time windows.

Valid small logs of every format are written with the project's writers
(:func:`axxb_cli.io.logwriters.write_log`, rosbags / mcap underneath), then damaged or
queried wrongly through `axxb solve`. Each case checks exit code 1, one message naming
the file (and topic or frames) and the problem, no traceback, and an untouched ``-o``.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from logfixtures import FORMATS, log_name, storage_file, tf_tree_log, write_string_topic_log
from reliability_common import (
    CONSOLE_SCRIPT,
    OutputGuard,
    assert_clean_error,
    assert_cli_error,
    run_cli,
)

LOG_LABELS = {
    "bag": "ROS 1 bag",
    "ros2": "ROS 2 bag (sqlite3)",
    "ros2-mcap": "ROS 2 bag (MCAP storage)",
    "mcap": "MCAP file",
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """fmt -> a valid log with /pose (PoseStamped) and a TF tree (see logfixtures)."""
    root = tmp_path_factory.mktemp("logs")
    out = {}
    for fmt in FORMATS:
        path = root / log_name(fmt, "run_" + fmt.replace("-", "_"))
        tf_tree_log(path, fmt)
        out[fmt] = path
    return out


@pytest.fixture
def guard(tmp_path: Path) -> OutputGuard:
    return OutputGuard(tmp_path / "results", "X.yaml")


def damaged_copy(good: Path, tmp_path: Path, data: bytes, stem: str) -> Path:
    """A copy of ``good`` whose storage file holds ``data`` (bag directories copied whole)."""
    if good.is_dir():
        bad = tmp_path / stem
        shutil.copytree(good, bad)
        (bad / storage_file(good).name).write_bytes(data)
        return bad
    bad = tmp_path / f"{stem}{good.suffix}"
    bad.write_bytes(data)
    return bad


def _solve_pose_topic(path: Path, guard: OutputGuard):
    # about reading damaged logs: an answer is written whatever its verdict (exit 0)
    return run_cli(
        "solve", path, path, "--a-topic", "/pose", "--b-frames", "world:tool", "-o", guard.path,
        "--fail-on", "never",
    )  # fmt: skip


# --------------------------------------------------------------------------- damage


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("fraction", [0.02, 0.3, 0.5, 0.77, 0.995])
def test_truncated_log(
    logs: dict[str, Path], tmp_path: Path, guard: OutputGuard, fmt: str, fraction: float
) -> None:
    """A log cut short (a recorder killed mid-write): reported as damaged, with the file."""
    good = logs[fmt]
    data = storage_file(good).read_bytes()
    bad = damaged_copy(good, tmp_path, data[: int(fraction * len(data))], "cut")
    result = _solve_pose_topic(bad, guard)
    message = assert_cli_error(result, 1, str(bad))
    assert "damaged" in message or "truncated" in message, message
    guard.assert_untouched()


@pytest.mark.parametrize("fmt", FORMATS)
def test_bit_flipped_log(
    logs: dict[str, Path], tmp_path: Path, guard: OutputGuard, fmt: str
) -> None:
    """Random flipped bits: each copy gives a result or one clean error, never a crash.

    A flip inside a float of a message payload can leave a readable log (then X is
    printed and the old output replaced); damage the reader notices must be one line
    naming the file, with the old output untouched. At least one copy must be noticed.
    """
    good = logs[fmt]
    data = storage_file(good).read_bytes()
    rng = np.random.default_rng(len(data))
    noticed = 0
    for k in range(12):
        flipped = bytearray(data)
        for _ in range(int(rng.integers(1, 6))):
            position = int(rng.integers(0, len(flipped)))
            flipped[position] ^= 1 << int(rng.integers(0, 8))
        bad = damaged_copy(good, tmp_path, bytes(flipped), f"flip{k}")
        case_guard = OutputGuard(tmp_path / f"results{k}", "X.yaml")
        result = _solve_pose_topic(bad, case_guard)
        assert "Traceback" not in result.stderr and "internal error" not in result.stderr, (
            k,
            result.stderr,
        )
        if result.exit_code == 0:
            assert case_guard.path.read_text().startswith("method: ")
            continue
        assert_cli_error(result, 1, str(bad))
        case_guard.assert_untouched()
        noticed += 1
    assert noticed > 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_log_header_overwritten(
    logs: dict[str, Path], tmp_path: Path, guard: OutputGuard, fmt: str
) -> None:
    """The first 64 bytes zeroed: the signature is gone, the message says what was expected."""
    good = logs[fmt]
    data = storage_file(good).read_bytes()
    bad = damaged_copy(good, tmp_path, bytes(64) + data[64:], "zeroed")
    result = _solve_pose_topic(bad, guard)
    message = assert_cli_error(result, 1, str(bad))
    assert "damaged" in message or "signature" in message, message
    guard.assert_untouched()


@pytest.mark.parametrize("fmt", ["bag", "mcap"])
def test_truncated_log_through_the_console_script(
    logs: dict[str, Path], tmp_path: Path, guard: OutputGuard, fmt: str
) -> None:
    good = logs[fmt]
    data = good.read_bytes()
    bad = damaged_copy(good, tmp_path, data[: len(data) // 3], "cut")
    done = subprocess.run(
        [
            str(CONSOLE_SCRIPT),
            "solve",
            str(bad),
            str(bad),
            "--a-topic",
            "/pose",
            "--b-frames",
            "world:tool",
            "-o",
            str(guard.path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert_clean_error(
        1, done.returncode, done.stderr, str(bad), "damaged", LOG_LABELS[fmt], stdout=done.stdout
    )
    guard.assert_untouched()


def test_empty_bag_directory_metadata(tmp_path: Path, guard: OutputGuard) -> None:
    bag = tmp_path / "bagdir"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("")
    result = run_cli("solve", bag, bag, "-o", guard.path)
    assert_cli_error(result, 1, str(bag), "damaged")
    guard.assert_untouched()


# --------------------------------------------------------------------------- topics


@pytest.mark.parametrize("fmt", FORMATS)
def test_topic_that_does_not_exist_lists_the_topics(
    logs: dict[str, Path], guard: OutputGuard, fmt: str
) -> None:
    log = logs[fmt]
    result = run_cli(
        "solve", log, log, "--a-topic", "/hand", "--b-topic", "/pose", "-o", guard.path
    )
    assert_cli_error(
        result,
        1,
        str(log),
        "'/hand' not found",
        "/pose (geometry_msgs/msg/PoseStamped)",
        "/tf (tf2_msgs/msg/TFMessage)",
        "/tf_static",
    )
    guard.assert_untouched()


@pytest.mark.parametrize("fmt", FORMATS)
def test_unsupported_message_type_names_the_supported_ones(
    tmp_path: Path, guard: OutputGuard, fmt: str
) -> None:
    log = tmp_path / log_name(fmt, "chatter")
    write_string_topic_log(log, fmt)
    result = run_cli(
        "solve", log, log, "--a-topic", "/chatter", "--b-topic", "/pose", "-o", guard.path
    )
    assert_cli_error(
        result,
        1,
        str(log),
        "/chatter",
        "std_msgs/msg/String",
        "not supported",
        "geometry_msgs/msg/PoseStamped",
        "nav_msgs/msg/Odometry",
        "tf2_msgs/msg/TFMessage",
    )
    guard.assert_untouched()


def test_topic_option_on_a_csv_file(tmp_path: Path, guard: OutputGuard) -> None:
    from reliability_common import pose_rows, write_rows

    csv = write_rows(tmp_path / "hand.csv", pose_rows(10))
    result = run_cli("solve", csv, csv, "--a-topic", "/pose", "-o", guard.path)
    assert_cli_error(result, 1, str(csv), "no topics", "--a-topic")
    guard.assert_untouched()


def test_several_pose_topics_and_no_choice_lists_candidates(
    tmp_path: Path, guard: OutputGuard
) -> None:
    from logfixtures import random_stream

    from axxb_cli.io.logwriters import write_log

    log = write_log(
        tmp_path / "two.mcap",
        {"/hand": random_stream(20, 1), "/eye": random_stream(20, 2)},
        "mcap",
    )
    result = run_cli("solve", log, log, "--b-topic", "/eye", "-o", guard.path)
    assert_cli_error(result, 1, str(log), "2 pose topics", "/eye", "/hand", "--a-topic")
    guard.assert_untouched()


# --------------------------------------------------------------------------- TF


@pytest.mark.parametrize("fmt", FORMATS)
def test_tf_frames_not_connected_lists_the_frames(
    logs: dict[str, Path], guard: OutputGuard, fmt: str
) -> None:
    log = logs[fmt]
    result = run_cli(
        "solve", log, log, "--a-frames", "world:robot", "--b-topic", "/pose", "-o", guard.path
    )
    message = assert_cli_error(result, 1, str(log), "'world'", "'robot'", "not connected")
    for frame in ("base", "camera", "link", "odom", "robot", "tool", "world"):
        assert frame in message.split("not connected", 1)[1], (frame, message)
    guard.assert_untouched()


def test_tf_frame_that_does_not_exist_lists_the_frames(
    logs: dict[str, Path], guard: OutputGuard
) -> None:
    log = logs["bag"]
    result = run_cli(
        "solve", log, log, "--a-frames", "world:gripper", "--b-topic", "/pose", "-o", guard.path
    )
    assert_cli_error(result, 1, str(log), "'gripper' does not exist", "tool", "world")
    guard.assert_untouched()


def test_malformed_frames_option(logs: dict[str, Path], guard: OutputGuard) -> None:
    log = logs["mcap"]
    result = run_cli(
        "solve", log, log, "--a-frames", "world", "--b-topic", "/pose", "-o", guard.path
    )
    assert_cli_error(result, 1, str(log), "PARENT:CHILD")
    guard.assert_untouched()


def test_frames_on_a_log_without_tf(tmp_path: Path, guard: OutputGuard) -> None:
    from logfixtures import random_stream

    from axxb_cli.io.logwriters import write_log

    log = write_log(tmp_path / "pose_only.bag", {"/pose": random_stream(20)}, "bag")
    result = run_cli("solve", log, log, "--a-frames", "a:b", "--b-topic", "/pose", "-o", guard.path)
    assert_cli_error(result, 1, str(log), "no /tf or /tf_static topic", "/pose")
    guard.assert_untouched()


# --------------------------------------------------------------------------- time window


@pytest.mark.parametrize(
    ("window", "needle"),
    [
        pytest.param(["--start", "5000"], "no poses between --start 5000 and its end"),
        pytest.param(["--end", "10"], "no poses between its start and --end 10"),
        (["--start", "1001.1", "--end", "1001.105"], "no poses between --start 1001.1"),
    ],
)
def test_empty_time_window(
    logs: dict[str, Path], guard: OutputGuard, window: list[str], needle: str
) -> None:
    log = logs["ros2"]
    result = run_cli(
        "solve",
        log,
        log,
        "--a-frames",
        "world:tool",
        "--b-topic",
        "/pose",
        *window,
        "-o",
        guard.path,
    )
    message = assert_cli_error(result, 1, str(log), needle, "the stream covers")
    assert "None" not in message, message  # an open bound is not printed as 'None'
    guard.assert_untouched()


def test_end_before_start(logs: dict[str, Path], guard: OutputGuard) -> None:
    log = logs["mcap"]
    result = run_cli(
        "solve",
        log,
        log,
        "--a-topic",
        "/pose",
        "--b-topic",
        "/pose",
        "--start",
        "1001",
        "--end",
        "1000",
        "-o",
        guard.path,
    )
    assert_cli_error(result, 1, "--end 1000 is before --start 1001")
    guard.assert_untouched()


@pytest.mark.parametrize("fmt", FORMATS)
def test_inspect_and_export_on_a_truncated_log(
    logs: dict[str, Path], tmp_path: Path, fmt: str
) -> None:
    """`axxb inspect` and `axxb export` report damage the same way as `solve`."""
    good = logs[fmt]
    data = storage_file(good).read_bytes()
    bad = damaged_copy(good, tmp_path, data[: len(data) // 2], "half")
    message = assert_cli_error(run_cli("inspect", bad), 1, str(bad))
    assert "damaged" in message, message
    guard = OutputGuard(tmp_path / "results", "pose.csv")
    result = run_cli("export", bad, "--topic", "/pose", "-o", guard.path)
    assert_cli_error(result, 1, str(bad), "damaged")
    guard.assert_untouched()

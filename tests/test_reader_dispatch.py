"""read_stream / describe_source: format detection and dispatch (CSV here, logs via a stand-in).

The log reader (axxb_cli.io.logs) is another module; these tests replace it with a stand-in
module exposing the agreed names ``read_log_stream`` and ``describe_log``, so they check only
the dispatch, not the log reading.
"""

from __future__ import annotations

import inspect
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import axxb_cli
import axxb_cli.io
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError
from axxb_cli.io.csvfile import read_csv_stream
from axxb_cli.io.reader import describe_source, detect_format, read_stream

ROS1 = b"#ROSBAG V2.0\n"
MCAP = b"\x89MCAP0\r\n"
SQLITE = b"SQLite format 3\x00"


def csv_text(n: int = 5, seed: int = 0) -> str:
    rng = np.random.default_rng(seed)
    quaternions = Rotation.random(n, random_state=rng).as_quat()
    rows = [
        ",".join(repr(float(v)) for v in [0.1 * i, *rng.normal(size=3), *q])
        for i, q in enumerate(quaternions)
    ]
    return "\n".join(rows) + "\n"


class FakeLogs(types.ModuleType):
    """Stand-in for axxb_cli.io.logs that records its calls."""

    def __init__(self) -> None:
        super().__init__("axxb_cli.io.logs")
        self.calls: list[tuple[str, tuple[Any, ...], dict[str, Any]]] = []

    def read_log_stream(self, path: Any, topic=None, frames=None, time_source="header"):
        self.calls.append(("read", (path,), {"topic": topic, "frames": frames, "ts": time_source}))
        return PoseStream(
            t=np.array([1.0, 2.0]),
            poses=np.tile(np.eye(4), (2, 1, 1)),
            source=str(path),
            topic=topic,
            msgtype="geometry_msgs/msg/PoseStamped",
        )

    def describe_log(self, path: Any) -> dict[str, Any]:
        self.calls.append(("describe", (path,), {}))
        return {"format": "fake-log", "topics": []}


@pytest.fixture
def fake_logs(monkeypatch: pytest.MonkeyPatch) -> FakeLogs:
    fake = FakeLogs()
    monkeypatch.setitem(sys.modules, "axxb_cli.io.logs", fake)
    monkeypatch.setattr(axxb_cli.io, "logs", fake, raising=False)
    return fake


def message_of(call, path: Path) -> str:
    with pytest.raises(AxxbError) as info:
        call()
    message = str(info.value)
    assert str(path) in message and "\n" not in message, message
    return message


# --- CSV -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["a.csv", "a.txt", "a.tum", "a", "a.CSV", "poses.dat"])
def test_text_files_go_to_the_csv_reader(tmp_path: Path, name: str, fake_logs: FakeLogs) -> None:
    path = tmp_path / name
    path.write_text(csv_text())
    assert detect_format(path) == "csv"
    stream = read_stream(path)
    expected = read_csv_stream(path)
    np.testing.assert_array_equal(stream.t, expected.t)
    np.testing.assert_array_equal(stream.poses, expected.poses)
    assert stream.msgtype == "csv" and stream.source == str(path)
    assert fake_logs.calls == []


def test_package_level_read_stream_is_the_dispatcher() -> None:
    assert axxb_cli.read_stream is read_stream


def test_csv_options_pass_through(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_text("# axxb kind: motions\n" + csv_text())
    assert read_stream(path).kind == "motions"
    assert read_stream(path, kind="poses").kind == "poses"
    swapped = read_stream(path, quat_order="wxyz")
    # w x y z are in columns 7 4 5 6: the default layout again.
    by_columns = read_stream(path, columns="0,1,2,3,7,4,5,6", quat_order="wxyz")
    assert np.abs(swapped.poses - read_stream(path).poses).max() > 1e-3
    np.testing.assert_allclose(by_columns.poses, read_stream(path).poses, rtol=0, atol=0)


@pytest.mark.parametrize(
    ("option", "shown"),
    [({"topic": "/pose"}, "--topic /pose"), ({"frames": "a:b"}, "--frames a:b")],
)
def test_topic_or_frames_for_csv_is_an_error(tmp_path: Path, option, shown: str) -> None:
    path = tmp_path / "a.csv"
    path.write_text(csv_text())
    message = message_of(lambda: read_stream(path, **option), path)
    assert "CSV" in message and "no topics" in message and shown in message


def test_bad_time_source_and_kind(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_text(csv_text())
    assert "time source" in message_of(lambda: read_stream(path, time_source="wall"), path)
    assert "kind" in message_of(lambda: read_stream(path, kind="both"), path)
    read_stream(path, time_source="log")  # CSV rows have one time column: accepted, unused


def test_missing_and_unreadable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    missing = tmp_path / "nope.bag"
    assert "no such file" in message_of(lambda: read_stream(missing), missing)
    path = tmp_path / "a.csv"
    path.write_text(csv_text())

    def denied(self: Path, *args: Any, **kwargs: Any):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "open", denied)
    assert "permission denied" in message_of(lambda: read_stream(path), path)


def test_binary_non_log_file_is_a_clear_csv_error(tmp_path: Path) -> None:
    path = tmp_path / "image.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    assert "binary" in message_of(lambda: read_stream(path), path)


def test_describe_csv(tmp_path: Path, fake_logs: FakeLogs) -> None:
    path = tmp_path / "a.csv"
    path.write_text("# axxb kind: motions\n" + csv_text(11))
    info = describe_source(path)
    assert info["format"] == "csv" and info["kind"] == "motions" and info["rows"] == 11
    assert info["t_start"] == 0.0 and info["t_end"] == pytest.approx(1.0, abs=1e-12)
    assert info["rate_hz"] == pytest.approx(10.0, rel=1e-12)
    assert info["warnings"] == [] and info["path"] == str(path)
    single = tmp_path / "one.csv"
    single.write_text(csv_text(1))
    assert describe_source(single)["rate_hz"] is None
    assert fake_logs.calls == []


# --- logs ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "head", "expected"),
    [
        ("run.bag", ROS1, "rosbag1"),
        ("run.mcap", MCAP, "mcap"),
        ("run.db3", SQLITE, "sqlite"),
        ("misnamed.csv", ROS1, "rosbag1"),  # signature beats the name
        ("misnamed.txt", MCAP, "mcap"),
        ("noext", SQLITE, "sqlite"),
    ],
)
def test_log_signatures_dispatch_to_logs(
    tmp_path: Path, fake_logs: FakeLogs, name: str, head: bytes, expected: str
) -> None:
    path = tmp_path / name
    path.write_bytes(head + b"\x00" * 100)
    assert detect_format(path) == expected
    stream = read_stream(path, topic="/pose", time_source="log")
    assert stream.topic == "/pose" and len(stream) == 2
    assert fake_logs.calls == [("read", (path,), {"topic": "/pose", "frames": None, "ts": "log"})]
    assert describe_source(path) == {"format": "fake-log", "topics": []}
    assert fake_logs.calls[-1] == ("describe", (path,), {})


@pytest.mark.parametrize("inside", ["metadata.yaml", "bag_0.db3", "bag_0.mcap"])
def test_ros2_bag_directory(tmp_path: Path, fake_logs: FakeLogs, inside: str) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / inside).write_bytes(b"x")
    assert detect_format(bag) == "ros2-dir"
    read_stream(bag, frames="base:tool")
    assert fake_logs.calls == [
        ("read", (bag,), {"topic": None, "frames": "base:tool", "ts": "header"})
    ]


def test_ros2_metadata_file_stands_for_its_bag(tmp_path: Path, fake_logs: FakeLogs) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert detect_format(bag / "metadata.yaml") == "ros2-dir"
    read_stream(bag / "metadata.yaml", topic="/x")
    assert fake_logs.calls[0][1] == (bag / "metadata.yaml",)


def test_plain_directory_is_an_error(tmp_path: Path, fake_logs: FakeLogs) -> None:
    (tmp_path / "notes.txt").write_text("hi")
    message = message_of(lambda: read_stream(tmp_path), tmp_path)
    assert "directory" in message and "metadata.yaml" in message
    assert fake_logs.calls == []


@pytest.mark.parametrize(
    ("name", "what"), [("a.bag", "ROS 1 bag"), ("a.mcap", "MCAP"), ("a.db3", "sqlite3")]
)
def test_log_extension_without_signature(tmp_path: Path, fake_logs, name: str, what: str) -> None:
    path = tmp_path / name
    path.write_text(csv_text())
    message = message_of(lambda: read_stream(path), path)
    assert what in message and "signature" in message
    path.write_bytes(b"")
    assert "empty" in message_of(lambda: read_stream(path), path)
    assert fake_logs.calls == []


def test_kind_override_and_csv_options_for_logs(tmp_path: Path, fake_logs: FakeLogs) -> None:
    path = tmp_path / "run.bag"
    path.write_bytes(ROS1)
    assert read_stream(path, topic="/a", kind="motions").kind == "motions"
    assert read_stream(path, topic="/a").kind == "poses"
    # CSV-only options (the CLI passes them for both streams) are not given to the log reader.
    stream = read_stream(path, topic="/a", columns="0,1,2,3,4,5,6,7", quat_order="wxyz")
    assert len(stream) == 2
    assert fake_logs.calls[-1] == ("read", (path,), {"topic": "/a", "frames": None, "ts": "header"})
    assert describe_source(path, columns="0,1,2,3,4,5,6,7") == {"format": "fake-log", "topics": []}


def test_csv_reading_does_not_import_the_log_readers(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_text(csv_text())
    code = (
        "import sys, axxb_cli\n"
        f"s = axxb_cli.read_stream({str(path)!r})\n"
        "assert len(s) == 5\n"
        "loaded = [m for m in ('axxb_cli.io.logs', 'rosbags', 'mcap') if m in sys.modules]\n"
        "print(','.join(loaded))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""


def test_real_logs_module_has_the_agreed_functions() -> None:
    try:
        from axxb_cli.io import logs
    except ImportError as exc:  # the logs helper's module may not be written yet
        pytest.skip(f"axxb_cli.io.logs not importable yet: {exc}")
    read_params = inspect.signature(logs.read_log_stream).parameters
    assert list(read_params)[:4] == ["path", "topic", "frames", "time_source"]
    assert read_params["time_source"].default == "header"
    assert list(inspect.signature(logs.describe_log).parameters)[:1] == ["path"]


def test_files_written_by_the_real_libraries_are_detected(tmp_path: Path) -> None:
    """The signatures checked are the ones sqlite3, mcap and rosbags actually write."""
    import sqlite3

    from mcap.writer import Writer as McapWriter
    from rosbags.rosbag1 import Writer as Rosbag1Writer

    database = tmp_path / "x.data"
    with sqlite3.connect(database) as connection:
        connection.execute("create table t (a integer)")
    connection.close()
    assert detect_format(database) == "sqlite"

    mcap_path = tmp_path / "x.bin"
    with mcap_path.open("wb") as handle:
        writer = McapWriter(handle)
        writer.start()
        writer.finish()
    assert detect_format(mcap_path) == "mcap"

    bag = tmp_path / "x.csv"  # a misnamed bag
    with Rosbag1Writer(tmp_path / "real.bag"):
        pass
    bag.write_bytes((tmp_path / "real.bag").read_bytes())
    assert detect_format(bag) == "rosbag1"
    assert detect_format(tmp_path / "real.bag") == "rosbag1"

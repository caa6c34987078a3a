"""Log-reader messages of issue 14: what a file is, instead of 'damaged' or a traceback."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from logfixtures import random_stream
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_typestore

from axxb_cli.errors import AxxbError
from axxb_cli.io import logs
from axxb_cli.io.logwriters import DynamicTransform, write_log

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
POSE = "geometry_msgs/msg/PoseStamped"
POSE_DEFINITION = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + "=" * 80 + "\nMSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\nstring frame_id\n" + "=" * 80 + "\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n" + "=" * 80 + "\n"
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion "
    "orientation\n" + "=" * 80 + "\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\n"
    "float64 z\n" + "=" * 80 + "\nMSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\n"
    "float64 z 0\nfloat64 w 1\n"
)


def _pose_payload(k: int) -> bytes:
    T = ROS2.types
    msg = T[POSE](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id="w"
        ),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=1.0 * k, y=2.0, z=3.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return bytes(ROS2.serialize_cdr(msg, POSE))


def _mcap(path: Path, profile: str, schema: tuple[str, str], payloads: list[bytes]) -> Path:
    with path.open("wb") as handle:
        writer = McapWriter(handle)
        writer.start(profile=profile, library="test")
        sid = writer.register_schema(schema[0], "ros2msg", schema[1].encode())
        cid = writer.register_channel("/p", "cdr", sid)
        for k, data in enumerate(payloads):
            writer.add_message(cid, log_time=k * 10**9, data=data, publish_time=k * 10**9)
        writer.finish()
    return path


def test_mcap_without_ros2_profile_reads_or_says_what_it_is(tmp_path: Path) -> None:
    good = _mcap(
        tmp_path / "a.mcap", "", (POSE, POSE_DEFINITION), [_pose_payload(k) for k in range(5)]
    )
    stream = logs.read_log_stream(good, topic="/p")
    np.testing.assert_array_equal(stream.poses[:, 0, 3], np.arange(5.0))
    # a payload the bulk decoder refuses goes to rosbags, which refuses the profile
    bad = _mcap(tmp_path / "b.mcap", "", (POSE, POSE_DEFINITION), [_pose_payload(0) + b"\0" * 8])
    with pytest.raises(
        AxxbError, match=r"MCAP file with profile '', not 'ros2' \(message encodings: cdr\)"
    ) as err:
        logs.read_log_stream(bad, topic="/p")
    assert "damaged" not in str(err.value)


def test_pose_named_schema_with_other_fields(tmp_path: Path) -> None:
    odd = "float64 x\nfloat64 y\n"
    data = np.array([0, 1, 0, 0], np.uint8).tobytes() + np.array([1.0, 2.0]).tobytes()
    path = _mcap(tmp_path / "odd.mcap", "ros2", ("my_msgs/msg/PoseStamped", odd), [data] * 3)
    with pytest.raises(AxxbError) as err:
        logs.read_log_stream(path, topic="/p")
    assert "/p" in str(err.value) and "\n" not in str(err.value)
    same_name = _mcap(tmp_path / "same.mcap", "ros2", (POSE, odd), [data] * 3)
    with pytest.raises(
        AxxbError, match=r"\[/p\]: the log's own definition of geometry_msgs/msg/PoseStamped lacks"
    ):
        logs.read_log_stream(same_name, topic="/p")


def test_ros2_directory_without_metadata(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = write_log(tmp_path / "bag", {"/p": random_stream(12)}, "ros2")
    want = logs.read_log_stream(bag, topic="/p")
    (bag / "metadata.yaml").unlink()
    got = logs.read_log_stream(bag, topic="/p")  # bulk path: the .db3 alone
    np.testing.assert_array_equal(got.poses, want.poses)
    monkeypatch.setattr(logs, "_fast_read", lambda *args, **kwargs: None)
    got = logs.read_log_stream(bag, topic="/p")  # rosbags on the one storage file
    np.testing.assert_array_equal(got.poses, want.poses)
    shutil.copy(next(bag.glob("*.db3")), bag / "second.db3")
    with pytest.raises(AxxbError, match=r"without metadata.yaml, holding 2 storage files"):
        logs.read_log_stream(bag, topic="/p")


def test_two_parents_warned_when_reading(tmp_path: Path) -> None:
    s = random_stream(30)
    path = write_log(
        tmp_path / "tf.mcap",
        {"/p": random_stream(5)},
        "mcap",
        tf=[
            DynamicTransform("world", "base", s),
            DynamicTransform("odom", "base", s),
            DynamicTransform("base", "tool", s),
        ],
    )
    stream = logs.read_log_stream(path, frames="world:tool")
    assert any("'base' has 2 parents (odom, world)" in w for w in stream.warnings)

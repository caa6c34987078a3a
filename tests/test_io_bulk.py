"""The bulk decoder against rosbags' own per-message deserialisation, on every format.

Each log is written with the real writers (rosbags ROS 1 and ROS 2 writers, the mcap
writer) and holds the pose topic with frame ids of varied lengths (so payloads of
several layouts share a topic), both CDR byte orders where the format allows it, log
times out of header order, and a second topic interleaved.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from axxb_cli.io.bulk import read_topic_bulk, read_topic_fast, stamp_seconds

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)

POSE = "geometry_msgs/msg/PoseStamped"
TYPES = [
    POSE,
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TransformStamped",
    "nav_msgs/msg/Odometry",
]
FRAMES = ["", "w", "map", "odom", "world", "base_link", "camera_color_optical_frame_xyz"]
N = 120


def make_message(
    typestore: object,
    msgtype: str,
    i: int,
    rng: np.random.Generator,
    frames: list[str] = FRAMES,
) -> object:
    """One message of ``msgtype`` with random pose, varied frame ids, random stamp."""
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, 10**9))
    )
    header_fields = {"stamp": stamp, "frame_id": frames[i % len(frames)]}
    if typestore is ROS1:
        header_fields["seq"] = i * 31 + 7
    header = types["std_msgs/msg/Header"](**header_fields)
    child = frames[(3 * i + 1) % len(frames)]
    xyz = rng.normal(size=3) * 10.0
    quat = Rotation.random(random_state=int(rng.integers(2**31))).as_quat()
    point = types["geometry_msgs/msg/Point"](*map(float, xyz))
    orientation = types["geometry_msgs/msg/Quaternion"](*map(float, quat))
    pose = types["geometry_msgs/msg/Pose"](point, orientation)
    covariance = rng.normal(size=36)
    if msgtype == POSE:
        return types[POSE](header, pose)
    if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return types[msgtype](
            header, types["geometry_msgs/msg/PoseWithCovariance"](pose, covariance)
        )
    if msgtype == "geometry_msgs/msg/TransformStamped":
        translation = types["geometry_msgs/msg/Vector3"](*map(float, xyz))
        transform = types["geometry_msgs/msg/Transform"](translation, orientation)
        return types[msgtype](header, child, transform)
    twist = types["geometry_msgs/msg/Twist"](
        types["geometry_msgs/msg/Vector3"](1.0, 2.0, 3.0),
        types["geometry_msgs/msg/Vector3"](4.0, 5.0, 6.0),
    )
    return types[msgtype](
        header,
        child,
        types["geometry_msgs/msg/PoseWithCovariance"](pose, covariance),
        types["geometry_msgs/msg/TwistWithCovariance"](twist, rng.normal(size=36)),
    )


def log_times(n: int, rng: np.random.Generator) -> list[int]:
    """Distinct log times in ns, written out of order (readers must sort them)."""
    times = 1_600_000_000 * 10**9 + np.arange(n) * 7_000_001 + 13
    return [int(x) for x in rng.permutation(times)]


def string_message(typestore: object, i: int) -> object:
    return typestore.types["std_msgs/msg/String"](data="x" * (i % 9))


def write_ros1(
    path: Path, msgtype: str, compression: str | None = None, frames: list[str] = FRAMES
) -> Path:
    rng = np.random.default_rng(1)
    writer = Ros1Writer(path)
    if compression:
        writer.set_compression(Ros1Writer.CompressionFormat[compression.upper()])
    writer.chunk_threshold = 3000  # many chunks
    with writer:
        pose = writer.add_connection("/pose", msgtype, typestore=ROS1)
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ROS1)
        for i, t in enumerate(log_times(N, rng)):
            msg = make_message(ROS1, msgtype, i, rng, frames)
            writer.write(pose, t, ROS1.serialize_ros1(msg, msgtype))
            if i % 3 == 0:
                writer.write(
                    chatter,
                    t + 1,
                    ROS1.serialize_ros1(string_message(ROS1, i), "std_msgs/msg/String"),
                )
    return path


def cdr_payloads(
    msgtype: str, mixed_endian: bool, in_order: bool = False, frames: list[str] = FRAMES
) -> list[tuple[int, bytes]]:
    """(log time, CDR payload) pairs; every third one big-endian when ``mixed_endian``."""
    rng = np.random.default_rng(2)
    out = []
    times = log_times(N, rng)
    for i, t in enumerate(sorted(times) if in_order else times):
        msg = make_message(ROS2, msgtype, i, rng, frames)
        little = not (mixed_endian and i % 3 == 1)
        out.append((t, bytes(ROS2.serialize_cdr(msg, msgtype, little_endian=little))))
    return out


def write_ros2(
    path: Path,
    msgtype: str,
    storage: StoragePlugin,
    mixed_endian: bool = True,
    compression: CompressionMode | None = None,
    frames: list[str] = FRAMES,
) -> Path:
    writer = Ros2Writer(path, version=9, storage_plugin=storage)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        pose = writer.add_connection("/pose", msgtype, typestore=ROS2)
        chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ROS2)
        for i, (t, data) in enumerate(cdr_payloads(msgtype, mixed_endian, frames=frames)):
            writer.write(pose, t, data)
            if i % 3 == 0:
                string = ROS2.serialize_cdr(string_message(ROS2, i), "std_msgs/msg/String")
                writer.write(chatter, t + 1, string)
    return path


def write_mcap(
    path: Path,
    msgtype: str,
    compression: CompressionType,
    mixed_endian: bool = True,
    chunk_size: int = 2500,
    in_order: bool = False,
    **options: object,
) -> Path:
    pose_def = ROS2.generate_msgdef(msgtype, ros_version=2)[0]
    string_def = ROS2.generate_msgdef("std_msgs/msg/String", ros_version=2)[0]
    with path.open("wb") as handle:
        writer = McapWriter(handle, chunk_size=chunk_size, compression=compression, **options)
        writer.start(profile="ros2", library="test")
        pose_schema = writer.register_schema(msgtype, "ros2msg", pose_def.encode())
        string_schema = writer.register_schema(
            "std_msgs/msg/String", "ros2msg", string_def.encode()
        )
        pose = writer.register_channel("/pose", "cdr", pose_schema)
        chatter = writer.register_channel("/chatter", "cdr", string_schema)
        for i, (t, data) in enumerate(cdr_payloads(msgtype, mixed_endian, in_order)):
            writer.add_message(pose, t, data, t)
            if i % 3 == 0:
                string = ROS2.serialize_cdr(string_message(ROS2, i), "std_msgs/msg/String")
                writer.add_message(chatter, t + 1, bytes(string), t + 1)
        writer.finish()
    return path


def distinct(names: list[str]) -> list[str]:
    return list(dict.fromkeys(names))


def reference(path: Path, topic: str, time_source: str) -> dict[str, object]:
    """rosbags' own reading: AnyReader, deserialize each message, then arrays."""
    t, values, frames, children = [], [], [], []
    with AnyReader([path], default_typestore=ROS2) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, log_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            if time_source == "header":
                t.append(stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec))
            else:
                t.append(stamp_seconds(*divmod(log_ns, 10**9)))
            if hasattr(msg, "transform"):
                position, orientation = msg.transform.translation, msg.transform.rotation
            else:
                pose = msg.pose.pose if hasattr(msg.pose, "covariance") else msg.pose
                position, orientation = pose.position, pose.orientation
            xyz = [position.x, position.y, position.z]
            values.append([*xyz, orientation.x, orientation.y, orientation.z, orientation.w])
            frames.append(msg.header.frame_id)
            if hasattr(msg, "child_frame_id"):
                children.append(msg.child_frame_id)
    return {
        "t": np.array(t),
        "values": np.array(values),
        "frame_ids": distinct(frames),
        "child_frame_ids": distinct(children),
    }


def assert_matches_rosbags(path: Path, msgtype: str, topic: str = "/pose", n: int = N) -> None:
    """t, poses and frame ids equal rosbags' per-message decode, for both time sources."""
    for time_source in ("header", "log"):
        result = read_topic_fast(path, topic, msgtype, time_source)
        assert result is not None, f"bulk path declined {path.name} ({msgtype})"
        full = read_topic_bulk(path, topic, msgtype, time_source)
        assert full is not None
        t, poses, frame_id = result
        expected = reference(path, topic, time_source)
        values = expected["values"]
        assert t.shape == (n,) and poses.shape == (n, 4, 4)
        np.testing.assert_array_equal(t, expected["t"])
        np.testing.assert_array_equal(poses[:, :3, 3], values[:, :3])
        rotations = np.stack([Rotation.from_quat(q).as_matrix() for q in values[:, 3:]])
        np.testing.assert_allclose(poses[:, :3, :3], rotations, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(poses[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
        assert frame_id == expected["frame_ids"][0]
        assert full.frame_ids == expected["frame_ids"]
        assert full.child_frame_ids == expected["child_frame_ids"]
        np.testing.assert_array_equal(full.t, t)
        np.testing.assert_array_equal(full.poses, poses)


# Every type uncompressed; the compressions with PoseStamped.
@pytest.mark.parametrize(
    ("msgtype", "compression"), [(m, None) for m in TYPES] + [(POSE, "bz2"), (POSE, "lz4")]
)
def test_ros1_bag(tmp_path: Path, msgtype: str, compression: str | None) -> None:
    assert_matches_rosbags(write_ros1(tmp_path / "log.bag", msgtype, compression), msgtype)


@pytest.mark.parametrize("msgtype", TYPES)
@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bag(tmp_path: Path, msgtype: str, storage: StoragePlugin) -> None:
    path = write_ros2(tmp_path / "bag", msgtype, storage)
    assert_matches_rosbags(path, msgtype)


def test_ros2_bag_storage_files_directly(tmp_path: Path) -> None:
    sqlite = write_ros2(tmp_path / "a", POSE, StoragePlugin.SQLITE3)
    mcap = write_ros2(tmp_path / "b", POSE, StoragePlugin.MCAP)
    assert_matches_rosbags(sqlite / "a.db3", POSE)
    assert_matches_rosbags(mcap / "b.mcap", POSE)


def test_ros2_mcap_storage_zstd(tmp_path: Path) -> None:
    path = write_ros2(
        tmp_path / "bag", POSE, StoragePlugin.MCAP, compression=CompressionMode.STORAGE
    )
    assert_matches_rosbags(path, POSE)


# Every type zstd-compressed; the other chunk compressions with PoseStamped.
@pytest.mark.parametrize(
    ("msgtype", "compression"),
    [(m, CompressionType.ZSTD) for m in TYPES]
    + [(POSE, CompressionType.NONE), (POSE, CompressionType.LZ4)],
)
def test_standalone_mcap(tmp_path: Path, msgtype: str, compression: CompressionType) -> None:
    path = write_mcap(tmp_path / "log.mcap", msgtype, compression)
    assert_matches_rosbags(path, msgtype)


def test_big_endian_only_and_msgtype_spellings(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / "be.mcap"
    with path.open("wb") as handle:
        writer = McapWriter(handle, chunk_size=4000, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(POSE, "ros2msg", ROS2.generate_msgdef(POSE, 2)[0].encode())
        channel = writer.register_channel("/pose", "cdr", schema)
        for i, t in enumerate(sorted(log_times(N, rng))):
            msg = make_message(ROS2, POSE, i, rng)
            writer.add_message(
                channel, t, bytes(ROS2.serialize_cdr(msg, POSE, little_endian=False)), t
            )
        writer.finish()
    assert_matches_rosbags(path, POSE)
    a = read_topic_fast(path, "/pose", "geometry_msgs/PoseStamped")
    b = read_topic_fast(path, "/pose", POSE)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a[1], b[1])


# ------------------------------------------------------------------ unsupported -> None


def test_none_for_unknown_type_wrong_type_missing_topic_and_options(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "log.bag", POSE)
    ros2 = write_ros2(tmp_path / "bag", POSE, StoragePlugin.SQLITE3)
    mcap = write_mcap(tmp_path / "log.mcap", POSE, CompressionType.ZSTD)
    for path in (bag, ros2, mcap):
        assert read_topic_fast(path, "/chatter", "std_msgs/msg/String") is None
        assert read_topic_fast(path, "/pose", "geometry_msgs/msg/TransformStamped") is None
        assert read_topic_fast(path, "/chatter", POSE) is None  # topic holds another type
        assert read_topic_fast(path, "/nothing", POSE) is None
        assert read_topic_fast(path, "/pose", POSE, time_source="publish") is None
        assert read_topic_fast(path, "/pose", POSE) is not None
    other = tmp_path / "poses.csv"
    other.write_text("0 0 0 0 0 0 0 1\n")
    assert read_topic_fast(other, "/pose", POSE) is None
    assert read_topic_fast(tmp_path / "missing.bag", "/pose", POSE) is None


@pytest.mark.parametrize("mode", [CompressionMode.MESSAGE, CompressionMode.FILE])
def test_none_for_ros2_message_and_file_compression(tmp_path: Path, mode: CompressionMode) -> None:
    path = write_ros2(tmp_path / "bag", POSE, StoragePlugin.SQLITE3, compression=mode)
    assert read_topic_fast(path, "/pose", POSE) is None
    for storage_file in path.glob("*.db3*"):
        assert read_topic_fast(storage_file, "/pose", POSE) is None


def test_none_for_mcap_without_index_or_chunks(tmp_path: Path) -> None:
    plain = {"compression": CompressionType.NONE, "in_order": True}
    no_index = write_mcap(tmp_path / "a.mcap", POSE, index_types=IndexType.NONE, **plain)
    no_chunks = write_mcap(tmp_path / "b.mcap", POSE, use_chunking=False, **plain)
    no_stats = write_mcap(tmp_path / "c.mcap", POSE, use_statistics=False, **plain)
    for path in (no_index, no_chunks, no_stats):
        assert read_topic_fast(path, "/pose", POSE) is None
        assert len(reference(path, "/pose", "header")["t"]) == N  # rosbags still reads them


def test_none_for_xcdr2_and_non_unit_quaternions(tmp_path: Path) -> None:
    def write(path: Path, payloads: list[bytes]) -> Path:
        with path.open("wb") as handle:
            writer = McapWriter(handle, compression=CompressionType.NONE)
            writer.start(profile="ros2", library="test")
            schema = writer.register_schema(POSE, "ros2msg", b"")
            channel = writer.register_channel("/pose", "cdr", schema)
            for i, data in enumerate(payloads):
                writer.add_message(channel, i + 1, data, i + 1)
            writer.finish()
        return path

    rng = np.random.default_rng(3)
    good = [bytearray(ROS2.serialize_cdr(make_message(ROS2, POSE, i, rng), POSE)) for i in range(5)]
    assert read_topic_fast(write(tmp_path / "ok.mcap", [bytes(g) for g in good]), "/pose", POSE)
    xcdr2 = [bytes(g) for g in good]
    xcdr2[2] = b"\x00\x07" + xcdr2[2][2:]
    assert read_topic_fast(write(tmp_path / "x.mcap", xcdr2), "/pose", POSE) is None
    scaled = ROS2.deserialize_cdr(bytes(good[1]), POSE)
    scaled.pose.orientation.w *= 1.01
    far = [bytes(g) for g in good]
    far[1] = bytes(ROS2.serialize_cdr(scaled, POSE))
    assert read_topic_fast(write(tmp_path / "q.mcap", far), "/pose", POSE) is None


def damaged_variants(data: bytes) -> list[bytes]:
    """Truncations and overwritten spans at many places of a file."""
    rng = np.random.default_rng(4)
    out = [data[:cut] for cut in (0, 10, len(data) // 3, len(data) // 2, len(data) - 9)]
    for begin in itertools.chain(rng.integers(0, len(data) - 16, size=30), [len(data) - 40]):
        spoiled = bytearray(data)
        spoiled[begin : begin + 16] = rng.integers(0, 256, size=16, dtype=np.uint8).tobytes()
        out.append(bytes(spoiled))
    return out


@pytest.mark.parametrize("kind", ["bag", "mcap", "db3"])
def test_damaged_files_never_raise(tmp_path: Path, kind: str) -> None:
    if kind == "bag":
        source = write_ros1(tmp_path / "src.bag", POSE)
    elif kind == "mcap":
        source = write_mcap(tmp_path / "src.mcap", POSE, CompressionType.ZSTD)
    else:
        source = write_ros2(tmp_path / "src", POSE, StoragePlugin.SQLITE3) / "src.db3"
    expected = read_topic_fast(source, "/pose", POSE)
    assert expected is not None
    for k, data in enumerate(damaged_variants(source.read_bytes())):
        target = tmp_path / f"damaged{k}{source.suffix}"
        target.write_bytes(data)
        result = read_topic_fast(target, "/pose", POSE)  # must not raise
        if result is not None:  # damage outside what is read, or inside the pose values
            assert result[0].shape == expected[0].shape


def test_small_windows_batches_and_blocks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Many memory-mapped windows, sqlite3 batches and pose blocks give the same result."""
    from axxb_cli.io import bulk

    paths = [
        write_ros1(tmp_path / "log.bag", POSE),
        write_ros2(tmp_path / "sq", POSE, StoragePlugin.SQLITE3),
        write_ros2(tmp_path / "mc", POSE, StoragePlugin.MCAP),
        write_mcap(tmp_path / "log.mcap", POSE, CompressionType.NONE),
    ]
    monkeypatch.setattr(bulk, "_WINDOW_BYTES", 700)
    monkeypatch.setattr(bulk, "_SQLITE_BATCH", 7)
    monkeypatch.setattr(bulk, "_BLOCK", 16)
    for path in paths:
        assert_matches_rosbags(path, POSE)


@pytest.mark.parametrize("msgtype", [POSE, "geometry_msgs/msg/TransformStamped"])
def test_sqlite_uniform_payloads_and_mixed_batches(
    tmp_path: Path, msgtype: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One frame id (equal payload sizes: the one-blob-per-batch path), and batches that
    mix both paths (a few payloads of another size)."""
    from axxb_cli.io import bulk

    uniform = write_ros2(tmp_path / "u", msgtype, StoragePlugin.SQLITE3, frames=["world"])
    assert_matches_rosbags(uniform, msgtype)
    mostly = ["world"] * 40 + ["map"]
    mixed = write_ros2(tmp_path / "m", msgtype, StoragePlugin.SQLITE3, frames=mostly)
    monkeypatch.setattr(bulk, "_SQLITE_BATCH", 16)
    assert_matches_rosbags(mixed, msgtype)
    assert_matches_rosbags(uniform, msgtype)


def test_none_when_metadata_count_is_wrong(tmp_path: Path) -> None:
    path = write_ros2(tmp_path / "bag", POSE, StoragePlugin.SQLITE3, frames=["world"])
    metadata = path / "metadata.yaml"
    text = metadata.read_text()
    assert f"message_count: {N}" in text
    assert read_topic_fast(path, "/pose", POSE) is not None
    for wrong in (N - 1, N + 1):
        metadata.write_text(text.replace(f"message_count: {N}", f"message_count: {wrong}"))
        assert read_topic_fast(path, "/pose", POSE) is None


def test_sqlite_scan_goes_on_when_rows_follow_the_announced_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The scan may stop once a topic's announced rows are found, but only when no row of
    it follows: a count lower than the rows, reached mid-table, still shows every row
    (and the decoder then hands the topic back)."""
    from axxb_cli.io import bulk
    from axxb_cli.io.bulk import sqlite

    path = write_ros2(tmp_path / "bag", POSE, StoragePlugin.SQLITE3, frames=["world"])
    (database,) = path.glob("*.db3")
    # /chatter follows every third /pose message: 2 of its rows in the first 7 row ids.
    plan = sqlite.sqlite_plan(database, "/chatter", "std_msgs/msg/String", 7, count=2)
    assert sum(s.starts.size for s in plan.segments) == len(range(0, N, 3))
    monkeypatch.setattr(bulk, "_SQLITE_BATCH", 7)
    metadata = path / "metadata.yaml"
    text = metadata.read_text()
    assert read_topic_fast(path, "/pose", POSE) is not None
    metadata.write_text(text.replace(f"message_count: {N}", f"message_count: {N - 1}"))
    assert read_topic_fast(path, "/pose", POSE) is None  # one more row than announced


def test_sqlite_scan_stops_early_for_a_topic_recorded_first(tmp_path: Path) -> None:
    """A topic whose rows all come first: one batch, then one count, then the scan stops,
    with every row decoded as rosbags reads it."""
    from axxb_cli.io.bulk import sqlite

    bag = tmp_path / "bag"
    writer = Ros2Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3)
    payloads = cdr_payloads(POSE, mixed_endian=False, in_order=True, frames=["world"])
    with writer:
        first = writer.add_connection("/first", POSE, typestore=ROS2)
        later = writer.add_connection("/pose", POSE, typestore=ROS2)
        for t, data in payloads[:5]:
            writer.write(first, t, data)
        for t, data in payloads[5:]:
            writer.write(later, t, data)
    (database,) = bag.glob("*.db3")
    queries: list[str] = []
    connection = sqlite.sqlite3.connect(database)
    real_connect = sqlite.sqlite3.connect
    try:
        sqlite.sqlite3.connect = lambda *a, **k: connection  # type: ignore[assignment]
        connection.set_trace_callback(queries.append)
        plan = sqlite.sqlite_plan(database, "/first", POSE, 8, count=5)
        segments = list(plan.segments)
    finally:
        sqlite.sqlite3.connect = real_connect  # type: ignore[assignment]
    assert [s.starts.size for s in segments] == [5]
    assert sum(1 for q in queries if "group_concat" in q) == 1  # not one per batch of ids
    got = read_topic_bulk(bag, "/first", POSE)
    assert got is not None
    with AnyReader([bag], default_typestore=ROS2) as reader:
        connections = [c for c in reader.connections if c.topic == "/first"]
        stamps = [
            reader.deserialize(raw, POSE).header.stamp
            for _, _, raw in reader.messages(connections=connections)
        ]
    np.testing.assert_array_equal(got.t, [stamp_seconds(s.sec, s.nanosec) for s in stamps])


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_ros2_bag_split_into_two_files(tmp_path: Path, storage: StoragePlugin) -> None:
    """A bag whose metadata.yaml lists two storage files (as `ros2 bag record` splits)."""
    import yaml

    suffix = ".db3" if storage == StoragePlugin.SQLITE3 else ".mcap"
    payloads = cdr_payloads(POSE, mixed_endian=True, in_order=True)
    halves = [payloads[: N // 2], payloads[N // 2 :]]
    for k, half in enumerate(halves):
        with Ros2Writer(tmp_path / f"part{k}", version=9, storage_plugin=storage) as writer:
            connection = writer.add_connection("/pose", POSE, typestore=ROS2)
            for t, data in half:
                writer.write(connection, t, data)
    bag = tmp_path / "part0"
    (tmp_path / "part1" / f"part1{suffix}").rename(bag / f"part1{suffix}")
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    info["relative_file_paths"].append(f"part1{suffix}")
    info["message_count"] = N
    info["topics_with_message_count"][0]["message_count"] = N
    (bag / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    assert_matches_rosbags(bag, POSE)


def test_chunk_crc_checked_like_rosbags(tmp_path: Path) -> None:
    """A flipped bit inside a pose value of a chunk with a CRC: rosbags raises, we decline."""
    path = write_mcap(tmp_path / "log.mcap", POSE, CompressionType.NONE, mixed_endian=False)
    data = bytearray(path.read_bytes())
    first = bytes(cdr_payloads(POSE, mixed_endian=False)[0][1])
    at = bytes(data).index(first) + len(first) - 56 + 5  # inside position.x
    data[at] ^= 0x10
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    assert read_topic_fast(path, "/pose", POSE) is not None
    assert read_topic_fast(damaged, "/pose", POSE) is None
    with pytest.raises(Exception, match=r"(?i)checksum|crc"):
        reference(damaged, "/pose", "header")


def test_none_for_unindexed_ros1_bag(tmp_path: Path) -> None:
    """A bag whose writer never wrote the index (index_pos 0): rosbags refuses it too."""
    path = tmp_path / "unindexed.bag"
    writer = Ros1Writer(path)
    writer.open()
    connection = writer.add_connection("/pose", POSE, typestore=ROS1)
    rng = np.random.default_rng(6)
    for i, t in enumerate(log_times(10, rng)):
        writer.write(connection, t, ROS1.serialize_ros1(make_message(ROS1, POSE, i, rng), POSE))
    writer.write_chunk(writer.chunks[-1])
    writer.abort()
    assert read_topic_fast(path, "/pose", POSE) is None
    with pytest.raises(Exception, match=r"(?i)index"):
        reference(path, "/pose", "header")


def test_sqlite_topic_stats_one_scan_equals_group_by(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Counts and first / last log times per topic from FILTERed aggregates (one scan)
    equal GROUP BY's, and rosbags' own; a topic without messages counts 0."""
    from axxb_cli.io.bulk import sqlite

    bag = tmp_path / "bag"
    payloads = cdr_payloads(POSE, mixed_endian=False, frames=["world"])
    with Ros2Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        pose = writer.add_connection("/pose", POSE, typestore=ROS2)
        other = writer.add_connection("/other", POSE, typestore=ROS2)
        writer.add_connection("/empty", POSE, typestore=ROS2)
        for i, (t, data) in enumerate(payloads):
            writer.write(pose if i % 4 else other, t, data)
    (database,) = bag.glob("*.db3")
    one_scan = sqlite.sqlite_topics(database, with_times=True)
    monkeypatch.setattr(sqlite, "FILTER_TOPICS", 0)
    assert sqlite.sqlite_topics(database, with_times=True) == one_scan
    expected = {}
    with AnyReader([bag], default_typestore=ROS2) as reader:
        for connection in reader.connections:
            times = [ns for _, ns, _ in reader.messages(connections=[connection])]
            expected[connection.topic] = (
                (len(times), min(times), max(times)) if times else (0, -1, -1)
            )
    assert {name: tuple(rest) for name, _, *rest in one_scan} == expected

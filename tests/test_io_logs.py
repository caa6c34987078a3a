"""Log readers and writers: round trips through the real libraries, errors, damage."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from logfixtures import (
    FORMAT_KEYS,
    FORMATS,
    LOG_VARIANTS,
    MSGTYPES,
    log_name,
    nanosecond_times,
    random_poses,
    random_stream,
    raw_pose_messages,
    storage_file,
    tf_tree_log,
    write_string_topic_log,
)
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError
from axxb_cli.io import bulk, logs
from axxb_cli.io.logs import describe_log, detect_log_format, read_log_stream
from axxb_cli.io.logwriters import (
    WRITE_MSGTYPES,
    DynamicTransform,
    RawTopic,
    encode_pose_payloads,
    log_typestore,
    seconds_to_sec_nsec,
    write_log,
    write_raw_log,
)

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TRANSFORM = "geometry_msgs/msg/TransformStamped"


@pytest.fixture(params=["rosbags", "bulk"])
def decoder(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run a test through the per-message rosbags path and through the bulk hook."""
    if request.param == "rosbags":
        monkeypatch.setattr(bulk, "read_topic_bulk", lambda *args: None)
    return str(request.param)


# ------------------------------------------------------------------ round trips


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("msgtype", MSGTYPES)
def test_round_trip_every_format_and_type(
    tmp_path: Path, decoder: str, fmt: str, msgtype: str
) -> None:
    a, b = random_stream(200, seed=1), random_stream(150, seed=2, start_s=1000.003)
    path = write_log(tmp_path / log_name(fmt), {"/hand": a, "/eye": b}, fmt, msgtype=msgtype)
    for topic, expected in (("/hand", a), ("/eye", b)):
        got = read_log_stream(path, topic=topic)
        assert got.t.shape == expected.t.shape
        np.testing.assert_allclose(got.t, expected.t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.poses, expected.poses, rtol=0, atol=1e-12)
        assert got.msgtype == WRITE_MSGTYPES[msgtype]
        assert got.topic == topic and got.frame_id == "world"
        assert got.warnings == []
    assert detect_log_format(path) == FORMAT_KEYS[fmt]


@pytest.mark.parametrize(("fmt", "compression", "name"), LOG_VARIANTS)
def test_round_trip_every_compression(
    tmp_path: Path, fmt: str, compression: str | None, name: str, decoder: str
) -> None:
    stream = random_stream(200, seed=3)
    path = write_log(tmp_path / name, {"/p": stream}, fmt, compression=compression)
    got = read_log_stream(path)
    np.testing.assert_allclose(got.t, stream.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.poses, stream.poses, rtol=0, atol=1e-12)


def test_standalone_mcap_is_read_by_the_mcap_library(tmp_path: Path) -> None:
    """An independent decoder (mcap_ros2) reads our .mcap: it is a standard ROS 2 MCAP."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    stream = random_stream(20, seed=4)
    path = write_log(tmp_path / "x.mcap", {"/p": stream}, "mcap", compression="zstd")
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        decoded = [msg for _, _, _, msg in reader.iter_decoded_messages()]
    assert len(decoded) == 20
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in decoded])
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in decoded])
    np.testing.assert_allclose(pos, stream.poses[:, :3, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(stamps, stream.t, rtol=0, atol=1e-12)


@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize("msgtype", list(WRITE_MSGTYPES.values()))
def test_bulk_payloads_equal_library_serialization(ros1: bool, msgtype: str) -> None:
    fmt = "bag" if ros1 else "ros2"
    t = nanosecond_times(7, 12.5, 333_333_333)
    poses = random_poses(7, 5)
    fields = np.hstack([poses[:, :3, 3], Rotation.from_matrix(poses[:, :3, :3]).as_quat()])
    _, expected = raw_pose_messages(fmt, msgtype, t, fields, frame_id="base_link")
    sec, nsec = seconds_to_sec_nsec("x", t)
    bulk_rows = encode_pose_payloads(
        log_typestore(ros1), msgtype, ros1, sec, nsec, fields, "base_link", "child"
    )
    assert [row.tobytes() for row in bulk_rows] == expected


def test_header_versus_log_time(tmp_path: Path, decoder: str) -> None:
    stream = random_stream(100, seed=6)
    receive = stream.t + 0.25
    for fmt in FORMATS:
        path = write_log(tmp_path / log_name(fmt), {"/p": stream}, fmt, log_times={"/p": receive})
        header = read_log_stream(path, "/p", time_source="header")
        logged = read_log_stream(path, "/p", time_source="log")
        np.testing.assert_allclose(header.t, stream.t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(logged.t, receive, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(logged.poses, header.poses)
    with pytest.raises(AxxbError, match="time source"):
        read_log_stream(path, "/p", time_source="wall")


def test_unsorted_and_duplicate_stamps(tmp_path: Path, decoder: str) -> None:
    t = nanosecond_times(10)
    order = np.array([0, 1, 5, 2, 3, 3, 4, 6, 7, 7, 9, 8])  # backwards twice, 2 duplicates
    poses = random_poses(order.shape[0], 7)
    stream = PoseStream(t[order], poses)
    receive = nanosecond_times(order.shape[0], 2000.0)  # recorded in this (wrong) order
    for fmt in FORMATS:
        path = write_log(tmp_path / log_name(fmt), {"/p": stream}, fmt, log_times={"/p": receive})
        got = read_log_stream(path, "/p")
        np.testing.assert_allclose(got.t, t, rtol=0, atol=1e-12)
        # stable sort, first duplicate kept: rows 4 (not 5) and 8 (not 9) of the file
        keep = [0, 1, 3, 4, 6, 2, 7, 8, 11, 10]
        np.testing.assert_allclose(got.poses, poses[keep], rtol=0, atol=1e-12)
        text = " ".join(got.warnings)
        assert "backwards" in text and "sorted" in text
        assert "2 message(s) repeating an earlier timestamp dropped" in text
        assert "first of each stamp kept" in text


def test_zero_header_stamps_suggest_log_time(tmp_path: Path) -> None:
    fields = np.tile([1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0], (4, 1))
    store, payloads = raw_pose_messages(
        "mcap", "geometry_msgs/msg/PoseStamped", np.zeros(4), fields
    )
    ns = np.arange(1, 5, dtype=np.int64) * 1_000_000_000
    path = write_raw_log(
        tmp_path / "z.mcap",
        [RawTopic("/p", "geometry_msgs/msg/PoseStamped", ns, payloads)],
        "mcap",
        typestore=store,
    )
    with pytest.raises(AxxbError, match="--time log"):
        read_log_stream(path)
    np.testing.assert_allclose(read_log_stream(path, time_source="log").t, [1, 2, 3, 4])


# ------------------------------------------------------------------ choosing topics


def test_automatic_topic_choice_and_candidates(tmp_path: Path) -> None:
    one = write_log(tmp_path / "one.bag", {"/only": random_stream(30, 1)}, "bag")
    assert read_log_stream(one).topic == "/only"
    two = write_log(
        tmp_path / "two.mcap", {"/a": random_stream(30, 1), "/b": random_stream(30, 2)}, "mcap"
    )
    with pytest.raises(AxxbError) as err:
        read_log_stream(two)
    message = str(err.value)
    assert "/a (geometry_msgs/msg/PoseStamped)" in message
    assert "/b (geometry_msgs/msg/PoseStamped)" in message
    assert "--topic" in message and "\n" not in message
    # with TF present the message also points at --frames; a single pose topic still wins
    tf_log = tmp_path / "tf.bag"
    tf_tree_log(tf_log, "bag")
    assert read_log_stream(tf_log).topic == "/pose"


def test_only_tf_topics_point_to_frames(tmp_path: Path) -> None:
    path = tmp_path / "tf.mcap"
    tf_tree_log(path, "mcap")
    only_tf = tmp_path / "only_tf.mcap"
    write_log(
        only_tf,
        {},
        "mcap",
        tf=[DynamicTransform("a", "b", random_stream(10, 1))],
    )
    with pytest.raises(AxxbError, match="--frames PARENT:CHILD"):
        read_log_stream(only_tf)
    # a TF topic with a single edge may be read with --topic alone
    edge = read_log_stream(only_tf, topic="/tf")
    np.testing.assert_allclose(edge.poses, random_stream(10, 1).poses, rtol=0, atol=1e-12)
    assert edge.frames == "a:b" and edge.topic == "/tf"
    with pytest.raises(AxxbError, match=r"carries 3 TF edges.*world->base"):
        read_log_stream(path, topic="/tf")


def test_topic_not_found_lists_topics(tmp_path: Path) -> None:
    path = write_log(tmp_path / "a", {"/hand": random_stream(5), "/eye": random_stream(5)}, "ros2")
    with pytest.raises(AxxbError) as err:
        read_log_stream(path, topic="/nope")
    message = str(err.value)
    assert str(path) in message and "/nope" in message
    assert "/hand (geometry_msgs/msg/PoseStamped)" in message and "/eye" in message


@pytest.mark.parametrize("fmt", FORMATS)
def test_unsupported_type_names_supported_ones(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / log_name(fmt)
    write_string_topic_log(path, fmt)
    with pytest.raises(AxxbError) as err:
        read_log_stream(path, topic="/chatter")
    message = str(err.value)
    assert "std_msgs/msg/String" in message and "/chatter" in message
    for name in ("PoseStamped", "PoseWithCovarianceStamped", "TransformStamped", "Odometry"):
        assert name in message
    assert "tf2_msgs/msg/TFMessage" in message
    assert read_log_stream(path).topic == "/pose"  # the one supported topic is chosen


def test_empty_topic_and_bad_quaternion(tmp_path: Path) -> None:
    empty = PoseStream(np.zeros(0), np.zeros((0, 4, 4)))
    path = write_log(tmp_path / "e.bag", {"/p": empty, "/q": random_stream(3)}, "bag")
    with pytest.raises(AxxbError, match=r"\[/p\]: the topic has no messages"):
        read_log_stream(path, "/p")
    fields = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (3, 1))
    fields[1, 6] = 2.0  # |q| = 2
    store, payloads = raw_pose_messages(
        "ros2", "geometry_msgs/msg/PoseStamped", nanosecond_times(3), fields
    )
    bad = write_raw_log(
        tmp_path / "q",
        [RawTopic("/p", "geometry_msgs/msg/PoseStamped", np.arange(3) + 1, payloads)],
        "ros2",
        typestore=store,
    )
    with pytest.raises(AxxbError, match=r"message 1 has a quaternion of norm 2"):
        read_log_stream(bad)
    fields[1, 6] = 1.004  # slightly off: normalised with a warning
    store, payloads = raw_pose_messages(
        "ros2", "geometry_msgs/msg/PoseStamped", nanosecond_times(3), fields
    )
    ok = write_raw_log(
        tmp_path / "q2",
        [RawTopic("/p", "geometry_msgs/msg/PoseStamped", np.arange(3) + 1, payloads)],
        "ros2",
        typestore=store,
    )
    got = read_log_stream(ok)
    np.testing.assert_allclose(got.poses[:, :3, :3], np.tile(np.eye(3), (3, 1, 1)), atol=1e-15)
    assert any("normalised 1 quaternion" in w for w in got.warnings)


def test_path_errors(tmp_path: Path) -> None:
    with pytest.raises(AxxbError, match="does not exist"):
        read_log_stream(tmp_path / "missing.bag")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(AxxbError, match="is empty"):
        read_log_stream(tmp_path / "empty.mcap")
    (tmp_path / "plain").mkdir()
    with pytest.raises(AxxbError, match="is not a log"):
        read_log_stream(tmp_path / "plain")
    (tmp_path / "fake.bag").write_bytes(b"this is not a bag at all\n")
    with pytest.raises(AxxbError, match=r"damaged or not a valid ROS 1 bag"):
        read_log_stream(tmp_path / "fake.bag")


def test_misnamed_logs_and_metadata_path(tmp_path: Path) -> None:
    stream = random_stream(20, 8)
    for fmt in ("bag", "mcap"):
        path = write_log(tmp_path / log_name(fmt), {"/p": stream}, fmt)
        renamed = path.rename(tmp_path / f"{fmt}.data")
        np.testing.assert_allclose(read_log_stream(renamed).poses, stream.poses, atol=1e-12)
    bag_dir = write_log(tmp_path / "dir", {"/p": stream}, "ros2")
    got = read_log_stream(bag_dir / "metadata.yaml")
    np.testing.assert_allclose(got.t, stream.t, rtol=0, atol=1e-12)
    # the bare .db3 storage file of a ROS 2 bag reads too
    got = read_log_stream(storage_file(bag_dir))
    np.testing.assert_allclose(got.t, stream.t, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ bulk path hook


def test_bulk_answer_is_used_and_failures_fall_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    stream = random_stream(40, 9)
    path = write_log(tmp_path / "b.mcap", {"/p": stream}, "mcap")
    calls: list[tuple[object, ...]] = []
    marker = random_poses(3, 99)

    def answer(*args: object) -> bulk.BulkTopic:
        calls.append(args)
        return bulk.BulkTopic(np.array([3.0, 1.0, 2.0]), marker, ["bulk_frame", "other"], [])

    monkeypatch.setattr(bulk, "read_topic_bulk", answer)
    got = read_log_stream(path, "/p", time_source="log")
    assert calls == [(Path(path), "/p", "geometry_msgs/msg/PoseStamped", "log")]
    np.testing.assert_array_equal(got.t, [1.0, 2.0, 3.0])  # sorted like any other source
    np.testing.assert_array_equal(got.poses, marker[[1, 2, 0]])
    assert got.frame_id == "bulk_frame" and any("sorted" in w for w in got.warnings)
    assert any("frame_id changes" in w for w in got.warnings)

    def broken(*args: object) -> None:
        raise RuntimeError("bulk bug")

    for replacement in (
        broken,
        lambda *a: bulk.BulkTopic(np.zeros(2), np.zeros((3, 4, 4)), [], []),
    ):
        monkeypatch.setattr(bulk, "read_topic_bulk", replacement)
        got = read_log_stream(path, "/p")
        np.testing.assert_allclose(got.poses, stream.poses, rtol=0, atol=1e-12)
    monkeypatch.setattr(bulk, "read_topic_bulk", broken)
    with pytest.raises(AxxbError, match="not found"):  # our own errors are not masked
        read_log_stream(path, "/missing")


# ------------------------------------------------------------------ describe


@pytest.mark.parametrize("fmt", FORMATS)
def test_describe_log(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / log_name(fmt)
    tf_tree_log(path, fmt)
    info = describe_log(path)
    assert info["format"] == FORMAT_KEYS[fmt]
    topics = {row["name"]: row for row in info["topics"]}
    assert set(topics) == {"/pose", "/tf", "/tf_static"}
    assert topics["/pose"]["count"] == 50 and topics["/pose"]["kind"] == "pose"
    assert topics["/pose"]["msgtype"] == "geometry_msgs/msg/PoseStamped"
    assert topics["/pose"]["t_start"] == pytest.approx(1000.0, abs=1e-9)
    assert topics["/pose"]["t_end"] == pytest.approx(1000.49, abs=1e-9)
    assert topics["/tf_static"]["count"] == 1 and topics["/tf"]["kind"] == "tf"
    # /tf holds one message per distinct stamp of the three dynamic edges
    assert info["message_count"] == sum(row["count"] for row in info["topics"])
    edges = {(e["parent"], e["child"]): e for e in info["tf"]["edges"]}
    assert set(edges) == {
        ("world", "base"),
        ("base", "link"),
        ("odom", "robot"),
        ("link", "tool"),
        ("world", "camera"),
    }
    assert edges["world", "base"]["static"] is False and edges["world", "base"]["count"] == 200
    assert edges["world", "base"]["rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert edges["base", "link"]["rate_hz"] == pytest.approx(1 / 0.03, rel=1e-9)
    assert edges["link", "tool"]["static"] is True and edges["link", "tool"]["rate_hz"] is None
    assert info["tf"]["frames"] == ["base", "camera", "link", "odom", "robot", "tool", "world"]


def test_describe_log_without_tf(tmp_path: Path) -> None:
    path = write_log(tmp_path / "p", {"/p": random_stream(10)}, "ros2-mcap")
    info = describe_log(path)
    assert info["tf"] is None and info["format"] == "ros2-mcap"
    assert info["topics"][0]["count"] == 10


# ------------------------------------------------------------------ writer safety


def test_writer_errors_and_atomic_replace(tmp_path: Path) -> None:
    stream = random_stream(10)
    with pytest.raises(AxxbError, match="unknown log format"):
        write_log(tmp_path / "x", {"/p": stream}, "rosbag3")
    with pytest.raises(AxxbError, match="compression 'lz4' is not available"):
        write_log(tmp_path / "x", {"/p": stream}, "ros2", compression="lz4")
    with pytest.raises(AxxbError, match="does not exist"):
        write_log(tmp_path / "no" / "x.bag", {"/p": stream}, "bag")
    with pytest.raises(AxxbError, match="cannot write message type"):
        write_log(tmp_path / "x.bag", {"/p": stream}, "bag", msgtype="Imu")
    with pytest.raises(AxxbError, match=r"within \[0, 2\^31\)"):
        write_log(tmp_path / "x.bag", {"/p": PoseStream([-1.0], np.eye(4)[None])}, "bag")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing half-written

    path = write_log(tmp_path / "r", {"/p": stream}, "ros2")
    new = random_stream(12, 5)
    write_log(path, {"/q": new}, "ros2")  # a directory replaced by a complete new bag
    np.testing.assert_allclose(read_log_stream(path).poses, new.poses, atol=1e-12)
    before = b"old"
    (tmp_path / "keep.mcap").write_bytes(before)
    with pytest.raises(AxxbError, match="exists already"):
        write_log(tmp_path / "keep.mcap", {"/p": stream}, "mcap", overwrite=False)
    assert (tmp_path / "keep.mcap").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap", "r"]


# ------------------------------------------------------------------ damaged files


def _damaged_copies(data: bytes, seed: int, cases: int) -> list[bytes]:
    """Truncations at spread-out offsets (incl. inside the header and the index) and
    copies with 1-3 flipped bits at random positions."""
    rng = np.random.default_rng(seed)
    cuts = sorted(
        {0, 1, 8, 13, 40, len(data) - 1, len(data) - 37, *rng.integers(0, len(data), cases)}
    )
    copies = [data[:c] for c in cuts if 0 <= c < len(data)]
    for _ in range(cases):
        flipped = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            pos = int(rng.integers(0, len(flipped)))
            flipped[pos] ^= 1 << int(rng.integers(0, 8))
        copies.append(bytes(flipped))
    return copies


def _check_valid(stream: PoseStream) -> None:
    assert len(stream) > 0 and np.all(np.isfinite(stream.t)) and np.all(np.diff(stream.t) > 0)
    rot = stream.poses[:, :3, :3]
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.tile(np.eye(3), (len(stream), 1, 1)), atol=1e-9
    )
    assert np.all(np.isfinite(stream.poses))


@pytest.mark.parametrize(
    ("fmt", "compression", "name"),
    LOG_VARIANTS,
)
def test_damaged_logs_raise_axxb_error_only(
    tmp_path: Path, fmt: str, compression: str | None, name: str, decoder: str
) -> None:
    good = tmp_path / name
    tf_tree_log(good, fmt, compression)
    target = storage_file(good)
    data = target.read_bytes()
    bad = tmp_path / f"bad_{name}"
    if good.is_dir():
        shutil.copytree(good, bad)  # metadata.yaml intact, storage file damaged below
    damaged_file = bad / target.name if good.is_dir() else bad
    calls = [lambda: read_log_stream(bad, "/pose")]
    if decoder == "rosbags":  # TF and describe never use the bulk path: run them once
        calls += [lambda: read_log_stream(bad, frames="world:tool"), lambda: describe_log(bad)]
    outcomes = {"stream": 0, "error": 0}
    for k, copy in enumerate(_damaged_copies(data, seed=len(name), cases=12)):
        damaged_file.write_bytes(copy)
        for call in calls:
            start = time.perf_counter()
            try:
                result = call()
            except AxxbError as err:
                assert "\n" not in str(err) and str(bad) in str(err), (k, err)
                outcomes["error"] += 1
            else:
                if isinstance(result, PoseStream):
                    _check_valid(result)
                outcomes["stream"] += 1
            assert time.perf_counter() - start < 5.0, f"case {k} took too long"
    assert outcomes["error"] > 0  # the damage was noticed at least sometimes


def test_damaged_metadata_yaml(tmp_path: Path) -> None:
    good = write_log(tmp_path / "d", {"/p": random_stream(10)}, "ros2")
    meta = good / "metadata.yaml"
    text = meta.read_text()
    for broken in (text[: len(text) // 2], text.replace("version: 9", "version: 99"), "[: :", ""):
        meta.write_text(broken)
        with pytest.raises(AxxbError, match=r"damaged or not a valid ROS 2 bag"):
            read_log_stream(good)


def test_message_time_validation(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A reader yielding a non-integer time (seen from damaged sqlite files) is 'damaged'."""
    path = write_log(tmp_path / "s", {"/p": random_stream(5)}, "ros2")

    class FakeReader:
        def messages(self, connections: object) -> object:
            return iter([(None, "12", b"")])

    with pytest.raises(AxxbError, match="non-integer time"):
        list(logs._iter_messages(FakeReader(), [object()], path, "ros2-sqlite3"))


@pytest.mark.parametrize("fmt", FORMATS)
def test_failed_write_leaves_nothing_behind(
    tmp_path: Path, fmt: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A writer failing half-way leaves neither a partial log nor temporary files, and an
    existing log at the destination is untouched."""
    from axxb_cli.io import logwriters

    dest = write_log(tmp_path / log_name(fmt), {"/old": random_stream(5, 1)}, fmt)
    before = {p.name: p.read_bytes() for p in ([dest] if dest.is_file() else dest.iterdir())}
    real = RawTopic.payload
    calls = {"n": 0}

    def failing(self: RawTopic, index: int) -> bytes:
        calls["n"] += 1
        if calls["n"] > 50:
            raise OSError(28, "No space left on device")
        return real(self, index)

    monkeypatch.setattr(logwriters.RawTopic, "payload", failing)
    with pytest.raises(AxxbError, match="No space left on device"):
        write_log(dest, {"/new": random_stream(200, 2)}, fmt)
    assert sorted(p.name for p in tmp_path.iterdir()) == [dest.name]
    after = {p.name: p.read_bytes() for p in ([dest] if dest.is_file() else dest.iterdir())}
    assert after == before


def test_ros1_tf_tfmessage_type(tmp_path: Path) -> None:
    """Old ROS 1 bags carry TF as tf/tfMessage: composed like tf2_msgs/TFMessage."""
    from rosbags.typesys import get_types_from_msg

    from axxb_cli.io.logwriters import make_pose_message, serialize

    store = log_typestore(True)
    store.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf/msg/tfMessage")
    )
    t = nanosecond_times(20)
    poses = random_poses(20, 3)
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    sec, nsec = seconds_to_sec_nsec("x", t)
    payloads = []
    for k in range(20):
        fields = (*poses[k, :3, 3], *quats[k])
        tr = make_pose_message(
            store, TRANSFORM, True, int(sec[k]), int(nsec[k]), k, "/odom", "/base", fields
        )
        msg = store.types["tf/msg/tfMessage"](transforms=[tr])
        payloads.append(serialize(store, msg, "tf/msg/tfMessage", True))
    ns = sec * 1_000_000_000 + nsec
    topic = RawTopic("/tf", "tf/msg/tfMessage", ns, payloads)
    path = write_raw_log(tmp_path / "old.bag", [topic], "bag", typestore=store)
    got = read_log_stream(path, frames="odom:base")
    np.testing.assert_allclose(got.t, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.poses, poses, rtol=0, atol=1e-12)
    assert describe_log(path)["topics"][0]["msgtype"] == "tf/msg/tfMessage"

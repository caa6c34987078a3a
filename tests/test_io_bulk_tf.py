"""The bulk TFMessage decoder against rosbags' per-message path (the oracle), every format.

Each log holds /tf messages with 0 to 4 transforms (so payloads of many layouts and
lengths share the topic), frame names of odd lengths (CDR string alignment), frames
spelled with and without a leading slash, duplicate stamps, log times out of header
order, a /tf_static topic with two messages (the later one wins), both CDR byte orders
where the writer allows it, and compressed chunks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axxb_cli.errors import AxxbError
from axxb_cli.io import bulk, logs
from axxb_cli.io.bulk import tfmsg
from axxb_cli.io.logwriters import RawTopic, log_typestore, make_pose_message, write_raw_log
from axxb_cli.io.tf import TfBuffer

TF = "tf2_msgs/msg/TFMessage"
FRAMES = ["a", "bb", "/ccc", "dddd", "eeeee", "c"]
# Edges: parent -> child; two of them spell a frame with a slash.
EDGES = [("a", "bb"), ("bb", "/ccc"), ("ccc", "dddd"), ("dddd", "eeeee")]
CASES = [
    ("bag", None, "log.bag"),
    ("bag", "lz4", "log.bag"),
    ("bag", "bz2", "log.bag"),
    ("ros2", None, "log_dir"),
    ("ros2-mcap", None, "log_dir"),
    ("mcap", None, "log.mcap"),
    ("mcap", "zstd", "log.mcap"),
    ("mcap", "lz4", "log.mcap"),
]


def _transforms(typestore, ros1, rng, k, edges, sec, nsec):
    out = []
    for parent, child in edges:
        q = Rotation.random(random_state=int(rng.integers(2**31))).as_quat()
        fields = (*rng.normal(size=3), *q)
        out.append(
            make_pose_message(
                typestore,
                "geometry_msgs/msg/TransformStamped",
                ros1,
                sec,
                nsec,
                k,
                parent,
                child,
                tuple(float(v) for v in fields),
            )
        )
    return out


def _serialize(typestore, msg, ros1: bool, big: bool) -> bytes:
    if ros1:
        return bytes(typestore.serialize_ros1(msg, TF))
    return bytes(typestore.serialize_cdr(msg, TF, little_endian=not big))


def write_tf_log(path: Path, fmt: str, compression: str | None, n: int = 300) -> Path:
    ros1 = fmt == "bag"
    typestore = log_typestore(ros1)
    rng = np.random.default_rng(11)
    types = typestore.types
    payloads, log_ns = [], []
    for k in range(n):
        count = int(rng.integers(0, 5))
        chosen = [EDGES[int(i)] for i in rng.choice(len(EDGES), size=count, replace=False)]
        sec = 1000 + k // 10
        nsec = int(rng.integers(0, 10**9)) if k % 17 else 5  # some duplicate stamps
        msg = types[TF](transforms=_transforms(typestore, ros1, rng, k, chosen, sec, nsec))
        big = (not ros1) and fmt == "mcap" and k % 3 == 0
        payloads.append(_serialize(typestore, msg, ros1, big))
        log_ns.append(2_000_000_000_000 + 1_000_000 * k + int(rng.integers(-3, 4)) * 1_000_000)
    static = []
    for k, pose_rng in enumerate((np.random.default_rng(1), np.random.default_rng(2))):
        msg = types[TF](
            transforms=_transforms(
                typestore, ros1, pose_rng, k, [("eeeee", "c"), ("/a", "w")], 900 + k, 7
            )
        )
        static.append(_serialize(typestore, msg, ros1, False))
    topics = [
        RawTopic("/tf", TF, np.asarray(log_ns, np.int64), payloads),
        RawTopic("/tf_static", TF, np.array([1_999_000_000_000, 2_500_000_000_000]), static),
    ]
    return write_raw_log(path, topics, fmt, typestore=typestore, compression=compression)


def oracle(path: Path, time_source: str) -> TfBuffer:
    """rosbags AnyReader + deserialize, message by message."""
    p, fmt = logs._check_path(path)
    with logs._open_log(p, fmt) as reader:
        topics = logs._topics(reader, p, fmt)
        return logs._read_tf(reader, p, fmt, logs._tf_topics_for(p, topics, None), time_source)


def assert_same_buffers(got: TfBuffer, want: TfBuffer) -> None:
    assert got.frames == want.frames
    assert [(e.parent, e.child) for e in got.edges] == [(e.parent, e.child) for e in want.edges]
    for a, b in zip(got.edges, want.edges, strict=True):
        assert (a.static, a.count, a.topics) == (b.static, b.count, b.topics)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_array_equal(a.poses, b.poses)
        assert a.warnings == b.warnings


@pytest.mark.parametrize(("fmt", "compression", "name"), CASES)
@pytest.mark.parametrize("time_source", ["header", "log"])
def test_bulk_tf_equals_rosbags(
    tmp_path: Path, fmt: str, compression: str | None, name: str, time_source: str
) -> None:
    path = write_tf_log(tmp_path / name, fmt, compression)
    topics = logs._fast_topics(path)
    assert topics == {"/tf": TF, "/tf_static": TF}
    got = logs.bulk_tf_buffer(path, topics, ["/tf", "/tf_static"], time_source)
    assert got is not None, "the bulk path fell back"
    want = oracle(path, time_source)
    assert_same_buffers(got, want)
    # The later static message wins; slashes are normalised.
    assert [e.child for e in got.edges if e.static] == ["w", "c"]
    assert got.frames == ["a", "bb", "c", "ccc", "dddd", "eeeee", "w"]
    # A chain through dynamic and static edges, and its inverse.
    for frames in ("a:c", "w:dddd"):
        parent, child = frames.split(":")
        np.testing.assert_array_equal(
            got.lookup(parent, child).poses, want.lookup(parent, child).poses
        )
    stream = logs.read_log_stream(path, frames="a:c", time_source=time_source)
    np.testing.assert_array_equal(stream.poses, want.lookup("a", "c").poses)


def test_many_templates_fall_back_to_single_messages(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past MAX_TEMPLATES in a segment the rest is parsed one message at a time."""
    path = write_tf_log(tmp_path / "log.mcap", "mcap", None)
    monkeypatch.setattr(tfmsg, "MAX_TEMPLATES", 2)
    topics = logs._fast_topics(path)
    got = logs.bulk_tf_buffer(path, topics, ["/tf", "/tf_static"], "header")
    assert got is not None
    assert_same_buffers(got, oracle(path, "header"))


def test_template_parse_matches_layout() -> None:
    """Offsets of the CDR template: odd frame lengths move the doubles to 8-byte bounds."""
    typestore = log_typestore(False)
    rng = np.random.default_rng(0)
    msg = typestore.types[TF](
        transforms=_transforms(typestore, False, rng, 0, [("a", "bb"), ("ccc", "d")], 7, 9)
    )
    data = bytes(typestore.serialize_cdr(msg, TF))
    template = tfmsg._parse_cdr(data, len(data))
    assert [(s.parent, s.child) for s in template.slots] == [("a", "bb"), ("ccc", "d")]
    for slot, tr in zip(template.slots, msg.transforms, strict=True):
        assert (slot.doubles_at - 4) % 8 == 0
        x = np.frombuffer(data, "<f8", 7, slot.doubles_at)
        assert x[0] == tr.transform.translation.x and x[6] == tr.transform.rotation.w
        assert np.frombuffer(data, "<u4", 2, slot.stamp_at).tolist() == [7, 9]


def test_damaged_tf_payload_falls_back(tmp_path: Path) -> None:
    """A payload whose length disagrees with its layout hands the topic to rosbags."""
    typestore = log_typestore(False)
    msg = typestore.types[TF](
        transforms=_transforms(typestore, False, np.random.default_rng(0), 0, EDGES[:1], 1, 2)
    )
    good = bytes(typestore.serialize_cdr(msg, TF))
    path = write_raw_log(
        tmp_path / "log.mcap",
        [RawTopic("/tf", TF, np.array([10, 20]), [good, good + b"\0" * 8])],
        "mcap",
        typestore=typestore,
    )
    assert bulk.read_tf_bulk(path, {"/tf": TF}) is None
    with pytest.raises(tfmsg.Unsupported):
        tfmsg._parse_cdr(good[:-8], len(good) - 8)
    # The per-message path then names the damage.
    with pytest.raises(AxxbError, match=r"damaged or not a valid MCAP file: CDR message size"):
        logs.read_log_stream(path, frames="a:bb")


def test_two_parents_and_cycles_are_named(tmp_path: Path) -> None:
    buffer = TfBuffer("x.bag")
    for parent, child in (("a", "b"), ("c", "b"), ("b", "d"), ("d", "a")):
        buffer.add(parent, child, 1.0, (0, 0, 0), (0, 0, 0, 1), static=True)
    notes = buffer.tree_warnings()
    assert any("'b' has 2 parents (a, c)" in n for n in notes)
    assert any("cycle" in n for n in notes)
    assert set(notes) <= set(buffer.lookup("a", "d").warnings)
    tree = TfBuffer("y.bag")
    tree.add("a", "b", 1.0, (0, 0, 0), (0, 0, 0, 1), static=True)
    tree.add("b", "c", 1.0, (0, 0, 0), (0, 0, 0, 1), static=True)
    assert tree.tree_warnings() == []


def test_no_transforms_is_an_error(tmp_path: Path) -> None:
    typestore = log_typestore(True)
    empty = bytes(typestore.serialize_ros1(typestore.types[TF](transforms=[]), TF))
    path = write_raw_log(
        tmp_path / "log.bag", [RawTopic("/tf", TF, np.array([10]), [empty])], "bag"
    )
    with pytest.raises(AxxbError, match=r"hold no transforms"):
        logs.read_log_stream(path, frames="a:b")


@pytest.mark.parametrize(("fmt", "compression", "name"), CASES[::2])
def test_describe_from_records_equals_rosbags(
    tmp_path: Path, fmt: str, compression: str | None, name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """inspect's description from index / summary records and a stamps-only TF decode is
    the one the per-message path gives (counts, log times, TF edges, rates)."""
    path = write_tf_log(tmp_path / name, fmt, compression)
    fast = logs._fast_describe(*logs._check_path(path))
    assert fast is not None
    monkeypatch.setattr(logs, "_fast_describe", lambda *args: None)
    slow = logs.describe_log(path)
    assert fast == slow
    assert fast["tf"]["edges"][0]["count"] > 50

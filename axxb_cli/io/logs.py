"""Pose streams from ROS 1 bags, ROS 2 bags (sqlite3 / MCAP storage) and ROS 2 .mcap files.

Reading first tries the bulk path (:mod:`axxb_cli.io.bulk`), which needs no rosbags at
all: the topic table from the container's own records (:func:`axxb_cli.io.bulk.topic_table`),
pose topics decoded in bulk, TF topics decoded per edge (:func:`axxb_cli.io.bulk.read_tf_bulk`)
into a :class:`axxb_cli.io.tf.TfBuffer` with the samples in exactly the order the
per-message path adds them. Whenever the bulk path does not handle the input, or the
request would be an error, everything runs as before through rosbags
(:class:`rosbags.highlevel.AnyReader`), which handles every one of these containers, uses
the message definitions stored in the log, falls back to the ROS 2 Humble type store for
old sqlite3 bags that carry none, and reports errors and damage.
:func:`read_log_streams` reads several streams of one file in one pass.

Supported message types (ROS 1 names are normalised by rosbags to the ROS 2 spelling):
``geometry_msgs/PoseStamped``, ``geometry_msgs/PoseWithCovarianceStamped``,
``geometry_msgs/TransformStamped``, ``nav_msgs/Odometry`` (one pose per message) and
``tf2_msgs/TFMessage`` / ``tf/tfMessage`` (TF edges, composed with ``frames``; see
:mod:`axxb_cli.io.tf`).

Time: ``time_source="header"`` (default) uses ``header.stamp`` (seconds = sec + 1e-9 nsec);
``"log"`` uses the receive time the recorder stored with each message.

Order and duplicates (same rule as the CSV reader): the stream is stably sorted by time and
of several messages with exactly the same stamp the first in file order is kept; each such
step adds a warning to ``PoseStream.warnings``.

Memory: only 8 float64 per pose are kept (:class:`axxb_cli.io.tf.RowBuffer`), so memory
grows with the poses kept, not the file. For ``frames`` every TF edge's samples are kept
(8 float64 each) and the (n, 4, 4) poses of the chain's edges are built when the chain is
known (1 h of a 3-link chain at 200 Hz: about 700 MB at the peak).

Damaged files: anything the libraries raise while opening or reading (truncation,
flipped bytes, bad indexes, bad compression) becomes an :class:`AxxbError` "file X is
damaged or not a valid <format>: <reason>".
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from axxb_cli.core.stream import PoseStream, check_magnitudes, sort_and_deduplicate
from axxb_cli.errors import AxxbError
from axxb_cli.io import signatures
from axxb_cli.io.tf import (
    RowBuffer,
    TfBuffer,
    list_names,
    poses_from_rows,
)

POSE_MSGTYPES: tuple[str, ...] = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TransformStamped",
    "nav_msgs/msg/Odometry",
)
"""Message types that give one pose per message."""

TF_MSGTYPES: tuple[str, ...] = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
"""Message types that carry TF edges (a list of TransformStamped)."""

SUPPORTED_MSGTYPES: tuple[str, ...] = POSE_MSGTYPES + TF_MSGTYPES

LOG_FORMATS: dict[str, str] = {
    "ros1": "ROS 1 bag",
    "ros2-sqlite3": "ROS 2 bag (sqlite3)",
    "ros2-mcap": "ROS 2 bag (MCAP storage)",
    "mcap": "MCAP file",
}
"""Format keys returned by :func:`detect_log_format` and their names in messages."""

TIME_SOURCES = ("header", "log")

_SUFFIX = {s.key: s.suffix for s in signatures.SIGNATURES}


# --------------------------------------------------------------------------- format


def detect_log_format(path: str | os.PathLike[str]) -> str | None:
    """``ros1`` | ``ros2-sqlite3`` | ``ros2-mcap`` | ``mcap`` for a log, else None.

    Files are recognised by their magic bytes (falling back to the suffix ``.bag``,
    ``.db3``, ``.mcap`` so that damaged logs are still reported as logs); a directory is a
    ROS 2 bag when it holds ``metadata.yaml`` (or, without it, ``.db3`` / ``.mcap`` files).
    A ``metadata.yaml`` path stands for its directory. Never raises for a missing path.
    """
    p = Path(path)
    if p.name == "metadata.yaml" and p.is_file():
        p = p.parent
    if p.is_dir():
        return _directory_format(p)
    if not p.is_file():
        return None
    try:
        with p.open("rb") as handle:
            head = handle.read(signatures.HEAD_BYTES)
    except OSError:
        head = b""
    found = signatures.claimed(head) or signatures.by_suffix(p.suffix)
    return found.key if found is not None else None


def _directory_format(p: Path) -> str | None:
    meta = p / "metadata.yaml"
    if meta.is_file():
        try:
            text = meta.read_text(errors="replace")
        except OSError:
            text = ""
        if "storage_identifier: mcap" in text:
            return "ros2-mcap"
        if "storage_identifier: sqlite3" in text:
            return "ros2-sqlite3"
    if any(p.glob("*.mcap")):
        return "ros2-mcap"
    if any(p.glob("*.db3")):
        return "ros2-sqlite3"
    return "ros2-sqlite3" if meta.is_file() else None


def _label(fmt: str) -> str:
    return LOG_FORMATS.get(fmt, "log")


def _one_line(err: BaseException) -> str:
    """The reason on one line; errors not raised by rosbags itself carry their type."""
    text = " ".join(str(err).split())
    if not type(err).__module__.startswith("rosbags"):
        text = f"{type(err).__name__}: {text}" if text else type(err).__name__
    text = text or type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _damaged(path: Path, fmt: str, err: BaseException) -> AxxbError:
    return AxxbError(f"file {path} is damaged or not a valid {_label(fmt)}: {_one_line(err)}")


def _check_path(path: Path) -> tuple[Path, str]:
    """(path to open, format) or AxxbError for missing / empty / unreadable / non-logs."""
    if not path.exists():
        raise AxxbError(f"file {path} does not exist; check the path")
    if path.name == "metadata.yaml" and path.is_file():
        path = path.parent
    fmt = detect_log_format(path)
    if fmt is None:
        kinds = ", ".join(LOG_FORMATS.values())
        what = "directory" if path.is_dir() else "file"
        raise AxxbError(f"{what} {path} is not a log this tool reads ({kinds})")
    if path.is_file():
        if not os.access(path, os.R_OK):
            raise AxxbError(f"cannot read file {path}: permission denied")
        if path.stat().st_size == 0:
            raise AxxbError(f"file {path} is empty; expected a {_label(fmt)}")
    return path, fmt


@contextlib.contextmanager
def _open_log(path: Path, fmt: str) -> Iterator[Any]:
    """An open AnyReader on ``path``; library errors become AxxbError (damaged file).

    rosbags picks the reader from the suffix, so a file whose suffix does not match its
    content is opened through a correctly named symlink in a temporary directory.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with contextlib.ExitStack() as stack:
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            path, fmt = _storage_without_metadata(path)
        target = path
        want = _SUFFIX.get(fmt) if path.is_file() else None
        if want is not None and path.suffix.lower() != want:
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="axxb-log-")))
            target = tmp / f"log{want}"
            target.symlink_to(path.resolve())
        try:
            reader = AnyReader([target], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except PermissionError:
            raise AxxbError(f"cannot read {path}: permission denied") from None
        except Exception as err:
            if fmt in ("mcap", "ros2-mcap") and "profile" in str(err).lower():
                raise _not_ros2_mcap(path) from None
            raise _damaged(path, fmt, err) from None
        try:
            yield reader
        finally:
            with contextlib.suppress(Exception):
                reader.close()


def _storage_without_metadata(path: Path) -> tuple[Path, str]:
    """A ROS 2 bag directory without ``metadata.yaml``: its one storage file, else an
    error saying exactly what is missing."""
    files = sorted(path.glob("*.db3")) + sorted(path.glob("*.mcap"))
    if len(files) == 1:
        storage = files[0]
        return storage, "ros2-sqlite3" if storage.suffix == ".db3" else "mcap"
    names = ", ".join(f.name for f in files) or "none"
    raise AxxbError(
        f"{path}: ROS 2 bag directory without metadata.yaml, holding {len(files)} storage "
        f"files ({names}); restore metadata.yaml (it gives their order) or give one storage "
        "file as the input"
    )


def _not_ros2_mcap(path: Path) -> AxxbError:
    """An MCAP file whose profile is not ``ros2``: say what it is instead of 'damaged'."""
    profile = "?"
    encodings: set[str] = set()
    with contextlib.suppress(Exception):
        from mcap.reader import make_reader

        with path.open("rb") as handle:
            reader = make_reader(handle)
            profile = reader.get_header().profile
            summary = reader.get_summary()
            if summary is not None:
                encodings = {c.message_encoding for c in summary.channels.values()}
    listed = ", ".join(sorted(encodings)) or "unknown"
    return AxxbError(
        f"file {path} is an MCAP file with profile {profile!r}, not 'ros2' (message "
        f"encodings: {listed}); only ROS 2 messages (CDR with ros2msg schemas) are read, and "
        "this topic could not be read by the bulk decoder; re-record with the ros2 profile "
        "or convert the topic"
    )


def _topics(reader: Any, path: Path, fmt: str) -> dict[str, str]:
    """topic -> normalised msgtype (topics with several types keep the first)."""
    try:
        result: dict[str, str] = {}
        for conn in reader.connections:
            result.setdefault(conn.topic, normalize_msgtype(conn.msgtype))
        return result
    except Exception as err:
        raise _damaged(path, fmt, err) from None


def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (rosbags already does so for ROS 1 bags)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def _iter_messages(
    reader: Any, connections: list[Any], path: Path, fmt: str
) -> Iterator[tuple[Any, int, bytes]]:
    """(connection, log time ns, raw) for ``connections``; library errors -> AxxbError."""
    if not connections:
        return
    try:
        iterator = reader.messages(connections=connections)
    except Exception as err:
        raise _damaged(path, fmt, err) from None
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except Exception as err:
            raise _damaged(path, fmt, err) from None
        conn, ns, raw = item
        if not isinstance(ns, int) or not isinstance(raw, bytes | bytearray | memoryview):
            raise _damaged(path, fmt, ValueError("a message has a non-integer time or no payload"))
        yield conn, ns, bytes(raw) if not isinstance(raw, bytes) else raw


def _deserialize(reader: Any, raw: bytes, msgtype: str, path: Path, fmt: str) -> Any:
    try:
        return reader.deserialize(raw, msgtype)
    except Exception as err:
        raise _damaged(path, fmt, err) from None


# --------------------------------------------------------------------------- messages


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def log_ns_to_seconds(ns: int | np.ndarray) -> Any:
    """Log receive time (integer ns) -> float seconds, splitting to keep precision."""
    if isinstance(ns, np.ndarray):
        ns = ns.astype(np.int64)
        return (ns // 1_000_000_000).astype(np.float64) + (ns % 1_000_000_000) * 1e-9
    return float(ns // 1_000_000_000) + float(ns % 1_000_000_000) * 1e-9


def _pose_of(msg: Any) -> Any:
    """The geometry_msgs/Pose inside a pose message."""
    pose = msg.pose
    return pose.pose if hasattr(pose, "pose") else pose


def _fields_pose(msg: Any) -> tuple[float, ...]:
    pose = _pose_of(msg)
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def _fields_transform(msg: Any) -> tuple[float, ...]:
    tr, q = msg.transform.translation, msg.transform.rotation
    return (tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w)


_EXTRACTORS: dict[str, Callable[[Any], tuple[float, ...]]] = {
    "geometry_msgs/msg/PoseStamped": _fields_pose,
    "geometry_msgs/msg/PoseWithCovarianceStamped": _fields_pose,
    "nav_msgs/msg/Odometry": _fields_pose,
    "geometry_msgs/msg/TransformStamped": _fields_transform,
}


@dataclass
class _FrameIds:
    """The distinct frame ids seen on a topic (first kept, a few more for the warning)."""

    seen: list[str]

    def add(self, name: str) -> None:
        if name not in self.seen and len(self.seen) < 5:
            self.seen.append(name)


# --------------------------------------------------------------------------- public


def read_log_stream(
    path: str | os.PathLike[str],
    topic: str | None = None,
    frames: str | None = None,
    time_source: str = "header",
) -> PoseStream:
    """One pose stream from a log.

    Args:
        path: a ``.bag``, a ROS 2 bag directory (or its ``metadata.yaml`` / ``.db3``), or
            a ``.mcap`` file.
        topic: a topic of a pose type; or a TF topic (with ``frames``, or alone when it
            holds exactly one edge).
        frames: ``"PARENT:CHILD"``: the pose of CHILD in PARENT composed from /tf and
            /tf_static (rule in :mod:`axxb_cli.io.tf`).
        time_source: ``"header"`` (header.stamp) or ``"log"`` (receive time).

    With neither ``topic`` nor ``frames``: the one topic of a pose type, else AxxbError
    listing the candidates.

    Raises:
        AxxbError: missing / damaged file, unknown topic, unsupported type, no messages,
            frames not connected, bad quaternions.
    """
    p, fmt = _check_path(Path(path))
    if time_source not in TIME_SOURCES:
        raise AxxbError(f"{p}: unknown time source {time_source!r}; use 'header' or 'log'")
    parent_child = _parse_frames(p, frames) if frames is not None else None
    fast = _fast_read(p, topic, parent_child, time_source)
    if fast is not None:
        return fast
    with _open_log(p, fmt) as reader:
        topics = _topics(reader, p, fmt)
        if parent_child is not None:
            tf_topics = _tf_topics_for(p, topics, topic)
            buffer = _read_tf(reader, p, fmt, tf_topics, time_source)
            stream = buffer.lookup(*parent_child)
            return stream.replace(topic=topic)
        chosen = topic if topic is not None else _choose_topic(p, topics)
        if chosen not in topics:
            raise AxxbError(
                f"{p}: topic {chosen!r} not found; topics in the file: "
                f"{list_names(_describe_topics(topics))}"
            )
        msgtype = topics[chosen]
        if msgtype in TF_MSGTYPES:
            return _single_tf_edge(reader, p, fmt, chosen, time_source)
        if msgtype not in POSE_MSGTYPES:
            raise AxxbError(
                f"{p}: topic {chosen} has message type {msgtype}, which is not supported; "
                f"supported types: {', '.join(SUPPORTED_MSGTYPES)}"
            )
        return _read_pose_topic(reader, p, fmt, chosen, msgtype, time_source)


def read_log_streams(
    path: str | os.PathLike[str],
    requests: list[tuple[str | None, str | None, str]],
) -> list[PoseStream]:
    """Several pose streams of one log, ``(topic, frames, time_source)`` each, as
    :func:`read_log_stream` gives them one by one, reading the file once: the topic table
    once, each TF tree (by TF topics and time source) once for every ``frames`` request,
    each pose topic once. A request the bulk path does not handle is read on its own by
    :func:`read_log_stream` (which also reports its errors).
    """
    p, _ = _check_path(Path(path))
    topics = _fast_topics(p)
    buffers: dict[tuple[tuple[str, ...], str], TfBuffer | None] = {}
    done: dict[tuple[str | None, str | None, str], PoseStream] = {}
    out: list[PoseStream] = []
    for topic, frames, time_source in requests:
        key = (topic, frames, time_source)
        if key in done:
            out.append(done[key].replace())
            continue
        stream = None
        if topics is not None and time_source in TIME_SOURCES:
            parent_child = _parse_frames(p, frames) if frames is not None else None
            stream = _fast_read(p, topic, parent_child, time_source, topics, buffers)
        if stream is None:
            stream = read_log_stream(p, topic=topic, frames=frames, time_source=time_source)
        done[key] = stream
        out.append(stream)
    return out


def read_tf_buffer(
    path: str | os.PathLike[str],
    time_source: str = "header",
    topics: list[str] | None = None,
) -> TfBuffer:
    """The TF tree of a log from all TF topics (or the given ones)."""
    p, fmt = _check_path(Path(path))
    if time_source not in TIME_SOURCES:
        raise AxxbError(f"{p}: unknown time source {time_source!r}; use 'header' or 'log'")
    fast_topics = _fast_topics(p)
    if fast_topics is not None:
        try:
            wanted = topics if topics is not None else _tf_topics_for(p, fast_topics, None)
            if all(name in fast_topics for name in wanted):
                buffer = bulk_tf_buffer(p, fast_topics, wanted, time_source)
                if buffer is not None:
                    return buffer
        except AxxbError:
            pass
    with _open_log(p, fmt) as reader:
        all_topics = _topics(reader, p, fmt)
        chosen = topics if topics is not None else _tf_topics_for(p, all_topics, None)
        return _read_tf(reader, p, fmt, chosen, time_source)


def describe_log(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What ``axxb inspect`` prints about a log.

    Returns:
        ``{"path", "format", "format_name", "message_count", "t_start", "t_end",
        "topics": [{"name", "msgtype", "count", "t_start", "t_end", "kind"}],
        "tf": None | {"frames": [...], "edges": [{"parent", "child", "static", "count",
        "rate_hz", "t_start", "t_end", "topics"}]}}``.
        Topic times are log (receive) times in seconds, counts are the messages actually
        read; ``kind`` is "pose", "tf" or None (unsupported). TF edge times and rates use
        header stamps; ``rate_hz`` is None for static edges.
    """
    p, fmt = _check_path(Path(path))
    fast = _fast_describe(p, fmt)
    if fast is not None:
        return fast
    with _open_log(p, fmt) as reader:
        topics = _topics(reader, p, fmt)
        counts: dict[str, int] = dict.fromkeys(topics, 0)
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        tf_names = [name for name, mt in topics.items() if mt in TF_MSGTYPES]
        buffer = TfBuffer(str(p))
        for conn, ns, raw in _iter_messages(reader, list(reader.connections), p, fmt):
            name = conn.topic
            counts[name] = counts.get(name, 0) + 1
            first.setdefault(name, ns)
            first[name] = min(first[name], ns)
            last[name] = max(last.get(name, ns), ns)
            if name in tf_names:
                msg = _deserialize(reader, raw, conn.msgtype, p, fmt)
                _add_tf_message(buffer, msg, ns, name, "header")
        tf = None
        if tf_names:
            tf = {
                "frames": buffer.frames,
                "edges": [
                    {
                        "parent": e.parent,
                        "child": e.child,
                        "static": e.static,
                        "count": e.count,
                        "rate_hz": e.rate,
                        "t_start": float(e.t[0]),
                        "t_end": float(e.t[-1]),
                        "topics": list(e.topics),
                    }
                    for e in buffer.edges
                ],
            }
        return _description(p, fmt, topics, counts, first, last, tf)


def _fast_describe(p: Path, fmt: str) -> dict[str, Any] | None:
    """:func:`describe_log` from the file's own records: topics, counts and log times from
    the index / summary (sqlite3: one aggregate query), TF edges from a stamps-only bulk
    decode of the TF topics (no poses are built). None to fall back to rosbags."""
    from axxb_cli.io import bulk

    rows = bulk.topic_table(p, with_times=True)
    if rows is None:
        return None
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    for name, msgtype, count, lo, hi in rows:
        topics.setdefault(name, normalize_msgtype(msgtype))
        counts[name] = counts.get(name, 0) + count
        if count and lo >= 0:
            first[name] = min(first.get(name, lo), lo)
            last[name] = max(last.get(name, hi), hi)
    tf_names = sorted(name for name, mt in topics.items() if mt in TF_MSGTYPES)
    tf = None
    if tf_names:
        decoded = bulk.read_tf_bulk(p, {t: topics[t] for t in tf_names}, "header", values=False)
        if decoded is None:
            return None
        tf = _describe_tf(decoded)
    return _description(p, fmt, topics, counts, first, last, tf)


def _description(
    p: Path,
    fmt: str,
    topics: dict[str, str],
    counts: dict[str, int],
    first: dict[str, int],
    last: dict[str, int],
    tf: dict[str, Any] | None,
) -> dict[str, Any]:
    """The :func:`describe_log` dict from per-topic message counts and first / last log
    times (ns), whichever way they were gathered."""
    topic_rows = [
        {
            "name": name,
            "msgtype": msgtype,
            "count": counts.get(name, 0),
            "t_start": log_ns_to_seconds(first[name]) if name in first else None,
            "t_end": log_ns_to_seconds(last[name]) if name in last else None,
            "kind": "pose"
            if msgtype in POSE_MSGTYPES
            else "tf"
            if msgtype in TF_MSGTYPES
            else None,
        }
        for name, msgtype in sorted(topics.items())
    ]
    return {
        "path": str(p),
        "format": fmt,
        "format_name": _label(fmt),
        "message_count": int(sum(counts.values())),
        "t_start": log_ns_to_seconds(min(first.values())) if first else None,
        "t_end": log_ns_to_seconds(max(last.values())) if last else None,
        "topics": topic_rows,
        "tf": tf,
    }


def _describe_tf(decoded: dict[str, Any]) -> dict[str, Any]:
    """The ``tf`` entry of :func:`describe_log` from stamps-only decoded TF topics: the
    same edges, counts, spans and rates as :class:`TfBuffer` gives (sorted unique stamps;
    a static edge keeps its last sample in message order)."""
    from axxb_cli.io.tf import normalize_frame

    groups: dict[tuple[str, str], list[tuple[int, str, Any]]] = {}
    for rank, (topic, decoder) in enumerate(sorted(decoded.items())):
        for (parent, child), samples in decoder.edges.items():
            key = (normalize_frame(parent), normalize_frame(child))
            groups.setdefault(key, []).append((rank, topic, samples))
    edges = []
    for (parent, child), parts in sorted(groups.items()):
        topics_of_edge = sorted({topic for _, topic, _ in parts})
        static = all(_is_static_topic(name) for name in topics_of_edge)
        t = np.concatenate([x for _, _, s in parts for x in s.t])
        count = int(t.shape[0])
        if static:
            order = np.concatenate([o for _, _, s in parts for o in s.order])
            ranks = np.concatenate(
                [np.full(o.shape[0], r, np.int64) for r, _, s in parts for o in s.order]
            )
            latest = np.lexsort((order[:, 2], order[:, 1], ranks, order[:, 0]))[-1]
            t_start = t_end = float(t[latest])
            rate = None
        else:
            unique = np.unique(t)
            t_start, t_end = float(unique[0]), float(unique[-1])
            rate = (
                float((unique.shape[0] - 1) / (t_end - t_start))
                if unique.shape[0] > 1 and t_end > t_start
                else None
            )
        edges.append(
            {
                "parent": parent,
                "child": child,
                "static": static,
                "count": count,
                "rate_hz": rate,
                "t_start": t_start,
                "t_end": t_end,
                "topics": topics_of_edge,
            }
        )
    frames = sorted({f for key in groups for f in key})
    return {"frames": frames, "edges": edges}


# --------------------------------------------------------------------------- helpers


def _parse_frames(path: Path, frames: str) -> tuple[str, str]:
    parts = frames.split(":")
    if len(parts) != 2 or not parts[0].strip() or not parts[1].strip():
        raise AxxbError(f"{path}: --frames {frames!r} must be PARENT:CHILD, e.g. base_link:tool0")
    return parts[0].strip(), parts[1].strip()


def _describe_topics(topics: dict[str, str]) -> list[str]:
    return [f"{name} ({msgtype})" for name, msgtype in sorted(topics.items())]


def _tf_topics_for(path: Path, topics: dict[str, str], topic: str | None) -> list[str]:
    """TF topics to read for a frames lookup: all of them, or ``topic`` plus static ones."""
    tf_topics = sorted(name for name, mt in topics.items() if mt in TF_MSGTYPES)
    if topic is not None:
        if topic not in topics:
            raise AxxbError(
                f"{path}: topic {topic!r} not found; topics in the file: "
                f"{list_names(_describe_topics(topics))}"
            )
        if topics[topic] not in TF_MSGTYPES:
            raise AxxbError(
                f"{path}: topic {topic} ({topics[topic]}) is not a TF topic; give either "
                "--topic for a pose topic or --frames PARENT:CHILD for TF, not both"
            )
        tf_topics = sorted({topic, *(t for t in tf_topics if _is_static_topic(t))})
    if not tf_topics:
        raise AxxbError(
            f"{path}: --frames needs TF but the file has no /tf or /tf_static topic; "
            f"topics in the file: {list_names(_describe_topics(topics))}"
        )
    return tf_topics


def _is_static_topic(name: str) -> bool:
    return name.rstrip("/").endswith("tf_static")


def _choose_topic(path: Path, topics: dict[str, str]) -> str:
    candidates = [name for name, mt in sorted(topics.items()) if mt in POSE_MSGTYPES]
    if len(candidates) == 1:
        return candidates[0]
    has_tf = any(mt in TF_MSGTYPES for mt in topics.values())
    tf_hint = "; or --frames PARENT:CHILD to compose a pose from TF" if has_tf else ""
    if not candidates:
        if has_tf:
            raise AxxbError(
                f"{path}: no topic of a pose type; use --frames PARENT:CHILD to compose a "
                f"pose from TF (run `axxb inspect {path}` for the frames); topics: "
                f"{list_names(_describe_topics(topics))}"
            )
        raise AxxbError(
            f"{path}: no topic of a supported type (supported: "
            f"{', '.join(SUPPORTED_MSGTYPES)}); topics: {list_names(_describe_topics(topics))}"
        )
    listed = list_names([f"{name} ({topics[name]})" for name in candidates])
    raise AxxbError(
        f"{path}: {len(candidates)} pose topics; choose one with --topic: {listed}{tf_hint}"
    )


def _read_pose_topic(
    reader: Any, path: Path, fmt: str, topic: str, msgtype: str, time_source: str
) -> PoseStream:
    where = f"{path} [{topic}]"
    fast = _try_bulk(path, topic, msgtype, time_source)
    connections = [c for c in reader.connections if c.topic == topic]
    warnings: list[str] = []
    if fast is not None:
        t, poses, frame_ids_seen, child_ids_seen = fast
        frame_id = frame_ids_seen[0] if frame_ids_seen else None
        child_frame_id = child_ids_seen[0] if child_ids_seen else None
        if len(frame_ids_seen) > 1:
            warnings.append(
                f"{where}: header.frame_id changes within the topic ({', '.join(frame_ids_seen)})"
            )
    else:
        extract = _EXTRACTORS[msgtype]
        rows = RowBuffer(8)
        frame_ids = _FrameIds([])
        child_ids = _FrameIds([])
        has_child = msgtype in ("geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry")
        for conn, ns, raw in _iter_messages(reader, connections, path, fmt):
            msg = _deserialize(reader, raw, conn.msgtype, path, fmt)
            try:
                stamp = _stamp(msg.header) if time_source == "header" else log_ns_to_seconds(ns)
                rows.append((stamp, *extract(msg)))
                frame_ids.add(msg.header.frame_id)
                if has_child:
                    child_ids.add(msg.child_frame_id)
            except (AttributeError, TypeError, ValueError) as err:
                raise AxxbError(
                    f"{where}: the log's own definition of {msgtype} lacks the fields a "
                    f"{msgtype.rsplit('/', 1)[-1]} has ({_one_line(err)}); the topic cannot "
                    "be read as poses"
                ) from None
        if len(rows) == 0:
            raise AxxbError(f"{where}: the topic has no messages")
        data = rows.array()
        t = data[:, 0].copy()
        poses = poses_from_rows(data[:, 1:], where, warnings, stamps=t)
        frame_id = frame_ids.seen[0] if frame_ids.seen else None
        child_frame_id = child_ids.seen[0] if child_ids.seen else None
        if len(frame_ids.seen) > 1:
            warnings.append(
                f"{where}: header.frame_id changes within the topic ({', '.join(frame_ids.seen)})"
            )
    return _finish_pose_stream(
        path, topic, msgtype, time_source, t, poses, frame_id, child_frame_id, warnings
    )


def _finish_pose_stream(
    path: Path,
    topic: str,
    msgtype: str,
    time_source: str,
    t: np.ndarray,
    poses: np.ndarray,
    frame_id: str | None,
    child_frame_id: str | None,
    warnings: list[str],
) -> PoseStream:
    """Checks on the stamps, then the stream sorted and de-duplicated (both paths)."""
    where = f"{path} [{topic}]"
    if len(t) == 0:
        raise AxxbError(f"{where}: the topic has no messages")
    if not np.all(np.isfinite(t)):
        raise AxxbError(f"{where}: non-finite timestamps; the log may be damaged")
    if time_source == "header" and len(t) > 1 and np.all(t == 0.0):
        raise AxxbError(
            f"{where}: every header.stamp is zero; use --time log to use the receive times"
        )
    check_magnitudes(PoseStream(t, poses, source=str(path), topic=topic), unit="message")
    t, poses, more = sort_and_deduplicate(t, poses, where, unit="message")
    warnings.extend(more)
    return PoseStream(
        t=t,
        poses=poses,
        source=str(path),
        topic=topic,
        msgtype=msgtype,
        frame_id=frame_id,
        child_frame_id=child_frame_id,
        warnings=warnings,
    )


def _try_bulk(
    path: Path, topic: str, msgtype: str, time_source: str
) -> tuple[np.ndarray, np.ndarray, list[str], list[str]] | None:
    """The bulk decoder's answer (t, poses, frame ids, child frame ids) when well-formed.

    None means: fall back to the per-message rosbags path (which names any bad message).
    """
    try:
        from axxb_cli.io import bulk

        got = bulk.read_topic_bulk(path, topic, msgtype, time_source)
        if got is None:
            return None
        t = np.asarray(got.t, dtype=np.float64).reshape(-1)
        poses = np.asarray(got.poses, dtype=np.float64)
        if t.shape[0] == 0 or poses.shape != (t.shape[0], 4, 4):
            return None
        # The rotations are scipy's from unit quaternions (the bulk path rejects others),
        # so they are orthonormal by construction: only finiteness is left to check.
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(poses))):
            return None
        return t, poses, [str(f) for f in got.frame_ids], [str(c) for c in got.child_frame_ids]
    except Exception:
        return None


def _fast_topics(path: Path) -> dict[str, str] | None:
    """topic -> normalised msgtype from the file's own records (no rosbags), or None."""
    from axxb_cli.io import bulk

    rows = bulk.topic_table(path)
    if rows is None:
        return None
    result: dict[str, str] = {}
    for topic, msgtype, *_ in rows:
        result.setdefault(topic, normalize_msgtype(msgtype))
    return result


def _fast_read(
    path: Path,
    topic: str | None,
    parent_child: tuple[str, str] | None,
    time_source: str,
    topics: dict[str, str] | None = None,
    buffers: dict[tuple[tuple[str, ...], str], TfBuffer | None] | None = None,
) -> PoseStream | None:
    """The stream from the bulk path alone (the file's own records, no AnyReader).

    None whenever anything is not for the bulk path or would be an error: the rosbags
    path then runs and reports it exactly as before. ``topics`` (the topic table) and
    ``buffers`` (TF trees already decoded, by TF topics and time source) let several
    requests share one reading of the file (:func:`read_log_streams`).
    """
    if topics is None:
        topics = _fast_topics(path)
    if topics is None:
        return None
    try:
        if parent_child is not None:
            tf_topics = _tf_topics_for(path, topics, topic)
        else:
            chosen = topic if topic is not None else _choose_topic(path, topics)
            if chosen not in topics:
                return None
            tf_topics = [chosen]
    except AxxbError:
        return None
    if parent_child is None and topics[tf_topics[0]] not in TF_MSGTYPES:
        msgtype = topics[tf_topics[0]]
        if msgtype not in POSE_MSGTYPES:
            return None
        fast = _try_bulk(path, tf_topics[0], msgtype, time_source)
        if fast is None:
            return None
        t, poses, frame_ids_seen, child_ids_seen = fast
        warnings: list[str] = []
        if len(frame_ids_seen) > 1:
            warnings.append(
                f"{path} [{tf_topics[0]}]: header.frame_id changes within the topic "
                f"({', '.join(frame_ids_seen)})"
            )
        return _finish_pose_stream(
            path,
            tf_topics[0],
            msgtype,
            time_source,
            t,
            poses,
            frame_ids_seen[0] if frame_ids_seen else None,
            child_ids_seen[0] if child_ids_seen else None,
            warnings,
        )
    key = (tuple(tf_topics), time_source)
    if buffers is not None and key in buffers:
        buffer = buffers[key]
    else:
        buffer = bulk_tf_buffer(path, topics, tf_topics, time_source)
        if buffers is not None:
            buffers[key] = buffer
    if buffer is None:
        return None
    if parent_child is not None:
        return buffer.lookup(*parent_child).replace(topic=topic)
    return _single_edge_stream(buffer, path, tf_topics[0])


def bulk_tf_buffer(
    path: Path, topics: dict[str, str], tf_topics: list[str], time_source: str
) -> TfBuffer | None:
    """The TF tree of ``tf_topics`` decoded by :func:`axxb_cli.io.bulk.read_tf_bulk`,
    with the samples in the order the per-message path adds them; None to fall back."""
    from axxb_cli.io import bulk

    decoded = bulk.read_tf_bulk(path, {t: topics[t] for t in tf_topics}, time_source)
    if decoded is None:
        return None
    return _tf_buffer_from_decoded(path, decoded)


def _tf_buffer_from_decoded(path: Path, decoded: dict[str, Any]) -> TfBuffer:
    """Samples grouped by normalised edge, sorted by (log time, topic, file order, slot)."""
    from axxb_cli.io.bulk.payloads import _allocate_populated
    from axxb_cli.io.tf import normalize_frame

    groups: dict[tuple[str, str], list[tuple[int, str, Any]]] = {}
    for rank, (topic, decoder) in enumerate(sorted(decoded.items())):
        for (parent, child), samples in decoder.edges.items():
            key = (normalize_frame(parent), normalize_frame(child))
            groups.setdefault(key, []).append((rank, topic, samples))
    buffer = TfBuffer(str(path))
    for (parent, child), parts in sorted(groups.items()):
        order = np.concatenate([o for _, _, s in parts for o in s.order])
        ranks = np.concatenate(
            [np.full(o.shape[0], r, np.int64) for r, _, s in parts for o in s.order]
        )
        rows = _allocate_populated((order.shape[0], 8))
        at = 0
        for _, _, samples in parts:
            for t, values in zip(samples.t, samples.values, strict=True):
                rows[at : at + t.shape[0], 0] = t
                rows[at : at + t.shape[0], 1:] = values
                at += t.shape[0]
        keys = (order[:, 2], order[:, 1], ranks, order[:, 0])
        if not _is_sorted(keys):
            rows = rows[np.lexsort(keys)]
        topics_of_edge = sorted({topic for _, topic, _ in parts})
        buffer.add_rows(
            parent,
            child,
            rows,
            static=all(_is_static_topic(name) for name in topics_of_edge),
            topics=topics_of_edge,
        )
    if not buffer.frames:
        raise AxxbError(f"{path}: the TF topics ({', '.join(sorted(decoded))}) hold no transforms")
    return buffer


def _is_sorted(keys: tuple[np.ndarray, ...]) -> bool:
    """True when rows are already in lexicographic order of ``keys`` (last key primary),
    i.e. ``np.lexsort(keys)`` would be the identity."""
    if keys[0].shape[0] < 2:
        return True
    undecided = np.ones(keys[0].shape[0] - 1, dtype=bool)
    for key in reversed(keys):
        step = np.diff(key)
        if np.any(undecided & (step < 0)):
            return False
        undecided &= step == 0
    return True


def _single_edge_stream(buffer: TfBuffer, path: Path, topic: str) -> PoseStream:
    edges = buffer.edges
    if len(edges) != 1:
        listed = list_names([f"{e.parent}->{e.child}" for e in edges])
        raise AxxbError(
            f"{path}: topic {topic} carries {len(edges)} TF edges; choose the pose with "
            f"--frames PARENT:CHILD (edges: {listed})"
        )
    edge = edges[0]
    return buffer.lookup(edge.parent, edge.child).replace(topic=topic)


def _add_tf_message(buffer: TfBuffer, msg: Any, ns: int, topic: str, time_source: str) -> None:
    static = _is_static_topic(topic)
    log_t = log_ns_to_seconds(ns)
    for tr in msg.transforms:
        stamp = _stamp(tr.header) if time_source == "header" else log_t
        t, q = tr.transform.translation, tr.transform.rotation
        buffer.add(
            tr.header.frame_id,
            tr.child_frame_id,
            stamp,
            (t.x, t.y, t.z),
            (q.x, q.y, q.z, q.w),
            static=static,
            topic=topic,
        )


def _read_tf(reader: Any, path: Path, fmt: str, tf_topics: list[str], time_source: str) -> TfBuffer:
    buffer = TfBuffer(str(path))
    connections = [c for c in reader.connections if c.topic in tf_topics]
    for conn, ns, raw in _iter_messages(reader, connections, path, fmt):
        msg = _deserialize(reader, raw, conn.msgtype, path, fmt)
        _add_tf_message(buffer, msg, ns, conn.topic, time_source)
    if not buffer.frames:
        raise AxxbError(f"{path}: the TF topics ({', '.join(tf_topics)}) hold no transforms")
    return buffer


def _single_tf_edge(reader: Any, path: Path, fmt: str, topic: str, time_source: str) -> PoseStream:
    """``--topic /tf`` alone: the stream of its only edge, else ask for --frames."""
    buffer = _read_tf(reader, path, fmt, [topic], time_source)
    return _single_edge_stream(buffer, path, topic)

"""Fast bulk decoding of pose messages straight from a log's own index.

``read_topic_fast(path, topic, msgtype, time_source)`` reads every message of one topic
without deserialising messages one by one:

1. the message positions come from the file's own index (ROS 1 chunk-info and index
   records, MCAP chunk and message indexes; for a ROS 2 sqlite3 database, batches of
   rows aggregated by SQLite into one blob each);
2. payloads are never copied one at a time: each field is read with one numpy gather
   over all the messages of a chunk or memory-mapped window, and the layout of each
   payload is computed from its own string lengths (:mod:`.payloads`).

This package dispatches on the container format, one module each: :mod:`.ros1` (ROS 1
``.bag``, chunks uncompressed, bz2 or lz4), :mod:`.sqlite` (ROS 2 sqlite3 storage) and
:mod:`.mcap` (ROS 2 MCAP storage and standalone ``.mcap``, chunks uncompressed, zstd or
lz4); :mod:`.chunked` holds what the two chunked formats share (memory-mapped windows,
decompression one chunk at a time) and :mod:`.payloads` the message layouts and their
decoding. A ROS 2 bag directory is read through its ``metadata.yaml``, its storage files
one after another.

The same index access gives :func:`topic_table` (topics, types, counts and log times
from the container's own records, no message decoded) and :func:`read_tf_bulk`
(``tf2_msgs/TFMessage`` topics decoded per edge by :mod:`.tfmsg`).

Everything else (other types or encodings, compression it cannot read, files without an
index, anything that does not look exactly like the expected layout, non-finite values,
quaternions that are not unit within :data:`QUATERNION_NORM_TOLERANCE`) makes it return
None; it never raises, so the caller falls back to the rosbags per-message path, which
then reports damage or warns properly.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml

from axxb_cli.io.bulk.mcap import mcap_plan, mcap_topics
from axxb_cli.io.bulk.payloads import (
    LAYOUTS,
    QUATERNION_NORM_TOLERANCE,
    BulkTopic,
    Decoder,
    Plan,
    Segment,
    Unsupported,
    concatenate,
    normalize_msgtype,
    stamp_seconds,
)
from axxb_cli.io.bulk.ros1 import ros1_plan, ros1_topics
from axxb_cli.io.bulk.sqlite import sqlite_plan, sqlite_topics
from axxb_cli.io.bulk.tfmsg import TfDecoder, decode_tf_plan

__all__ = [
    "QUATERNION_NORM_TOLERANCE",
    "BulkTopic",
    "TfDecoder",
    "read_tf_bulk",
    "read_topic_bulk",
    "read_topic_fast",
    "stamp_seconds",
    "topic_table",
]

# The decoder's tunables, read at every call (tests shrink them on this module).

#: Bytes of uncompressed chunks decoded per memory-mapped window (pages of a window
#: are released from the process after decoding, so resident memory does not grow with
#: the file).
_WINDOW_BYTES = 8 << 20
#: Poses converted from quaternions per block (bounds temporaries).
_BLOCK = 1 << 16
#: Row ids per sqlite3 query.
_SQLITE_BATCH = 1 << 15


def read_topic_fast(
    path: Path, topic: str, msgtype: str, time_source: str = "header"
) -> tuple[np.ndarray, np.ndarray, str | None] | None:
    """Decode every message of ``topic`` in bulk, or return None to fall back.

    Args:
        path: a ROS 1 ``.bag``, a ROS 2 bag directory (sqlite3 or MCAP storage), a
            ``.db3`` or a standalone ``.mcap`` file.
        topic: the topic name as rosbags reports it.
        msgtype: ``geometry_msgs/msg/PoseStamped`` (or ``geometry_msgs/PoseStamped``),
            ``PoseWithCovarianceStamped``, ``TransformStamped`` or ``nav_msgs/msg/Odometry``.
        time_source: ``"header"`` for ``header.stamp``, ``"log"`` for the log's receive time.

    Returns:
        ``(t, poses, frame_id)`` as in :class:`BulkTopic`, with the ``header.frame_id``
        of the first message; or None whenever the bulk path does not handle this input
        (including an empty topic or a damaged file).
    """
    got = read_topic_bulk(path, topic, msgtype, time_source)
    return None if got is None else (got.t, got.poses, got.frame_ids[0])


def read_topic_bulk(
    path: Path, topic: str, msgtype: str, time_source: str = "header"
) -> BulkTopic | None:
    """Like :func:`read_topic_fast`, with every distinct frame id and child frame id."""
    try:
        return _read_topic(Path(path), topic, msgtype, time_source)
    except Exception:
        return None


def _read_topic(path: Path, topic: str, msgtype: str, time_source: str) -> BulkTopic | None:
    """Dispatch on the container format, then decode the plan's segments (may raise)."""
    msgtype = normalize_msgtype(msgtype)
    layout = LAYOUTS.get(msgtype)
    if layout is None or time_source not in ("header", "log"):
        return None
    plan, encoding = _plan(path, topic, msgtype)
    if plan.n == 0:
        return None
    decoder = Decoder(plan, encoding, layout, time_source, _BLOCK)
    for segment in plan.segments:
        if segment.starts.size:
            decoder.add(segment)
    return decoder.result()


def _plan(path: Path, topic: str, msgtype: str) -> tuple[Plan, str]:
    """The container's plan for one topic and the payloads' encoding (may raise)."""
    if path.is_dir():
        return _ros2_directory_plan(path, topic, msgtype), "cdr"
    if path.suffix == ".bag":
        return ros1_plan(path, topic, msgtype, _WINDOW_BYTES), "ros1"
    if path.suffix == ".db3":
        return sqlite_plan(path, topic, msgtype, _SQLITE_BATCH), "cdr"
    if path.suffix == ".mcap":
        return mcap_plan(path, topic, msgtype, _WINDOW_BYTES), "cdr"
    raise Unsupported("not a log file name")


def _ros2_storage(path: Path) -> tuple[str, list[Path], dict | None]:
    """(storage identifier, storage files, the bag information of metadata.yaml or None).

    Without ``metadata.yaml`` the directory's ``.db3`` files (else its ``.mcap`` files)
    are the storage, in name order.
    """
    meta = path / "metadata.yaml"
    if not meta.is_file():
        for suffix, storage in ((".db3", "sqlite3"), (".mcap", "mcap")):
            files = sorted(path.glob(f"*{suffix}"))
            if files:
                return storage, files, None
        raise Unsupported("no storage files")
    with meta.open("rb") as handle:
        metadata = yaml.load(handle, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    info = metadata["rosbag2_bagfile_information"]
    version = info.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= 9:
        raise Unsupported("metadata.yaml version (rosbags reads 1 to 9)")
    if info.get("compression_mode") or info.get("compression_format"):
        raise Unsupported("ROS 2 file or message compression")
    return info["storage_identifier"], [path / n for n in info["relative_file_paths"]], info


def _ros2_directory_plan(path: Path, topic: str, msgtype: str) -> Plan:
    """Every storage file listed in a ROS 2 bag's ``metadata.yaml``, one after another."""
    storage, files, info = _ros2_storage(path)
    if info is None:
        info = {}
    if storage == "sqlite3" and all(f.suffix == ".db3" for f in files):
        known = _metadata_count(info, topic) if len(files) == 1 else None
        plans = [sqlite_plan(f, topic, msgtype, _SQLITE_BATCH, known) for f in files]
    elif storage == "mcap" and all(f.suffix == ".mcap" for f in files):
        plans = [mcap_plan(f, topic, msgtype, _WINDOW_BYTES) for f in files]
    else:
        raise Unsupported(f"storage {storage!r}")
    if len(plans) == 1:
        return plans[0]
    known = all(p.log_ns is not None for p in plans)
    log_ns = (
        concatenate([p.log_ns for p in plans if p.log_ns is not None]) if known and plans else None
    )
    return Plan(sum(p.n for p in plans), log_ns, _chained(plans))


def _metadata_count(info: dict, topic: str) -> int | None:
    """The topic's message count in metadata.yaml, when it names the topic once.

    For one storage file it saves a full scan (the decoder checks it when reading)."""
    counts = [
        entry.get("message_count")
        for entry in info.get("topics_with_message_count") or []
        if entry.get("topic_metadata", {}).get("name") == topic
    ]
    return counts[0] if len(counts) == 1 else None


def _chained(plans: list[Plan]) -> Iterator[Segment]:
    """The plans' segments one plan after another, renumbered into one message order."""
    offset = 0
    for plan in plans:
        for segment in plan.segments:
            segment.first += offset
            yield segment
        offset += plan.n


# --------------------------------------------------------------------------- topics, TF

#: ``(topic, msgtype, count, first log ns, last log ns)``; -1 where not asked for.
TopicRow = tuple[str, str, int, int, int]


def topic_table(path: Path, with_times: bool = False) -> list[TopicRow] | None:
    """The log's topics from its own records (no message is decoded), or None.

    One row per connection / channel / topics-table row (a topic may repeat), message
    types normalised (``pkg/msg/Type``). ``with_times`` adds exact message counts and the
    first / last log time per row (reading the index entries; for sqlite3 one aggregate
    query over the messages). None when the file is not one this package reads (the
    caller falls back to rosbags, which reports damage).
    """
    try:
        return _topic_table(Path(path), with_times)
    except Exception:
        return None


def _topic_table(path: Path, with_times: bool) -> list[TopicRow]:
    if path.is_dir():
        storage, files, _ = _ros2_storage(path)
        reader = {"sqlite3": sqlite_topics, "mcap": mcap_topics}.get(storage)
        if reader is None:
            raise Unsupported(f"storage {storage!r}")
        rows: list[TopicRow] = []
        for f in files:
            rows.extend(reader(f, with_times))
        return _merge_rows(rows) if len(files) > 1 else rows
    if path.suffix == ".bag":
        return ros1_topics(path, with_times)
    if path.suffix == ".db3":
        return sqlite_topics(path, with_times)
    if path.suffix == ".mcap":
        return mcap_topics(path, with_times)
    raise Unsupported("not a log file name")


def _merge_rows(rows: list[TopicRow]) -> list[TopicRow]:
    """One row per (topic, msgtype) over several storage files."""
    merged: dict[tuple[str, str], TopicRow] = {}
    for topic, msgtype, count, lo, hi in rows:
        old = merged.get((topic, msgtype))
        if old is None:
            merged[(topic, msgtype)] = (topic, msgtype, count, lo, hi)
            continue
        firsts = [x for x in (old[3], lo) if x >= 0]
        lasts = [x for x in (old[4], hi) if x >= 0]
        merged[(topic, msgtype)] = (
            topic,
            msgtype,
            old[2] + count,
            min(firsts) if firsts else -1,
            max(lasts) if lasts else -1,
        )
    return list(merged.values())


def read_tf_bulk(
    path: Path, topics: dict[str, str], time_source: str = "header", values: bool = True
) -> dict[str, TfDecoder] | None:
    """Every TFMessage of the given TF topics (topic -> msgtype), decoded per edge.

    Returns topic -> :class:`.tfmsg.TfDecoder` (its ``edges``: raw (parent, child) ->
    samples with their message order), or None to fall back (never raises).
    """
    try:
        out: dict[str, TfDecoder] = {}
        for topic, msgtype in topics.items():
            name = normalize_msgtype(msgtype)
            if name not in ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"):
                return None
            plan, encoding = _plan(Path(path), topic, name)
            out[topic] = decode_tf_plan(plan, encoding, time_source, values)
        return out
    except Exception:
        return None

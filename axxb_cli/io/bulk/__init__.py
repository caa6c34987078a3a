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

from axxb_cli.io.bulk.mcap import mcap_plan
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
from axxb_cli.io.bulk.ros1 import ros1_plan
from axxb_cli.io.bulk.sqlite import sqlite_plan

__all__ = [
    "QUATERNION_NORM_TOLERANCE",
    "BulkTopic",
    "read_topic_bulk",
    "read_topic_fast",
    "stamp_seconds",
]

# The decoder's tunables, read at every call (tests shrink them on this module).

#: Bytes of uncompressed chunks decoded per memory-mapped window (pages of a window
#: are released from the process after decoding, so resident memory does not grow with
#: the file).
_WINDOW_BYTES = 8 << 20
#: Poses converted from quaternions per block (bounds temporaries).
_BLOCK = 1 << 16
#: Row ids per sqlite3 query.
_SQLITE_BATCH = 1 << 17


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
    if path.is_dir():
        plan, encoding = _ros2_directory_plan(path, topic, msgtype), "cdr"
    elif path.suffix == ".bag":
        plan, encoding = ros1_plan(path, topic, msgtype, _WINDOW_BYTES), "ros1"
    elif path.suffix == ".db3":
        plan, encoding = sqlite_plan(path, topic, msgtype, _SQLITE_BATCH), "cdr"
    elif path.suffix == ".mcap":
        plan, encoding = mcap_plan(path, topic, msgtype, _WINDOW_BYTES), "cdr"
    else:
        return None
    if plan.n == 0:
        return None
    decoder = Decoder(plan, encoding, layout, time_source, _BLOCK)
    for segment in plan.segments:
        if segment.starts.size:
            decoder.add(segment)
    return decoder.result()


def _ros2_directory_plan(path: Path, topic: str, msgtype: str) -> Plan:
    """Every storage file listed in a ROS 2 bag's ``metadata.yaml``, one after another."""
    import yaml

    with (path / "metadata.yaml").open("rb") as handle:
        metadata = yaml.load(handle, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    info = metadata["rosbag2_bagfile_information"]
    if info.get("compression_mode") or info.get("compression_format"):
        raise Unsupported("ROS 2 file or message compression")
    storage = info["storage_identifier"]
    files = [path / name for name in info["relative_file_paths"]]
    if storage == "sqlite3" and all(f.suffix == ".db3" for f in files):
        # One file: the count in metadata.yaml saves a full scan (checked when reading).
        counts = [
            entry.get("message_count")
            for entry in info.get("topics_with_message_count") or []
            if entry.get("topic_metadata", {}).get("name") == topic
        ]
        known = counts[0] if len(files) == 1 and len(counts) == 1 else None
        plans = [sqlite_plan(f, topic, msgtype, _SQLITE_BATCH, known) for f in files]
    elif storage == "mcap" and all(f.suffix == ".mcap" for f in files):
        plans = [mcap_plan(f, topic, msgtype, _WINDOW_BYTES) for f in files]
    else:
        raise Unsupported(f"storage {storage!r}")
    if len(plans) == 1:
        return plans[0]
    known = all(p.log_ns is not None for p in plans)
    log_ns = concatenate([p.log_ns for p in plans]) if known and plans else None
    return Plan(sum(p.n for p in plans), log_ns, _chained(plans))


def _chained(plans: list[Plan]) -> Iterator[Segment]:
    """The plans' segments one plan after another, renumbered into one message order."""
    offset = 0
    for plan in plans:
        for segment in plan.segments:
            segment.first += offset
            yield segment
        offset += plan.n

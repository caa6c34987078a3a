"""Fast bulk decoding of pose messages straight from a log's own index.

``read_topic_fast(path, topic, msgtype, time_source)`` reads every message of one topic
without deserialising messages one by one:

1. the message positions come from the file's own index (ROS 1 chunk index records,
   MCAP chunk and message indexes, one bulk ``SELECT`` for a ROS 2 sqlite3 database);
2. payloads are never copied one at a time: for every payload start a numpy *gather*
   pulls a fixed-size record out of the buffer (a structured dtype viewed with a byte
   stride of 1 over the buffer, indexed by the start offsets), so each field read is one
   vectorised operation over all messages of a chunk, for any mix of frame_id lengths;
3. the layout of each payload (where its doubles start) is computed from its own string
   lengths, so payloads of different layouts are decoded together by the same gathers.

Layouts handled (position, then orientation x y z w, seven float64 values):
``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped`` and
``nav_msgs/Odometry``, each in ROS 1 serialisation (``seq`` first, strings without NUL
and padding) and CDR (4-byte encapsulation header giving the endianness in byte 1,
alignment counted from the end of that header, strings with their NUL).

Everything else (other types or encodings, compression it cannot read, files without an
index, anything that does not look exactly like the expected layout, quaternions that
are not unit within :data:`QUATERNION_NORM_TOLERANCE`) makes it return None; it never
raises, so the caller falls back to the rosbags per-message path, which then reports
damage properly.
"""

from __future__ import annotations

import bz2
import contextlib
import mmap
import sqlite3
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Largest deviation |‖q‖ - 1| the bulk path accepts; beyond it the caller's own
#: per-message path (with its normalisation warnings and errors) takes over.
QUATERNION_NORM_TOLERANCE = 1e-6

#: Bytes of contiguous file data decoded per memory-mapped window (pages of a window
#: are released from the process after decoding, so peak memory does not grow with
#: the file).
_WINDOW_BYTES = 32 << 20
#: Poses converted from quaternions per block (bounds temporaries).
_BLOCK = 1 << 16
#: Rows fetched per sqlite3 round trip.
_SQLITE_BATCH = 1 << 16

_NS_PER_S = 1_000_000_000


class _Unsupported(Exception):
    """Internal signal: this file, topic or layout is not for the bulk path."""


@dataclass(frozen=True)
class _MessageLayout:
    """Where the seven pose doubles sit in one message type.

    Attributes:
        child_frame: a second string (``child_frame_id``) follows ``header.frame_id``.
        tail: bytes from the first pose double to the end of the message.
    """

    child_frame: bool
    tail: int


_COVARIANCE = 36 * 8
_LAYOUTS: dict[str, _MessageLayout] = {
    "geometry_msgs/msg/PoseStamped": _MessageLayout(child_frame=False, tail=56),
    "geometry_msgs/msg/PoseWithCovarianceStamped": _MessageLayout(
        child_frame=False, tail=56 + _COVARIANCE
    ),
    "geometry_msgs/msg/TransformStamped": _MessageLayout(child_frame=True, tail=56),
    "nav_msgs/msg/Odometry": _MessageLayout(
        child_frame=True, tail=56 + _COVARIANCE + 48 + _COVARIANCE
    ),
}


@dataclass
class _Segment:
    """Payloads of one topic inside one buffer.

    Attributes:
        buffer: 1-D uint8 array (a memory-mapped window or a decompressed chunk).
        starts: (m,) int64 payload start offsets into ``buffer``.
        lengths: (m,) int64 payload lengths.
        log_ns: (m,) int64 log (receive) times in nanoseconds.
    """

    buffer: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    log_ns: np.ndarray


@dataclass
class _Decoded:
    """Fields decoded from one segment."""

    sec: np.ndarray  # (m,) int64
    nsec: np.ndarray  # (m,) int64
    values: np.ndarray  # (m, 7) float64: x y z qx qy qz qw
    log_ns: np.ndarray  # (m,) int64
    first_frame_id: str  # frame_id of the earliest message (by log time) of the segment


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
        ``(t, poses, frame_id)``: t (n,) float64 seconds, poses (n, 4, 4) float64, both in
        the log's message order (log time, ties in file order, as rosbags iterates), and
        the ``header.frame_id`` of the first message; or None whenever the bulk path
        does not handle this input (including an empty topic or a damaged file).
    """
    try:
        return _read_topic(Path(path), topic, msgtype, time_source)
    except Exception:
        return None


def stamp_seconds(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    """Seconds as float64 from integer (sec, nsec): ``sec + nsec * 1e-9``.

    One rounding at the final addition, so the result is within half an ulp (plus
    ~1e-25 s) of the exact value.
    """
    return np.asarray(sec, dtype=np.float64) + np.asarray(nsec, dtype=np.float64) * 1e-9


def _read_topic(
    path: Path, topic: str, msgtype: str, time_source: str
) -> tuple[np.ndarray, np.ndarray, str | None] | None:
    layout = _LAYOUTS.get(_normalize_msgtype(msgtype))
    if layout is None or time_source not in ("header", "log"):
        return None
    msgtype = _normalize_msgtype(msgtype)
    if path.is_dir():
        parts = _decode_all(_ros2_directory_segments(path, topic, msgtype), "cdr", layout)
    elif path.suffix == ".bag":
        parts = _decode_all(_ros1_segments(path, topic, msgtype), "ros1", layout)
    elif path.suffix == ".db3":
        parts = _decode_all(_sqlite_segments(path, topic, msgtype), "cdr", layout)
    elif path.suffix == ".mcap":
        parts = _decode_all(_mcap_segments(path, topic, msgtype), "cdr", layout)
    else:
        return None
    if not parts:
        return None
    return _assemble(parts, time_source)


def _normalize_msgtype(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (rosbags' normalised spelling)."""
    pieces = name.strip("/").split("/")
    if len(pieces) == 2:
        pieces.insert(1, "msg")
    return "/".join(pieces)


def _normalize_topic(name: str) -> str:
    """Collapse repeated slashes the way rosbags' ROS 1 reader reports topic names."""
    if not name:
        return name
    return ("/" if name[0] == "/" else "") + "/".join(x for x in name.split("/") if x)


# --------------------------------------------------------------------------------------
# Vectorised decoding of payloads
# --------------------------------------------------------------------------------------


def _gather(buffer: np.ndarray, positions: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``dtype`` records read at byte offsets ``positions`` of ``buffer``, as one copy.

    A view of ``buffer`` with byte stride 1 has one (overlapping) record at every byte
    offset; fancy indexing it with ``positions`` copies the records in one operation.
    """
    dtype = np.dtype(dtype)
    count = buffer.size - dtype.itemsize + 1
    if positions.size == 0:
        return np.empty((0, *dtype.shape), dtype=dtype.base)
    if count <= 0 or positions.min() < 0 or positions.max() >= count:
        raise _Unsupported("record outside its buffer")
    if dtype.subdtype is not None:  # (base, (k,)): rows of k values
        base, (k,) = dtype.subdtype
        view = np.ndarray((count, k), dtype=base, buffer=buffer, strides=(1, base.itemsize))
    else:
        view = np.ndarray((count,), dtype=dtype, buffer=buffer, strides=(1,))
    return view[positions]


def _uint32_at(buffer: np.ndarray, positions: np.ndarray, byteorder: str) -> np.ndarray:
    return _gather(buffer, positions, np.dtype(byteorder + "u4")).astype(np.int64)


def _string_at(buffer: np.ndarray, start: int, length: int) -> str:
    return bytes(buffer[start : start + length]).decode("utf-8")


def _align(offsets: np.ndarray, alignment: int) -> np.ndarray:
    return (offsets + (alignment - 1)) & ~(alignment - 1)


def _decode_all(segments: Iterator[_Segment], encoding: str, layout: _MessageLayout) -> list:
    decode = _decode_cdr if encoding == "cdr" else _decode_ros1
    parts: list[_Decoded] = []
    for segment in segments:
        if segment.starts.size:
            parts.append(decode(segment, layout))
    return parts


def _decode_cdr(segment: _Segment, layout: _MessageLayout) -> _Decoded:
    """Decode CDR payloads of either endianness (byte 1 of the encapsulation header)."""
    buffer, starts = segment.buffer, segment.starts
    header = _gather(buffer, starts, np.dtype(("u1", (2,))))
    if np.any(header[:, 0] != 0) or np.any(header[:, 1] > 1):
        raise _Unsupported("not plain CDR (XCDR2, compressed or damaged payload)")
    little = header[:, 1] == 1
    if little.all():
        return _decode_cdr_uniform(segment, layout, "<")
    if not little.any():
        return _decode_cdr_uniform(segment, layout, ">")
    m = starts.size
    out = _Decoded(
        np.empty(m, np.int64), np.empty(m, np.int64), np.empty((m, 7)), segment.log_ns, ""
    )
    first = int(np.argmin(segment.log_ns))
    for mask, byteorder in ((little, "<"), (~little, ">")):
        index = np.flatnonzero(mask)
        part = _decode_cdr_uniform(
            _Segment(buffer, starts[index], segment.lengths[index], segment.log_ns[index]),
            layout,
            byteorder,
        )
        out.sec[index], out.nsec[index], out.values[index] = part.sec, part.nsec, part.values
        if mask[first]:
            out.first_frame_id = part.first_frame_id
    return out


def _decode_cdr_uniform(segment: _Segment, layout: _MessageLayout, byteorder: str) -> _Decoded:
    """CDR payloads of one byte order: header, frame_id[, child_frame_id], 7 doubles.

    Offsets inside the CDR body count from the end of the 4-byte encapsulation header:
    stamp (int32 sec, uint32 nanosec) at 0, frame_id length L (with NUL) at 8, chars at
    12, so the doubles start at ``4 + align8(12 + L)`` (or, with a child frame id of
    length L2 at ``align4(12 + L)``, at ``4 + align8(align4(12 + L) + 4 + L2)``).
    """
    buffer, starts = segment.buffer, segment.starts
    fixed = np.dtype(
        {
            "names": ["sec", "nsec", "frame_len"],
            "formats": [byteorder + "i4", byteorder + "u4", byteorder + "u4"],
            "offsets": [4, 8, 12],
            "itemsize": 16,
        }
    )
    head = _gather(buffer, starts, fixed)
    frame_len = head["frame_len"].astype(np.int64)
    if np.any(frame_len < 1):
        raise _Unsupported("CDR string without its NUL")
    ends = [starts + 16 + frame_len - 1]  # positions of the NULs
    body_end = 12 + frame_len
    if layout.child_frame:
        child_at = _align(body_end, 4)
        child_len = _uint32_at(buffer, starts + 4 + child_at, byteorder)
        if np.any(child_len < 1):
            raise _Unsupported("CDR string without its NUL")
        ends.append(starts + 4 + child_at + 4 + child_len - 1)
        body_end = child_at + 4 + child_len
    doubles_at = 4 + _align(body_end, 8)
    _check_layout(buffer, segment.lengths, doubles_at + layout.tail, ends)
    values = _gather(buffer, starts + doubles_at, np.dtype((byteorder + "f8", (7,))))
    first = int(np.argmin(segment.log_ns))
    return _Decoded(
        sec=head["sec"].astype(np.int64),
        nsec=head["nsec"].astype(np.int64),
        values=values.astype(np.float64, copy=False),
        log_ns=segment.log_ns,
        first_frame_id=_string_at(buffer, int(starts[first]) + 16, int(frame_len[first]) - 1),
    )


def _decode_ros1(segment: _Segment, layout: _MessageLayout) -> _Decoded:
    """ROS 1 payloads: seq, stamp (uint32 sec, nsec), frame_id (uint32 length, chars,
    no NUL, no padding)[, child_frame_id], then the 7 doubles (at 16 + len(frame_id))."""
    buffer, starts = segment.buffer, segment.starts
    fixed = np.dtype(
        {
            "names": ["sec", "nsec", "frame_len"],
            "formats": ["<u4", "<u4", "<u4"],
            "offsets": [4, 8, 12],
            "itemsize": 16,
        }
    )
    head = _gather(buffer, starts, fixed)
    frame_len = head["frame_len"].astype(np.int64)
    doubles_at = 16 + frame_len
    if layout.child_frame:
        doubles_at = doubles_at + 4 + _uint32_at(buffer, starts + doubles_at, "<")
    _check_layout(buffer, segment.lengths, doubles_at + layout.tail, [])
    values = _gather(buffer, starts + doubles_at, np.dtype(("<f8", (7,))))
    first = int(np.argmin(segment.log_ns))
    return _Decoded(
        sec=head["sec"].astype(np.int64),
        nsec=head["nsec"].astype(np.int64),
        values=values.astype(np.float64, copy=False),
        log_ns=segment.log_ns,
        first_frame_id=_string_at(buffer, int(starts[first]) + 16, int(frame_len[first])),
    )


def _check_layout(
    buffer: np.ndarray, lengths: np.ndarray, expected: np.ndarray, nul_positions: list
) -> None:
    """Every payload must be exactly as long as its layout says, strings NUL-terminated."""
    if np.any(lengths != expected):
        raise _Unsupported("payload length does not match the message layout")
    for positions in nul_positions:
        if np.any(_gather(buffer, positions, np.dtype("u1")) != 0):
            raise _Unsupported("CDR string not NUL-terminated")


def _assemble(parts: list[_Decoded], time_source: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Concatenate segments, order by log time (stable), build the (n, 4, 4) poses."""
    log_ns = np.concatenate([p.log_ns for p in parts])
    values = np.concatenate([p.values for p in parts]) if len(parts) > 1 else parts[0].values
    if time_source == "header":
        sec = np.concatenate([p.sec for p in parts])
        nsec = np.concatenate([p.nsec for p in parts])
    else:
        sec, nsec = np.divmod(log_ns, _NS_PER_S)
    first_of = [int(p.log_ns.min()) for p in parts]
    frame_id = parts[int(np.argmin(first_of))].first_frame_id
    del parts
    if log_ns.size > 1 and np.any(log_ns[1:] < log_ns[:-1]):
        order = np.argsort(log_ns, kind="stable")
        values, sec, nsec = values[order], sec[order], nsec[order]
    t = stamp_seconds(sec, nsec)
    return t, _poses_from_values(values), frame_id


def _poses_from_values(values: np.ndarray) -> np.ndarray:
    """(n, 7) x y z qx qy qz qw -> (n, 4, 4), in blocks to bound temporaries."""
    from scipy.spatial.transform import Rotation

    n = values.shape[0]
    poses = np.zeros((n, 4, 4))
    poses[:, 3, 3] = 1.0
    for begin in range(0, n, _BLOCK):
        block = values[begin : begin + _BLOCK]
        quaternions = block[:, 3:7]
        norms = np.sqrt(np.einsum("ij,ij->i", quaternions, quaternions))
        if not np.all(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE):
            raise _Unsupported("quaternion far from unit norm: let the caller decide")
        poses[begin : begin + block.shape[0], :3, :3] = Rotation.from_quat(quaternions).as_matrix()
        poses[begin : begin + block.shape[0], :3, 3] = block[:, :3]
    return poses


# --------------------------------------------------------------------------------------
# Memory-mapped files, windows over them
# --------------------------------------------------------------------------------------


def _map_file(path: Path) -> mmap.mmap:
    """Read-only memory map of ``path`` (closed by garbage collection with its views)."""
    with path.open("rb") as handle:
        return mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)


def _windows(
    mapped: mmap.mmap,
    positions: np.ndarray,
    log_ns: np.ndarray,
    payloads: Callable[[np.ndarray, slice], tuple[np.ndarray, np.ndarray]],
) -> Iterator[_Segment]:
    """Split records of a mapped file into windows of about ``_WINDOW_BYTES``.

    Args:
        mapped: the memory-mapped file.
        positions: (m,) absolute file offsets of the records, ascending.
        log_ns: (m,) their log times.
        payloads: ``(file bytes, slice of the records) -> (payload starts, lengths)``.

    After each window is decoded its pages are released from the process (they stay in
    the page cache), so resident memory stays bounded for any file size.
    """
    file_bytes = np.frombuffer(mapped, dtype=np.uint8)
    page = mmap.PAGESIZE
    can_release = hasattr(mapped, "madvise") and hasattr(mmap, "MADV_DONTNEED")
    begin, m = 0, positions.size
    while begin < m:
        window_start = int(positions[begin])
        end = int(np.searchsorted(positions, window_start + _WINDOW_BYTES, side="left"))
        end = max(end, begin + 1)
        starts, lengths = payloads(file_bytes, slice(begin, end))
        yield _Segment(file_bytes, starts, lengths, log_ns[begin:end])
        if can_release:
            first_page = window_start - window_start % page
            window_end = min(int((starts + lengths).max()), len(mapped))
            with contextlib.suppress(OSError, ValueError):
                mapped.madvise(mmap.MADV_DONTNEED, first_page, window_end - first_page)
        begin = end


# --------------------------------------------------------------------------------------
# ROS 1 bag (format 2.0)
# --------------------------------------------------------------------------------------

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSGDATA, _OP_BAGHEADER, _OP_IDXDATA, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05
_OP_CHUNK_INFO, _OP_CONNECTION = 0x06, 0x07
_INDEX_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


def _ros1_header(data: mmap.mmap | bytes, pos: int) -> tuple[dict[str, bytes], int]:
    """Parse a ROS 1 record header at ``pos``: (fields, position after the header)."""
    (size,) = struct.unpack_from("<I", data, pos)
    pos += 4
    end = pos + size
    if end > len(data):
        raise _Unsupported("truncated record header")
    fields: dict[str, bytes] = {}
    while pos < end:
        (field_size,) = struct.unpack_from("<I", data, pos)
        pos += 4
        name, sep, value = bytes(data[pos : pos + field_size]).partition(b"=")
        if not sep or pos + field_size > end:
            raise _Unsupported("bad header field")
        fields[name.decode()] = value
        pos += field_size
    return fields, end


def _ros1_record(data: mmap.mmap, pos: int) -> tuple[dict[str, bytes], int, int, int]:
    """(header fields, data position, data length, next record position)."""
    fields, pos = _ros1_header(data, pos)
    (data_len,) = struct.unpack_from("<I", data, pos)
    return fields, pos + 4, data_len, pos + 4 + data_len


def _u32(value: bytes) -> int:
    return struct.unpack("<I", value)[0]


def _ros1_segments(path: Path, topic: str, msgtype: str) -> Iterator[_Segment]:
    """Segments of ``topic`` from a ROS 1 bag's connection, chunk-info and index records."""
    mapped = _map_file(path)
    if mapped[: len(_ROS1_MAGIC)] != _ROS1_MAGIC:
        raise _Unsupported("not a ROS 1 bag 2.0")
    header, _, _, _ = _ros1_record(mapped, len(_ROS1_MAGIC))
    if header.get("op") != bytes([_OP_BAGHEADER]) or header.get("encryptor"):
        raise _Unsupported("no plain bag header")
    index_pos = struct.unpack("<Q", header["index_pos"])[0]
    conn_count, chunk_count = _u32(header["conn_count"]), _u32(header["chunk_count"])
    if index_pos == 0:
        raise _Unsupported("bag is not indexed")

    conn_ids: set[int] = set()
    chunk_infos: list[tuple[int, dict[int, int]]] = []
    pos = index_pos
    for _ in range(conn_count + chunk_count):
        fields, data_pos, data_len, pos = _ros1_record(mapped, pos)
        op = fields.get("op")
        if op == bytes([_OP_CONNECTION]):
            details, _ = _ros1_header(mapped, data_pos - 4)
            if _normalize_topic(fields["topic"].decode()) != topic:
                continue
            if _normalize_msgtype(details["type"].decode()) != msgtype:
                raise _Unsupported("topic has another message type")
            conn_ids.add(_u32(fields["conn"]))
        elif op == bytes([_OP_CHUNK_INFO]):
            if _u32(fields["ver"]) != 1:
                raise _Unsupported("chunk info version")
            counts = np.frombuffer(mapped, "<u4", 2 * _u32(fields["count"]), data_pos)
            chunk_infos.append(
                (
                    struct.unpack("<Q", fields["chunk_pos"])[0],
                    dict(zip(counts[0::2].tolist(), counts[1::2].tolist(), strict=True)),
                )
            )
        else:
            raise _Unsupported("unexpected record in the bag index")
    if not conn_ids:
        return

    pending_positions: list[np.ndarray] = []
    pending_times: list[np.ndarray] = []
    for chunk_pos, counts in sorted(chunk_infos):
        wanted = sum(counts.get(c, 0) for c in conn_ids)
        if wanted == 0:
            continue
        fields, data_pos, data_len, pos = _ros1_record(mapped, chunk_pos)
        if fields.get("op") != bytes([_OP_CHUNK]):
            raise _Unsupported("chunk info does not point at a chunk")
        entries = []
        for _ in range(len(counts)):
            index_fields, index_pos, index_len, pos = _ros1_record(mapped, pos)
            if index_fields.get("op") != bytes([_OP_IDXDATA]) or _u32(index_fields["ver"]) != 1:
                raise _Unsupported("missing index data record")
            if _u32(index_fields["conn"]) in conn_ids:
                count = _u32(index_fields["count"])
                if index_len != 12 * count:
                    raise _Unsupported("index data size")
                entries.append(np.frombuffer(mapped, _INDEX_ENTRY, count, index_pos))
        index = np.concatenate(entries) if len(entries) != 1 else entries[0]
        if index.size != wanted:
            raise _Unsupported("index counts disagree")
        offsets = index["offset"].astype(np.int64)
        times = index["sec"].astype(np.int64) * _NS_PER_S + index["nsec"].astype(np.int64)
        order = np.argsort(offsets, kind="stable")  # file order; time order comes last
        offsets, times = offsets[order], times[order]
        compression = fields["compression"].decode()
        if compression == "none":
            if np.any(offsets >= data_len):
                raise _Unsupported("index offset outside its chunk")
            pending_positions.append(data_pos + offsets)
            pending_times.append(times)
            continue
        yield from _ros1_flush(mapped, pending_positions, pending_times, conn_ids)
        raw = bytes(mapped[data_pos : data_pos + data_len])
        if compression == "bz2":
            chunk = bz2.decompress(raw)
        elif compression == "lz4":
            import lz4.frame

            chunk = lz4.frame.decompress(raw)
        else:
            raise _Unsupported(f"chunk compression {compression!r}")
        if len(chunk) != _u32(fields["size"]):
            raise _Unsupported("decompressed chunk size")
        buffer = np.frombuffer(chunk, dtype=np.uint8)
        starts, lengths = _ros1_message_payloads(buffer, offsets, times, conn_ids)
        yield _Segment(buffer, starts, lengths, times)
    yield from _ros1_flush(mapped, pending_positions, pending_times, conn_ids)


def _ros1_flush(
    mapped: mmap.mmap, positions: list[np.ndarray], times: list[np.ndarray], conn_ids: set[int]
) -> Iterator[_Segment]:
    """Uncompressed chunks waiting to be decoded (in file order), through mapped windows."""
    if not positions:
        return
    all_positions, all_times = np.concatenate(positions), np.concatenate(times)
    positions.clear()
    times.clear()

    def payloads(buffer: np.ndarray, part: slice) -> tuple[np.ndarray, np.ndarray]:
        return _ros1_message_payloads(buffer, all_positions[part], all_times[part], conn_ids)

    yield from _windows(mapped, all_positions, all_times, payloads)


def _ros1_message_payloads(
    buffer: np.ndarray, positions: np.ndarray, times: np.ndarray, conn_ids: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(payload starts, lengths) of message-data records at ``positions``.

    Every record must have the same header layout as the first one (same field names in
    the same order: ``op=0x02``, ``conn``, ``time``), its time must equal the index's.
    """
    (header_len,) = struct.unpack_from("<I", buffer, int(positions[0]))
    fields_at: dict[str, tuple[int, int]] = {}
    pos = int(positions[0]) + 4
    end = pos + header_len
    while pos < end:
        (field_size,) = struct.unpack_from("<I", buffer, pos)
        name = bytes(buffer[pos + 4 : pos + 4 + field_size]).partition(b"=")[0]
        value_at = pos + 4 + len(name) + 1 - int(positions[0])
        fields_at[name.decode()] = (value_at, field_size - len(name) - 1)
        pos += 4 + field_size
    if (
        fields_at.get("op", (0, 0))[1] != 1
        or fields_at.get("conn", (0, 0))[1] != 4
        or fields_at.get("time", (0, 0))[1] != 8
    ):
        raise _Unsupported("unexpected message record header")
    record = _gather(buffer, positions, np.dtype(("u1", (4 + header_len + 4,))))
    variable = np.zeros(record.shape[1], dtype=bool)
    for name in ("conn", "time"):
        at, size = fields_at[name]
        variable[at : at + size] = True
    constant = ~variable
    constant[-4:] = False  # data length
    if np.any(record[:, constant] != record[0, constant]):
        raise _Unsupported("message records differ in header layout")
    op_at = fields_at["op"][0]
    if np.any(record[:, op_at] != _OP_MSGDATA):
        raise _Unsupported("index points at a non-message record")
    time_at = fields_at["time"][0]
    stamp = np.ascontiguousarray(record[:, time_at : time_at + 8]).view("<u4").astype(np.int64)
    if np.any(stamp[:, 0] * _NS_PER_S + stamp[:, 1] != times):
        raise _Unsupported("record time differs from the index")
    conn_at = fields_at["conn"][0]
    conn = np.ascontiguousarray(record[:, conn_at : conn_at + 4]).view("<u4").ravel()
    if not np.all(np.isin(conn, list(conn_ids))):
        raise _Unsupported("record of another connection")
    lengths = np.ascontiguousarray(record[:, -4:]).view("<u4").ravel().astype(np.int64)
    return positions + 4 + header_len + 4, lengths


# --------------------------------------------------------------------------------------
# ROS 2 bag directory, sqlite3 storage
# --------------------------------------------------------------------------------------


def _ros2_directory_segments(path: Path, topic: str, msgtype: str) -> Iterator[_Segment]:
    """Segments from every storage file listed in a ROS 2 bag's ``metadata.yaml``."""
    import yaml

    with (path / "metadata.yaml").open("rb") as handle:
        metadata = yaml.load(handle, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    info = metadata["rosbag2_bagfile_information"]
    if info.get("compression_mode") or info.get("compression_format"):
        raise _Unsupported("ROS 2 file or message compression")
    storage = info["storage_identifier"]
    files = [path / name for name in info["relative_file_paths"]]
    if storage == "sqlite3" and all(f.suffix == ".db3" for f in files):
        source = _sqlite_segments
    elif storage == "mcap" and all(f.suffix == ".mcap" for f in files):
        source = _mcap_segments
    else:
        raise _Unsupported(f"storage {storage!r}")
    for file in files:
        yield from source(file, topic, msgtype)


def _sqlite_segments(path: Path, topic: str, msgtype: str) -> Iterator[_Segment]:
    """One bulk ``SELECT`` of the topic's rows (in rosbags' order), fetched in batches."""
    if not path.is_file():
        raise _Unsupported("missing database")
    connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        if connection.execute("PRAGMA encoding").fetchone()[0] != "UTF-8":
            raise _Unsupported("database text encoding")
        rows = connection.execute(
            "SELECT id, type, serialization_format FROM topics WHERE name = ?", (topic,)
        ).fetchall()
        if not rows:
            return
        if any(_normalize_msgtype(t) != msgtype or f != "cdr" for _, t, f in rows):
            raise _Unsupported("topic type or serialisation format")
        ids = [r[0] for r in rows]
        cursor = connection.execute(
            "SELECT timestamp, data FROM messages WHERE topic_id IN "
            f"({','.join('?' * len(ids))}) ORDER BY timestamp",
            ids,
        )
        while batch := cursor.fetchmany(_SQLITE_BATCH):
            timestamps, payloads = zip(*batch, strict=True)
            del batch
            lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
            buffer = np.frombuffer(b"".join(payloads), dtype=np.uint8)
            del payloads
            starts = np.zeros_like(lengths)
            np.cumsum(lengths[:-1], out=starts[1:])
            yield _Segment(buffer, starts, lengths, np.array(timestamps, dtype=np.int64))
    finally:
        connection.close()


# --------------------------------------------------------------------------------------
# MCAP (ROS 2 storage or standalone), chunked and indexed
# --------------------------------------------------------------------------------------

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_MCAP_MESSAGE_HEADER = np.dtype(
    {
        "names": ["op", "length", "channel", "log_time"],
        "formats": ["u1", "<u8", "<u2", "<u8"],
        "offsets": [0, 1, 9, 15],
        "itemsize": 31,
    }
)
_MCAP_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def _mcap_segments(path: Path, topic: str, msgtype: str) -> Iterator[_Segment]:
    """Segments from an MCAP file's summary: chunk indexes and message indexes."""
    from mcap.reader import make_reader

    mapped = _map_file(path)
    if mapped[:8] != _MCAP_MAGIC or mapped[-8:] != _MCAP_MAGIC:
        raise _Unsupported("not an MCAP file")
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        raise _Unsupported("MCAP without summary, statistics or chunk index")
    channels = {cid: channel for cid, channel in summary.channels.items() if channel.topic == topic}
    if not channels:
        return
    for channel in channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if (
            channel.message_encoding != "cdr"
            or schema is None
            or _normalize_msgtype(schema.name) != msgtype
        ):
            raise _Unsupported("channel encoding or schema")
    expected = sum(summary.statistics.channel_message_counts.get(c, 0) for c in channels)

    # Every chunk's message index first, so that incomplete indexes fall back before work.
    plan: list[tuple[Any, np.ndarray, np.ndarray]] = []
    found = 0
    for chunk_index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        entries = [
            _mcap_message_index(mapped, chunk_index.message_index_offsets[c], c)
            for c in channels
            if c in chunk_index.message_index_offsets
        ]
        if not entries:
            continue
        index = np.concatenate(entries) if len(entries) > 1 else entries[0]
        found += index.size
        if index.size:
            offsets = index["offset"].astype(np.int64)
            order = np.argsort(offsets, kind="stable")  # file order; time order comes last
            plan.append((chunk_index, offsets[order], index["log_time"].astype(np.int64)[order]))
    if found != expected:
        raise _Unsupported("message indexes do not cover every message")

    channel_ids = set(channels)
    pending: list[tuple[np.ndarray, np.ndarray]] = []
    for chunk_index, offsets, times in plan:
        records_at, records_len = _mcap_chunk_records(mapped, chunk_index)
        if chunk_index.compression == "":
            if np.any(offsets >= records_len):
                raise _Unsupported("message index offset outside its chunk")
            pending.append((records_at + offsets, times))
            continue
        yield from _mcap_flush(mapped, pending, channel_ids)
        compressed = memoryview(mapped)[records_at : records_at + records_len]
        if chunk_index.compression == "zstd":
            import zstandard

            chunk = zstandard.decompress(compressed, chunk_index.uncompressed_size)
        elif chunk_index.compression == "lz4":
            import lz4.frame

            chunk = lz4.frame.decompress(compressed)
        else:
            raise _Unsupported(f"chunk compression {chunk_index.compression!r}")
        compressed.release()
        if len(chunk) != chunk_index.uncompressed_size:
            raise _Unsupported("decompressed chunk size")
        buffer = np.frombuffer(chunk, dtype=np.uint8)
        starts, lengths = _mcap_message_payloads(buffer, offsets, times, channel_ids)
        yield _Segment(buffer, starts, lengths, times)
    yield from _mcap_flush(mapped, pending, channel_ids)


def _mcap_message_index(mapped: mmap.mmap, pos: int, channel_id: int) -> np.ndarray:
    """(log_time, offset) entries of one MessageIndex record (opcode 0x07)."""
    op, _length, channel, size = struct.unpack_from("<BQHI", mapped, pos)
    if op != 0x07 or channel != channel_id or size % 16:
        raise _Unsupported("bad message index record")
    return np.frombuffer(mapped, _MCAP_INDEX_ENTRY, size // 16, pos + 15)


def _mcap_chunk_records(mapped: mmap.mmap, chunk_index: Any) -> tuple[int, int]:
    """(file offset, length) of the (possibly compressed) records of a Chunk record."""
    pos = chunk_index.chunk_start_offset
    op, _length = struct.unpack_from("<BQ", mapped, pos)
    if op != 0x06:
        raise _Unsupported("chunk index does not point at a chunk")
    pos += 9 + 8 + 8 + 8 + 4
    (name_len,) = struct.unpack_from("<I", mapped, pos)
    pos += 4 + name_len
    (records_len,) = struct.unpack_from("<Q", mapped, pos)
    if records_len != chunk_index.compressed_size:
        raise _Unsupported("chunk size disagrees with its index")
    return pos + 8, records_len


def _mcap_flush(
    mapped: mmap.mmap, pending: list[tuple[np.ndarray, np.ndarray]], channels: set[int]
) -> Iterator[_Segment]:
    """Uncompressed chunks waiting to be decoded (in file order), through mapped windows."""
    if not pending:
        return
    positions = np.concatenate([p for p, _ in pending])
    times = np.concatenate([t for _, t in pending])
    pending.clear()

    def payloads(buffer: np.ndarray, part: slice) -> tuple[np.ndarray, np.ndarray]:
        return _mcap_message_payloads(buffer, positions[part], times[part], channels)

    yield from _windows(mapped, positions, times, payloads)


def _mcap_message_payloads(
    buffer: np.ndarray, positions: np.ndarray, times: np.ndarray, channels: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(payload starts, lengths) of Message records (opcode 0x05) at ``positions``."""
    record = _gather(buffer, positions, _MCAP_MESSAGE_HEADER)
    if np.any(record["op"] != 0x05) or np.any(record["length"] < 22):
        raise _Unsupported("message index points at a non-message record")
    if np.any(record["log_time"].astype(np.int64) != times):
        raise _Unsupported("message time differs from its index")
    if not np.all(np.isin(record["channel"], list(channels))):
        raise _Unsupported("message of another channel")
    return positions + 31, record["length"].astype(np.int64) - 22

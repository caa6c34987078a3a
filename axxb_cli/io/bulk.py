"""Fast bulk decoding of pose messages straight from a log's own index.

``read_topic_fast(path, topic, msgtype, time_source)`` reads every message of one topic
without deserialising messages one by one:

1. the message positions come from the file's own index (ROS 1 chunk-info and index
   records, MCAP chunk and message indexes; for a ROS 2 sqlite3 database, batches of
   rows aggregated by SQLite into one blob each);
2. payloads are never copied one at a time: for every payload start a numpy *gather*
   pulls a fixed-size field out of the buffer (a numeric view of the buffer with a byte
   stride of 1, indexed by the start offsets), so each field read is one vectorised
   operation over all the messages of a chunk or memory-mapped window;
3. the layout of each payload (where its doubles start) is computed from its own string
   lengths, so payloads of different layouts (frame_id lengths) are decoded together.

Layouts handled (position, then orientation x y z w, seven float64 values):
``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped`` and
``nav_msgs/Odometry``, each in ROS 1 serialisation (``seq`` first, strings without NUL
and padding) and CDR (4-byte encapsulation header giving the endianness in byte 1,
alignment counted from the end of that header, strings with their NUL).

Everything else (other types or encodings, compression it cannot read, files without an
index, anything that does not look exactly like the expected layout, non-finite values,
quaternions that are not unit within :data:`QUATERNION_NORM_TOLERANCE`) makes it return
None; it never raises, so the caller falls back to the rosbags per-message path, which
then reports damage or warns properly.
"""

from __future__ import annotations

import bz2
import contextlib
import mmap
import sqlite3
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Largest deviation |‖q‖ - 1| the bulk path accepts (the per-message path in
#: :mod:`axxb_cli.io.tf` normalises silently up to the same 1e-6 and warns beyond it);
#: beyond it the caller's own path, with its warnings and errors, takes over.
QUATERNION_NORM_TOLERANCE = 1e-6

#: Bytes of uncompressed chunks decoded per memory-mapped window (pages of a window
#: are released from the process after decoding, so resident memory does not grow with
#: the file).
_WINDOW_BYTES = 8 << 20
#: Poses converted from quaternions per block (bounds temporaries).
_BLOCK = 1 << 16
#: Row ids per sqlite3 query.
_SQLITE_BATCH = 1 << 17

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
class BulkTopic:
    """Every message of one topic, decoded in bulk.

    Attributes:
        t: (n,) float64 seconds (``header.stamp`` or log time), in the log's message
            order (log time, ties in file order, as rosbags iterates).
        poses: (n, 4, 4) float64.
        frame_ids: the distinct ``header.frame_id`` values, in order of first appearance.
        child_frame_ids: the same for ``child_frame_id`` (TransformStamped, Odometry),
            empty for the other types.
    """

    t: np.ndarray
    poses: np.ndarray
    frame_ids: list[str]
    child_frame_ids: list[str] = field(default_factory=list)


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


def stamp_seconds(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    """Seconds as float64 from integer (sec, nsec): ``sec + nsec * 1e-9``.

    The same formula as the per-message path in :mod:`axxb_cli.io.logs`, so both paths
    give bit-identical times.
    """
    return np.asarray(sec, dtype=np.float64) + np.asarray(nsec, dtype=np.float64) * 1e-9


def _read_topic(path: Path, topic: str, msgtype: str, time_source: str) -> BulkTopic | None:
    msgtype = _normalize_msgtype(msgtype)
    layout = _LAYOUTS.get(msgtype)
    if layout is None or time_source not in ("header", "log"):
        return None
    if path.is_dir():
        plan, encoding = _ros2_directory_plan(path, topic, msgtype), "cdr"
    elif path.suffix == ".bag":
        plan, encoding = _ros1_plan(path, topic, msgtype), "ros1"
    elif path.suffix == ".db3":
        plan, encoding = _sqlite_plan(path, topic, msgtype), "cdr"
    elif path.suffix == ".mcap":
        plan, encoding = _mcap_plan(path, topic, msgtype), "cdr"
    else:
        return None
    if plan.n == 0:
        return None
    decoder = _Decoder(plan, encoding, layout, time_source)
    for segment in plan.segments:
        if segment.starts.size:
            decoder.add(segment)
    return decoder.result()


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
# Vectorised reads out of a byte buffer
# --------------------------------------------------------------------------------------


def _gather(buffer: np.ndarray, positions: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``dtype`` values read at byte offsets ``positions`` of ``buffer``, as one copy.

    A view of ``buffer`` with byte stride 1 has one (overlapping, unaligned) value at
    every byte offset; fancy indexing it with ``positions`` copies them in one
    operation. ``dtype`` is a numeric scalar, a numeric subarray ``(base, (k,))`` giving
    (m, k) rows, or a structured dtype. (Numeric views gather much faster than void.)
    """
    dtype = np.dtype(dtype)
    count = buffer.size - dtype.itemsize + 1
    if positions.size and (count <= 0 or positions.min() < 0 or positions.max() >= count):
        raise _Unsupported("read outside its buffer")
    count = max(count, 0)
    if dtype.subdtype is not None:
        base, (k,) = dtype.subdtype
        view = np.ndarray((count, k), dtype=base, buffer=buffer, strides=(1, base.itemsize))
    else:
        view = np.ndarray((count,), dtype=dtype, buffer=buffer, strides=(1,))
    return view[positions]


def _u32_at(buffer: np.ndarray, positions: np.ndarray, byteorder: str = "<") -> np.ndarray:
    return _gather(buffer, positions, np.dtype(byteorder + "u4")).astype(np.int64)


def _words_at(buffer: np.ndarray, positions: np.ndarray, size: int) -> np.ndarray:
    """(m, ceil(size / 8)) little-endian uint64 words of the ``size`` bytes at each
    position, bytes past ``size`` in the last word zeroed (so rows compare as bytes)."""
    words = -(-size // 8)
    if size <= 0:
        return np.zeros((positions.size, 0), dtype=np.uint64)
    last = size - 8 * (words - 1)
    out = _gather(buffer, positions, np.dtype(("<u8", (words,))))
    if last < 8:
        out[:, -1] &= np.uint64((1 << (8 * last)) - 1)
    return out


def _align(offsets: np.ndarray, alignment: int) -> np.ndarray:
    return (offsets + (alignment - 1)) & ~(alignment - 1)


class _Names:
    """Interned strings (frame ids) read out of payloads, as int32 codes."""

    def __init__(self) -> None:
        self.codes: dict[str, int] = {}

    def _code(self, raw: bytes) -> int:
        return self.codes.setdefault(raw.decode("utf-8"), len(self.codes))

    def read(self, buffer: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Codes of the strings of ``lengths`` bytes at ``starts`` (one value when all equal)."""
        out = np.empty(starts.size, dtype=np.int32)
        first = int(lengths[0])
        if np.all(lengths == first):
            groups: list[tuple[int, np.ndarray | slice]] = [(first, slice(None))]
        else:
            groups = [(int(n), np.flatnonzero(lengths == n)) for n in np.unique(lengths)]
        for size, where in groups:
            at = starts[where]
            words = _words_at(buffer, at, size)
            if np.all(words == words[0]):
                out[where] = self._code(bytes(buffer[at[0] : at[0] + size]))
                continue
            _, first_index, inverse = np.unique(
                words, axis=0, return_index=True, return_inverse=True
            )
            codes = [self._code(bytes(buffer[at[k] : at[k] + size])) for k in first_index]
            out[where] = np.asarray(codes, dtype=np.int32)[inverse.reshape(-1)]
        return out

    def in_order_of_first_use(self, codes: np.ndarray) -> list[str]:
        names = list(self.codes)
        if len(names) == 1:
            return names
        used, first = np.unique(codes, return_index=True)
        return [names[int(c)] for c in used[np.argsort(first)]]


# --------------------------------------------------------------------------------------
# Decoding payloads straight into the output arrays
# --------------------------------------------------------------------------------------


@dataclass
class _Segment:
    """Payloads of one topic inside one buffer, consecutive in the plan's message order.

    Attributes:
        buffer: 1-D uint8 array (a memory-mapped file or a decompressed chunk / batch).
        starts: (m,) int64 payload start offsets into ``buffer``.
        lengths: (m,) int64 payload lengths.
        log_ns: (m,) int64 log (receive) times in nanoseconds.
        first: index of the segment's first message in the plan's message order.
    """

    buffer: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    log_ns: np.ndarray
    first: int = 0


@dataclass
class _Plan:
    """What a container reader found in the index, and the payloads to decode.

    Attributes:
        n: number of messages of the topic.
        log_ns: (n,) their log times in the order the segments will come, when the index
            gives them up front (the decoder then writes every message straight to its
            final, log-time-ordered place); None when not known ahead (sqlite3).
        segments: the payloads, lazily (chunks are decompressed one at a time).
    """

    n: int
    log_ns: np.ndarray | None
    segments: Iterator[_Segment]


@dataclass
class _Fields:
    """What is kept of each message of a segment."""

    t: np.ndarray  # (m,) float64 seconds from header.stamp
    values: np.ndarray  # (m, 7) float64: x y z qx qy qz qw
    frames: np.ndarray  # (m,) int32 codes of header.frame_id
    children: np.ndarray | None  # (m,) int32 codes of child_frame_id


def _destinations(log_ns: np.ndarray | None) -> np.ndarray | None:
    """Final place of each message (stable order by log time); None when already sorted."""
    if log_ns is None or log_ns.size < 2 or np.all(log_ns[1:] >= log_ns[:-1]):
        return None
    order = np.argsort(log_ns, kind="stable")
    destination = np.empty_like(order)
    destination[order] = np.arange(order.size)
    return destination


class _Decoder:
    """Decodes segments and writes each message's fields to its place in the outputs.

    The outputs are allocated once (n messages) and every entry is written exactly once,
    so no intermediate copy of the whole topic is made (fresh memory is expensive: every
    page is faulted in on first write).
    """

    def __init__(self, plan: _Plan, encoding: str, layout: _MessageLayout, time_source: str):
        self.encoding, self.layout, self.time_source = encoding, layout, time_source
        self.n = plan.n
        self.destination = _destinations(plan.log_ns)
        self.t = np.empty(self.n)
        self.log_ns = np.empty(self.n, dtype=np.int64)
        self.poses = _allocate_populated((self.n, 4, 4))
        self.frames = np.empty(self.n, dtype=np.int32)
        self.children = np.empty(self.n, dtype=np.int32) if layout.child_frame else None
        self.frame_names, self.child_names = _Names(), _Names()
        self.written = 0

    def add(self, segment: _Segment) -> None:
        m = segment.starts.size
        if segment.first + m > self.n:
            raise _Unsupported("more messages than the index announced")
        fields = self._ros1(segment) if self.encoding == "ros1" else self._cdr(segment)
        if self.destination is None:
            where: slice | np.ndarray = slice(segment.first, segment.first + m)
        else:
            where = self.destination[segment.first : segment.first + m]
        if self.time_source == "log":
            self.t[where] = stamp_seconds(*np.divmod(segment.log_ns, _NS_PER_S))
        else:
            self.t[where] = fields.t
        self.log_ns[where] = segment.log_ns
        self.frames[where] = fields.frames
        if self.children is not None:
            self.children[where] = fields.children
        _write_poses(self.poses, where, fields.values)
        self.written += m

    def result(self) -> BulkTopic | None:
        if self.written == 0:
            return None
        if self.written != self.n:
            raise _Unsupported("fewer messages than the index announced")
        if np.any(self.log_ns[1:] < self.log_ns[:-1]):  # order not known ahead (sqlite3)
            order = np.argsort(self.log_ns, kind="stable")
            self.t, self.frames, self.poses = self.t[order], self.frames[order], self.poses[order]
            if self.children is not None:
                self.children = self.children[order]
        return BulkTopic(
            t=self.t,
            poses=self.poses,
            frame_ids=self.frame_names.in_order_of_first_use(self.frames),
            child_frame_ids=(
                self.child_names.in_order_of_first_use(self.children)
                if self.children is not None
                else []
            ),
        )

    # CDR ------------------------------------------------------------------------------

    def _cdr(self, segment: _Segment) -> _Fields:
        """CDR payloads of either endianness (byte 1 of the encapsulation header)."""
        header = _gather(segment.buffer, segment.starts, np.dtype(("u1", (2,))))
        if np.any(header[:, 0] != 0) or np.any(header[:, 1] > 1):
            raise _Unsupported("not plain CDR (XCDR2, compressed or damaged payload)")
        little = header[:, 1] == 1
        if little.all():
            return self._cdr_uniform(segment.buffer, segment.starts, segment.lengths, "<")
        if not little.any():
            return self._cdr_uniform(segment.buffer, segment.starts, segment.lengths, ">")
        m = segment.starts.size
        out = _Fields(np.empty(m), np.empty((m, 7)), np.empty(m, np.int32), None)
        if self.layout.child_frame:
            out.children = np.empty(m, np.int32)
        for mask, byteorder in ((little, "<"), (~little, ">")):
            where = np.flatnonzero(mask)
            part = self._cdr_uniform(
                segment.buffer, segment.starts[where], segment.lengths[where], byteorder
            )
            out.t[where], out.values[where], out.frames[where] = part.t, part.values, part.frames
            if out.children is not None:
                out.children[where] = part.children
        return out

    def _cdr_uniform(
        self, buffer: np.ndarray, starts: np.ndarray, lengths: np.ndarray, byteorder: str
    ) -> _Fields:
        """CDR payloads of one byte order: header, frame_id[, child_frame_id], 7 doubles.

        Offsets inside the CDR body count from the end of the 4-byte encapsulation
        header: stamp (int32 sec, uint32 nanosec) at 0, frame_id length L (with NUL) at
        8, chars at 12, so the doubles start at ``4 + align8(12 + L)`` (with a child
        frame id of length L2 at ``align4(12 + L)``: ``4 + align8(align4(12 + L) + 4 + L2)``).
        """
        layout = self.layout
        head = _gather(buffer, starts + 4, np.dtype((byteorder + "u4", (3,))))
        frame_len = head[:, 2].astype(np.int64)
        if np.any(frame_len < 1):
            raise _Unsupported("CDR string without its NUL")
        nuls = [starts + 16 + frame_len - 1]
        body_end = 12 + frame_len
        if layout.child_frame:
            child_at = starts + 4 + _align(body_end, 4)
            child_len = _u32_at(buffer, child_at, byteorder)
            if np.any(child_len < 1):
                raise _Unsupported("CDR string without its NUL")
            nuls.append(child_at + 4 + child_len - 1)
            body_end = _align(body_end, 4) + 4 + child_len
        doubles_at = 4 + _align(body_end, 8)
        _check_layout(buffer, lengths, doubles_at + layout.tail, nuls)
        children = None
        if layout.child_frame:
            children = self.child_names.read(buffer, child_at + 4, child_len - 1)
        values = _gather(buffer, starts + doubles_at, np.dtype((byteorder + "f8", (7,))))
        return _Fields(
            t=stamp_seconds(head[:, 0].astype(np.uint32).view(np.int32), head[:, 1]),
            values=values.astype(np.float64, copy=False),
            frames=self.frame_names.read(buffer, starts + 16, frame_len - 1),
            children=children,
        )

    # ROS 1 ----------------------------------------------------------------------------

    def _ros1(self, segment: _Segment) -> _Fields:
        """ROS 1 payloads: seq, stamp (uint32 sec, nsec), frame_id (uint32 length, chars,
        no NUL, no padding)[, child_frame_id], then the 7 doubles (at 16 + len(frame_id))."""
        buffer, starts, layout = segment.buffer, segment.starts, self.layout
        head = _gather(buffer, starts + 4, np.dtype(("<u4", (3,))))
        frame_len = head[:, 2].astype(np.int64)
        doubles_at = 16 + frame_len
        if layout.child_frame:
            child_len = _u32_at(buffer, starts + doubles_at)
            child_at = starts + doubles_at + 4
            doubles_at = doubles_at + 4 + child_len
        _check_layout(buffer, segment.lengths, doubles_at + layout.tail, [])
        children = None
        if layout.child_frame:
            children = self.child_names.read(buffer, child_at, child_len)
        return _Fields(
            t=stamp_seconds(head[:, 0], head[:, 1]),
            values=_gather(buffer, starts + doubles_at, np.dtype(("<f8", (7,)))),
            frames=self.frame_names.read(buffer, starts + 16, frame_len),
            children=children,
        )


def _allocate_populated(shape: tuple[int, ...]) -> np.ndarray:
    """An uninitialised float64 array whose pages the kernel maps in one go.

    The output is written once, in full; faulting its pages in one by one on first write
    costs more (and varies much more in a VM) than ``MAP_POPULATE``. Falls back to
    ``np.empty`` where that is not available.
    """
    size = int(np.prod(shape)) * 8
    populate = getattr(mmap, "MAP_POPULATE", 0)
    if size >= 1 << 24 and populate and hasattr(mmap, "MAP_ANONYMOUS"):
        with contextlib.suppress(OSError, ValueError, OverflowError):
            memory = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | populate)
            return np.frombuffer(memory, dtype=np.float64).reshape(shape)
    return np.empty(shape)


def _check_layout(
    buffer: np.ndarray, lengths: np.ndarray, expected: np.ndarray, nul_positions: list
) -> None:
    """Every payload must be exactly as long as its layout says, strings NUL-terminated."""
    if np.any(lengths != expected):
        raise _Unsupported("payload length does not match the message layout")
    for positions in nul_positions:
        if np.any(_gather(buffer, positions, np.dtype("u1")) != 0):
            raise _Unsupported("CDR string not NUL-terminated")


def _write_poses(poses: np.ndarray, where: slice | np.ndarray, values: np.ndarray) -> None:
    """Write (m, 7) x y z qx qy qz qw as 4x4 poses to ``poses[where]``, in blocks.

    Rotation matrices by scipy's ``Rotation.from_quat(q).as_matrix()`` (which normalises),
    like the per-message path. Non-finite values or quaternions off unit norm by more
    than :data:`QUATERNION_NORM_TOLERANCE` hand the topic back to the caller.
    """
    from scipy.spatial.transform import Rotation

    if not np.all(np.isfinite(values)):
        raise _Unsupported("non-finite values: let the caller report them")
    quaternions = values[:, 3:7]
    norms = np.sqrt(np.einsum("ij,ij->i", quaternions, quaternions))
    if not np.all(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE):
        raise _Unsupported("quaternion far from unit norm: let the caller decide")
    m = values.shape[0]
    for begin in range(0, m, _BLOCK):
        end = min(begin + _BLOCK, m)
        # In place when the destination is contiguous, else through a scattered block.
        contiguous = isinstance(where, slice)
        if contiguous:
            out = poses[where.start + begin : where.start + end]
        else:
            out = np.empty((end - begin, 4, 4))
        out[:, :3, :3] = Rotation.from_quat(quaternions[begin:end]).as_matrix()
        out[:, :3, 3] = values[begin:end, :3]
        out[:, 3, :3] = 0.0
        out[:, 3, 3] = 1.0
        if not contiguous:
            poses[where[begin:end]] = out


# --------------------------------------------------------------------------------------
# Chunked containers (ROS 1 bag, MCAP): memory-mapped windows and decompressed chunks
# --------------------------------------------------------------------------------------

#: ``(buffer, record positions, their log times) -> (payload starts, payload lengths)``,
#: checking each record against the index.
_RecordReader = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class _Chunk:
    """The topic's records in one chunk, in file order.

    Attributes:
        offsets: (m,) record offsets: absolute in the file when ``load`` is None, else
            in the decompressed chunk.
        log_ns: (m,) log times from the index.
        span: the chunk's (possibly compressed) bytes in the file, [start, end).
        crc: CRC-32 of the uncompressed records, 0 for none (MCAP; checked like rosbags).
        load: returns the decompressed chunk (CRC checked), or None when uncompressed.
    """

    offsets: np.ndarray
    log_ns: np.ndarray
    span: tuple[int, int]
    crc: int = 0
    load: Callable[[], bytes] | None = None


def _map_file(path: Path) -> mmap.mmap:
    """Read-only memory map of ``path`` (closed by garbage collection with its views)."""
    with path.open("rb") as handle:
        return mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)


def _chunked_plan(mapped: mmap.mmap, chunks: list[_Chunk], records: _RecordReader) -> _Plan:
    """A plan over chunks: runs of uncompressed chunks are read in memory-mapped windows
    of about ``_WINDOW_BYTES``, compressed ones are decompressed one at a time."""
    log_ns = _concatenate([c.log_ns for c in chunks]) if chunks else np.empty(0, np.int64)
    return _Plan(int(log_ns.size), log_ns, _chunk_segments(mapped, chunks, records))


def _concatenate(arrays: list[np.ndarray]) -> np.ndarray:
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _check_crc(data: memoryview | bytes, crc: int) -> None:
    if crc and zlib.crc32(data) != crc:
        raise _Unsupported("chunk CRC mismatch")


def _chunk_segments(
    mapped: mmap.mmap, chunks: list[_Chunk], records: _RecordReader
) -> Iterator[_Segment]:
    """Segments in chunk order. After a window of the mapped file is decoded its pages
    are released from the process (they stay in the page cache), so resident memory
    stays bounded for any file size."""
    file_bytes = np.frombuffer(mapped, dtype=np.uint8)
    view = memoryview(mapped)
    first = 0
    window: list[_Chunk] = []
    for k, chunk in enumerate(chunks):
        if chunk.load is None:
            window.append(chunk)
            following = chunks[k + 1] if k + 1 < len(chunks) else None
            size = chunk.span[1] - window[0].span[0]
            if following is not None and following.load is None and size < _WINDOW_BYTES:
                continue
            for part in window:
                _check_crc(view[part.span[0] : part.span[1]], part.crc)
            positions = _concatenate([c.offsets for c in window])
            times = _concatenate([c.log_ns for c in window])
            starts, lengths = records(file_bytes, positions, times)
            yield _Segment(file_bytes, starts, lengths, times, first)
            _release(mapped, window[0].span[0], chunk.span[1])
            first += starts.size
            window = []
        else:
            buffer = np.frombuffer(chunk.load(), dtype=np.uint8)
            starts, lengths = records(buffer, chunk.offsets, chunk.log_ns)
            yield _Segment(buffer, starts, lengths, chunk.log_ns, first)
            first += starts.size


def _release(mapped: mmap.mmap, start: int, end: int) -> None:
    """Drop the mapped pages of [start, end) from the process (they stay in the page
    cache; reading them again maps them again)."""
    if not (hasattr(mapped, "madvise") and hasattr(mmap, "MADV_DONTNEED")):
        return
    first_page = start - start % mmap.PAGESIZE
    end = min(end, len(mapped))
    if end > first_page:
        with contextlib.suppress(OSError, ValueError):
            mapped.madvise(mmap.MADV_DONTNEED, first_page, end - first_page)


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


def _ros1_plan(path: Path, topic: str, msgtype: str) -> _Plan:
    """The topic's records from a ROS 1 bag's connection, chunk-info and index records."""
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
        fields, data_pos, _, pos = _ros1_record(mapped, pos)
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

    chunks: list[_Chunk] = []
    for chunk_pos, counts in sorted(chunk_infos):
        wanted = sum(counts.get(c, 0) for c in conn_ids)
        if wanted:
            chunks.append(_ros1_chunk(mapped, chunk_pos, len(counts), wanted, conn_ids))

    def records(buffer: np.ndarray, at: np.ndarray, times: np.ndarray) -> tuple:
        return _ros1_message_payloads(buffer, at, times, conn_ids)

    return _chunked_plan(mapped, chunks, records)


def _ros1_chunk(
    mapped: mmap.mmap, chunk_pos: int, connections: int, wanted: int, conn_ids: set[int]
) -> _Chunk:
    """One chunk's index entries for the topic's connections (the index data records
    follow the chunk record, one per connection in the chunk)."""
    fields, data_pos, data_len, pos = _ros1_record(mapped, chunk_pos)
    if fields.get("op") != bytes([_OP_CHUNK]):
        raise _Unsupported("chunk info does not point at a chunk")
    entries = []
    for _ in range(connections):
        index_fields, index_pos, index_len, pos = _ros1_record(mapped, pos)
        if index_fields.get("op") != bytes([_OP_IDXDATA]) or _u32(index_fields["ver"]) != 1:
            raise _Unsupported("missing index data record")
        if _u32(index_fields["conn"]) in conn_ids:
            count = _u32(index_fields["count"])
            if index_len != 12 * count:
                raise _Unsupported("index data size")
            entries.append(np.frombuffer(mapped, _INDEX_ENTRY, count, index_pos))
    index = _concatenate(entries)
    if index.size != wanted:
        raise _Unsupported("index counts disagree")
    offsets = index["offset"].astype(np.int64)
    times = index["sec"].astype(np.int64) * _NS_PER_S + index["nsec"].astype(np.int64)
    order = np.argsort(offsets, kind="stable")  # file order; log-time order comes later
    offsets, times = offsets[order], times[order]
    compression = fields["compression"].decode()
    size = _u32(fields["size"])  # uncompressed
    if np.any(offsets >= size) or (compression == "none" and size != data_len):
        raise _Unsupported("index offset outside its chunk")
    span = (data_pos, data_pos + data_len)
    if compression == "none":
        return _Chunk(data_pos + offsets, times, span)
    if compression not in ("bz2", "lz4"):
        raise _Unsupported(f"chunk compression {compression!r}")

    def load() -> bytes:
        raw = memoryview(mapped)[data_pos : data_pos + data_len]
        if compression == "bz2":
            chunk = bz2.decompress(raw)
        else:
            import lz4.frame

            chunk = lz4.frame.decompress(raw)
        raw.release()
        _release(mapped, *span)
        if len(chunk) != size:
            raise _Unsupported("decompressed chunk size")
        return chunk

    return _Chunk(offsets, times, span, load=load)


def _ros1_message_payloads(
    buffer: np.ndarray, positions: np.ndarray, times: np.ndarray, conn_ids: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(payload starts, lengths) of message-data records at ``positions``.

    Every record must have the same header layout as the first one (same fields in the
    same order: ``op=0x02``, ``conn``, ``time``), a connection of the topic and the time
    the index gives.
    """
    first = int(positions[0])
    (header_len,) = struct.unpack_from("<I", buffer, first)
    fields_at: dict[str, tuple[int, int]] = {}  # name -> (value offset in record, size)
    pos, end = first + 4, first + 4 + header_len
    while pos < end:
        (field_size,) = struct.unpack_from("<I", buffer, pos)
        name = bytes(buffer[pos + 4 : pos + 4 + field_size]).partition(b"=")[0]
        fields_at[name.decode()] = (pos + 4 + len(name) + 1 - first, field_size - len(name) - 1)
        pos += 4 + field_size
    if (
        fields_at.get("op", (0, 0))[1] != 1
        or fields_at.get("conn", (0, 0))[1] != 4
        or fields_at.get("time", (0, 0))[1] != 8
        or buffer[first + fields_at["op"][0]] != _OP_MSGDATA
    ):
        raise _Unsupported("unexpected message record header")
    # Bytes that must equal the first record's: all but the conn and time values.
    size = 4 + header_len
    constant = np.ones(size, dtype=bool)
    for name in ("conn", "time"):
        at, width = fields_at[name]
        constant[at : at + width] = False
    words = _words_at(buffer, positions, size)
    byte_mask = np.zeros(words.shape[1] * 8, dtype=np.uint8)
    byte_mask[:size][constant] = 0xFF
    word_mask = byte_mask.view("<u8")
    if np.any((words ^ words[0]) & word_mask):
        raise _Unsupported("message records differ in header layout")
    del words
    stamp = _gather(buffer, positions + fields_at["time"][0], np.dtype(("<u4", (2,))))
    if np.any(stamp[:, 0].astype(np.int64) * _NS_PER_S + stamp[:, 1] != times):
        raise _Unsupported("record time differs from the index")
    conn = _gather(buffer, positions + fields_at["conn"][0], np.dtype("<u4"))
    if not np.all(np.isin(conn, list(conn_ids))):
        raise _Unsupported("record of another connection")
    lengths = _u32_at(buffer, positions + size)
    return positions + size + 4, lengths


# --------------------------------------------------------------------------------------
# ROS 2 bag directory, sqlite3 storage
# --------------------------------------------------------------------------------------


def _ros2_directory_plan(path: Path, topic: str, msgtype: str) -> _Plan:
    """Every storage file listed in a ROS 2 bag's ``metadata.yaml``, one after another."""
    import yaml

    with (path / "metadata.yaml").open("rb") as handle:
        metadata = yaml.load(handle, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    info = metadata["rosbag2_bagfile_information"]
    if info.get("compression_mode") or info.get("compression_format"):
        raise _Unsupported("ROS 2 file or message compression")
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
        plans = [_sqlite_plan(f, topic, msgtype, known) for f in files]
    elif storage == "mcap" and all(f.suffix == ".mcap" for f in files):
        plans = [_mcap_plan(f, topic, msgtype) for f in files]
    else:
        raise _Unsupported(f"storage {storage!r}")
    if len(plans) == 1:
        return plans[0]
    known = all(p.log_ns is not None for p in plans)
    log_ns = _concatenate([p.log_ns for p in plans]) if known and plans else None
    return _Plan(sum(p.n for p in plans), log_ns, _chained(plans))


def _chained(plans: list[_Plan]) -> Iterator[_Segment]:
    offset = 0
    for plan in plans:
        for segment in plan.segments:
            segment.first += offset
            yield segment
        offset += plan.n


def _sqlite_plan(path: Path, topic: str, msgtype: str, count: int | None = None) -> _Plan:
    """The topic's rows of a ROS 2 sqlite3 database (see :func:`_sqlite_segments`).

    ``count``: the topic's number of messages when known (metadata.yaml); the decoder
    falls back when the rows do not match it.
    """
    if not path.is_file():
        raise _Unsupported("missing database")
    connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        if connection.execute("PRAGMA encoding").fetchone()[0] != "UTF-8":
            raise _Unsupported("database text encoding")
        rows = connection.execute(
            "SELECT id, type, serialization_format FROM topics WHERE name = ?", (topic,)
        ).fetchall()
        if any(_normalize_msgtype(t) != msgtype or f != "cdr" for _, t, f in rows):
            raise _Unsupported("topic type or serialisation format")
        ids = [r[0] for r in rows]
        in_topic = f"topic_id IN ({','.join('?' * len(ids))})"
        if not ids:
            count = 0
        elif not isinstance(count, int) or isinstance(count, bool) or count < 0:
            (count,) = connection.execute(
                f"SELECT count(*) FROM messages WHERE {in_topic}", ids
            ).fetchone()
    except BaseException:
        connection.close()
        raise
    if not count:
        connection.close()
        return _Plan(0, None, iter(()))
    return _Plan(count, None, _sqlite_segments(connection, ids, in_topic))


def _sqlite_segments(
    connection: sqlite3.Connection, ids: list[int], in_topic: str
) -> Iterator[_Segment]:
    """The topic's rows in batches of row ids, each batch as one blob built by SQLite.

    Per batch, one aggregate query returns the log times (as text) and every payload
    concatenated into one blob (``group_concat`` keeps the bytes of a BLOB as they are;
    the database text encoding must be UTF-8), plus the shortest and longest payload:
    when they are equal the payloads are cut at that stride; otherwise the batch's rows
    are fetched one by one. Rows come in id order; the decoder's stable sort by log time
    then gives rosbags' ``ORDER BY timestamp`` order (its index orders ties by row id).
    """
    try:
        low, high = connection.execute("SELECT min(id), max(id) FROM messages").fetchone()
        aggregate = (
            "SELECT count(*), min(length(data)), max(length(data)), "
            "group_concat(timestamp, ','), CAST(group_concat(data, '') AS BLOB) "
            f"FROM messages WHERE id >= ? AND id < ? AND {in_topic}"
        )
        one_by_one = (
            f"SELECT timestamp, data FROM messages WHERE id >= ? AND id < ? AND {in_topic} "
            "ORDER BY id"
        )
        first = 0
        for begin in range(low, high + 1, _SQLITE_BATCH):
            bounds = (begin, begin + _SQLITE_BATCH, *ids)
            count, shortest, longest, times, blob = connection.execute(aggregate, bounds).fetchone()
            if not count:
                continue
            if shortest == longest and len(blob) == count * shortest:
                log_ns = np.fromstring(times, dtype=np.int64, sep=",")
                if log_ns.size != count:
                    raise _Unsupported("timestamps")
                lengths = np.full(count, shortest, dtype=np.int64)
                starts = np.arange(count, dtype=np.int64) * shortest
                buffer = np.frombuffer(blob, dtype=np.uint8)
            else:
                del blob, times
                stamps, payloads = zip(*connection.execute(one_by_one, bounds), strict=True)
                lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
                buffer = np.frombuffer(b"".join(payloads), dtype=np.uint8)
                del payloads
                starts = np.zeros_like(lengths)
                np.cumsum(lengths[:-1], out=starts[1:])
                log_ns = np.array(stamps, dtype=np.int64)
            yield _Segment(buffer, starts, lengths, log_ns, first)
            first += count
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


def _mcap_plan(path: Path, topic: str, msgtype: str) -> _Plan:
    """The topic's records from an MCAP file's summary: chunk and message indexes."""
    from mcap.reader import make_reader

    mapped = _map_file(path)
    if mapped[:8] != _MCAP_MAGIC or mapped[-8:] != _MCAP_MAGIC:
        raise _Unsupported("not an MCAP file")
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    if summary is None or summary.statistics is None:
        raise _Unsupported("MCAP without summary or statistics")
    channels = {cid: channel for cid, channel in summary.channels.items() if channel.topic == topic}
    for channel in channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if (
            channel.message_encoding != "cdr"
            or schema is None
            or _normalize_msgtype(schema.name) != msgtype
        ):
            raise _Unsupported("channel encoding or schema")
    expected = sum(summary.statistics.channel_message_counts.get(c, 0) for c in channels)

    chunks: list[_Chunk] = []
    for chunk_index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        entries = [
            _mcap_message_index(mapped, chunk_index.message_index_offsets[c], c)
            for c in channels
            if c in chunk_index.message_index_offsets
        ]
        index = _concatenate(entries) if entries else None
        if index is not None and index.size:
            chunks.append(_mcap_chunk(mapped, chunk_index, index))
    if sum(c.offsets.size for c in chunks) != expected:
        raise _Unsupported("message indexes do not cover every message")
    channel_ids = set(channels)

    def records(buffer: np.ndarray, at: np.ndarray, times: np.ndarray) -> tuple:
        return _mcap_message_payloads(buffer, at, times, channel_ids)

    return _chunked_plan(mapped, chunks, records)


def _mcap_chunk(mapped: mmap.mmap, chunk_index: Any, index: np.ndarray) -> _Chunk:
    """The topic's records of one Chunk record (opcode 0x06), in file order."""
    offsets = index["offset"].astype(np.int64)
    order = np.argsort(offsets, kind="stable")  # file order; log-time order comes later
    offsets, times = offsets[order], index["log_time"].astype(np.int64)[order]
    pos = chunk_index.chunk_start_offset
    op, _length = struct.unpack_from("<BQ", mapped, pos)
    if op != 0x06:
        raise _Unsupported("chunk index does not point at a chunk")
    pos += 9 + 8 + 8 + 8
    (crc,) = struct.unpack_from("<I", mapped, pos)
    pos += 4
    (name_len,) = struct.unpack_from("<I", mapped, pos)
    compression = bytes(mapped[pos + 4 : pos + 4 + name_len]).decode()
    pos += 4 + name_len
    (records_len,) = struct.unpack_from("<Q", mapped, pos)
    records_at = pos + 8
    if records_len != chunk_index.compressed_size or compression != chunk_index.compression:
        raise _Unsupported("chunk disagrees with its index")
    if np.any(offsets >= chunk_index.uncompressed_size):
        raise _Unsupported("message index offset outside its chunk")
    span = (records_at, records_at + records_len)
    if compression == "":
        return _Chunk(records_at + offsets, times, span, crc)
    if compression not in ("zstd", "lz4"):
        raise _Unsupported(f"chunk compression {compression!r}")
    size = chunk_index.uncompressed_size

    def load() -> bytes:
        raw = memoryview(mapped)[records_at : records_at + records_len]
        if compression == "zstd":
            import zstandard

            chunk = zstandard.decompress(raw, size)
        else:
            import lz4.frame

            chunk = lz4.frame.decompress(raw)
        raw.release()
        _release(mapped, *span)
        if len(chunk) != size:
            raise _Unsupported("decompressed chunk size")
        _check_crc(chunk, crc)
        return chunk

    return _Chunk(offsets, times, span, crc, load)


def _mcap_message_index(mapped: mmap.mmap, pos: int, channel_id: int) -> np.ndarray:
    """(log_time, offset) entries of one MessageIndex record (opcode 0x07)."""
    op, _length, channel, size = struct.unpack_from("<BQHI", mapped, pos)
    if op != 0x07 or channel != channel_id or size % 16:
        raise _Unsupported("bad message index record")
    return np.frombuffer(mapped, _MCAP_INDEX_ENTRY, size // 16, pos + 15)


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

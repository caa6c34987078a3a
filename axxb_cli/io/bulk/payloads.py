"""Payload layouts and their vectorised decoding, shared by every container reader.

A container reader (:mod:`.ros1`, :mod:`.sqlite`, :mod:`.mcap`) finds the topic's
payloads in the file's own index and hands them over as a :class:`Plan` of
:class:`Segment` objects; :class:`Decoder` turns them into a :class:`BulkTopic`:

1. payloads are never copied one at a time: for every payload start a numpy *gather*
   pulls a fixed-size field out of the buffer (a numeric view of the buffer with a byte
   stride of 1, indexed by the start offsets), so each field read is one vectorised
   operation over all the messages of a chunk or memory-mapped window;
2. the layout of each payload (where its doubles start) is computed from its own string
   lengths, so payloads of different layouts (frame_id lengths) are decoded together.

Layouts handled (position, then orientation x y z w, seven float64 values):
``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped`` and
``nav_msgs/Odometry``, each in ROS 1 serialisation (``seq`` first, strings without NUL
and padding) and CDR (4-byte encapsulation header giving the endianness in byte 1,
alignment counted from the end of that header, strings with their NUL).

Anything that does not look exactly like the expected layout, non-finite values and
quaternions that are not unit within :data:`QUATERNION_NORM_TOLERANCE` raise
:class:`Unsupported`, which the package's entry points turn into None.
"""

from __future__ import annotations

import contextlib
import mmap
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

#: Largest deviation |‖q‖ - 1| the bulk path accepts (the per-message path in
#: :mod:`axxb_cli.io.tf` normalises silently up to the same 1e-6 and warns beyond it);
#: beyond it the caller's own path, with its warnings and errors, takes over.
QUATERNION_NORM_TOLERANCE = 1e-6

NS_PER_S = 1_000_000_000


class Unsupported(Exception):
    """Internal signal: this file, topic or layout is not for the bulk path."""


@dataclass(frozen=True)
class MessageLayout:
    """Where the seven pose doubles sit in one message type.

    Attributes:
        child_frame: a second string (``child_frame_id``) follows ``header.frame_id``.
        tail: bytes from the first pose double to the end of the message.
    """

    child_frame: bool
    tail: int


_COVARIANCE = 36 * 8
LAYOUTS: dict[str, MessageLayout] = {
    "geometry_msgs/msg/PoseStamped": MessageLayout(child_frame=False, tail=56),
    "geometry_msgs/msg/PoseWithCovarianceStamped": MessageLayout(
        child_frame=False, tail=56 + _COVARIANCE
    ),
    "geometry_msgs/msg/TransformStamped": MessageLayout(child_frame=True, tail=56),
    "nav_msgs/msg/Odometry": MessageLayout(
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


def stamp_seconds(sec: np.ndarray, nsec: np.ndarray) -> np.ndarray:
    """Seconds as float64 from integer (sec, nsec): ``sec + nsec * 1e-9``.

    The same formula as the per-message path in :mod:`axxb_cli.io.logs`, so both paths
    give bit-identical times.
    """
    return np.asarray(sec, dtype=np.float64) + np.asarray(nsec, dtype=np.float64) * 1e-9


def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (rosbags' normalised spelling)."""
    pieces = name.strip("/").split("/")
    if len(pieces) == 2:
        pieces.insert(1, "msg")
    return "/".join(pieces)


def gather(buffer: np.ndarray, positions: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``dtype`` values read at byte offsets ``positions`` of ``buffer``, as one copy.

    A view of ``buffer`` with byte stride 1 has one (overlapping, unaligned) value at
    every byte offset; fancy indexing it with ``positions`` copies them in one
    operation. ``dtype`` is a numeric scalar, a numeric subarray ``(base, (k,))`` giving
    (m, k) rows, or a structured dtype. (Numeric views gather much faster than void.)
    """
    dtype = np.dtype(dtype)
    count = buffer.size - dtype.itemsize + 1
    if positions.size and (count <= 0 or positions.min() < 0 or positions.max() >= count):
        raise Unsupported("read outside its buffer")
    count = max(count, 0)
    if dtype.subdtype is not None:
        base, (k,) = dtype.subdtype
        view = np.ndarray((count, k), dtype=base, buffer=buffer, strides=(1, base.itemsize))
    else:
        view = np.ndarray((count,), dtype=dtype, buffer=buffer, strides=(1,))
    return view[positions]


def u32_at(buffer: np.ndarray, positions: np.ndarray, byteorder: str = "<") -> np.ndarray:
    return gather(buffer, positions, np.dtype(byteorder + "u4")).astype(np.int64)


def words_at(buffer: np.ndarray, positions: np.ndarray, size: int) -> np.ndarray:
    """(m, ceil(size / 8)) little-endian uint64 words of the ``size`` bytes at each
    position, bytes past ``size`` in the last word zeroed (so rows compare as bytes)."""
    words = -(-size // 8)
    if size <= 0:
        return np.zeros((positions.size, 0), dtype=np.uint64)
    last = size - 8 * (words - 1)
    out = gather(buffer, positions, np.dtype(("<u8", (words,))))
    if last < 8:
        out[:, -1] &= np.uint64((1 << (8 * last)) - 1)
    return out


def same_bytes(
    buffer: np.ndarray, positions: np.ndarray, constant: np.ndarray, reference: int
) -> np.ndarray:
    """Which records at ``positions`` equal the one at ``reference`` on the bytes where
    ``constant`` (a bool mask over the record's bytes) holds: (m,) bool.

    Only the 8-byte words that hold constant bytes are read, one column at a time (no
    (m, words) temporaries); records ending less than 8 bytes before the buffer's end are
    read from a zero-padded copy of the buffer's tail.
    """
    size = constant.shape[0]
    span = -(-size // 8) * 8
    mask = np.zeros(span, dtype=np.uint8)
    mask[:size][constant] = 0xFF
    word_mask = mask.view("<u8")
    columns = np.flatnonzero(word_mask)
    word_mask = word_mask[columns]
    offsets = 8 * columns
    if positions.size and (positions.min() < 0 or reference < 0):
        raise Unsupported("read outside its buffer")
    if positions.size and int(max(positions.max(), reference)) + span > buffer.size:
        tail_start = int(min(positions.min(), reference))
        tail = np.zeros(buffer.size - tail_start + span, dtype=np.uint8)
        tail[: buffer.size - tail_start] = buffer[tail_start:]
        buffer, positions, reference = tail, positions - tail_start, reference - tail_start
    if buffer.size < 8:
        raise Unsupported("read outside its buffer")
    view = np.ndarray((buffer.size - 7,), dtype="<u8", buffer=buffer, strides=(1,))
    expected = view[reference + offsets] & word_mask
    ok = np.ones(positions.size, dtype=bool)
    for k in range(columns.size):
        ok &= (view[positions + offsets[k]] & word_mask[k]) == expected[k]
    return ok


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
            words = words_at(buffer, at, size)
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


@dataclass
class Segment:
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
class Plan:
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
    segments: Iterator[Segment]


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


class Decoder:
    """Decodes segments and writes each message's fields to its place in the outputs.

    The outputs are allocated once (n messages) and every entry is written exactly once,
    so no intermediate copy of the whole topic is made (fresh memory is expensive: every
    page is faulted in on first write). ``block``: poses converted from quaternions at a
    time (bounds temporaries).
    """

    def __init__(
        self,
        plan: Plan,
        encoding: str,
        layout: MessageLayout,
        time_source: str,
        block: int,
    ):
        self.encoding, self.layout, self.time_source = encoding, layout, time_source
        self.block = block
        self.n = plan.n
        self.destination = _destinations(plan.log_ns)
        self.t = np.empty(self.n)
        self.log_ns = np.empty(self.n, dtype=np.int64)
        self.poses = _allocate_populated((self.n, 4, 4))
        self.frames = np.empty(self.n, dtype=np.int32)
        self.children = np.empty(self.n, dtype=np.int32) if layout.child_frame else None
        self.frame_names, self.child_names = _Names(), _Names()
        self.written = 0

    def add(self, segment: Segment) -> None:
        m = segment.starts.size
        if segment.first + m > self.n:
            raise Unsupported("more messages than the index announced")
        fields = self._ros1(segment) if self.encoding == "ros1" else self._cdr(segment)
        if self.destination is None:
            where: slice | np.ndarray = slice(segment.first, segment.first + m)
        else:
            where = self.destination[segment.first : segment.first + m]
        if self.time_source == "log":
            self.t[where] = stamp_seconds(*np.divmod(segment.log_ns, NS_PER_S))
        else:
            self.t[where] = fields.t
        self.log_ns[where] = segment.log_ns
        self.frames[where] = fields.frames
        if self.children is not None and fields.children is not None:
            self.children[where] = fields.children
        _write_poses(self.poses, where, fields.values, self.block)
        self.written += m

    def result(self) -> BulkTopic | None:
        if self.written == 0:
            return None
        if self.written != self.n:
            raise Unsupported("fewer messages than the index announced")
        if np.any(self.log_ns[1:] < self.log_ns[:-1]):  # order not known ahead (sqlite3)
            order = np.argsort(self.log_ns, kind="stable")
            self.t, self.frames, self.poses = (
                self.t[order],
                self.frames[order],
                self.poses[order],
            )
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

    def _cdr(self, segment: Segment) -> _Fields:
        """CDR payloads of either endianness (byte 1 of the encapsulation header)."""
        header = gather(segment.buffer, segment.starts, np.dtype(("u1", (2,))))
        if np.any(header[:, 0] != 0) or np.any(header[:, 1] > 1):
            raise Unsupported("not plain CDR (XCDR2, compressed or damaged payload)")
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
            out.t[where], out.values[where], out.frames[where] = (
                part.t,
                part.values,
                part.frames,
            )
            if out.children is not None:
                out.children[where] = part.children
        return out

    def _cdr_uniform(
        self,
        buffer: np.ndarray,
        starts: np.ndarray,
        lengths: np.ndarray,
        byteorder: str,
    ) -> _Fields:
        """CDR payloads of one byte order: header, frame_id[, child_frame_id], 7 doubles.

        Offsets inside the CDR body count from the end of the 4-byte encapsulation
        header: stamp (int32 sec, uint32 nanosec) at 0, frame_id length L (with NUL) at
        8, chars at 12, so the doubles start at ``4 + align8(12 + L)`` (with a child
        frame id of length L2 at ``align4(12 + L)``: ``4 + align8(align4(12 + L) + 4 + L2)``).
        """
        layout = self.layout
        head = gather(buffer, starts + 4, np.dtype((byteorder + "u4", (3,))))
        frame_len = head[:, 2].astype(np.int64)
        if np.any(frame_len < 1):
            raise Unsupported("CDR string without its NUL")
        nuls = [starts + 16 + frame_len - 1]
        body_end = 12 + frame_len
        if layout.child_frame:
            child_at = starts + 4 + _align(body_end, 4)
            child_len = u32_at(buffer, child_at, byteorder)
            if np.any(child_len < 1):
                raise Unsupported("CDR string without its NUL")
            nuls.append(child_at + 4 + child_len - 1)
            body_end = _align(body_end, 4) + 4 + child_len
        doubles_at = 4 + _align(body_end, 8)
        _check_layout(buffer, lengths, doubles_at + layout.tail, nuls)
        children = None
        if layout.child_frame:
            children = self.child_names.read(buffer, child_at + 4, child_len - 1)
        values = gather(buffer, starts + doubles_at, np.dtype((byteorder + "f8", (7,))))
        return _Fields(
            t=stamp_seconds(head[:, 0].astype(np.uint32).view(np.int32), head[:, 1]),
            values=values.astype(np.float64, copy=False),
            frames=self.frame_names.read(buffer, starts + 16, frame_len - 1),
            children=children,
        )

    # ROS 1 ----------------------------------------------------------------------------

    def _ros1(self, segment: Segment) -> _Fields:
        """ROS 1 payloads: seq, stamp (uint32 sec, nsec), frame_id (uint32 length, chars,
        no NUL, no padding)[, child_frame_id], then the 7 doubles (at 16 + len(frame_id))."""
        buffer, starts, layout = segment.buffer, segment.starts, self.layout
        head = gather(buffer, starts + 4, np.dtype(("<u4", (3,))))
        frame_len = head[:, 2].astype(np.int64)
        doubles_at = 16 + frame_len
        if layout.child_frame:
            child_len = u32_at(buffer, starts + doubles_at)
            child_at = starts + doubles_at + 4
            doubles_at = doubles_at + 4 + child_len
        _check_layout(buffer, segment.lengths, doubles_at + layout.tail, [])
        children = None
        if layout.child_frame:
            children = self.child_names.read(buffer, child_at, child_len)
        return _Fields(
            t=stamp_seconds(head[:, 0], head[:, 1]),
            values=gather(buffer, starts + doubles_at, np.dtype(("<f8", (7,)))),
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
        raise Unsupported("payload length does not match the message layout")
    for positions in nul_positions:
        if np.any(gather(buffer, positions, np.dtype("u1")) != 0):
            raise Unsupported("CDR string not NUL-terminated")


def _write_poses(
    poses: np.ndarray, where: slice | np.ndarray, values: np.ndarray, block: int
) -> None:
    """Write (m, 7) x y z qx qy qz qw as 4x4 poses to ``poses[where]``, ``block`` at a time.

    Rotation matrices by scipy's ``Rotation.from_quat(q).as_matrix()`` (which normalises),
    like the per-message path. Non-finite values or quaternions off unit norm by more
    than :data:`QUATERNION_NORM_TOLERANCE` hand the topic back to the caller.
    """
    from scipy.spatial.transform import Rotation

    if not np.all(np.isfinite(values)):
        raise Unsupported("non-finite values: let the caller report them")
    quaternions = values[:, 3:7]
    norms = np.sqrt(np.einsum("ij,ij->i", quaternions, quaternions))
    if not np.all(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE):
        raise Unsupported("quaternion far from unit norm: let the caller decide")
    m = values.shape[0]
    for begin in range(0, m, block):
        end = min(begin + block, m)
        # In place when the destination is contiguous, else through a scattered block.
        if isinstance(where, slice):
            out = poses[where.start + begin : where.start + end]
        else:
            out = np.empty((end - begin, 4, 4))
        out[:, :3, :3] = Rotation.from_quat(quaternions[begin:end]).as_matrix()
        out[:, :3, 3] = values[begin:end, :3]
        out[:, 3, :3] = 0.0
        out[:, 3, 3] = 1.0
        if not isinstance(where, slice):
            poses[where[begin:end]] = out


def concatenate(arrays: list[np.ndarray]) -> np.ndarray:
    """The arrays joined end to end (a single array is returned as it is, uncopied)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)

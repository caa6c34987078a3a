"""Bulk decoding of ``tf2_msgs/TFMessage`` (and ROS 1 ``tf/tfMessage``) payloads.

A TFMessage holds a variable number of ``geometry_msgs/TransformStamped``, each with two
strings, so payloads of one topic have many layouts. They are decoded by *templates*:

1. the first payload not yet decoded is parsed in Python (one message, a tight loop over
   its raw bytes with :mod:`struct`), which gives its layout: the transform count, every
   frame string, and the byte offsets of each transform's stamp and seven doubles;
2. every payload of the same length whose *constant* bytes (the count, the strings'
   lengths and characters, the encapsulation header) equal the template's is decoded by
   the same layout: one numpy gather per field over all of them;
3. repeat with the next undecoded payload. A recorder publishing a fixed tree gives one
   or a few templates per topic; after :data:`MAX_TEMPLATES` templates in one segment
   the rest of it is parsed message by message (still from raw bytes).

Padding bytes (CDR alignment) are not compared, sequence numbers and stamps vary freely.
Every sample keeps its message's place in the log's message order (log time, ties in
file order, as rosbags iterates) and its index inside the message, so the caller can
feed them to :class:`axxb_cli.io.tf.TfBuffer` in exactly the order the per-message path
would, and get the same edges bit for bit. Quaternions and non-finite values are not
judged here: the TfBuffer's own rules (normalise, warn, or name the bad message) apply.

Layouts: ROS 1 (``uint32`` count; per transform ``seq``, ``sec``, ``nsec``, frame_id
(``uint32`` length, chars), child_frame_id, 7 doubles; no padding) and CDR (4-byte
encapsulation header, either byte order; alignment counted from the end of the header;
strings with their NUL). Anything that does not parse exactly raises
:class:`.payloads.Unsupported`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from axxb_cli.io.bulk.payloads import (
    NS_PER_S,
    Plan,
    Segment,
    Unsupported,
    gather,
    same_bytes,
    stamp_seconds,
)

#: Templates tried per segment before the rest of it is parsed message by message.
MAX_TEMPLATES = 64


@dataclass
class _Slot:
    """One transform of a template: its frames and where its values sit."""

    parent: str
    child: str
    stamp_at: int  # offset of (sec, nsec) from the payload start
    doubles_at: int  # offset of the 7 doubles


@dataclass
class _Template:
    length: int
    byteorder: str
    slots: list[_Slot]
    constant: np.ndarray  # (length,) bool: bytes that must equal the template's


def _parse_ros1(data: bytes | memoryview, length: int) -> _Template:
    """Layout of one ROS 1 TFMessage payload of ``length`` bytes."""
    constant = np.zeros(length, dtype=bool)
    if length < 4:
        raise Unsupported("TFMessage payload too short")
    (count,) = struct.unpack_from("<I", data, 0)
    constant[0:4] = True
    pos = 4
    slots = []
    for _ in range(count):
        if pos + 16 > length:
            raise Unsupported("TFMessage payload truncated")
        (frame_len,) = struct.unpack_from("<I", data, pos + 12)
        stamp_at = pos + 4
        constant[pos + 12 : pos + 16 + frame_len] = True
        frame = bytes(data[pos + 16 : pos + 16 + frame_len])
        pos += 16 + frame_len
        if pos + 4 > length:
            raise Unsupported("TFMessage payload truncated")
        (child_len,) = struct.unpack_from("<I", data, pos)
        constant[pos : pos + 4 + child_len] = True
        child = bytes(data[pos + 4 : pos + 4 + child_len])
        pos += 4 + child_len
        if pos + 56 > length:
            raise Unsupported("TFMessage payload truncated")
        slots.append(_Slot(frame.decode(), child.decode(), stamp_at, pos))
        pos += 56
    if pos != length:
        raise Unsupported("TFMessage payload length does not match its layout")
    return _Template(length, "<", slots, constant)


def _parse_cdr(data: bytes | memoryview, length: int) -> _Template:
    """Layout of one CDR TFMessage payload (either byte order) of ``length`` bytes."""
    constant = np.zeros(length, dtype=bool)
    if length < 8 or data[0] != 0 or data[1] > 1:
        raise Unsupported("not plain CDR (XCDR2, compressed or damaged payload)")
    byteorder = "<" if data[1] == 1 else ">"
    u32 = struct.Struct(byteorder + "I")
    constant[0:8] = True  # encapsulation header and the count

    def align(pos: int, k: int) -> int:
        body = pos - 4
        return 4 + ((body + k - 1) & ~(k - 1))

    (count,) = u32.unpack_from(data, 4)
    pos = 8
    slots = []

    def string(pos: int) -> tuple[str, int]:
        pos = align(pos, 4)
        if pos + 4 > length:
            raise Unsupported("TFMessage payload truncated")
        (n,) = u32.unpack_from(data, pos)
        end = pos + 4 + n
        if n < 1 or end > length or data[end - 1] != 0:
            raise Unsupported("CDR string without its NUL")
        constant[pos:end] = True
        return bytes(data[pos + 4 : end - 1]).decode(), end

    for _ in range(count):
        stamp_at = align(pos, 4)
        frame, pos = string(stamp_at + 8)
        child, pos = string(pos)
        doubles_at = align(pos, 8)
        pos = doubles_at + 56
        if pos > length:
            raise Unsupported("TFMessage payload truncated")
        slots.append(_Slot(frame, child, stamp_at, doubles_at))
    if pos != length:
        raise Unsupported("TFMessage payload length does not match its layout")
    return _Template(length, byteorder, slots, constant)


@dataclass
class TfEdgeSamples:
    """The samples of one (raw parent, raw child) edge on one topic.

    ``order``: (m, 3) int64 rows (log time ns, message index in file order, index inside
    the message): sorting by them gives the per-message path's order.
    ``t``: (m,) stamps in seconds (header or log time); ``values``: (m, 7) float64
    ``x y z qx qy qz qw``.
    """

    order: list[np.ndarray] = field(default_factory=list)
    t: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    @property
    def count(self) -> int:
        return sum(o.shape[0] for o in self.order)


class TfDecoder:
    """Decodes the TFMessage segments of one topic into per-edge samples.

    ``values=False`` keeps only the stamps (what ``inspect`` needs).
    """

    def __init__(self, encoding: str, time_source: str, values: bool = True) -> None:
        if time_source not in ("header", "log"):
            raise Unsupported("time source")
        self.encoding, self.time_source, self.keep_values = encoding, time_source, values
        self.edges: dict[tuple[str, str], TfEdgeSamples] = {}
        self.messages = 0

    def add(self, segment: Segment) -> None:
        buffer, starts, lengths = segment.buffer, segment.starts, segment.lengths
        m = starts.size
        if m == 0:
            return
        parse = _parse_ros1 if self.encoding == "ros1" else _parse_cdr
        index = segment.first + np.arange(m, dtype=np.int64)
        done = np.zeros(m, dtype=bool)
        templates = 0
        while not done.all():
            k = int(np.argmin(done))
            start, length = int(starts[k]), int(lengths[k])
            if start < 0 or start + length > buffer.size:
                raise Unsupported("payload outside its buffer")
            template = parse(buffer[start : start + length].tobytes(), length)
            templates += 1
            if templates > MAX_TEMPLATES:
                where = np.array([k])
            else:
                where = np.flatnonzero(~done & (lengths == length))
                where = where[self._matches(buffer, starts[where], template, start)]
            done[where] = True
            self._emit(segment, template, where, index)
        self.messages += m

    @staticmethod
    def _matches(buffer: np.ndarray, at: np.ndarray, template: _Template, first: int) -> np.ndarray:
        """Which payloads at ``at`` have the template's constant bytes."""
        return same_bytes(buffer, at, template.constant, first)

    def _emit(
        self, segment: Segment, template: _Template, where: np.ndarray, index: np.ndarray
    ) -> None:
        buffer, at = segment.buffer, segment.starts[where]
        log_ns = segment.log_ns[where]
        order_base = np.stack([log_ns, index[where]], axis=1)
        bo = template.byteorder
        stamp_dtype = np.dtype((bo + "u4", (2,)))
        for slot_index, slot in enumerate(template.slots):
            if self.time_source == "header":
                stamp = gather(buffer, at + slot.stamp_at, stamp_dtype)
                sec = stamp[:, 0]
                if self.encoding != "ros1":
                    sec = sec.astype(np.uint32).view(np.int32)
                t = stamp_seconds(sec, stamp[:, 1])
            else:
                t = stamp_seconds(*np.divmod(log_ns, NS_PER_S))
            if self.keep_values:
                values = gather(buffer, at + slot.doubles_at, np.dtype((bo + "f8", (7,))))
                values = values.astype(np.float64, copy=False)
            else:
                values = np.empty((at.size, 0))
            order = np.empty((at.size, 3), dtype=np.int64)
            order[:, :2] = order_base
            order[:, 2] = slot_index
            samples = self.edges.setdefault((slot.parent, slot.child), TfEdgeSamples())
            samples.order.append(order)
            samples.t.append(t)
            samples.values.append(values)


def decode_tf_plan(plan: Plan, encoding: str, time_source: str, values: bool = True) -> TfDecoder:
    """Every TFMessage of a plan, decoded (may raise :class:`Unsupported`)."""
    decoder = TfDecoder(encoding, time_source, values)
    for segment in plan.segments:
        decoder.add(segment)
    if decoder.messages != plan.n:
        raise Unsupported("message count differs from the index")
    return decoder

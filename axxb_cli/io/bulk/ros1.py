"""ROS 1 bag (format 2.0) reader for the bulk decoder.

The topic's message positions come from the bag's own index: the connection and
chunk-info records at ``index_pos``, then the index data records after each chunk.
Uncompressed chunks are read from the memory-mapped file, ``bz2`` and ``lz4`` chunks are
decompressed one at a time (:mod:`.chunked`). Every message-data record must have the
same header layout as the first, a connection of the topic and the time the index gives;
payloads are in ROS 1 serialisation. Anything else (encrypted or unindexed bags, other
compressions, records that disagree with the index) raises :class:`.payloads.Unsupported`.
"""

from __future__ import annotations

import bz2
import mmap
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

from axxb_cli.io.bulk.chunked import Chunk, chunked_plan, decompress_span, map_file
from axxb_cli.io.bulk.payloads import (
    NS_PER_S,
    Plan,
    Unsupported,
    concatenate,
    gather,
    normalize_msgtype,
    same_bytes,
    u32_at,
)


def _normalize_topic(name: str) -> str:
    """Collapse repeated slashes the way rosbags' ROS 1 reader reports topic names."""
    if not name:
        return name
    return ("/" if name[0] == "/" else "") + "/".join(x for x in name.split("/") if x)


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
        raise Unsupported("truncated record header")
    fields: dict[str, bytes] = {}
    while pos < end:
        (field_size,) = struct.unpack_from("<I", data, pos)
        pos += 4
        name, sep, value = bytes(data[pos : pos + field_size]).partition(b"=")
        if not sep or pos + field_size > end:
            raise Unsupported("bad header field")
        fields[name.decode()] = value
        pos += field_size
    return fields, end


def _ros1_record(data: mmap.mmap, pos: int) -> tuple[dict[str, bytes], int, int, int]:
    """(header fields, data position, data length, next record position)."""
    fields, pos = _ros1_header(data, pos)
    (data_len,) = struct.unpack_from("<I", data, pos)
    return fields, pos + 4, data_len, pos + 4 + data_len


def _u32(value: bytes) -> int:
    """A little-endian uint32 header field value."""
    return struct.unpack("<I", value)[0]


def _open_indexed_bag(path: Path) -> tuple[mmap.mmap, int, int, int]:
    """(memory map, index position, connection count, chunk count) of an indexed,
    unencrypted ROS 1 bag 2.0 from its bag header record."""
    mapped = map_file(path)
    if mapped[: len(_ROS1_MAGIC)] != _ROS1_MAGIC:
        raise Unsupported("not a ROS 1 bag 2.0")
    header, _, _, _ = _ros1_record(mapped, len(_ROS1_MAGIC))
    if header.get("op") != bytes([_OP_BAGHEADER]) or header.get("encryptor"):
        raise Unsupported("no plain bag header")
    index_pos = struct.unpack("<Q", header["index_pos"])[0]
    conn_count, chunk_count = _u32(header["conn_count"]), _u32(header["chunk_count"])
    if index_pos == 0:
        raise Unsupported("bag is not indexed")
    return mapped, index_pos, conn_count, chunk_count


def _walk_index(
    mapped: mmap.mmap,
    index_pos: int,
    records: int,
    connection: Callable[[dict[str, bytes], dict[str, bytes]], None],
    chunk_info: Callable[[int, np.ndarray], None],
) -> None:
    """Hand the ``records`` connection and chunk-info records of the bag index at
    ``index_pos``, in file order, to ``connection(header fields, connection details)``
    and ``chunk_info(chunk position, (conn, count) uint32 pairs, flat)``."""
    pos = index_pos
    for _ in range(records):
        fields, data_pos, _, pos = _ros1_record(mapped, pos)
        op = fields.get("op")
        if op == bytes([_OP_CONNECTION]):
            details, _ = _ros1_header(mapped, data_pos - 4)
            connection(fields, details)
        elif op == bytes([_OP_CHUNK_INFO]):
            if _u32(fields["ver"]) != 1:
                raise Unsupported("chunk info version")
            pairs = np.frombuffer(mapped, "<u4", 2 * _u32(fields["count"]), data_pos)
            chunk_info(struct.unpack("<Q", fields["chunk_pos"])[0], pairs)
        else:
            raise Unsupported("unexpected record in the bag index")


def ros1_plan(path: Path, topic: str, msgtype: str, window_bytes: int) -> Plan:
    """The topic's records from a ROS 1 bag's connection, chunk-info and index records
    (uncompressed chunks read in memory-mapped windows of about ``window_bytes``)."""
    mapped, index_pos, conn_count, chunk_count = _open_indexed_bag(path)

    conn_ids: set[int] = set()
    chunk_infos: list[tuple[int, dict[int, int]]] = []

    def connection(fields: dict[str, bytes], details: dict[str, bytes]) -> None:
        if _normalize_topic(fields["topic"].decode()) != topic:
            return
        if normalize_msgtype(details["type"].decode()) != msgtype:
            raise Unsupported("topic has another message type")
        conn_ids.add(_u32(fields["conn"]))

    def chunk_info(chunk_pos: int, counts: np.ndarray) -> None:
        chunk_infos.append(
            (chunk_pos, dict(zip(counts[0::2].tolist(), counts[1::2].tolist(), strict=True)))
        )

    _walk_index(mapped, index_pos, conn_count + chunk_count, connection, chunk_info)

    chunks: list[Chunk] = []
    for chunk_pos, per_conn in sorted(chunk_infos):
        wanted = sum(per_conn.get(c, 0) for c in conn_ids)
        if wanted:
            chunks.append(_ros1_chunk(mapped, chunk_pos, len(per_conn), wanted, conn_ids))

    def records(buffer: np.ndarray, at: np.ndarray, times: np.ndarray) -> tuple:
        return _ros1_message_payloads(buffer, at, times, conn_ids)

    return chunked_plan(mapped, chunks, records, window_bytes)


def _ros1_chunk(
    mapped: mmap.mmap, chunk_pos: int, connections: int, wanted: int, conn_ids: set[int]
) -> Chunk:
    """One chunk's index entries for the topic's connections (the index data records
    follow the chunk record, one per connection in the chunk)."""
    fields, data_pos, data_len, pos = _ros1_record(mapped, chunk_pos)
    if fields.get("op") != bytes([_OP_CHUNK]):
        raise Unsupported("chunk info does not point at a chunk")
    entries = []
    for _ in range(connections):
        index_fields, index_pos, index_len, pos = _ros1_record(mapped, pos)
        if index_fields.get("op") != bytes([_OP_IDXDATA]) or _u32(index_fields["ver"]) != 1:
            raise Unsupported("missing index data record")
        if _u32(index_fields["conn"]) in conn_ids:
            count = _u32(index_fields["count"])
            if index_len != 12 * count:
                raise Unsupported("index data size")
            entries.append(np.frombuffer(mapped, _INDEX_ENTRY, count, index_pos))
    index = concatenate(entries)
    if index.size != wanted:
        raise Unsupported("index counts disagree")
    offsets = index["offset"].astype(np.int64)
    times = index["sec"].astype(np.int64) * NS_PER_S + index["nsec"].astype(np.int64)
    order = np.argsort(offsets, kind="stable")  # file order; log-time order comes later
    offsets, times = offsets[order], times[order]
    compression = fields["compression"].decode()
    size = _u32(fields["size"])  # uncompressed
    if np.any(offsets >= size) or (compression == "none" and size != data_len):
        raise Unsupported("index offset outside its chunk")
    span = (data_pos, data_pos + data_len)
    if compression == "none":
        return Chunk(data_pos + offsets, times, span)
    if compression not in ("bz2", "lz4"):
        raise Unsupported(f"chunk compression {compression!r}")

    def load() -> bytes:
        if compression == "bz2":
            return decompress_span(mapped, span, size, bz2.decompress)
        import lz4.frame

        return decompress_span(mapped, span, size, lz4.frame.decompress)

    return Chunk(offsets, times, span, load=load)


def _ros1_message_payloads(
    buffer: np.ndarray, positions: np.ndarray, times: np.ndarray, conn_ids: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(payload starts, lengths) of message-data records at ``positions``.

    Every record must have the same header layout as the first one (same fields in the
    same order: ``op=0x02``, ``conn``, ``time``), a connection of the topic and the time
    the index gives.
    """
    first = int(positions[0])
    (header_len,) = struct.unpack_from("<I", buffer, first)  # type: ignore[arg-type]
    fields_at: dict[str, tuple[int, int]] = {}  # name -> (value offset in record, size)
    pos, end = first + 4, first + 4 + header_len
    while pos < end:
        (field_size,) = struct.unpack_from("<I", buffer, pos)  # type: ignore[arg-type]
        raw_name = bytes(buffer[pos + 4 : pos + 4 + field_size]).partition(b"=")[0]
        fields_at[raw_name.decode()] = (
            pos + 4 + len(raw_name) + 1 - first,
            field_size - len(raw_name) - 1,
        )
        pos += 4 + field_size
    if (
        fields_at.get("op", (0, 0))[1] != 1
        or fields_at.get("conn", (0, 0))[1] != 4
        or fields_at.get("time", (0, 0))[1] != 8
        or buffer[first + fields_at["op"][0]] != _OP_MSGDATA
    ):
        raise Unsupported("unexpected message record header")
    # Bytes that must equal the first record's: all but the conn and time values.
    size = 4 + header_len
    constant = np.ones(size, dtype=bool)
    for name in ("conn", "time"):
        at, width = fields_at[name]
        constant[at : at + width] = False
    if not same_bytes(buffer, positions, constant, first).all():
        raise Unsupported("message records differ in header layout")
    stamp = gather(buffer, positions + fields_at["time"][0], np.dtype(("<u4", (2,))))
    if np.any(stamp[:, 0].astype(np.int64) * NS_PER_S + stamp[:, 1] != times):
        raise Unsupported("record time differs from the index")
    conn = gather(buffer, positions + fields_at["conn"][0], np.dtype("<u4"))
    if not np.all(np.isin(conn, list(conn_ids))):
        raise Unsupported("record of another connection")
    lengths = u32_at(buffer, positions + size)
    return positions + size + 4, lengths


def ros1_topics(path: Path, with_times: bool = False) -> list[tuple[str, str, int, int, int]]:
    """``(topic, msgtype, count, first log ns, last log ns)`` per connection of a ROS 1 bag,
    from its connection and chunk-info records (and, ``with_times``, the index data
    records after each chunk for the exact first / last log time; else -1, -1).

    Connections come in the order of their ids; a topic may repeat (several connections).
    """
    mapped, index_pos, conn_count, chunk_count = _open_indexed_bag(path)
    connections: dict[int, tuple[str, str]] = {}
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    chunk_positions: list[tuple[int, int]] = []

    def connection(fields: dict[str, bytes], details: dict[str, bytes]) -> None:
        connections[_u32(fields["conn"])] = (
            _normalize_topic(fields["topic"].decode()),
            normalize_msgtype(details["type"].decode()),
        )

    def chunk_info(chunk_pos: int, pairs: np.ndarray) -> None:
        for conn, count in zip(pairs[0::2].tolist(), pairs[1::2].tolist(), strict=True):
            counts[conn] = counts.get(conn, 0) + count
        chunk_positions.append((chunk_pos, pairs.shape[0] // 2))

    _walk_index(mapped, index_pos, conn_count + chunk_count, connection, chunk_info)
    if with_times:
        for chunk_pos, n in chunk_positions:
            fields, _, _, pos = _ros1_record(mapped, chunk_pos)
            if fields.get("op") != bytes([_OP_CHUNK]):
                raise Unsupported("chunk info does not point at a chunk")
            for _ in range(n):
                index_fields, index_pos, index_len, pos = _ros1_record(mapped, pos)
                if index_fields.get("op") != bytes([_OP_IDXDATA]):
                    raise Unsupported("missing index data record")
                count = _u32(index_fields["count"])
                if count == 0 or index_len != 12 * count:
                    continue
                entries = np.frombuffer(mapped, _INDEX_ENTRY, count, index_pos)
                ns = entries["sec"].astype(np.int64) * NS_PER_S + entries["nsec"]
                conn = _u32(index_fields["conn"])
                lo, hi = int(ns.min()), int(ns.max())
                first[conn] = min(first.get(conn, lo), lo)
                last[conn] = max(last.get(conn, hi), hi)
    return [
        (topic, msgtype, counts.get(c, 0), first.get(c, -1), last.get(c, -1))
        for c, (topic, msgtype) in sorted(connections.items())
    ]

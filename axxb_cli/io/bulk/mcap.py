"""MCAP reader for the bulk decoder: ROS 2 bags with MCAP storage and standalone ``.mcap``.

The topic's message positions come from the file's summary (read with the ``mcap``
library): the chunk indexes and, per chunk, the message indexes of the topic's channels,
which together must cover every message the statistics count. Uncompressed chunks are
read from the memory-mapped file, ``zstd`` and ``lz4`` chunks are decompressed one at a
time (:mod:`.chunked`), CRCs checked. Channels must carry CDR with the expected schema;
anything else (no summary or statistics, other compressions, records that disagree with
their index) raises :class:`.payloads.Unsupported`.
"""

from __future__ import annotations

import mmap
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from axxb_cli.io.bulk.chunked import (
    Chunk,
    check_crc,
    chunked_plan,
    decompress_span,
    map_file,
)
from axxb_cli.io.bulk.payloads import (
    Plan,
    Unsupported,
    concatenate,
    gather,
    normalize_msgtype,
)

if TYPE_CHECKING:
    from mcap.records import Statistics
    from mcap.summary import Summary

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


def _open_summarized(path: Path) -> tuple[mmap.mmap, Summary, Statistics]:
    """(memory map, summary, statistics) of an MCAP file that has a summary section with
    statistics (read with the ``mcap`` library)."""
    from mcap.reader import make_reader

    mapped = map_file(path)
    if mapped[:8] != _MCAP_MAGIC or mapped[-8:] != _MCAP_MAGIC:
        raise Unsupported("not an MCAP file")
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    if summary is None or summary.statistics is None:
        raise Unsupported("MCAP without summary or statistics")
    return mapped, summary, summary.statistics


def mcap_plan(path: Path, topic: str, msgtype: str, window_bytes: int) -> Plan:
    """The topic's records from an MCAP file's summary: chunk and message indexes
    (uncompressed chunks read in memory-mapped windows of about ``window_bytes``)."""
    mapped, summary, statistics = _open_summarized(path)
    channels = {cid: channel for cid, channel in summary.channels.items() if channel.topic == topic}
    for channel in channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if (
            channel.message_encoding != "cdr"
            or schema is None
            or normalize_msgtype(schema.name) != msgtype
        ):
            raise Unsupported("channel encoding or schema")
    expected = sum(statistics.channel_message_counts.get(c, 0) for c in channels)

    chunks: list[Chunk] = []
    for chunk_index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        entries = [
            _mcap_message_index(mapped, chunk_index.message_index_offsets[c], c)
            for c in channels
            if c in chunk_index.message_index_offsets
        ]
        index = concatenate(entries) if entries else None
        if index is not None and index.size:
            chunks.append(_mcap_chunk(mapped, chunk_index, index))
    if sum(c.offsets.size for c in chunks) != expected:
        raise Unsupported("message indexes do not cover every message")
    channel_ids = set(channels)

    def records(buffer: np.ndarray, at: np.ndarray, times: np.ndarray) -> tuple:
        return _mcap_message_payloads(buffer, at, times, channel_ids)

    return chunked_plan(mapped, chunks, records, window_bytes)


def _mcap_chunk(mapped: mmap.mmap, chunk_index: Any, index: np.ndarray) -> Chunk:
    """The topic's records of one Chunk record (opcode 0x06), in file order."""
    offsets = index["offset"].astype(np.int64)
    order = np.argsort(offsets, kind="stable")  # file order; log-time order comes later
    offsets, times = offsets[order], index["log_time"].astype(np.int64)[order]
    pos = chunk_index.chunk_start_offset
    op, _length = struct.unpack_from("<BQ", mapped, pos)
    if op != 0x06:
        raise Unsupported("chunk index does not point at a chunk")
    pos += 9 + 8 + 8 + 8
    (crc,) = struct.unpack_from("<I", mapped, pos)
    pos += 4
    (name_len,) = struct.unpack_from("<I", mapped, pos)
    compression = bytes(mapped[pos + 4 : pos + 4 + name_len]).decode()
    pos += 4 + name_len
    (records_len,) = struct.unpack_from("<Q", mapped, pos)
    records_at = pos + 8
    if records_len != chunk_index.compressed_size or compression != chunk_index.compression:
        raise Unsupported("chunk disagrees with its index")
    if np.any(offsets >= chunk_index.uncompressed_size):
        raise Unsupported("message index offset outside its chunk")
    span = (records_at, records_at + records_len)
    if compression == "":
        return Chunk(records_at + offsets, times, span, crc)
    if compression not in ("zstd", "lz4"):
        raise Unsupported(f"chunk compression {compression!r}")
    size = chunk_index.uncompressed_size

    def load() -> bytes:
        if compression == "zstd":
            import zstandard

            chunk = decompress_span(mapped, span, size, lambda raw: zstandard.decompress(raw, size))
        else:
            import lz4.frame

            chunk = decompress_span(mapped, span, size, lz4.frame.decompress)
        check_crc(chunk, crc)
        return chunk

    return Chunk(offsets, times, span, crc, load)


def _mcap_message_index(mapped: mmap.mmap, pos: int, channel_id: int) -> np.ndarray:
    """(log_time, offset) entries of one MessageIndex record (opcode 0x07)."""
    op, _length, channel, size = struct.unpack_from("<BQHI", mapped, pos)
    if op != 0x07 or channel != channel_id or size % 16:
        raise Unsupported("bad message index record")
    return np.frombuffer(mapped, _MCAP_INDEX_ENTRY, size // 16, pos + 15)


def _mcap_message_payloads(
    buffer: np.ndarray, positions: np.ndarray, times: np.ndarray, channels: set[int]
) -> tuple[np.ndarray, np.ndarray]:
    """(payload starts, lengths) of Message records (opcode 0x05) at ``positions``."""
    record = gather(buffer, positions, _MCAP_MESSAGE_HEADER)
    if np.any(record["op"] != 0x05) or np.any(record["length"] < 22):
        raise Unsupported("message index points at a non-message record")
    if np.any(record["log_time"].astype(np.int64) != times):
        raise Unsupported("message time differs from its index")
    if not np.all(np.isin(record["channel"], list(channels))):
        raise Unsupported("message of another channel")
    return positions + 31, record["length"].astype(np.int64) - 22


def mcap_topics(path: Path, with_times: bool = False) -> list[tuple[str, str, int, int, int]]:
    """``(topic, msgtype, count, first log ns, last log ns)`` per channel of an MCAP file,
    from its summary (statistics; with ``with_times`` the message indexes for the exact
    first / last log time of each channel, else -1, -1). Channels in the order of their ids;
    channels without a schema get the message encoding as their type.
    """
    mapped, summary, statistics = _open_summarized(path)
    counts = statistics.channel_message_counts
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    if with_times:
        for chunk_index in summary.chunk_indexes:
            for cid, offset in chunk_index.message_index_offsets.items():
                entries = _mcap_message_index(mapped, offset, cid)
                if entries.size:
                    times = entries["log_time"]
                    lo, hi = int(times.min()), int(times.max())
                    first[cid] = min(first.get(cid, lo), lo)
                    last[cid] = max(last.get(cid, hi), hi)
    rows = []
    for cid, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        msgtype = normalize_msgtype(schema.name) if schema is not None else channel.message_encoding
        rows.append(
            (channel.topic, msgtype, counts.get(cid, 0), first.get(cid, -1), last.get(cid, -1))
        )
    return rows

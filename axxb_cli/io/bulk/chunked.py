"""Chunked containers (ROS 1 bag, MCAP): memory-mapped windows and decompressed chunks.

A container reader lists the topic's records per chunk (:class:`Chunk`, from the file's
own index) and :func:`chunked_plan` turns them into the decoder's segments: runs of
uncompressed chunks are read straight from the memory-mapped file in windows, whose pages
are released from the process after decoding (so resident memory does not grow with the
file); compressed chunks are decompressed one at a time. CRCs are checked like rosbags.
"""

from __future__ import annotations

import contextlib
import mmap
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from axxb_cli.io.bulk.payloads import Plan, Segment, Unsupported, concatenate

#: ``(buffer, record positions, their log times) -> (payload starts, payload lengths)``,
#: checking each record against the index.
RecordReader = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class Chunk:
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


def map_file(path: Path) -> mmap.mmap:
    """Read-only memory map of ``path`` (closed by garbage collection with its views)."""
    with path.open("rb") as handle:
        return mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)


def chunked_plan(
    mapped: mmap.mmap, chunks: list[Chunk], records: RecordReader, window_bytes: int
) -> Plan:
    """A plan over chunks: runs of uncompressed chunks are read in memory-mapped windows
    of about ``window_bytes``, compressed ones are decompressed one at a time."""
    log_ns = concatenate([c.log_ns for c in chunks]) if chunks else np.empty(0, np.int64)
    segments = _chunk_segments(mapped, chunks, records, window_bytes)
    return Plan(int(log_ns.size), log_ns, segments)


def check_crc(data: memoryview | bytes, crc: int) -> None:
    """Raise :class:`Unsupported` unless ``data`` has CRC-32 ``crc`` (0: not recorded)."""
    if crc and zlib.crc32(data) != crc:
        raise Unsupported("chunk CRC mismatch")


def _chunk_segments(
    mapped: mmap.mmap, chunks: list[Chunk], records: RecordReader, window_bytes: int
) -> Iterator[Segment]:
    """Segments in chunk order. After a window of the mapped file is decoded its pages
    are released from the process (they stay in the page cache), so resident memory
    stays bounded for any file size."""
    file_bytes = np.frombuffer(mapped, dtype=np.uint8)
    view = memoryview(mapped)
    first = 0
    window: list[Chunk] = []
    for k, chunk in enumerate(chunks):
        if chunk.load is None:
            window.append(chunk)
            following = chunks[k + 1] if k + 1 < len(chunks) else None
            size = chunk.span[1] - window[0].span[0]
            if following is not None and following.load is None and size < window_bytes:
                continue
            for part in window:
                check_crc(view[part.span[0] : part.span[1]], part.crc)
            positions = concatenate([c.offsets for c in window])
            times = concatenate([c.log_ns for c in window])
            starts, lengths = records(file_bytes, positions, times)
            yield Segment(file_bytes, starts, lengths, times, first)
            release(mapped, window[0].span[0], chunk.span[1])
            first += starts.size
            window = []
        else:
            buffer = np.frombuffer(chunk.load(), dtype=np.uint8)
            starts, lengths = records(buffer, chunk.offsets, chunk.log_ns)
            yield Segment(buffer, starts, lengths, chunk.log_ns, first)
            first += starts.size


def decompress_span(
    mapped: mmap.mmap, span: tuple[int, int], size: int, decompress: Callable[[memoryview], bytes]
) -> bytes:
    """``decompress`` the mapped bytes of ``span`` (a compressed chunk), then drop its pages
    (:func:`release`); a result other than ``size`` bytes long is Unsupported."""
    raw = memoryview(mapped)[span[0] : span[1]]
    chunk = decompress(raw)
    raw.release()
    release(mapped, *span)
    if len(chunk) != size:
        raise Unsupported("decompressed chunk size")
    return chunk


def release(mapped: mmap.mmap, start: int, end: int) -> None:
    """Drop the mapped pages of [start, end) from the process (they stay in the page
    cache; reading them again maps them again)."""
    if not (hasattr(mapped, "madvise") and hasattr(mmap, "MADV_DONTNEED")):
        return
    first_page = start - start % mmap.PAGESIZE
    end = min(end, len(mapped))
    if end > first_page:
        with contextlib.suppress(OSError, ValueError):
            mapped.madvise(mmap.MADV_DONTNEED, first_page, end - first_page)

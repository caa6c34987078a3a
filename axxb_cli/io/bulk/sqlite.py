"""ROS 2 sqlite3 storage (``.db3``) reader for the bulk decoder, via the sqlite3 module.

The database is opened read-only; the topic's rows (CDR payloads) are read in batches of
row ids, each batch aggregated by SQLite into one blob when its payloads are all of one
size (row by row otherwise). The log-time order is not known ahead, so the decoder sorts
by log time at the end (stable, as rosbags' ``ORDER BY timestamp``). Other topic types or
serialisation formats and a text encoding other than UTF-8 raise
:class:`.payloads.Unsupported`.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from axxb_cli.io.bulk.payloads import Plan, Segment, Unsupported, normalize_msgtype


def sqlite_plan(path: Path, topic: str, msgtype: str, batch: int, count: int | None = None) -> Plan:
    """The topic's rows of a ROS 2 sqlite3 database (see :func:`_sqlite_segments`).

    ``batch``: row ids per query. ``count``: the topic's number of messages when known
    (metadata.yaml); the decoder falls back when the rows do not match it.
    """
    if not path.is_file():
        raise Unsupported("missing database")
    connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        if connection.execute("PRAGMA encoding").fetchone()[0] != "UTF-8":
            raise Unsupported("database text encoding")
        rows = connection.execute(
            "SELECT id, type, serialization_format FROM topics WHERE name = ?", (topic,)
        ).fetchall()
        if any(normalize_msgtype(t) != msgtype or f != "cdr" for _, t, f in rows):
            raise Unsupported("topic type or serialisation format")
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
        return Plan(0, None, iter(()))
    return Plan(count, None, _sqlite_segments(connection, ids, in_topic, batch, count))


def _sqlite_segments(
    connection: sqlite3.Connection, ids: list[int], in_topic: str, batch: int, expected: int
) -> Iterator[Segment]:
    """The topic's rows in batches of ``batch`` row ids, each as one blob built by SQLite.

    Per batch, one aggregate query returns the log times (as text) and every payload
    concatenated into one blob (``group_concat`` keeps the bytes of a BLOB as they are;
    the database text encoding must be UTF-8), plus the shortest and longest payload:
    when they are equal the payloads are cut at that stride; otherwise the batch's rows
    are fetched one by one. Rows come in id order; the decoder's stable sort by log time
    then gives rosbags' ``ORDER BY timestamp`` order (its index orders ties by row id).

    Once the ``expected`` rows are found, one count over the rows after them (cheaper
    than the batches' aggregates) decides whether the scan may stop: a topic recorded
    early (``/tf_static``) is not aggregated over the whole table, and a topic with more
    rows than announced still shows them all (the decoder then hands it back).
    """
    try:
        # Two queries: SQLite answers a lone min() or max() of the rowid from the b-tree's
        # ends, but scans the whole table for both in one query.
        (low,) = connection.execute("SELECT min(id) FROM messages").fetchone()
        (high,) = connection.execute("SELECT max(id) FROM messages").fetchone()
        # Log times as text relative to one row's (fewer digits to print and parse; the
        # int64 sums are exact, and text that is not all integers fails the count check).
        (base,) = connection.execute(
            "SELECT timestamp FROM messages WHERE id = ?", (low,)
        ).fetchone()
        if not isinstance(base, int):
            raise Unsupported("log times")
        aggregate = (
            "SELECT count(*), min(length(data)), max(length(data)), "
            "group_concat(timestamp - ?, ','), CAST(group_concat(data, '') AS BLOB) "
            f"FROM messages WHERE id >= ? AND id < ? AND {in_topic}"
        )
        one_by_one = (
            f"SELECT timestamp, data FROM messages WHERE id >= ? AND id < ? AND {in_topic} "
            "ORDER BY id"
        )
        rest = f"SELECT count(*) FROM messages WHERE id >= ? AND {in_topic}"
        first = 0
        for begin in range(low, high + 1, batch):
            if first >= expected and not connection.execute(rest, (begin, *ids)).fetchone()[0]:
                break
            bounds = (begin, begin + batch, *ids)
            count, shortest, longest, times, blob = connection.execute(
                aggregate, (base, *bounds)
            ).fetchone()
            if not count:
                continue
            if shortest == longest and len(blob) == count * shortest:
                log_ns = np.fromstring(times, dtype=np.int64, sep=",")
                if log_ns.size != count:
                    raise Unsupported("timestamps")
                log_ns += base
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
            yield Segment(buffer, starts, lengths, log_ns, first)
            first += count
    finally:
        connection.close()


#: SQLite from which an aggregate takes a FILTER clause.
FILTER_SQLITE = (3, 30, 0)
#: At most this many topics are counted by FILTERed aggregates (else by GROUP BY).
FILTER_TOPICS = 32


def _topic_stats(connection: sqlite3.Connection, ids: list[int]) -> dict[int, tuple[int, int, int]]:
    """topic id -> (count, first log ns, last log ns) of the messages, in one scan.

    Per-topic aggregates FILTERed by topic id read the table once; GROUP BY topic_id
    (no index on it) sorts every row first, half again as slow on the benchmark's
    1-hour recording. Many topics, or an SQLite without FILTER: GROUP BY.
    """
    stats: dict[int, tuple[int, int, int]] = {}
    if not ids:
        return stats
    if len(ids) > FILTER_TOPICS or sqlite3.sqlite_version_info < FILTER_SQLITE:
        for topic_id, count, lo, hi in connection.execute(
            "SELECT topic_id, count(*), min(timestamp), max(timestamp) FROM messages "
            "GROUP BY topic_id"
        ):
            stats[int(topic_id)] = (int(count), int(lo), int(hi))
        return stats
    columns = ", ".join(
        f"count(*) FILTER (WHERE topic_id = {i}), min(timestamp) FILTER (WHERE topic_id = {i}), "
        f"max(timestamp) FILTER (WHERE topic_id = {i})"
        for i in ids
    )
    row = connection.execute(f"SELECT {columns} FROM messages").fetchone()
    for k, topic_id in enumerate(ids):
        count, lo, hi = row[3 * k : 3 * k + 3]
        if count:
            stats[topic_id] = (int(count), int(lo), int(hi))
    return stats


def sqlite_topics(path: Path, with_times: bool = False) -> list[tuple[str, str, int, int, int]]:
    """``(topic, msgtype, count, first log ns, last log ns)`` per row of the topics table
    (counts and times from one aggregate query over the messages when ``with_times``,
    else -1 for all three)."""
    if not path.is_file():
        raise Unsupported("missing database")
    connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        topics = connection.execute("SELECT id, name, type FROM topics ORDER BY id").fetchall()
        stats: dict[int, tuple[int, int, int]] = {}
        if with_times:
            stats = _topic_stats(connection, [int(row[0]) for row in topics])
    finally:
        connection.close()
    default = (0, -1, -1) if with_times else (-1, -1, -1)
    return [
        (str(name), normalize_msgtype(str(msgtype)), *stats.get(int(tid), default))
        for tid, name, msgtype in topics
    ]

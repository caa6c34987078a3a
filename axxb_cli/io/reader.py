"""The single reader entry point: detect a source's format and dispatch to its reader.

Detection, in order:

0. A missing path, a broken symbolic link, and anything that is neither a directory nor a
   regular file (a FIFO, socket or device such as ``/dev/zero``, which would block or never
   end) are errors.
1. A directory is a ROS 2 bag when it holds ``metadata.yaml`` or a ``.db3`` / ``.mcap`` storage
   file; any other directory is an error. A bag's ``metadata.yaml`` stands for its directory.
2. A file's first bytes decide when they are a log signature: ``#ROSBAG V2.0`` (ROS 1 bag),
   ``\\x89MCAP0\\r\\n`` (MCAP) or ``SQLite format 3\\x00`` (ROS 2 sqlite3 storage), whatever the
   file's name, so a misnamed log still reads.
3. A file named ``.bag``, ``.db3`` or ``.mcap`` without its signature is an error (truncated,
   corrupted or not that format).
4. Anything else (``.csv``, ``.txt``, ``.tum``, any other name) is read as a text pose file by
   :func:`axxb_cli.io.csvfile.read_csv_stream`, which rejects binary content.

Logs are read by :mod:`axxb_cli.io.logs`, imported only when a log is read, so that reading CSV
files does not import rosbags; the CSV reader (pandas) is imported only for text files.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar, cast

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError, ReadError
from axxb_cli.io import signatures

TIME_SOURCES = ("header", "log")
F = TypeVar("F", bound=Callable[..., Any])


def _kinds() -> tuple[str, ...]:
    """The stream kinds (csvfile's, imported only when a kind is given: reading a log does
    not import pandas)."""
    from axxb_cli.io import csvfile

    return tuple(csvfile.KINDS)


def detect_format(path: str | Path) -> str:
    """The source's format: ``"ros2-dir"``, ``"rosbag1"``, ``"mcap"``, ``"sqlite"`` or ``"csv"``.

    Raises:
        AxxbError: the path does not exist, cannot be read, is a directory that is not a ROS 2
            bag, or has a log extension without the log's signature.
    """
    source = Path(path)
    name = str(path)
    try:
        if source.is_dir():
            return _detect_directory(source, name)
        if source.name == "metadata.yaml" and source.is_file():
            return _detect_directory(source.parent, name)
        if not source.exists():
            if source.is_symlink():
                raise AxxbError(
                    f"{name}: is a broken symbolic link (to {os.readlink(source)}); check the path"
                )
            raise AxxbError(f"{name}: no such file or directory; check the path")
        if not source.is_file():
            from axxb_cli.io import csvfile

            raise AxxbError(f"{name}: {csvfile.NOT_REGULAR_FILE}")
        with source.open("rb") as handle:
            head = handle.read(signatures.HEAD_BYTES)
    except PermissionError:
        raise AxxbError(
            f"{name}: cannot read it (permission denied); check its permissions"
        ) from None
    except OSError as exc:
        raise AxxbError(f"{name}: cannot read it ({exc.strerror or exc})") from None
    found = signatures.identify(head)
    if found is not None:
        return {"ros1": "rosbag1", "mcap": "mcap", "ros2-sqlite3": "sqlite"}[found.key]
    expected = signatures.by_suffix(source.suffix)
    if expected is not None:
        what = expected.description
        if not head:
            raise AxxbError(f"{name}: the file is empty; expected a {what}")
        raise AxxbError(
            f"{name}: does not start with the {what} signature {expected.magic!r}: the file is "
            f"truncated, corrupted or not a {what}"
        )
    return "csv"


def _detect_directory(source: Path, name: str) -> str:
    if (source / "metadata.yaml").is_file():
        return "ros2-dir"
    if any(source.glob("*.db3")) or any(source.glob("*.mcap")):
        return "ros2-dir"
    raise AxxbError(
        f"{name}: is a directory but not a ROS 2 bag (no metadata.yaml, .db3 or .mcap inside); "
        "give a file or a bag directory"
    )


def _read_errors(read: F) -> F:
    """Make every AxxbError of a reader a :class:`~axxb_cli.errors.ReadError` that names
    its source (the message and hint unchanged)."""

    @functools.wraps(read)
    def wrapper(path: str | Path, *args: Any, **kwargs: Any) -> Any:
        try:
            return read(path, *args, **kwargs)
        except ReadError:
            raise
        except AxxbError as err:
            raise ReadError(err.message, source=str(path), hint=err.hint) from err

    return cast(F, wrapper)


@_read_errors
def read_stream(
    path: str | Path,
    topic: str | None = None,
    frames: str | None = None,
    *,
    time_source: str = "header",
    columns: str | Sequence[int | str] | None = None,
    quat_order: str | None = None,
    kind: str | None = None,
) -> PoseStream:
    """Read a pose stream from a CSV / text file, a ROS 1 or ROS 2 bag, or an MCAP file.

    Args:
        path: the file, or a ROS 2 bag directory.
        topic: the log topic to read (logs only).
        frames: ``"PARENT:CHILD"`` to compose from ``/tf`` and ``/tf_static`` (logs only).
        time_source: ``"header"`` (``header.stamp``) or ``"log"`` (receive time); logs only,
            CSV rows have a single time column, used as is.
        columns: CSV column override (see :mod:`axxb_cli.io.csvfile`); CSV only, ignored for
            logs (the CLI passes one value for both streams, which may be a CSV and a log).
        quat_order: ``"xyzw"`` or ``"wxyz"``; CSV only, ignored for logs.
        kind: ``"poses"`` or ``"motions"`` to override the stream's kind.

    Returns:
        The stream with ``t`` sorted ascending without duplicates and ``poses`` (n, 4, 4).

    Raises:
        AxxbError: for every problem with the source, naming it.
    """
    name = str(path)
    if time_source not in TIME_SOURCES:
        raise AxxbError(
            f"{name}: unknown time source {time_source!r}; use one of {', '.join(TIME_SOURCES)}"
        )
    if kind is not None and kind not in _kinds():
        raise AxxbError(f"{name}: unknown kind {kind!r}; use one of {', '.join(_kinds())}")
    if detect_format(path) == "csv":
        if topic is not None or frames is not None:
            given = f"--topic {topic}" if topic is not None else f"--frames {frames}"
            raise AxxbError(
                f"{name}: is a CSV file, which has no topics or TF frames; drop {given}"
            )
        from axxb_cli.io import csvfile

        return csvfile.read_csv_stream(path, columns=columns, quat_order=quat_order, kind=kind)
    from axxb_cli.io import logs

    stream = logs.read_log_stream(path, topic=topic, frames=frames, time_source=time_source)
    return stream.replace(kind=kind) if kind is not None else stream


@dataclass(frozen=True)
class StreamRequest:
    """One stream to read from a file: :func:`read_stream`'s arguments after ``path``."""

    topic: str | None = None
    frames: str | None = None
    time_source: str = "header"
    columns: str | Sequence[int | str] | None = None
    quat_order: str | None = None
    kind: str | None = None


@_read_errors
def read_streams(
    path: str | Path, requests: Sequence[StreamRequest | Mapping[str, Any]]
) -> list[PoseStream]:
    """Several pose streams from one file, in one pass over it.

    Each request names what :func:`read_stream` would take after ``path``: a
    :class:`StreamRequest` or a mapping with the same keys (``topic``, ``frames``,
    ``time_source``, ``columns``, ``quat_order``, ``kind``; missing keys take
    :func:`read_stream`'s defaults). The result is the list of streams in request
    order, each equal to ``read_stream(path, **request)``.

    For a log the file's topic table is read once, the TF topics are decoded once for
    all ``frames`` requests with the same time source (the chains are then composed from
    the one tree) and each pose topic once; so giving the same file as A and B (``A =
    --frames base:tool``, ``B = --topic /camera/pose``) costs one scan, not two.
    Requests the bulk decoder does not handle are read one by one through rosbags. A CSV
    file is parsed once per distinct request.

    Raises:
        AxxbError: as :func:`read_stream`, for the first request that fails.
    """
    parsed = [r if isinstance(r, StreamRequest) else StreamRequest(**dict(r)) for r in requests]
    name = str(path)
    for request in parsed:
        if request.time_source not in TIME_SOURCES:
            raise AxxbError(
                f"{name}: unknown time source {request.time_source!r}; use one of "
                f"{', '.join(TIME_SOURCES)}"
            )
        if request.kind is not None and request.kind not in _kinds():
            raise AxxbError(
                f"{name}: unknown kind {request.kind!r}; use one of {', '.join(_kinds())}"
            )
    if detect_format(path) == "csv":
        done: dict[StreamRequest, PoseStream] = {}
        out = []
        for request in parsed:
            key = request if not isinstance(request.columns, list) else None
            if key is not None and key in done:
                out.append(done[key].replace())
                continue
            stream = read_stream(
                path,
                request.topic,
                request.frames,
                time_source=request.time_source,
                columns=request.columns,
                quat_order=request.quat_order,
                kind=request.kind,
            )
            if key is not None:
                done[key] = stream
            out.append(stream)
        return out
    from axxb_cli.io import logs

    streams = logs.read_log_streams(path, [(r.topic, r.frames, r.time_source) for r in parsed])
    return [
        s.replace(kind=r.kind) if r.kind is not None else s
        for s, r in zip(streams, parsed, strict=True)
    ]


def describe_source(
    path: str | Path,
    *,
    columns: str | Sequence[int | str] | None = None,
    quat_order: str | None = None,
) -> dict[str, Any]:
    """What ``axxb inspect`` prints about a source.

    For a CSV / text file: ``{path, format, rows, t_start, t_end, rate_hz, kind, warnings}`` where
    ``format`` is the reader's msgtype (``csv``, ``euroc``, ``csv-4x4``, ``csv-3x4``), ``rows`` the
    poses kept, ``rate_hz`` = (rows - 1) / (t_end - t_start) or None for fewer than two rows or
    a zero span. For logs: :func:`axxb_cli.io.logs.describe_log` (``columns`` and ``quat_order``
    ignored).
    """
    if detect_format(path) != "csv":
        from axxb_cli.io import logs

        return logs.describe_log(path)
    from axxb_cli.io import csvfile

    stream = csvfile.read_csv_stream(path, columns=columns, quat_order=quat_order)
    t_start, t_end = float(stream.t[0]), float(stream.t[-1])
    span = t_end - t_start
    rate = (len(stream) - 1) / span if len(stream) > 1 and span > 0 else None
    return {
        "path": str(path),
        "format": stream.msgtype,
        "rows": len(stream),
        "t_start": t_start,
        "t_end": t_end,
        "rate_hz": None if rate is None else float(rate),
        "kind": stream.kind,
        "warnings": list(stream.warnings),
    }

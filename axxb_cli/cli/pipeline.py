"""Reading the two input files of ``solve`` and ``compare`` (the rest is the library's).

:func:`read_streams` reads A and B with the per-stream options (``--a-topic``,
``--b-frames``, ...); the commands then call :func:`axxb_cli.calibrate` or
:func:`axxb_cli.compare_recordings` with the calibration options.
"""

from __future__ import annotations

import os
import re
from typing import Any

from axxb_cli.cli.options import ReadOptions
from axxb_cli.errors import AxxbError, UsageError


def read_streams(a_path: str, b_path: str, options: ReadOptions) -> tuple[Any, Any]:
    """The A and B :class:`~axxb_cli.core.stream.PoseStream` as the read options say.

    When A and B are the same log, both are read in one pass over it
    (:func:`axxb_cli.io.reader.read_streams`); should that fail, each stream is read on its
    own, so that the error names the stream's own option (``--a-topic``, ``--b-frames``).
    """
    from axxb_cli.io.reader import detect_format, read_stream

    for label, topic, frames in (
        ("a", options.a_topic, options.a_frames),
        ("b", options.b_topic, options.b_frames),
    ):
        if topic and frames:
            path = a_path if label == "a" else b_path
            raise UsageError(f"{path}: give either --{label}-topic or --{label}-frames, not both")
    together = _one_pass(a_path, b_path, options)
    if together is not None:
        return _checked(*together)

    # --columns / --quat-order describe the CSV input(s); a log given for the other stream
    # does not take them (when neither file is CSV, the reader says they do not apply).
    csv_options = options.columns is not None or any(
        options.quat_order_of(label) is not None for label in "ab"
    )
    is_csv = [detect_format(p) == "csv" if csv_options else True for p in (a_path, b_path)]
    streams = []
    for label, path, topic, frames, csv_file in (
        ("A", a_path, options.a_topic, options.a_frames, is_csv[0]),
        ("B", b_path, options.b_topic, options.b_frames, is_csv[1]),
    ):
        pass_csv_options = csv_file or not any(is_csv)
        try:
            stream = read_stream(
                path,
                topic=topic,
                frames=frames,
                time_source=options.time_source,
                columns=options.columns if pass_csv_options else None,
                quat_order=options.quat_order_of(label.lower()) if pass_csv_options else None,
                kind=options.kind,
            )
        except AxxbError as err:
            err.message = _per_stream_options(err.message, label.lower())
            if err.hint:
                err.hint = _per_stream_options(err.hint, label.lower())
            err.args = (err.message,)
            raise
        streams.append(stream)
    return _checked(*streams)


def _one_pass(a_path: str, b_path: str, options: ReadOptions) -> tuple[Any, Any] | None:
    """Both streams of one log from one scan, or None (not one log, or it failed)."""
    from axxb_cli.io.reader import detect_format, read_streams

    try:
        if not os.path.samefile(a_path, b_path) or detect_format(a_path) == "csv":
            return None
        a, b = read_streams(
            a_path,
            [
                {
                    "topic": topic,
                    "frames": frames,
                    "time_source": options.time_source,
                    "kind": options.kind,
                }
                for topic, frames in (
                    (options.a_topic, options.a_frames),
                    (options.b_topic, options.b_frames),
                )
            ],
        )
    except (OSError, AxxbError):
        return None
    return a, b


def _checked(a: Any, b: Any) -> tuple[Any, Any]:
    """Refuse A and B from the same source, or of different kinds."""
    from axxb_cli.checks import refuse_same_source

    refuse_same_source(a, b)
    if a.kind != b.kind:
        raise UsageError(
            f"{a.source} holds {a.kind} but {b.source} holds {b.kind}; "
            "pass --kind poses or --kind motions to read both the same way"
        )
    return a, b


def _per_stream_options(message: str, label: str) -> str:
    """The reader names --topic / --frames; solve and compare call them --a-topic etc."""
    return re.sub(r"--(topic|frames)\b", rf"--{label}-\1", message)

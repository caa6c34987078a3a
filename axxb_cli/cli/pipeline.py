"""From two input files to motion sets and solver results (shared by solve and compare).

Steps, in order: read each stream (:func:`axxb_cli.io.reader.read_stream`), add
``--time-offset`` to B's stamps, invert (``--invert-a`` / ``--invert-b``), cut to
``--start`` / ``--end``, then make motion sets:

* both streams are motion files (``kind: motions``): the rows are the A_i / B_j as given
  (kronecker pairs row i of A with row i of B);
* both are pose streams: :func:`axxb_cli.core.motions.build_motions` for the batch
  methods (no pairing), :func:`axxb_cli.core.motions.paired_motions` for kronecker
  (pairing by time within ``--max-dt``).

Between reading and making motions, :func:`axxb_cli.cli.realdata.prepare` rejects
outliers and aligns the clocks (``--robust``, ``--sync``); on motion files ``--robust``
trims the motion sets here (:func:`axxb_cli.core.robust.trim_motion_sets`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from axxb_cli.cli.options import StreamOptions
from axxb_cli.errors import AxxbError


@dataclass
class Streams:
    """The two prepared streams and what the user asked for."""

    a: Any  # PoseStream
    b: Any  # PoseStream
    options: StreamOptions
    warnings: list[str] = field(default_factory=list)
    #: Output sections of the real-data steps (``sync``, ``robust``), set by
    #: :func:`axxb_cli.cli.realdata.prepare`.
    sections: dict[str, Any] = field(default_factory=dict)
    #: One-line summaries printed on stderr after a successful run.
    notes: list[str] = field(default_factory=list)
    #: Motion files only: trim the motion sets (``--robust``).
    trim_motions: bool = False
    #: Pose streams: whether both are sampled trajectories (set by ``prepare``); decides
    #: the default bootstrap scheme.
    trajectories: bool = False

    @property
    def kind(self) -> str:
        return self.a.kind


def read_streams(a_path: str, b_path: str, options: StreamOptions) -> Streams:
    """Read, shift, invert and window the two streams."""
    from axxb_cli.core.motions import invert_stream
    from axxb_cli.io.reader import detect_format, read_stream

    # --columns / --quat-order describe the CSV input(s); a log given for the other stream
    # does not take them (when neither file is CSV, the reader says they do not apply).
    csv_options = options.columns is not None or options.quat_order is not None
    is_csv = [detect_format(p) == "csv" if csv_options else True for p in (a_path, b_path)]
    streams = []
    for label, path, topic, frames, csv_file in (
        ("A", a_path, options.a_topic, options.a_frames, is_csv[0]),
        ("B", b_path, options.b_topic, options.b_frames, is_csv[1]),
    ):
        pass_csv_options = csv_file or not any(is_csv)
        if topic and frames:
            raise AxxbError(
                f"{path}: give either --{label.lower()}-topic or --{label.lower()}-frames, not both"
            )
        try:
            stream = read_stream(
                path,
                topic=topic,
                frames=frames,
                time_source=options.time_source,
                columns=options.columns if pass_csv_options else None,
                quat_order=options.quat_order if pass_csv_options else None,
                kind=options.kind,
            )
        except AxxbError as err:
            raise AxxbError(_per_stream_options(str(err), label.lower())) from err
        streams.append(stream)
    a, b = streams
    if a.kind != b.kind:
        raise AxxbError(
            f"{a.source} holds {a.kind} but {b.source} holds {b.kind}; "
            "pass --kind poses or --kind motions to read both the same way"
        )
    if options.time_offset:
        b = b.replace(t=b.t + options.time_offset)
    if options.invert_a:
        a = invert_stream(a)
    if options.invert_b:
        b = invert_stream(b)
    if options.start is not None or options.end is not None:
        if options.start is not None and options.end is not None and options.end < options.start:
            raise AxxbError(f"--end {options.end:g} is before --start {options.start:g}")
        a = a.window(options.start, options.end)
        b = b.window(options.start, options.end)
        lower = f"--start {options.start:g}" if options.start is not None else "its start"
        upper = f"--end {options.end:g}" if options.end is not None else "its end"
        for stream in (a, b):
            if len(stream) == 0:
                raise AxxbError(
                    f"{stream.name}: no poses between {lower} and {upper}; the stream covers "
                    f"{_time_range(streams[0] if stream is a else streams[1])}"
                )
    warnings = [*a.warnings, *b.warnings]
    return Streams(a, b, options, warnings)


def _per_stream_options(message: str, label: str) -> str:
    """The reader names --topic / --frames; solve and compare call them --a-topic etc."""
    return re.sub(r"--(topic|frames)\b", rf"--{label}-\1", message)


def _time_range(stream: Any) -> str:
    if len(stream) == 0:
        return "no poses"
    return f"{stream.t[0]:.6f} .. {stream.t[-1]:.6f} s"


def motion_sets(streams: Streams, needs_correspondence: bool) -> Any:
    """The motion sets for one solver (a :class:`~axxb_cli.core.motions.MotionSets`)."""
    from axxb_cli.core.motions import MotionSets, build_motions, paired_motions

    a, b, options = streams.a, streams.b, streams.options
    if streams.kind == "motions":
        info: dict[str, Any] = {"construction": "given", "n_a": len(a), "n_b": len(b)}
        if needs_correspondence:
            info["pairs"] = "row order"
        sets = MotionSets(a.poses, b.poses, info)
        return trim_motion_sets(sets, needs_correspondence) if streams.trim_motions else sets
    if needs_correspondence:
        return paired_motions(a, b, options.pairing_max_dt, options.construction)
    return build_motions(a, b, options.construction)


def trim_motion_sets(sets: Any, needs_correspondence: bool) -> Any:
    """Motion sets without their gross outliers (``--robust`` on motion files).

    :func:`axxb_cli.core.robust.trim_motion_sets` cuts A and B independently; for a
    method that pairs row i of A with row i of B (kronecker),
    :func:`axxb_cli.core.robust.trim_motion_pairs` drops a pair when either motion is cut.
    """
    from axxb_cli.core import robust

    if needs_correspondence:
        return robust.trim_motion_pairs(sets)
    return robust.trim_motion_sets(sets)


def frame_names(streams: Streams) -> dict[str, str | None]:
    """X's parent (hand) and child (eye) frames and the streams' reference frames.

    A pose of CHILD in PARENT inverted is a pose of PARENT in CHILD, so inversion swaps
    which name is the body.
    """
    out: dict[str, str | None] = {}
    for label, stream, inverted in (
        ("a", streams.a, streams.options.invert_a),
        ("b", streams.b, streams.options.invert_b),
    ):
        parent, child = stream.frame_id, stream.child_frame_id
        if stream.frames and ":" in stream.frames:
            parent, child = stream.frames.split(":", 1)
        if inverted:
            parent, child = child, parent
        out[f"{label}_body"] = child
        out[f"{label}_reference"] = parent
    return {
        "hand": out["a_body"],
        "eye": out["b_body"],
        "a_reference": out["a_reference"],
        "b_reference": out["b_reference"],
    }


def input_summary(streams: Streams) -> dict[str, Any]:
    """Where each stream came from, for the output's ``inputs`` key."""
    out: dict[str, Any] = {}
    for label, stream, inverted in (
        ("a", streams.a, streams.options.invert_a),
        ("b", streams.b, streams.options.invert_b),
    ):
        entry: dict[str, Any] = {"source": str(Path(stream.source)) if stream.source else None}
        for key in ("topic", "frames", "msgtype"):
            value = getattr(stream, key, None)
            if value:
                entry[key] = value
        entry["kind"] = stream.kind
        entry["samples"] = len(stream)
        if len(stream):
            entry["time_range"] = [float(stream.t[0]), float(stream.t[-1])]
        if inverted:
            entry["inverted"] = True
        out[label] = entry
    if streams.options.time_offset:
        out["b"]["time_offset"] = streams.options.time_offset
    return out


def solve_streams(streams: Streams, method: str) -> tuple[Any, Any]:
    """(Result, MotionSets) for one method on the prepared streams."""
    from axxb_cli.core.solvers import SOLVERS, solve

    spec = SOLVERS[method]
    sets = motion_sets(streams, spec.needs_correspondence)
    try:
        result = solve(sets.A, sets.B, method, streams.options.fit)
    except AxxbError as err:
        raise AxxbError(f"A = {streams.a.name}, B = {streams.b.name}: {err}") from err
    return result, sets

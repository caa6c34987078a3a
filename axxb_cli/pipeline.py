"""The steps of the calibration pipeline, from two streams to motion sets and back.

In order (:func:`axxb_cli.calibration.calibrate` runs them; docs/real-data.md explains
why):

1. :func:`condition`: add ``time_offset`` to B's stamps, invert (``invert_a`` /
   ``invert_b``), keep ``start`` .. ``end``;
2. :func:`prepare`, on pose streams: outlier rejection (``robust``, default on:
   :func:`axxb_cli.core.robust.reject_temporal_outliers` on each stream), then clock
   sync (``sync``, default auto: :func:`axxb_cli.core.sync.auto_offset`; the offset is
   applied only when its time-aligned pairs fit better than the pairs without a shift).
   Both need a *sampled trajectory* (poses taken densely along a continuous motion);
   for independent draws (the paper's generators, simulated logs) they are skipped with
   a note (:func:`axxb_cli.core.sync.not_a_trajectory`);
3. :func:`motion_sets`: motion files give their rows as the motions; pose streams give
   :func:`axxb_cli.core.motions.build_motions` (batch methods, no pairing) or
   :func:`axxb_cli.core.motions.paired_motions` (methods that need pairs, by time within
   ``max_dt``); on motion files an explicit ``robust`` trims the sets;
4. :func:`bootstrap_section`: the bootstrap uncertainty
   (:func:`axxb_cli.core.uncertainty.bootstrap`), by default 200 resamples of time blocks
   for recordings, none for motion files and independent draws.

Messages name quantities, and options by :func:`axxb_cli.errors.option`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from axxb_cli.core.stream import PoseStream, require_distinct_stamps
from axxb_cli.errors import AxxbError, SyncError, UsageError, both_spellings, option
from axxb_cli.options import DEFAULT_BOOTSTRAP, CalibrationOptions, format_time

#: Rejected outliers are a note; more than this fraction of a stream, a warning.
MANY_OUTLIERS = 0.05

#: Key order of the ``sync`` output section (the estimate's details follow).
SYNC_KEY_ORDER = (
    "mode",
    "applied",
    "offset_s",
    "time_offset_s",
    "total_offset_s",
    "estimated_offset_s",
    "note",
)


@dataclass
class Prepared:
    """The two streams after each step, and what the steps reported."""

    a: PoseStream
    b: PoseStream
    options: CalibrationOptions
    warnings: list[str] = field(default_factory=list)
    #: Output sections of the real-data steps (``sync``, ``robust``).
    sections: dict[str, Any] = field(default_factory=dict)
    #: One-line summaries of what the steps did (the CLI prints them on stderr).
    notes: list[str] = field(default_factory=list)
    #: Motion files only: trim the motion sets (explicit ``robust``).
    trim_motions: bool = False
    #: Pose streams: whether both are sampled trajectories (decides the bootstrap).
    trajectories: bool = False
    #: Stamps of the poses rejected as outliers, per stream (``a``, ``b``).
    rejected: dict[str, list[float]] = field(default_factory=dict)
    #: The streams after step 1 (offset, inversions, window), before outliers and sync.
    conditioned: tuple[PoseStream, PoseStream] | None = None
    #: The checks' reasons to distrust X (:class:`axxb_cli.verdict.Finding`).
    findings: list[Any] = field(default_factory=list)

    @property
    def kind(self) -> str:
        return self.a.kind


# --------------------------------------------------------------------------- formatting


def format_seconds(value: float) -> str:
    """A signed duration: milliseconds below one second, else seconds."""
    if abs(value) < 1.0:
        return f"{value * 1e3:+.1f} ms"
    return f"{value:+.3f} s"


def format_length(value: float) -> str:
    """A length in the input's unit, three significant digits."""
    return f"{value:.3g}"


def _degrees(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{math.degrees(value):.2f} deg"


def _time_range(stream: PoseStream) -> str:
    if len(stream) == 0:
        return "no poses"
    return f"{stream.t[0]:.6f} .. {stream.t[-1]:.6f} s"


# --------------------------------------------------------------------------- step 1


def condition(a: PoseStream, b: PoseStream, options: CalibrationOptions) -> Prepared:
    """Shift B by ``time_offset``, invert, and keep ``start`` .. ``end``."""
    from axxb_cli.core.motions import invert_stream

    if a.kind != b.kind:
        raise UsageError(
            f"{a.source or 'A'} holds {a.kind} but {b.source or 'B'} holds {b.kind}",
            hint="read both the same way (kind='poses' or kind='motions')",
        )
    given = (a, b)
    if options.time_offset:
        b = b.replace(t=b.t + options.time_offset)
    if options.invert_a:
        a = invert_stream(a)
    if options.invert_b:
        b = invert_stream(b)
    if options.start is not None or options.end is not None:
        a = a.window(options.start, options.end)
        b = b.window(options.start, options.end)
        lower = (
            "its start" if options.start is None else option("start", format_time(options.start))
        )
        upper = "its end" if options.end is None else option("end", format_time(options.end))
        for stream, original in zip((a, b), given, strict=True):
            if len(stream) == 0:
                raise UsageError(
                    f"{stream.name}: no poses between {lower} and {upper}; the stream "
                    f"covers {_time_range(original)}"
                )
    for stream in (a, b):
        require_distinct_stamps(stream)
    return Prepared(a, b, options, [*a.warnings, *b.warnings])


# --------------------------------------------------------------------------- step 2


def _reject_outliers(
    streams: Prepared, explicit: bool, not_trajectories: dict[str, str | None]
) -> tuple[Prepared, dict[str, Any]]:
    """Temporal outlier rejection on both pose streams (see the module docstring).

    ``not_trajectories``: per stream label, why it is not a sampled trajectory (None
    when it is one); such a stream is not tested.
    """
    from axxb_cli.core import robust

    section: dict[str, Any] = {"mode": "temporal"}
    warnings: list[str] = []
    notes: list[str] = []
    cleaned = []
    rejected: dict[str, list[float]] = {}
    for label, stream in (("a", streams.a), ("b", streams.b)):
        reason = not_trajectories[label]
        if reason is not None:
            section[label] = {
                "method": "temporal",
                "threshold": robust.TEMPORAL_THRESHOLD,
                "rejected": 0,
                "kept": len(stream),
                "skipped": f"{reason}: neighbours do not predict its poses",
            }
            if explicit:
                warnings.append(
                    f"{reason}; outlier rejection ({both_spellings('robust')}) skipped for it"
                )
            cleaned.append(stream)
            continue
        clean, rejection = robust.reject_temporal_outliers(stream)
        section[label] = rejection.as_dict()
        rejected[label] = stream.t[~rejection.keep].tolist()
        if rejection.n_rejected:
            message = (
                f"{stream.name}: {rejection.n_rejected} of {len(stream)} poses rejected as "
                f"isolated outliers (deviation from their neighbours > {rejection.threshold:g} x "
                f"the stream's median); {both_spellings('robust', 'False')} keeps them"
            )
            if rejection.n_rejected > MANY_OUTLIERS * len(stream):
                warnings.append(f"{message}; that many suggests a bad tracker or the wrong stream")
            else:
                notes.append(message)
        cleaned.append(clean)
    return (
        dataclasses.replace(
            streams,
            a=cleaned[0],
            b=cleaned[1],
            warnings=[*streams.warnings, *warnings],
            notes=[*streams.notes, *notes],
            rejected=rejected,
        ),
        section,
    )


def sync_max_dt(streams: Prepared) -> float:
    """Pairing tolerance of the sync and the time-aligned answer.

    ``max_dt`` when given, else :func:`axxb_cli.core.sync.default_max_dt` (three sample
    periods of the denser stream).
    """
    from axxb_cli.core import sync

    if streams.options.max_dt is not None:
        return float(streams.options.max_dt)
    return sync.default_max_dt(streams.a, streams.b)


def _synchronise(
    streams: Prepared, explicit: bool, not_trajectories: dict[str, str | None]
) -> tuple[Prepared, dict[str, Any]]:
    """Estimate the clock offset and shift B (see the module docstring)."""
    from axxb_cli.core import sync

    a, b = streams.a, streams.b
    given = float(streams.options.time_offset or 0.0)
    section: dict[str, Any] = {
        "mode": "auto",
        "applied": False,
        "offset_s": 0.0,
        "time_offset_s": given,
        "total_offset_s": given,
    }
    warnings: list[str] = []
    notes: list[str] = []
    reason = not_trajectories["a"] or not_trajectories["b"]
    auto = None
    max_dt = math.nan
    if reason is not None:
        reason = f"{reason}: its clock offset cannot be estimated from angular speed"
    else:
        try:
            max_dt = sync_max_dt(streams)
            auto = sync.auto_offset(a, b, max_dt)
        except AxxbError as err:
            why = " ".join(err.render(both_spellings).split())
            reason = f"the clock offset could not be estimated: {why}"
    if auto is not None:
        estimate, at_zero = auto.estimate, auto.residual_without_rad
        section.update(estimate.as_dict())
        section["offset_s"] = 0.0
        section["estimated_offset_s"] = float(estimate.offset)
        section["max_dt_s"] = max_dt
        section["residual_without_rad"] = at_zero if math.isfinite(at_zero) else None
        residual = estimate.residual_rad
        if auto.applied:
            from axxb_cli import checks

            checks.refuse_offset(a, b, estimate.offset, streams.options)
            more_warnings, more_notes, entries = checks.sort_ambiguity(a, b, estimate, max_dt)
            section.update(entries)
            section["warnings"] = more_warnings
            notes.extend(more_notes)
            b = sync.shift_stream(b, estimate.offset)
            section["applied"] = True
            section["offset_s"] = float(estimate.offset)
            section["total_offset_s"] = given + float(estimate.offset)
            warnings.extend(more_warnings)
            total = (
                f"; {format_seconds(given + estimate.offset)} with {both_spellings('time_offset')}"
                if given
                else ""
            )
            notes.append(
                f"clock offset {format_seconds(estimate.offset)} added to B's stamps{total} "
                f"(sync auto: angular-speed correlation {estimate.correlation:.2f}, pair "
                f"residual {_degrees(residual)}, {_degrees(at_zero)} without)"
            )
        else:
            reason = (
                f"the estimated clock offset {format_seconds(estimate.offset)} does not pair "
                f"the streams better than no shift (kronecker rotation residual "
                f"{_degrees(residual)} vs {_degrees(at_zero)}): none applied"
            )
            if estimate.warnings:
                reason += f" ({'; '.join(estimate.warnings)})"
            if estimate.warnings or explicit:
                warnings.append(
                    f"{reason}; pass {both_spellings('time_offset')} if the clocks differ"
                )
            else:
                notes.append(reason)
    elif explicit:
        warnings.append(
            f"{reason}; no offset applied (pass {both_spellings('time_offset')} if the clocks "
            "differ)"
        )
    if reason is not None:
        section["note"] = reason
    section = {key: section[key] for key in SYNC_KEY_ORDER if key in section} | section
    if "warnings" in section:  # the estimate's warnings last
        section["warnings"] = section.pop("warnings")
    out = dataclasses.replace(
        streams,
        b=b,
        warnings=[*streams.warnings, *warnings],
        notes=[*streams.notes, *notes],
    )
    return out, section


def prepare(streams: Prepared) -> Prepared:
    """Outlier rejection and clock sync as the options ask; the output sections.

    Pose streams: ``robust`` (default on) and ``sync`` (default auto), in that order
    (outliers would disturb the offset estimate). Motion files: nothing here; with an
    explicit ``robust`` the motion sets are trimmed when they are made
    (:func:`motion_sets`). ``sync='auto'`` on motion files is an error: their rows have
    no time.
    """
    from axxb_cli.core.interpolate import shared_quaternions

    if streams.kind == "poses":
        # the outlier test and the sync convert the same streams' rotations: once
        with shared_quaternions():
            return _prepare(streams)
    return _prepare(streams)


def _prepare(streams: Prepared) -> Prepared:
    """The steps of :func:`prepare`."""
    from axxb_cli.core.sync import not_a_trajectory

    options = streams.options
    if streams.kind == "motions":
        if options.sync == "auto":
            raise SyncError(
                f"{streams.a.source or 'A'} and {streams.b.source or 'B'} hold motions, whose "
                f"rows carry no time: {option('sync', 'auto')} needs pose streams"
            )
        return dataclasses.replace(streams, trim_motions=bool(options.robust))
    sections: dict[str, Any] = {}
    not_trajectories = {"a": not_a_trajectory(streams.a), "b": not_a_trajectory(streams.b)}
    trajectories = not any(not_trajectories.values())
    streams = dataclasses.replace(streams, trajectories=trajectories)
    if options.robust is False:
        sections["robust"] = {"mode": "off"}
    else:
        streams, sections["robust"] = _reject_outliers(
            streams, options.robust is True, not_trajectories
        )
    if options.sync == "off":
        given = float(options.time_offset or 0.0)
        sections["sync"] = {
            "mode": "off",
            "applied": False,
            "offset_s": 0.0,
            "time_offset_s": given,
            "total_offset_s": given,
        }
        if trajectories:
            from axxb_cli import checks

            streams = checks.offset_without_sync(streams, sync_max_dt(streams))
    else:
        streams, sections["sync"] = _synchronise(streams, options.sync == "auto", not_trajectories)
    # the output lists sync before robust (the order the user reads them in)
    ordered = {"sync": sections["sync"], "robust": sections["robust"]}
    return dataclasses.replace(streams, sections={**streams.sections, **ordered})


# --------------------------------------------------------------------------- step 3


def motion_sets(streams: Prepared, needs_correspondence: bool) -> Any:
    """The motion sets for one solver (a :class:`~axxb_cli.core.motions.MotionSets`)."""
    from axxb_cli.core import robust
    from axxb_cli.core.motions import MotionSets, build_motions, paired_motions

    a, b, options = streams.a, streams.b, streams.options
    if streams.kind == "motions":
        info: dict[str, Any] = {"construction": "given", "n_a": len(a), "n_b": len(b)}
        if needs_correspondence:
            info["pairs"] = "row order"
        sets = MotionSets(a.poses, b.poses, info)
        if not streams.trim_motions:
            return sets
        # kronecker pairs row i of A with row i of B: drop a pair when either is cut
        if needs_correspondence:
            return robust.trim_motion_pairs(sets)
        return robust.trim_motion_sets(sets)
    if needs_correspondence:
        return paired_motions(a, b, options.pairing_max_dt, options.motions)
    return build_motions(a, b, options.motions)


def solve_prepared(streams: Prepared, method: str) -> tuple[Any, Any]:
    """(Result, MotionSets) for one method on the prepared streams."""
    from axxb_cli.core.solvers import SOLVERS, solve

    spec = SOLVERS[method]
    sets = motion_sets(streams, spec.needs_correspondence)
    try:
        result = solve(sets.A, sets.B, method, streams.options.fit, t_a=sets.t_a, t_b=sets.t_b)
    except AxxbError as err:
        err.message = f"A = {streams.a.name}, B = {streams.b.name}: {err.message}"
        err.args = (err.message,)
        raise
    return result, sets


def motion_robust_section(sets: Any) -> dict[str, Any] | None:
    """The ``robust`` section for trimmed motion files (counts from ``info["rejected"]``)."""
    from axxb_cli.core import robust

    rejected = sets.info.get("rejected")
    if not isinstance(rejected, dict):
        return None
    section: dict[str, Any] = {"mode": "mahalanobis"}
    for label in ("a", "b"):
        section[label] = {
            "method": "mahalanobis",
            "threshold": robust.TRIM_FACTOR,
            "rejected": int(rejected.get(label, 0)),
            "kept": int(sets.info.get(f"n_{label}", 0)),
        }
    if "pairs" in rejected:
        section["pairs_rejected"] = int(rejected["pairs"])
    return section


# --------------------------------------------------------------------------- names


def frame_names(streams: Prepared) -> dict[str, str | None]:
    """X's parent (hand) and child (eye) frames and the streams' reference frames.

    A pose of CHILD in PARENT inverted is a pose of PARENT in CHILD, so inversion swaps
    which name is the body. ``hand_frame`` / ``eye_frame`` override the names.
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
        "hand": streams.options.hand_frame or out["a_body"],
        "eye": streams.options.eye_frame or out["b_body"],
        "a_reference": out["a_reference"],
        "b_reference": out["b_reference"],
    }


def input_summary(streams: Prepared) -> dict[str, Any]:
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


# --------------------------------------------------------------------------- step 4


def bootstrap_count(streams: Prepared) -> int:
    """``bootstrap``, else DEFAULT_BOOTSTRAP for recordings, 0 otherwise.

    Recordings are pose streams that are sampled trajectories (:func:`prepare` decides);
    motion files and pose streams of independent draws (simulated logs) get no bootstrap
    unless asked for: there the time-block scheme does not apply, and the independent
    scheme on a few dozen motions mostly reports how unstable Eqs. (19)-(21) are for
    such small sets.
    """
    requested = streams.options.bootstrap
    if requested is not None:
        return requested
    return DEFAULT_BOOTSTRAP if streams.kind == "poses" and streams.trajectories else 0


def check_bootstrap_scheme(streams: Prepared) -> None:
    """The time-block scheme needs times: refuse it on motion files before solving."""
    options = streams.options
    if options.bootstrap and options.bootstrap_scheme == "blocks" and streams.kind == "motions":
        raise UsageError(
            f"{streams.a.source or 'A'} and {streams.b.source or 'B'} hold motions without "
            "times: the time-block bootstrap needs pose streams",
            hint=f"use {option('bootstrap_scheme', 'independent')}",
        )


def bootstrap_scheme(streams: Prepared) -> str:
    """``bootstrap_scheme``, else ``blocks`` for sampled trajectories, else ``independent``.

    Blocks of time are stretches of one trajectory seen by both streams; independent
    draws (motion files, simulated logs) have no such stretches, and when some of their
    B lost their partner (scrambled) shared block weights would give A and B different
    distributions. Independent resampling of A and B is the right scheme there.
    """
    if streams.options.bootstrap_scheme is not None:
        return streams.options.bootstrap_scheme
    return "blocks" if streams.kind == "poses" and streams.trajectories else "independent"


def bootstrap_section(
    sets: Any,
    result: Any,
    n_resamples: int,
    seed: int,
    scheme: str,
    unit: str | None = None,
    progress: Any = None,
) -> tuple[Any, dict[str, Any], list[str], list[str]]:
    """(Uncertainty or None, ``uncertainty`` section, warnings, summary) of the bootstrap.

    A bootstrap that fails (too few resamples solvable) does not fail the run: X stands,
    and the section holds the reason. ``unit``: the input's length unit for the summary;
    ``progress``: a callable taking the number of replicates done (where supported).
    """
    from axxb_cli.core import uncertainty

    try:
        spread = uncertainty.bootstrap(
            sets.A,
            sets.B,
            result.X,
            method=result.method,
            n_resamples=n_resamples,
            seed=seed,
            scheme=scheme,
            t_a=sets.t_a,
            t_b=sets.t_b,
            fit=result.fit or "likelihood",
            progress=progress,
        )
    except AxxbError as err:
        message = " ".join(err.render(both_spellings).split())
        section = {"resamples": n_resamples, "seed": seed, "error": message}
        return None, section, [f"no uncertainty: {message}"], []
    section = spread.as_dict()
    summary = uncertainty_summary(spread, f"bootstrap resamples, {spread.scheme}", unit)
    return spread, section, list(spread.warnings), [summary]


def uncertainty_summary(spread: Any, how: str, unit: str | None) -> str:
    """The one-line summary of an uncertainty (stderr): std and p95 of rotation (deg) and
    translation (``unit``, else the input's length unit); ``how`` names the resampling."""
    rot_p95 = spread.rotation_percentiles_deg[95.0]
    trans_p95 = spread.translation_percentiles[95.0]
    summary = (
        f"uncertainty ({spread.n_resamples} {how}): rotation "
        f"{spread.rotation_std_deg:.3g} deg std (p95 {rot_p95:.3g} deg), translation "
        f"{format_length(spread.translation_std)} {unit or ''} std (p95 "
        f"{format_length(trans_p95)} {unit or ''})"
        + ("" if unit else ", in the input's length unit")
    )
    return " ".join(summary.replace(" )", ")").split())

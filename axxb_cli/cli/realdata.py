"""The real-data steps of ``axxb solve`` and ``axxb compare A B`` (docs/real-data.md).

Between reading the streams (:func:`axxb_cli.cli.pipeline.read_streams`) and making
motions, :func:`prepare` runs, on pose streams:

1. outlier rejection (``--robust``, default on):
   :func:`axxb_cli.core.robust.reject_temporal_outliers` on each stream;
2. clock sync (``--sync auto``, the default): :func:`axxb_cli.core.sync.estimate_offset`,
   polished by :func:`axxb_cli.core.sync.refine_offset`, then B's stamps are shifted by
   the offset (after ``--time-offset``). The offset is applied only when its
   time-aligned pairs fit better (kronecker's rotation residual) than the pairs without a
   shift; otherwise none is applied and the output's ``sync.note`` says why.

After solving, :func:`bootstrap_section` adds the bootstrap uncertainty
(:func:`axxb_cli.core.uncertainty.bootstrap`, ``--bootstrap N``): by default 200
resamples of time blocks for recordings, none for motion files and independent draws
(:func:`bootstrap_count`, :func:`bootstrap_scheme`).

Neighbour predictions and angular-speed correlation mean something only on a *sampled
trajectory*, poses taken densely along a continuous motion. Independent draws (the
paper's generators, as in the logs of ``axxb simulate --format mcap``) are not one; there
both steps are skipped, with a note in the output, and such files solve exactly as they
would without them (the test is :func:`axxb_cli.core.sync.not_a_trajectory`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from axxb_cli.cli.options import DEFAULT_BOOTSTRAP
from axxb_cli.cli.pipeline import Streams
from axxb_cli.errors import AxxbError

#: Rejected outliers are a note on stderr; more than this fraction of a stream, a warning.
MANY_OUTLIERS = 0.05


# --------------------------------------------------------------------------- formatting


def format_seconds(value: float) -> str:
    """A signed duration: milliseconds below one second, else seconds."""
    if abs(value) < 1.0:
        return f"{value * 1e3:+.1f} ms"
    return f"{value:+.3f} s"


def format_length(value: float) -> str:
    """A length in the input's unit, three significant digits."""
    return f"{value:.3g}"


# --------------------------------------------------------------------------- outliers


def _reject_outliers(
    streams: Streams, explicit: bool, not_trajectories: dict[str, str | None]
) -> tuple[Streams, dict[str, Any]]:
    """Temporal outlier rejection on both pose streams (see the module docstring).

    ``not_trajectories``: per stream label, why it is not a sampled trajectory (None
    when it is one); such a stream is not tested.
    """
    from axxb_cli.core import robust

    section: dict[str, Any] = {"mode": "temporal"}
    warnings: list[str] = []
    notes: list[str] = []
    cleaned = []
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
                warnings.append(f"{reason}; outlier rejection (--robust) skipped for it")
            cleaned.append(stream)
            continue
        clean, rejection = robust.reject_temporal_outliers(stream)
        section[label] = rejection.as_dict()
        if rejection.n_rejected:
            message = (
                f"{stream.name}: {rejection.n_rejected} of {len(stream)} poses rejected as "
                f"isolated outliers (deviation from their neighbours > {rejection.threshold:g} x "
                "the stream's median); --no-robust keeps them"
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
        ),
        section,
    )


# --------------------------------------------------------------------------- clock sync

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


def sync_max_dt(streams: Streams) -> float:
    """Pairing tolerance of the sync and the time-aligned answer.

    ``--max-dt`` when given, else :func:`axxb_cli.core.sync.default_max_dt` (three
    sample periods of the denser stream).
    """
    from axxb_cli.core import sync

    if streams.options.max_dt is not None:
        return float(streams.options.max_dt)
    return sync.default_max_dt(streams.a, streams.b)


def _degrees(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{math.degrees(value):.2f} deg"


def _synchronise(
    streams: Streams, explicit: bool, not_trajectories: dict[str, str | None]
) -> tuple[Streams, dict[str, Any]]:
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
            reason = f"the clock offset could not be estimated: {' '.join(str(err).split())}"
    if auto is not None:
        estimate, at_zero = auto.estimate, auto.residual_without_rad
        section.update(estimate.as_dict())
        section["offset_s"] = 0.0
        section["estimated_offset_s"] = float(estimate.offset)
        section["max_dt_s"] = max_dt
        section["residual_without_rad"] = at_zero if math.isfinite(at_zero) else None
        residual = estimate.residual_rad
        if auto.applied:
            b = sync.shift_stream(b, estimate.offset)
            section["applied"] = True
            section["offset_s"] = float(estimate.offset)
            section["total_offset_s"] = given + float(estimate.offset)
            warnings.extend(estimate.warnings)
            total = (
                f"; {format_seconds(given + estimate.offset)} with --time-offset" if given else ""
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
                warnings.append(f"{reason}; pass --time-offset if the clocks differ")
            else:
                notes.append(reason)
    elif explicit:
        warnings.append(f"{reason}; no offset applied (pass --time-offset if the clocks differ)")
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


# --------------------------------------------------------------------------- prepare


def prepare(streams: Streams) -> Streams:
    """Outlier rejection and clock sync as the options ask; the output sections.

    Pose streams: ``--robust`` (default on) and ``--sync`` (default auto), in that order
    (outliers would disturb the offset estimate). Motion files: nothing here; with an
    explicit ``--robust`` the motion sets are trimmed when they are made
    (:func:`axxb_cli.cli.pipeline.trim_motion_sets`). ``--sync auto`` on motion files is
    an error: their rows have no time.
    """
    options = streams.options
    if streams.kind == "motions":
        if options.sync == "auto":
            raise AxxbError(
                f"{streams.a.source} and {streams.b.source} hold motions, whose rows carry no "
                "time: --sync auto needs pose streams"
            )
        return dataclasses.replace(streams, trim_motions=bool(options.robust))
    sections: dict[str, Any] = {}
    from axxb_cli.core.sync import not_a_trajectory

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
    else:
        streams, sections["sync"] = _synchronise(streams, options.sync == "auto", not_trajectories)
    # the output lists sync before robust (the order the user reads them in)
    ordered = {"sync": sections["sync"], "robust": sections["robust"]}
    return dataclasses.replace(streams, sections={**streams.sections, **ordered})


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


# --------------------------------------------------------------------------- bootstrap


def bootstrap_count(requested: int | None, streams: Streams) -> int:
    """--bootstrap N, else DEFAULT_BOOTSTRAP for recordings, 0 otherwise.

    Recordings are pose streams that are sampled trajectories (:func:`prepare` decides);
    motion files and pose streams of independent draws (simulated logs) get no bootstrap
    unless asked for: there the time-block scheme does not apply, and the independent
    scheme on a few dozen motions mostly reports how unstable Eqs. (19)-(21) are for
    such small sets.
    """
    if requested is not None:
        return requested
    return DEFAULT_BOOTSTRAP if streams.kind == "poses" and streams.trajectories else 0


def check_bootstrap_scheme(streams: Streams, scheme: str | None, n_resamples: int) -> None:
    """The time-block scheme needs times: refuse it on motion files before solving."""
    if n_resamples and scheme == "blocks" and streams.kind == "motions":
        raise AxxbError(
            f"{streams.a.source} and {streams.b.source} hold motions without times: the "
            "time-block bootstrap needs pose streams; use --bootstrap-scheme independent"
        )


def bootstrap_scheme(streams: Streams, scheme: str | None) -> str:
    """--bootstrap-scheme, else ``blocks`` for sampled trajectories, else ``independent``.

    Blocks of time are stretches of one trajectory seen by both streams; independent
    draws (motion files, simulated logs) have no such stretches, and when some of their
    B lost their partner (scrambled) shared block weights would give A and B different
    distributions. Independent resampling of A and B is the right scheme there.
    """
    if scheme is not None:
        return scheme
    return "blocks" if streams.kind == "poses" and streams.trajectories else "independent"


def bootstrap_section(
    sets: Any,
    result: Any,
    n_resamples: int,
    seed: int,
    scheme: str | None,
) -> tuple[dict[str, Any], list[str], list[str]]:
    """(``uncertainty`` section, warnings, stderr summary) of the bootstrap.

    A bootstrap that fails (too few resamples solvable) does not fail the run: X stands,
    and the section holds the reason.
    """
    from axxb_cli.core import uncertainty

    try:
        spread = uncertainty.bootstrap(
            sets.A,
            sets.B,
            result.X,
            result.method,
            n_resamples,
            seed,
            scheme,
            sets.t_a,
            sets.t_b,
            fit=result.fit or "likelihood",
        )
    except AxxbError as err:
        message = " ".join(str(err).split())
        section = {"resamples": n_resamples, "seed": seed, "error": message}
        return section, [f"no uncertainty: {message}"], []
    section = spread.as_dict()
    rot_p95 = spread.rotation_percentiles_deg[95.0]
    trans_p95 = spread.translation_percentiles[95.0]
    summary = (
        f"uncertainty ({spread.n_resamples} bootstrap resamples, {spread.scheme}): rotation "
        f"{spread.rotation_std_deg:.3g} deg std (p95 {rot_p95:.3g} deg), translation "
        f"{format_length(spread.translation_std)} std (p95 {format_length(trans_p95)}), "
        "in the input's length unit"
    )
    return section, list(spread.warnings), [summary]

"""Checks for the user's common silent mistakes, as warnings, findings and errors.

* :func:`orientation_step`: a forgotten (or extra) ``invert_a`` / ``invert_b``
  (:mod:`axxb_cli.core.orientation` tests the four choices); a warning that names the
  exact fix and a :class:`~axxb_cli.verdict.Finding` of level ``unusable``, or with
  ``orient='auto'`` the fix applied and reported.
* :func:`refuse_same_source`: A and B read from the same source (same file, topic and
  frames), e.g. a bag with /tf and one pose topic when ``--a-frames`` was forgotten: a
  UsageError listing the other candidates in the file.

Messages name options both as the CLI's flags and as keywords (``--invert-b``
(``invert_b=True``)), since warnings are plain text read by both.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError, UsageError, both_spellings, flag_option
from axxb_cli.pipeline import Prepared
from axxb_cli.verdict import Finding

#: Output key of the check's section.
SECTION = "orientation"


def flagged(
    streams: Prepared, finding: Finding, sections: dict[str, Any] | None = None
) -> Prepared:
    """``streams`` with the finding, its reason as a warning, and ``sections`` added."""
    return dataclasses.replace(
        streams,
        warnings=[*streams.warnings, finding.reason],
        findings=[*streams.findings, finding],
        sections={**streams.sections, **(sections or {})},
    )


def _flag_change(stream: str, given: bool) -> str:
    """``add --invert-b (invert_b=True)`` / ``drop --invert-a (invert_a=False)``."""
    verb = "drop" if given else "add"
    return f"{verb} --invert-{stream} (invert_{stream}={not given})"


def _fix_text(flip: tuple[bool, bool], given: tuple[bool, bool], options: Any = None) -> str:
    """The change that flips the inversions ``flip`` of those ``given``, in the options the
    user gave: the setup words (``--setup`` / ``--b-measures``) when the rig was described
    by them, else the raw ``--invert-a`` / ``--invert-b``."""
    words = _setup_words(flip, given, options)
    if words is not None:
        return words
    parts = [_flag_change(s, g) for s, f, g in zip("ab", flip, given, strict=True) if f]
    return " and ".join(parts)


def _fixed_setup(flip: tuple[bool, bool], given: tuple[bool, bool]) -> tuple[str, str]:
    """(setup, b_measures) whose inversions are ``given`` flipped by ``flip``."""
    invert_a, invert_b = given[0] != flip[0], given[1] != flip[1]
    return ("eye-to-hand" if invert_a else "eye-in-hand"), ("target" if invert_b else "eye")


def _setup_words(flip: tuple[bool, bool], given: tuple[bool, bool], options: Any) -> str | None:
    """``use --setup eye-in-hand (setup='eye-in-hand') instead of eye-to-hand`` (and / or
    ``--b-measures``), or None when the rig was not described by the setup words."""
    if options is None or getattr(options, "setup", None) is None:
        return None
    setup, measures = _fixed_setup(flip, given)
    parts = []
    if setup != options.setup:
        parts.append(f"{both_spellings('setup', setup)} instead of {options.setup}")
    if measures != options.b_measures:
        parts.append(f"{both_spellings('b_measures', measures)} instead of {options.b_measures}")
    return "use " + " and ".join(parts)


#: Words of a frame name that names the robot's or the world's fixed frame.
BASE_WORDS = ("base", "world", "map", "odom")


def _reversed_frames_hint(streams: Prepared, flip: tuple[bool, bool]) -> str:
    """``; if the frames are reversed by mistake, give --a-frames base_link:tool0 ...``
    when a stream to be flipped is a TF chain whose child, not its parent, names a fixed
    frame (``--a-frames tool0:base_link``): reversing the frames is then the fix to make,
    rather than the setup word that flips the same stream (the adversarial pass: the
    setup word gave the right numbers under a wrong description of X)."""
    hints = []
    for name, stream, flipped in (("a", streams.a, flip[0]), ("b", streams.b, flip[1])):
        if not flipped or not stream.frames or ":" not in stream.frames:
            continue
        parent, child = stream.frames.split(":", 1)
        if any(w in child.lower() for w in BASE_WORDS) and not any(
            w in parent.lower() for w in BASE_WORDS
        ):
            hints.append(both_spellings(f"{name}_frames", f"{child}:{parent}"))
    if not hints:
        return ""
    return (
        f"; the chain's frames look reversed (a fixed frame as the child): if so, give "
        f"{' and '.join(hints)} instead"
    )


def _deg(value: float) -> str:
    return "inf" if not math.isfinite(value) else f"{math.degrees(value):.2f} deg"


def _reference_frame(stream: PoseStream) -> str | None:
    """The frame a stream's poses are given in, as read (before any inversion)."""
    if stream.frames and ":" in stream.frames:
        return stream.frames.split(":", 1)[0]
    return stream.frame_id


def _section(test: Any, given: tuple[bool, bool], mode: str) -> dict[str, Any]:
    from axxb_cli.core.orientation import finite_or_none, residuals_as_choices

    choices = residuals_as_choices(test, given)
    section: dict[str, Any] = {
        "mode": mode,
        "basis": test.basis,
        "given": {"invert_a": given[0], "invert_b": given[1]},
        "residuals": [
            {
                "invert_a": ia,
                "invert_b": ib,
                "residual_deg": finite_or_none(math.degrees(value)),
            }
            for (ia, ib), value in sorted(choices.items())
        ],
        "mistaken": bool(test.mistaken),
        "applied": False,
    }
    if test.basis == "pairs":
        section["pairs"] = test.n_pairs
    if test.reason:
        section["note"] = f"unpaired test: {test.reason}"
    return section


def orientation_step(streams: Prepared, redo: Callable[[Any], Prepared] | None = None) -> Prepared:
    """The orientation check on prepared pose streams (after outliers and sync).

    ``redo(options)``: re-runs condition and prepare with other options (``orient='auto'``
    re-prepares the streams with the inversions that fit, since the clock sync's
    refinement depends on them). Returns the streams with the warning, finding, note and
    ``orientation`` section added.
    """
    from axxb_cli.core import orientation
    from axxb_cli.pipeline import sync_max_dt

    options = streams.options
    if streams.kind != "poses":
        return streams
    refuse_still(streams.a, streams.b)
    given = (bool(options.invert_a), bool(options.invert_b))
    try:
        max_dt = sync_max_dt(streams)
    except AxxbError:  # too short to have a median period: nothing to test
        return streams
    test = orientation.check_orientation(
        streams.a,
        streams.b,
        max_dt,
        paired=streams.trajectories,
        construction=options.motions,
        fit=options.fit,
    )
    section = _section(test, given, options.orient)
    misread = _quat_order_step(streams, given, max_dt, section)
    if misread is not None:
        return misread
    if not test.mistaken:
        warnings = list(streams.warnings)
        reference = _reference_frame(streams.b)
        if test.confirmed and not given[1] and orientation.looks_like_camera(reference):
            warnings.append(
                f"B's poses are given in a camera frame ({reference}: a detector's pose of "
                "what the camera sees) and are not inverted, so X is the pose of the observed "
                "target or marker, not of the camera; for the camera's pose "
                f"{_fix_text((True, True), given, options)} (fits alike: docs/conventions.md)"
            )
        return dataclasses.replace(
            streams, warnings=warnings, sections={**streams.sections, SECTION: section}
        )
    flip = orientation.preferred_fix(given, _reference_frame(streams.b))
    other = (not flip[0], not flip[1])
    fixed = (given[0] != flip[0], given[1] != flip[1])
    basis = (
        "median time-aligned pair residual (X by kronecker)"
        if test.basis == "pairs"
        else "Eq. (17) rotation residual (batch, unpaired)"
    )
    numbers = (
        f"{basis} {_deg(test.residuals[flip])} against {_deg(test.given)} as given; "
        f"threshold {orientation.MISTAKE_RATIO:g} x"
    )
    alternative = (
        f"{_fix_text(other, given, options)} fits alike but solves the dual problem (its X "
        "relates "
        "the streams' other frames: docs/conventions.md)"
    )
    section["best"] = {"invert_a": fixed[0], "invert_b": fixed[1]}
    if options.orient == "auto" and redo is not None:
        # the setup words set the inversions: the fix replaces them by the raw choice
        if options.setup is not None:  # the setup words that fit, as the user described it
            setup, measures = _fixed_setup(flip, given)
            fixed_options = options.replace(
                setup=setup, b_measures=measures, invert_a=False, invert_b=False
            )
        else:
            fixed_options = options.replace(invert_a=fixed[0], invert_b=fixed[1])
        redone = redo(fixed_options)
        section["applied"] = True
        message = (
            f"orient auto: the inversions as given do not fit the data; applied: "
            f"{_fix_text(flip, given, options)} ({numbers}); {alternative}; put it in your "
            "command"
        )
        return dataclasses.replace(
            redone,
            warnings=[*redone.warnings, message],
            sections={**redone.sections, SECTION: section},
        )
    message = (
        f"the poses are the wrong way round for AX = XB: {_fix_text(flip, given, options)} "
        "fits far "
        f"better ({numbers}), so X as given is wrong; {alternative}; --orient auto "
        f"(orient='auto') applies the first{_reversed_frames_hint(streams, flip)}"
    )
    return flagged(streams, Finding("orientation", "unusable", message), {SECTION: section})


def _is_quaternion_csv(stream: PoseStream) -> bool:
    """A CSV stream of quaternion rows (EuRoC and matrix rows name their components)."""
    return stream.msgtype == "csv"


def _order_words(order: str) -> str:
    return " ".join(order)


def _quat_order_step(
    streams: Prepared, given: tuple[bool, bool], max_dt: float, section: dict[str, Any]
) -> Prepared | None:
    """The quaternion-order check (:func:`axxb_cli.core.orientation.check_quat_order`) on
    CSV streams: the prepared streams with a warning and an ``unusable`` finding when
    another component order fits far better, else None."""
    from axxb_cli.core import orientation

    csv = (_is_quaternion_csv(streams.a), _is_quaternion_csv(streams.b))
    if not any(csv) or not streams.trajectories:
        return None
    try:
        test = orientation.check_quat_order(streams.a, streams.b, max_dt, given, csv)
    except AxxbError:
        return None
    if not test.mistaken:
        return None
    best, as_read = test.best, test.given
    fixes: list[tuple[str, str]] = []
    what: list[str] = []
    for label, stream, order in zip("AB", (streams.a, streams.b), best.orders, strict=True):
        if order is None:
            continue
        other = "xyzw" if order == "wxyz" else "wxyz"
        what.append(
            f"{label} ({stream.source}) looks stored {_order_words(order)} but was read as "
            f"{_order_words(other)}"
        )
        # --quat-order applies to every CSV input: per stream when only one is misread
        per_stream = all(csv) and best.orders[0] != best.orders[1]
        flag = flag_option(f"{label.lower()}_quat_order" if per_stream else "quat_order", order)
        keyword = f"read_stream(..., quat_order='{order}')"
        if fixes and fixes[-1][0] == flag:  # both streams misread alike: one flag
            fixes[-1] = (flag, f"{keyword} for A and B")
        else:
            fixes.append((flag, f"{keyword} for {label}"))
    numbers = (
        f"median time-aligned translation residual {100 * best.translation:.1f} % of the "
        f"motions' translation against {100 * as_read.translation:.1f} % as read, rotation "
        f"{_deg(best.rotation)} against {_deg(as_read.rotation)}; threshold "
        f"{orientation.QUAT_MISTAKE_RATIO:g} x"
    )
    also = ""
    if best.flip[0] != best.flip[1]:
        flip = orientation.preferred_fix(given, _reference_frame(streams.b))
        also = f"; then also {_fix_text(flip, given, streams.options)}"
    read_with = " and ".join(f"{flag} ({keyword})" for flag, keyword in fixes)
    message = (
        f"the quaternions are read in the wrong component order: {' and '.join(what)}; read "
        f"that way the pairs fit AX = XB far better ({numbers}), so X as given is wrong "
        "(an inversion cannot fix it, nor --orient auto (orient='auto')); read with "
        f"{read_with}{also}"
    )
    section["quat_order"] = {
        "mistaken": True,
        "best": {"a": best.orders[0], "b": best.orders[1]},
        "translation_residual": orientation.finite_or_none(best.translation),
        "translation_residual_as_read": orientation.finite_or_none(as_read.translation),
    }
    return flagged(streams, Finding("orientation", "unusable", message), {SECTION: section})


# --------------------------------------------------------------------------- still streams

#: A pose stream whose rotations all stay within this angle (deg) of its median pose over
#: the time both streams cover does not move for AX = XB (a hand-eye recording turns by
#: tens of degrees; a static detector's noise is a fraction of a degree).
STILL_ROTATION_DEG = 1.0
#: ... when the other stream turns at least this many times as far, or does not move either.
STILL_RATIO = 10.0


def motion_range(stream: PoseStream, start: float, end: float) -> tuple[float, float]:
    """(rotation range in deg, translation range) of the poses within ``start`` ..
    ``end``: the largest angle and distance from the sample nearest the middle."""
    import numpy as np

    from axxb_cli.core import se3

    keep = (stream.t >= start) & (stream.t <= end)
    poses = stream.poses[keep] if keep.any() else stream.poses
    if poses.shape[0] == 0:
        return 0.0, 0.0
    middle = poses[poses.shape[0] // 2]
    relative = np.swapaxes(middle[:3, :3], 0, 1)[None] @ poses[:, :3, :3]
    angles = se3.rotation_angle(relative)
    distances = np.linalg.norm(poses[:, :3, 3] - middle[:3, 3], axis=1)
    return float(np.degrees(np.max(angles))), float(np.max(distances))


def refuse_still(a: PoseStream, b: PoseStream) -> None:
    """DegenerateMotionError naming the stream that does not move (a static topic or
    frame chosen by mistake), with both streams' ranges, instead of "0 motions"."""
    from axxb_cli.errors import DegenerateMotionError

    if len(a) == 0 or len(b) == 0:
        return
    start, end = max(a.t[0], b.t[0]), min(a.t[-1], b.t[-1])
    if end <= start:
        start, end = -math.inf, math.inf
    ranges = {label: motion_range(s, start, end) for label, s in (("A", a), ("B", b))}
    rotation = {label: r[0] for label, r in ranges.items()}
    still = [label for label in "AB" if rotation[label] < STILL_ROTATION_DEG]
    if not still:
        return
    if len(still) == 1:
        other = "B" if still[0] == "A" else "A"
        if rotation[other] < STILL_RATIO * max(rotation[still[0]], 1e-9):
            return
    streams = {"A": a, "B": b}

    def described(label: str) -> str:
        turn, shift = ranges[label]
        return (
            f"{label} ({streams[label].name}) turns by {turn:.3g} deg at most and moves by "
            f"{shift:.3g} (input unit)"
        )

    moving = [label for label in "AB" if label not in still]
    contrast = f", while {described(moving[0])}" if moving else ""
    subject = " and ".join(f"stream {label}" for label in still)
    verb = "does" if len(still) == 1 else "do"
    sources = sorted({streams[label].source for label in still if streams[label].source})
    inspect = (
        " with " + " and ".join(f"`axxb inspect {source}`" for source in sources) if sources else ""
    )
    raise DegenerateMotionError(
        f"{subject} {verb} not move: {'; '.join(described(label) for label in still)} over the "
        f"time both streams cover{contrast}; AX = XB needs both to follow the same rigid "
        f"motion: a static topic or frame pair chosen by mistake? Check the topics and "
        f"frames{inspect}"
    )


# --------------------------------------------------------------------------- same source


def same_source(a: PoseStream, b: PoseStream) -> bool:
    """Whether A and B are one stream: the same object, or the same source, topic and
    frames (and kind)."""
    if a is b:
        return True
    if not a.source or not b.source:
        return False
    try:
        same_file = Path(a.source).resolve() == Path(b.source).resolve()
    except OSError:
        same_file = a.source == b.source
    return same_file and (a.topic, a.frames, a.kind) == (b.topic, b.frames, b.kind)


def same_content(a: PoseStream, b: PoseStream) -> bool:
    """Whether A and B hold equal stamps and poses (bit for bit)."""
    import numpy as np

    if len(a) != len(b) or len(a) == 0:
        return False
    return bool(np.array_equal(a.t, b.t) and np.array_equal(a.poses, b.poses))


def candidates(source: str) -> str:
    """The other streams a log offers: its pose topics and TF frames (io inspect)."""
    from axxb_cli.io.reader import describe_source
    from axxb_cli.io.tf import list_names

    try:
        described = describe_source(source)
    except AxxbError:
        return ""
    parts = []
    topics = [t["name"] for t in described.get("topics", []) if t.get("kind") == "pose"]
    if topics:
        parts.append(f"pose topics {list_names(topics)}")
    tf = described.get("tf")
    if tf and tf.get("frames"):
        parts.append(f"TF frames {list_names(list(tf['frames']))}")
    return "; ".join(parts)


def refuse_same_source(a: PoseStream, b: PoseStream) -> None:
    """UsageError when A and B are the same stream (see the module docstring), or hold
    the same poses at the same stamps (one file copied under two names)."""
    if not same_source(a, b):
        if same_content(a, b):
            raise UsageError(
                f"A ({a.name}) and B ({b.name}) hold the same {len(a)} poses at the same "
                "stamps (one recording under two names?): AX = XB needs the hand's and the "
                "eye's poses; give the other stream's file"
            )
        return
    if not a.source:
        raise UsageError(
            "A and B are the same stream object: AX = XB needs the hand's and the eye's "
            "poses; pass two streams"
        )
    from axxb_cli.io.reader import detect_format

    what = "AX = XB needs two different streams"
    try:
        fmt = detect_format(a.source)
    except AxxbError:  # an in-memory stream named after a file that is not there
        fmt = "csv"
    if fmt == "csv":
        raise UsageError(f"A and B are both {a.name}: {what}; give the other stream's file")
    listed = candidates(a.source)
    offer = f"; the file has {listed}" if listed else ""
    raise UsageError(
        f"A and B are both {a.name}: {what} (one topic read for both, e.g. --a-frames "
        "forgotten on a log with /tf and one pose topic); give A with --a-frames "
        f"PARENT:CHILD or --a-topic TOPIC (frames= / topic= of read_stream){offer}"
    )


__all__ = ["orientation_step", "refuse_same_source", "same_source"]


# --------------------------------------------------------------------------- sync honesty

#: The second correlation peak is a real ambiguity when its pairs' residual is at most
#: this many times the chosen offset's. Measured on the realistic recordings
#: (tests/recordings.py, seeds 0-5, both cameras, 45 s): the second peak of a smooth, aperiodic
#: motion is the main peak's flank and pairs 5.8-10.1 times worse; a periodic motion's
#: second peak (tests/test_silent_mistakes.py: 4 s period, 1 % aperiodic) pairs 1.19 times as well.
AMBIGUITY_RESIDUAL_RATIO = 2.0
#: An applied offset may not remove more than this fraction of the time both streams
#: cover before the shift.
MAX_OVERLAP_LOSS = 0.5


def overlap_seconds(a: PoseStream, b: PoseStream) -> float:
    """Seconds both streams cover (0 when they do not overlap)."""
    if len(a) == 0 or len(b) == 0:
        return 0.0
    return max(0.0, float(min(a.t[-1], b.t[-1]) - max(a.t[0], b.t[0])))


def refuse_offset(a: PoseStream, b: PoseStream, offset: float, options: Any) -> None:
    """SyncError when an estimated clock offset must not be applied silently.

    Refused: an offset that leaves less than half of the time both streams cover
    (:data:`MAX_OVERLAP_LOSS`), streams that never overlap, and an offset larger than
    ``max_offset`` (default :data:`axxb_cli.options.DEFAULT_MAX_OFFSET`).
    """
    from axxb_cli.core.sync import shift_stream
    from axxb_cli.errors import SyncError, option
    from axxb_cli.pipeline import format_seconds

    before = overlap_seconds(a, b)
    after = overlap_seconds(a, shift_stream(b, offset))
    estimated = f"the estimated clock offset {format_seconds(offset)}"
    fix = f"pass {option('time_offset')} SECONDS if you know the offset, or {option('sync', 'off')}"
    if before > 0 and after < (1.0 - MAX_OVERLAP_LOSS) * before:
        raise SyncError(
            f"{estimated} would leave {after:.1f} s of the {before:.1f} s both streams cover "
            "(more than half of the data dropped): more likely a periodic motion's wrong "
            f"correlation peak than the clocks' offset; {fix}"
        )
    bound = options.sync_max_offset
    if abs(offset) <= bound:
        return
    if before <= 0:
        raise SyncError(
            f"{a.name} and {b.name} never overlap in time ({a.t[0]:.3f} .. {a.t[-1]:.3f} s and "
            f"{b.t[0]:.3f} .. {b.t[-1]:.3f} s) and {estimated} exceeds {bound:g} s; two clocks "
            f"that far apart (epoch vs boot time?) need {option('time_offset')} SECONDS "
            f"(or {option('max_offset')} SECONDS to accept the estimate)"
        )
    raise SyncError(
        f"{estimated} exceeds the bound of {bound:g} s for an automatic offset: more likely a "
        f"periodic motion's wrong correlation peak than the clocks' offset; {fix}, or "
        f"{option('max_offset')} SECONDS to accept offsets that large"
    )


def sort_ambiguity(
    a: PoseStream, b: PoseStream, estimate: Any, max_dt: float
) -> tuple[list[str], list[str], dict[str, Any]]:
    """(warnings, notes, section entries) for the estimate's ambiguity.

    The correlation's second peak is tested on the pairs (kronecker residual, the best of
    the peak's grid offset and its two neighbours): a warning only when it pairs the
    streams nearly as well (:data:`AMBIGUITY_RESIDUAL_RATIO`), else a note.
    """
    from axxb_cli.core import sync
    from axxb_cli.pipeline import format_seconds

    ambiguous = [w for w in estimate.warnings if w.startswith(sync.AMBIGUOUS_MESSAGE)]
    others = [w for w in estimate.warnings if w not in ambiguous]
    second = float(estimate.second_offset)
    best = estimate.residual_rad
    if not ambiguous or not math.isfinite(second) or best is None:
        return list(estimate.warnings), [], {}
    step = float(estimate.grid_step)
    tried = {
        second + k * step: sync.pair_residual(a, b, second + k * step, max_dt) for k in (-1, 0, 1)
    }
    at_offset = min(tried, key=lambda k: tried[k])
    residual = tried[at_offset] if math.isfinite(tried[at_offset]) else None
    entries: dict[str, Any] = {
        "second_offset_s": float(at_offset),
        "second_residual_rad": None if residual is None else float(residual),
    }
    at = (
        f"another offset, {format_seconds(at_offset)}, correlates almost as well "
        f"({estimate.second_correlation:.2f} vs {estimate.correlation:.2f})"
    )
    pairs = f"pair residual {_deg(residual if residual is not None else math.inf)} vs {_deg(best)}"
    if residual is not None and residual <= AMBIGUITY_RESIDUAL_RATIO * best:
        entries["ambiguous"] = True
        message = (
            f"{sync.AMBIGUOUS_MESSAGE}: {at} and pairs the streams nearly as well ({pairs}); "
            "the motion may be periodic: check it or pass --time-offset (time_offset)"
        )
        return [*others, message], [], entries
    entries["ambiguous"] = False
    note = f"{at} but pairs the streams far worse ({pairs}): the offset is not ambiguous"
    return others, [note], entries


def swapped_streams(streams: Prepared) -> Prepared:
    """A warning and an ``unusable`` finding when A and B look exchanged.

    A is the hand (the robot's TF chain, base to tool), B the eye (a camera's detections).
    When A is a pose topic given in a camera frame and B a TF chain, the two were most
    likely given the wrong way round. The data cannot tell (AX = XB holds for the swapped
    pair with X^-1), so the answer is some other transform of the rig, depending on the
    inversions: the inverse of X, or with the setup words even the base's pose in the
    target (adversarial pass: 148-173 deg from the truth). Such an X must not be shipped,
    whatever its residuals: the verdict is unusable (exit status 3 by default).
    """
    from axxb_cli.core import orientation
    from axxb_cli.verdict import Finding

    a, b = streams.a, streams.b
    if not (a.topic and not a.frames and b.frames):
        return streams
    if not orientation.looks_like_camera(a.frame_id or ""):
        return streams
    message = (
        f"A ({a.name}) is a pose topic in a camera frame ({a.frame_id}) and B ({b.name}) a TF "
        "chain: A should be the hand (the robot's chain from the base to the tool) and B the "
        "camera's stream; with them exchanged X is not the camera's pose in the hand (the "
        "data cannot tell the two apart, the names can); give "
        f"{both_spellings('a_frames', b.frames or '')} and "
        f"{both_spellings('b_topic', a.topic)}"
    )
    return flagged(streams, Finding("streams", "unusable", message))


#: ``sync="off"`` on sampled trajectories: the clock-offset estimate is still computed, and
#: when it pairs the streams better than the stamps as given, is not ambiguous, and is at
#: least this many sample periods of the denser stream, the answer is doubtful. With the
#: clocks in step the estimate is within a fraction of a millisecond of zero (the
#: simulated recordings: 0.1 ms against a 5 ms period); on the realistic recording a
#: 35 ms offset left in place moves X by 7 times its noise (0.25 deg) while the pair
#: residual changes only from 0.70 to 0.62 deg, so the residual alone cannot decide.
UNSYNCED_MIN_PERIODS = 0.5


def offset_without_sync(streams: Prepared, max_dt: float) -> Prepared:
    """A warning and a ``doubtful`` finding when ``sync="off"`` leaves a clock offset.

    Runs :func:`axxb_cli.core.sync.auto_offset` as a check only (nothing is shifted); the
    warning names the offset, both pair residuals and the fix.
    """
    import numpy as np

    from axxb_cli.core import sync
    from axxb_cli.pipeline import format_seconds

    a, b = streams.a, streams.b
    try:
        auto = sync.auto_offset(a, b, max_dt)
    except AxxbError:
        return streams
    estimate, at_zero = auto.estimate, auto.residual_without_rad
    residual = estimate.residual_rad
    if not auto.applied or residual is None:
        return streams
    if estimate.warnings and sort_ambiguity(a, b, estimate, max_dt)[0]:
        return streams  # another offset pairs the streams nearly as well: no claim
    period = min(float(np.median(np.diff(a.t))), float(np.median(np.diff(b.t))))
    if abs(estimate.offset) < UNSYNCED_MIN_PERIODS * period:
        return streams
    total = f"{float(streams.options.time_offset or 0.0) + estimate.offset:.4f}"
    message = (
        f"with {both_spellings('sync', 'off')} the stamps are used as given, but the "
        f"angular speeds line up with B shifted by {format_seconds(estimate.offset)} "
        f"(correlation {estimate.correlation:.2f}; pair residual {math.degrees(residual):.2f}"
        f" deg shifted vs {math.degrees(at_zero):.2f} deg as given): the clocks seem to "
        f"differ and X is off by it; drop {both_spellings('sync', 'off')} (the default sync "
        f"estimates the offset) or pass {both_spellings('time_offset', total)}"
    )
    return flagged(streams, Finding("sync", "doubtful", message))

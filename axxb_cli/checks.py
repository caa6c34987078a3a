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
from axxb_cli.errors import AxxbError, UsageError
from axxb_cli.pipeline import Prepared
from axxb_cli.verdict import Finding

#: Output key of the check's section.
SECTION = "orientation"


def _flag_change(stream: str, given: bool) -> str:
    """``add --invert-b (invert_b=True)`` / ``drop --invert-a (invert_a=False)``."""
    verb = "drop" if given else "add"
    return f"{verb} --invert-{stream} (invert_{stream}={not given})"


def _fix_text(flip: tuple[bool, bool], given: tuple[bool, bool]) -> str:
    parts = [_flag_change(s, g) for s, f, g in zip("ab", flip, given, strict=True) if f]
    return " and ".join(parts)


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
    if not test.mistaken:
        return dataclasses.replace(streams, sections={**streams.sections, SECTION: section})
    flip = orientation.preferred_fix(given, _reference_frame(streams.b))
    other = (not flip[0], not flip[1])
    fixed = (given[0] != flip[0], given[1] != flip[1])
    basis = (
        "time-aligned pair residual (kronecker)"
        if test.basis == "pairs"
        else "Eq. (17) rotation residual (batch, unpaired)"
    )
    numbers = (
        f"{basis} {_deg(test.residuals[flip])} against {_deg(test.given)} as given; "
        f"threshold {orientation.MISTAKE_RATIO:g} x"
    )
    alternative = (
        f"{_fix_text(other, given)} fits alike but solves the dual problem (its X relates "
        "the streams' other frames: docs/conventions.md)"
    )
    section["best"] = {"invert_a": fixed[0], "invert_b": fixed[1]}
    if options.orient == "auto" and redo is not None:
        redone = redo(options.replace(invert_a=fixed[0], invert_b=fixed[1]))
        section["applied"] = True
        message = (
            f"orient auto: the inversions as given do not fit the data; applied: "
            f"{_fix_text(flip, given)} ({numbers}); {alternative}; put the flag in your "
            "command"
        )
        return dataclasses.replace(
            redone,
            warnings=[*redone.warnings, message],
            sections={**redone.sections, SECTION: section},
        )
    message = (
        f"the poses are the wrong way round for AX = XB: {_fix_text(flip, given)} fits far "
        f"better ({numbers}), so X as given is wrong; {alternative}; --orient auto "
        "(orient='auto') applies the first"
    )
    finding = Finding(check="orientation", level="unusable", reason=message)
    return dataclasses.replace(
        streams,
        warnings=[*streams.warnings, message],
        findings=[*streams.findings, finding],
        sections={**streams.sections, SECTION: section},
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


def refuse_same_source(a: PoseStream, b: PoseStream, describe: bool = True) -> None:
    """UsageError when A and B are the same stream (see the module docstring)."""
    if not same_source(a, b):
        return
    where = b.name or "the same array"
    if a is b and not a.source:
        raise UsageError(
            "A and B are the same stream object: AX = XB needs the hand's and the eye's "
            "poses; pass two streams"
        )
    listed = candidates(a.source) if describe else ""
    offer = f"; the file has {listed}" if listed else ""
    raise UsageError(
        f"A and B are both {where}: AX = XB needs two different streams (a topic read for "
        "both, e.g. --a-frames forgotten on a log with /tf and one pose topic); give A with "
        f"--a-frames PARENT:CHILD or --a-topic (frames= / topic=){offer}"
    )


__all__ = ["orientation_step", "refuse_same_source", "same_source"]

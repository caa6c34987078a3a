"""Every method on one recording, as ``axxb compare A B`` reports it.

:func:`compare_recordings` prepares the streams once (as :func:`axxb_cli.calibrate`
does), solves with each method, and on pose streams adds

* the *time-aligned* answer: pairs by time after the clock sync, kronecker
  (:func:`axxb_cli.core.sync.time_aligned_solution`), and each method's distance from it;
* the *stability* of each method: X of the first half of the recording against X of the
  second half (:func:`axxb_cli.core.motions.split_halves`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli import pipeline
from axxb_cli.answer import solve_streams
from axxb_cli.calibration import prepare_streams, resolve_options
from axxb_cli.errors import AxxbError, DegenerateMotionError, both_spellings
from axxb_cli.options import CalibrationOptions

#: Bootstrap resamples per method (compare only): of the pose pairs for paired answers,
#: of the motions for the batch methods.
COMPARE_RESAMPLES = 50


@dataclass
class Comparison:
    """Every method's answer on one pair of streams.

    Attributes:
        methods: per method, its output document (as ``axxb solve`` writes it, without
            the bootstrap) or ``{"error": message}``.
        transforms: per method that succeeded, its X (4, 4).
        aligned: the time-aligned answer and the distances from it (pose streams), or None.
        stability: the half-split X differences per method (pose streams), or None.
        warnings: the streams' warnings (reading, outliers, sync).
        notes: what the steps did.
        sections: the ``sync`` / ``robust`` sections of the prepared streams.
        choice: the automatic choice (:mod:`axxb_cli.choice`) on these streams, or None.
    """

    methods: dict[str, dict[str, Any]]
    transforms: dict[str, np.ndarray]
    aligned: dict[str, Any] | None
    stability: dict[str, Any] | None
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    sections: dict[str, Any] = field(default_factory=dict)
    #: The automatic choice on these streams (``method``, ``reason``, ``candidates``).
    choice: dict[str, Any] | None = None

    def differences(self) -> list[dict[str, Any]]:
        """Rotation (deg) and translation differences between every two methods' X."""
        from axxb_cli.io.report import pairwise_differences

        return pairwise_differences(self.transforms)

    def to_dict(self) -> dict[str, Any]:
        """The document of ``axxb compare A B -o all.json``."""
        document: dict[str, Any] = {"methods": self.methods, "differences": self.differences()}
        if self.choice is not None:
            document["choice"] = self.choice
        document.update(self.sections)
        if self.aligned is not None:
            document["aligned"] = self.aligned
            document["stability"] = self.stability
        return document


def compare_recordings(
    a: Any,
    b: Any,
    methods: list[str] | None = None,
    options: CalibrationOptions | None = None,
    truth: np.ndarray | None = None,
    **overrides: Any,
) -> Comparison:
    """Solve with every method in ``methods`` (default: all registered) and compare.

    ``a``, ``b``, ``options`` and ``overrides`` as for :func:`axxb_cli.calibrate` (the
    bootstrap is not run); ``truth`` adds each method's errors (Eqs. 47-48). Each
    method's document adds ``family`` (correspondence-free or paired), ``time_s``, an
    ``uncertainty`` from :data:`COMPARE_RESAMPLES` resamples (paired answers on pose
    pairs: of the pairs; batch methods: their motion bootstrap, as ``axxb solve``'s), and,
    on pose streams that pair in time, ``Y`` and ``residuals``; :attr:`Comparison.choice`
    is what ``method="auto"`` picks.
    Raises AxxbError when every method fails.
    """
    from axxb_cli.core.solvers import SOLVERS
    from axxb_cli.io.report import plain, result_to_dict
    from axxb_cli.pairs import pair_bootstrap, y_section

    opts = resolve_options(options, overrides)
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    names = list(SOLVERS) if methods is None else list(methods)
    for name in names:
        resolve_options(opts, {"method": name})
    streams = prepare_streams(a, b, opts)
    frames = pipeline.frame_names(streams)
    results: dict[str, dict[str, Any]] = {}
    for method in names:
        started = time.perf_counter()
        try:
            answer = solve_streams(streams, method)
        except AxxbError as err:
            results[method] = {"error": err.render(both_spellings)}
            continue
        result, sets = answer.result, answer.sets
        elapsed = time.perf_counter() - started
        sections = {}
        if streams.trim_motions:
            sections["robust"] = pipeline.motion_robust_section(sets)
        sections.update(answer.sections)
        if answer.Y is not None:
            sections["Y"] = y_section(answer.Y, frames)
        results[method] = result_to_dict(
            result,
            truth=truth,
            frames=frames,
            motions=sets.info,
            warnings=[*sets.warnings, *answer.warnings],
            sections=sections,
        )
        results[method]["family"] = (
            "paired" if SOLVERS[method].needs_correspondence else "correspondence-free"
        )
        results[method]["time_s"] = elapsed
        if answer.paired is not None:  # paired answers on pose pairs: a quick bootstrap
            try:
                spread = pair_bootstrap(
                    answer.paired.pairs.subset(answer.paired.inliers),
                    result.X,
                    method,
                    COMPARE_RESAMPLES,
                    opts.seed,
                )
            except AxxbError as err:
                results[method]["uncertainty"] = {"error": " ".join(str(err).split())}
            else:
                results[method]["uncertainty"] = plain(spread.as_dict())
        elif not SOLVERS[method].needs_correspondence:  # batch methods: their own bootstrap
            _spread, section, _warnings, _summary = pipeline.bootstrap_section(
                sets,
                result,
                COMPARE_RESAMPLES,
                opts.seed,
                pipeline.bootstrap_scheme(streams),
            )
            results[method]["uncertainty"] = plain(section)
    choice = None
    try:
        choice = solve_streams(streams, "auto").choice
    except AxxbError:
        pass
    if all("error" in r for r in results.values()):
        first = next(iter(results.values()))["error"]
        raise DegenerateMotionError(f"every method failed; {names[0]}: {first}")
    transforms = {m: np.array(r["X"]) for m, r in results.items() if "error" not in r}
    aligned = stability = None
    if streams.kind == "poses":
        aligned = aligned_section(streams, transforms, truth)
        stability = stability_section(streams, names)
    return Comparison(
        choice=None if choice is None else choice.as_dict(),
        methods=results,
        transforms=transforms,
        aligned=aligned,
        stability=stability,
        warnings=list(streams.warnings),
        notes=list(streams.notes),
        sections=dict(streams.sections),
    )


def aligned_section(
    streams: pipeline.Prepared, transforms: dict[str, Any], X_true: Any | None
) -> dict[str, Any]:
    """The time-aligned correspondence answer and each method's distance from it.

    :func:`axxb_cli.core.sync.time_aligned_solution` on the prepared (cleaned, shifted)
    streams with offset 0 (the offset the sync step applied is already in B's stamps):
    pairs by time within the sync tolerance, spread pairs, kronecker.
    """
    from axxb_cli.core import sync
    from axxb_cli.core.metrics import transform_difference
    from axxb_cli.io.report import plain, transform_summary, truth_errors

    sync_info = streams.sections.get("sync", {})
    section: dict[str, Any] = {
        "offset_s": sync_info.get("total_offset_s", 0.0),
        "sync": sync_info.get("mode"),
        "method": "kronecker",
    }
    try:
        max_dt = pipeline.sync_max_dt(streams)
        solution = sync.time_aligned_solution(streams.a, streams.b, offset=0.0, max_dt=max_dt)
    except AxxbError as err:
        section["error"] = " ".join(err.render(both_spellings).split())
        return section
    info = solution.motions.info
    section.update(
        {
            "construction": info.get("construction"),
            "pairs": info.get("pairs"),
            "pairs_dropped": info.get("pairs_dropped"),
            "max_dt_s": info.get("max_dt"),
        }
    )
    section.update(transform_summary(solution.result.X))
    section["metrics"] = plain(solution.result.metrics)
    if X_true is not None:
        section["errors"] = truth_errors(solution.result.X, X_true)
    section["warnings"] = list(solution.result.warnings)
    differences = {}
    for method, X in transforms.items():
        rotation, translation = transform_difference(X, solution.result.X)
        differences[method] = {
            "rotation_deg": math.degrees(rotation),
            "translation": translation,
        }
    section["differences"] = differences
    return section


def stability_section(streams: pipeline.Prepared, methods: list[str]) -> dict[str, Any]:
    """First half of the common window against the second half, per method.

    Each half of the prepared streams (:func:`axxb_cli.core.motions.split_halves`) is
    solved as the whole was (batch methods: the ``motions`` construction; paired methods:
    :func:`axxb_cli.core.sync.time_aligned_solution` with offset 0, ``max_dt`` and the
    ``motions`` construction, as ``calibrate(..., method="kronecker")``); the difference
    of the two X's shows how well the recording determines X.
    """
    from axxb_cli.core import motions, sync
    from axxb_cli.core.metrics import transform_difference
    from axxb_cli.core.solvers import SOLVERS, solve

    options = streams.options
    try:
        first, second, middle = motions.split_halves(streams.a, streams.b)
    except AxxbError as err:
        return {"error": " ".join(err.render(both_spellings).split()), "methods": {}}
    out: dict[str, Any] = {"t_middle": middle, "methods": {}}
    for method in methods:
        halves = []
        try:
            for a, b in (first, second):
                if SOLVERS[method].needs_correspondence:
                    solution = sync.time_aligned_solution(
                        a,
                        b,
                        offset=0.0,
                        max_dt=options.pairing_max_dt,
                        method=method,
                        construction=options.motions,
                    )
                    result = solution.result
                else:
                    sets = motions.build_motions(a, b, options.motions)
                    result = solve(sets.A, sets.B, method, options.fit, t_a=sets.t_a, t_b=sets.t_b)
                halves.append(result)
        except AxxbError as err:
            out["methods"][method] = {"error": " ".join(err.render(both_spellings).split())}
            continue
        rotation, translation = transform_difference(halves[0].X, halves[1].X)
        out["methods"][method] = {
            "rotation_deg": math.degrees(rotation),
            "translation": translation,
            "first": {"X": halves[0].X.tolist(), "n_a": halves[0].n_a, "n_b": halves[0].n_b},
            "second": {"X": halves[1].X.tolist(), "n_a": halves[1].n_a, "n_b": halves[1].n_b},
        }
    return out

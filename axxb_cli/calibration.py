"""The library's front door: :func:`calibrate` runs the whole pipeline of ``axxb solve``.

::

    import axxb_cli
    hand = axxb_cli.read_stream("hand.csv")
    eye = axxb_cli.read_stream("eye.csv")
    cal = axxb_cli.calibrate(hand, eye)            # the options of `axxb solve`
    cal.X, cal.uncertainty, cal.warnings, cal.to_dict()

The steps (:mod:`axxb_cli.pipeline`): condition the streams (``time_offset``, inversions,
``start``/``end``), reject outliers and estimate the clock offset (pose streams), build
motion sets, solve with the chosen method (the registry, :data:`axxb_cli.SOLVERS`), and
estimate the uncertainty of X by the bootstrap. :meth:`Calibration.to_dict` is the
document ``axxb solve --format json`` prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from axxb_cli import pairs, pipeline
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError, UsageError, both_spellings
from axxb_cli.options import DEFAULT_BOOTSTRAP, CalibrationOptions
from axxb_cli.verdict import Finding, verdict, verdict_entries

if TYPE_CHECKING:
    from axxb_cli.core.motions import MotionSets
    from axxb_cli.core.result import Result
    from axxb_cli.core.uncertainty import Uncertainty


@dataclass
class Calibration:
    """X and everything that tells how far to trust it.

    Attributes:
        X: (4, 4) pose of the eye (B's body) in the hand (A's body) frame.
        method: the solver that produced X.
        result: the solver's :class:`~axxb_cli.core.result.Result` (metrics, means,
            covariances, convergence).
        warnings: reasons to distrust X, from every step (empty when all is well).
        notes: one-line summaries of what the steps did (offset applied, outliers).
        uncertainty: the bootstrap spread of X, or None (off, or it failed: see
            ``sections["uncertainty"]``).
        sync: the clock-sync record (``offset_s``, ``applied``, ...), or None for motion
            files.
        robust: the outlier-rejection record, or None.
        motions: the motion sets X was solved from (``.A``, ``.B``, ``.info``).
        rejected: per stream (``a``, ``b``), the stamps of the poses rejected as outliers.
        frames: X's parent (``hand``) and child (``eye``) frame names where known.
        inputs: where each stream came from (source, topic or frames, samples, range).
        options: the options used.
        sections: the output sections of the steps (``sync``, ``robust``,
            ``uncertainty``), as :meth:`to_dict` writes them.
        findings: the checks' reasons to distrust X (:mod:`axxb_cli.verdict`); the
            :attr:`verdict` is the worst of them.
        streams: the prepared streams X was solved from (after outliers and the clock
            offset; ``streams.conditioned``: before them), for figures and trajectories.
        a, b: the streams as X was solved from: conditioned, cleaned of outliers and
            (B) shifted by the clock offset; None when not kept.
        Y: (4, 4) the pose of B's reference frame in A's reference frame (the target or
            world in the robot base for eye-in-hand; ``sections["Y"]`` names the frames),
            when the streams pair in time; else None.
        choice: the automatic choice (``method``, ``reason``, ``criterion``,
            ``candidates``), or None when the method was given.
    """

    X: np.ndarray
    method: str
    result: Result
    warnings: list[str]
    notes: list[str]
    uncertainty: Uncertainty | None
    motions: MotionSets
    options: CalibrationOptions
    frames: dict[str, str | None] = field(default_factory=dict)
    inputs: dict[str, Any] = field(default_factory=dict)
    rejected: dict[str, list[float]] = field(default_factory=dict)
    sections: dict[str, Any] = field(default_factory=dict)
    findings: list[Finding] = field(default_factory=list)
    a: PoseStream | None = None
    b: PoseStream | None = None
    streams: pipeline.Prepared | None = field(default=None, repr=False)
    Y: np.ndarray | None = None
    choice: dict[str, Any] | None = None

    @property
    def meaning(self) -> dict[str, str]:
        """What X and Y are, in words with frame names (:func:`axxb_cli.setup.describe`)."""
        from axxb_cli.setup import describe

        return describe(self.frames, self.options.setup, self.options.b_measures)

    @property
    def residuals(self) -> dict[str, Any] | None:
        """Per-sample residual summary of ``P_i X`` against ``Y Q_i`` (pose pairs)."""
        return self.sections.get("residuals")

    @property
    def verdict(self) -> str:
        """``ok``, ``doubtful`` or ``unusable`` (:func:`axxb_cli.verdict.verdict`)."""
        return verdict(self.findings)

    @property
    def sync(self) -> dict[str, Any] | None:
        return self.sections.get("sync")

    @property
    def robust(self) -> dict[str, Any] | None:
        return self.sections.get("robust")

    def to_dict(self, truth: np.ndarray | None = None) -> dict[str, Any]:
        """The document of ``axxb solve --format json`` (docs/output.md) as plain data.

        ``truth``: a ground-truth X (4, 4) to add the ``errors`` of Eqs. (47)-(48).
        """
        from axxb_cli.io.report import result_to_dict

        document = result_to_dict(
            self.result,
            truth=truth,
            frames=self.frames,
            motions=self.motions.info,
            inputs=self.inputs,
            sections=self.sections,
        )
        document["warnings"] = list(self.warnings)
        robust = document.get("robust")
        if isinstance(robust, dict):
            for label, stamps in self.rejected.items():
                if isinstance(robust.get(label), dict):
                    robust[label]["rejected_t"] = [float(t) for t in stamps]
        ordered: dict[str, Any] = {}
        for key, value in document.items():
            ordered[key] = value
            if key == "warnings":
                ordered["meaning"] = self.meaning
                if self.options.unit:
                    ordered["unit"] = self.options.unit
        method = {"method": ordered.pop("method")}
        choice = {"choice": self.choice} if self.choice is not None else {}
        return {**method, **verdict_entries(self.findings), **choice, **ordered}

    def aligned(self) -> Any:
        """The time-aligned correspondence answer on the streams X was solved from
        (:func:`axxb_cli.core.sync.time_aligned_solution`: pairs by time, kronecker)."""
        from axxb_cli.core import sync

        if self.a is None or self.b is None or self.a.kind != "poses":
            raise UsageError("the time-aligned answer needs the pose streams")
        max_dt = self.options.max_dt
        if max_dt is None:
            max_dt = sync.default_max_dt(self.a, self.b)
        return sync.time_aligned_solution(self.a, self.b, offset=0.0, max_dt=max_dt)

    def __repr__(self) -> str:
        from axxb_cli.io.report import quaternion_xyzw

        t = ", ".join(f"{v:.6g}" for v in self.X[:3, 3])
        q = ", ".join(f"{v:.6f}" for v in quaternion_xyzw(self.X))
        spread = "no uncertainty"
        if self.uncertainty is not None:
            spread = (
                f"+- {self.uncertainty.rotation_std_deg:.3g} deg, "
                f"{self.uncertainty.translation_std:.3g} (std)"
            )
        return (
            f"Calibration(method={self.method!r}, verdict={self.verdict!r}, t=[{t}], "
            f"q_xyzw=[{q}], {spread}, {len(self.warnings)} warning(s))"
        )


def as_stream(value: Any, label: str) -> PoseStream:
    """A PoseStream as given; a motion stack (n, 4, 4) as a stream of kind ``motions``."""
    if isinstance(value, PoseStream):
        return value
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise UsageError(
            f"{label}: expected a PoseStream (from read_stream) or a motion stack of shape "
            f"(n, 4, 4), got {type(value).__name__}"
        ) from err
    if array.ndim != 3 or array.shape[1:] != (4, 4):
        raise UsageError(
            f"{label}: expected a PoseStream (from read_stream) or a motion stack of shape "
            f"(n, 4, 4), got an array of shape {array.shape}"
        )
    return PoseStream(np.arange(array.shape[0], dtype=np.float64), array, kind="motions")


def resolve_options(options: CalibrationOptions | None, overrides: dict[str, Any]) -> Any:
    """``options`` (or the defaults) with keyword ``overrides``; the method is checked."""
    from axxb_cli.core.solvers import SOLVERS

    base = options if options is not None else CalibrationOptions()
    if overrides:
        unknown = sorted(set(overrides) - set(CalibrationOptions.names()))
        if unknown:
            raise UsageError(
                f"unknown option {unknown[0]!r}; the options are "
                + ", ".join(CalibrationOptions.names())
            )
        base = base.replace(**overrides)
    if base.method not in SOLVERS and base.method != "auto":
        raise UsageError(
            f"unknown method {base.method!r}; choose auto or one of {', '.join(SOLVERS)}"
        )
    return base


def prepare_streams(a: Any, b: Any, options: CalibrationOptions) -> pipeline.Prepared:
    """Steps 1 and 2 of the pipeline: conditioned, cleaned and synchronised streams
    (``conditioned``: the streams after step 1), and the orientation check
    (:func:`axxb_cli.checks.orientation_step`)."""
    import dataclasses

    from axxb_cli import checks

    a, b = as_stream(a, "A"), as_stream(b, "B")
    checks.refuse_same_source(a, b)

    def run(opts: CalibrationOptions) -> pipeline.Prepared:
        streams = pipeline.condition(a, b, opts)
        pipeline.check_bootstrap_scheme(streams)
        prepared = pipeline.prepare(streams)
        return dataclasses.replace(prepared, conditioned=(streams.a, streams.b))

    return checks.swapped_streams(checks.orientation_step(run(options), redo=run))


def calibrate(
    a: Any,
    b: Any,
    options: CalibrationOptions | None = None,
    *,
    progress: Any = None,
    **overrides: Any,
) -> Calibration:
    """Solve AX = XB for X from two streams, as ``axxb solve A B`` does.

    Args:
        a, b: the hand (A) and eye (B) streams: :class:`~axxb_cli.core.stream.PoseStream`
            (from :func:`~axxb_cli.io.reader.read_stream`), or motion stacks (n, 4, 4),
            which are taken as motions A_i / B_j (as ``--kind motions``).
        progress: called with the number of bootstrap replicates just done, or None.
        options: a :class:`~axxb_cli.options.CalibrationOptions`; keyword ``overrides``
            change single options (``calibrate(a, b, method="batch2", bootstrap=0)``).

    Returns:
        a :class:`Calibration`.

    Raises:
        UsageError for unknown or inconsistent options, ReadError, SyncError and
        DegenerateMotionError (all :class:`~axxb_cli.errors.AxxbError`) when the data
        cannot give X.
    """
    from axxb_cli.answer import findings, solve_streams
    from axxb_cli.core import limits

    opts = resolve_options(options, overrides)
    if opts.bootstrap:
        sizes = [len(v) if isinstance(v, PoseStream) else np.shape(v)[0] for v in (a, b)]
        limits.check_bootstrap(opts.bootstrap, sizes[0], sizes[1], opts.method, keyword="bootstrap")
    streams = prepare_streams(a, b, opts)
    n_resamples = pipeline.bootstrap_count(streams)
    answer = _second_look(streams, solve_streams(streams, opts.method))
    result, sets = answer.result, answer.sets
    sections = dict(streams.sections)
    if streams.trim_motions:
        sections["robust"] = pipeline.motion_robust_section(sets)
    notes = [*streams.notes, *answer.notes]
    warnings = [*streams.warnings, *sets.warnings, *answer.warnings]
    frames = pipeline.frame_names(streams)
    if answer.choice is not None and answer.choice.paired:
        notes.append(f"method auto: {answer.choice.method}, because {answer.choice.reason}")
    spread = None
    if answer.paired is not None:
        # a paired answer on pose pairs: resample the pairs (stations get it by default)
        count = opts.bootstrap if opts.bootstrap is not None else DEFAULT_BOOTSTRAP
        if count:
            try:
                spread = pairs.pair_bootstrap(
                    answer.paired.pairs.subset(answer.paired.inliers),
                    result.X,
                    result.method,
                    count,
                    opts.seed,
                )
            except AxxbError as err:
                message = " ".join(err.render(both_spellings).split())
                sections["uncertainty"] = {"resamples": count, "seed": opts.seed, "error": message}
                warnings.append(f"no uncertainty: {message}")
            else:
                sections["uncertainty"] = spread.as_dict()
                how = "resamples of the pose pairs, closed form"
                notes.append(pipeline.uncertainty_summary(spread, how, opts.unit))
    elif n_resamples:
        spread, section, more_warnings, summary = pipeline.bootstrap_section(
            sets,
            result,
            n_resamples,
            opts.seed,
            pipeline.bootstrap_scheme(streams),
            unit=opts.unit,
            progress=progress,
        )
        sections["uncertainty"] = section
        warnings += more_warnings
        notes += summary
    sections.update(answer.sections)
    if answer.Y is not None:
        sections["Y"] = pairs.y_section(answer.Y, frames)
    found, difference = findings(answer, spread)
    found += solver_findings(result.warnings, [] if spread is None else spread.warnings)
    if difference is not None:
        sections["disagreement"] = difference
    return Calibration(
        X=result.X,
        method=result.method,
        result=result,
        warnings=[*warnings, *result.warnings],
        notes=notes,
        uncertainty=spread,
        motions=sets,
        options=streams.options,
        frames=frames,
        inputs=pipeline.input_summary(streams),
        rejected=dict(streams.rejected),
        sections=sections,
        streams=streams,
        a=streams.a,
        b=streams.b,
        findings=[*streams.findings, *found],
        Y=answer.Y,
        choice=None if answer.choice is None else answer.choice.as_dict(),
    )


def _second_look(streams: pipeline.Prepared, answer: Any) -> Any:
    """``auto``'s safeguard: a batch answer that won the cross-validation but that the
    residual check rejects on all pose pairs (it explains them significantly worse than
    the refined paired answer: :func:`axxb_cli.trust.residual_excess`) gives way to the
    paired answer, and the choice's reason says so."""
    import dataclasses

    from axxb_cli.answer import findings, solve_streams

    choice = answer.choice
    if choice is None or choice.method != "batch" or not choice.paired:
        return answer
    early, _ = findings(answer, None)
    if not any(f.check == "residuals" for f in early):
        return answer
    paired = [c["method"] for c in choice.candidates if c["method"] != "batch" and "error" not in c]
    if not paired:
        return answer
    try:
        better = solve_streams(streams, paired[0])
    except AxxbError:
        return answer
    better.choice = dataclasses.replace(
        choice,
        method=paired[0],
        reason=f"{choice.reason}; but on all pose pairs the batch answer fits significantly "
        f"worse than the refined {paired[0]} answer (the residual check), so that is used",
    )
    return better


#: Solver warnings that make X unusable (the sets cannot be motions of one rigid body).
_UNUSABLE_WARNINGS = ("rotation angles of the A and B motions differ",)
#: Solver and bootstrap warnings that make X doubtful (it may be far off).
_DOUBTFUL_WARNINGS = (
    "is ambiguous",
    "is not satisfied",
    "do not fit AX = XB",
    "the pairs do not fit",
    "did not converge",
    "flip X by more than 90 deg",
    "poorly determined",
    "nearly parallel",
)


def solver_findings(warnings: list[str], bootstrap_warnings: list[str]) -> list[Finding]:
    """Findings from the solver's and the bootstrap's own warnings: what they report
    (an ambiguous Eq. (21) sign, unsatisfied key equations, replicates flipping X, motions
    that are no rigid body's) is a reason to distrust X, so the verdict says so too."""
    out: list[Finding] = []
    for warning in [*warnings, *bootstrap_warnings]:
        if any(key in warning for key in _UNUSABLE_WARNINGS):
            out.append(Finding("solver", "unusable", warning))
        elif any(key in warning for key in _DOUBTFUL_WARNINGS):
            out.append(Finding("solver", "doubtful", warning))
    return out

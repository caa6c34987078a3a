"""Step 3 of :func:`axxb_cli.calibrate` for every method: X (and Y), and what to trust.

:func:`solve_streams` takes the prepared streams and the method (a registry name or
``auto``) and returns an :class:`Answer`:

- ``auto``: :func:`axxb_cli.choice.choose` picks batch or the refined paired answer;
- batch methods: :func:`axxb_cli.pipeline.solve_prepared` (unchanged);
- kronecker: as before (the paper's correspondence baseline, not refined);
- paired methods on pose streams: :func:`axxb_cli.pairs.solve_pairs` (consensus, closed
  form, refinement); on motion files: the rows as pairs, refined on the motions;
- shah / li need pose streams.

On pose streams that pair in time, every answer gets Y and the per-sample residuals,
and the trust checks (:mod:`axxb_cli.trust`) compare it with the refined paired answer
and the correspondence-free one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli import pairs as pairs_mod
from axxb_cli.choice import AUTO, Choice, choose, consensus_keep, fit_paired
from axxb_cli.errors import AxxbError, SyncError
from axxb_cli.verdict import Finding


@dataclass
class Answer:
    """X with Y, the choice, the sections and the trust material of one solve."""

    result: Any
    sets: Any
    Y: np.ndarray | None = None
    choice: Choice | None = None
    pairs: Any = None
    paired: Any = None  # PairedAnswer of a paired method on pose pairs
    sections: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    free_X: np.ndarray | None = None
    reference_X: np.ndarray | None = None
    reference_residuals: dict[str, Any] | None = None
    free_residuals: dict[str, Any] | None = None
    reference_Y: np.ndarray | None = None


def solve_streams(streams: Any, method: str) -> Answer:
    """The answer of ``method`` (or ``auto``) on prepared streams (module docstring)."""
    from axxb_cli import pipeline
    from axxb_cli.core.solvers import SOLVERS

    options = streams.options
    pairs = None
    pair_error: str | None = None
    if streams.kind == "poses":
        try:
            pairs = pairs_mod.pose_pairs(streams)
        except SyncError as err:
            pair_error = " ".join(str(err).split())
    batch: tuple[Any, Any] | None = None
    batch_error: AxxbError | None = None
    if method == AUTO or not SOLVERS[method].needs_correspondence:
        try:
            batch = pipeline.solve_prepared(streams, "batch" if method == AUTO else method)
        except AxxbError as err:
            batch_error = err
    keep = None
    if pairs is not None and not pairs.trajectories and options.robust is not False:
        keep = consensus_keep(pairs.P, pairs.Q, options.seed)  # once, for every use
    choice = None
    if method == AUTO:
        choice = choose(
            streams,
            pairs,
            pair_error,
            None if batch is None else batch[0].X,
            keep=keep,
            batch_sets=None if batch is None else batch[1],
        )
        method = choice.method
        if method == "batch" and batch is None:
            assert batch_error is not None
            raise batch_error
    spec = SOLVERS[method]
    answer: Answer
    if not spec.needs_correspondence:
        if batch is None:
            assert batch_error is not None
            raise batch_error
        answer = Answer(batch[0], batch[1])
    elif streams.kind == "motions":
        if spec.needs_poses:
            raise pairs_mod.needs_poses_error(method)
        result, sets = pipeline.solve_prepared(streams, method)
        answer = Answer(result, sets)
        if options.refine and method != "kronecker":
            answer.sections["refinement"] = pairs_mod.refine_motion_pairs(result, sets.A, sets.B)
    elif method == "kronecker":
        result, sets = pipeline.solve_prepared(streams, method)
        answer = Answer(result, sets)
    else:
        if pairs is None:
            raise SyncError(
                f"A = {streams.a.name}, B = {streams.b.name}: {method} needs pose pairs: "
                f"{pair_error}"
            )
        paired = pairs_mod.solve_pairs(
            streams,
            pairs,
            method,
            refine=options.refine,
            robust=options.robust is not False,
            seed=options.seed,
            keep=keep,
        )
        answer = Answer(paired.result, paired.motions, paired=paired)
        answer.sections.update(paired.sections)
        answer.warnings += paired.warnings
        answer.notes += paired.notes
    answer.choice = choice
    if streams.kind != "poses" or pairs is None:
        if pair_error and streams.kind == "poses":
            answer.sections["Y_note"] = f"no Y: {pair_error}"
        return answer
    final_pairs = answer.paired.pairs if answer.paired is not None else pairs
    answer.pairs = final_pairs
    Y = answer.result.Y
    if Y is None:
        Y = pairs_mod.best_y(final_pairs, answer.result.X)
    answer.Y = Y
    answer.result.Y = Y
    answer.sections["residuals"] = pairs_mod.residual_section(final_pairs, answer.result.X, Y)
    # material of the trust checks: the correspondence-free and the refined paired answer
    if batch is not None and batch[0].method == "batch":
        answer.free_X = batch[0].X
        answer.free_residuals = pairs_mod.residual_section(
            pairs, batch[0].X, pairs_mod.best_y(pairs, batch[0].X)
        )
    if answer.paired is not None and options.refine:
        answer.reference_X = answer.result.X
        answer.reference_Y = Y
        answer.reference_residuals = answer.sections["residuals"]
    else:
        try:
            inliers = pairs if keep is None else pairs.subset(keep)
            X_ref, Y_ref = fit_paired(inliers.P, inliers.Q, pairs.trajectories, False)
        except (AxxbError, ValueError, np.linalg.LinAlgError):
            pass
        else:
            answer.reference_X = X_ref
            answer.reference_Y = Y_ref
            answer.reference_residuals = pairs_mod.residual_section(pairs, X_ref, Y_ref)
    return answer


def findings(answer: Answer, spread: Any) -> tuple[list[Finding], dict[str, Any] | None]:
    """The trust findings of an answer (:mod:`axxb_cli.trust`) and the batch-vs-paired
    difference (None when one of them is missing)."""
    from axxb_cli import trust
    from axxb_cli.core.solvers import SOLVERS

    spec = SOLVERS[answer.result.method]
    found = trust.degeneracy(
        getattr(answer.sets, "A", None), getattr(answer.sets, "B", None), spec.needs_correspondence
    )
    more = trust.residuals(answer.sections.get("residuals"), answer.reference_residuals)
    if (
        not more
        and answer.pairs is not None
        and answer.Y is not None
        and answer.reference_X is not None
        and answer.reference_Y is not None
        and answer.reference_X is not answer.result.X
    ):
        more, _ = trust.residual_excess(
            answer.pairs, answer.result.X, answer.Y, answer.reference_X, answer.reference_Y
        )
    found += more
    found += trust.uncertainty(spread, answer.result.X)
    more, difference = trust.disagreement(answer.free_X, answer.reference_X, spread)
    # the two disagree; it says something about X unless batch is plainly the worse fit
    # (then the residual check speaks for a batch answer, and a paired answer stands)
    plainly_worse = bool(trust.residuals(answer.free_residuals, answer.reference_residuals))
    if not (plainly_worse and spec.needs_correspondence):
        found += more
    return found, difference


__all__ = ["Answer", "findings", "solve_streams"]

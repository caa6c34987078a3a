"""``method="auto"``: choose the method the data supports, by a held-out residual.

The rule (docs/math.md, "The automatic choice"):

1. Motion files (rows are motions, without time), and pose streams that cannot be paired
   in time (fewer than :data:`axxb_cli.pairs.MIN_PAIRS` stamps with a partner within
   ``max_dt``): ``batch``, the correspondence-free method. Nothing else applies.
2. Pose streams that can be paired (synchronous stamps, or the time-aligned pairs of the
   sync step): two candidates, the correspondence-free ``batch`` and the refined paired
   answer (:data:`PAIRED_CANDIDATE`'s closed form, consensus on stations, then the
   least-squares refinement of X and Y). Both are scored by **K-fold cross-validation
   on the pose pairs** (:data:`FOLDS` folds; contiguous blocks of time for trajectories,
   interleaved samples for stations): each candidate is fitted without the held-out fold
   (batch: X from the streams without the held-out samples, Y from the training pairs;
   paired: the closed form on the training pairs, not refined, which keeps the folds
   cheap and can only understate the refined answer's fit),
   and its residuals of ``P_i X`` against ``Y Q_i`` are taken on the held-out pairs. The
   criterion is the median over all held-out pairs of
   ``(r_i / s_r)^2 + (d_i / s_t)^2`` (rotation angle r_i, translation distance d_i), with
   ``s_r``, ``s_t`` the medians of the pooled held-out residuals of all candidates, so it
   does not depend on the length unit. The paired answer is chosen unless batch's
   criterion is lower.

An explicit ``method`` forces that method; the choice is then not made.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli.errors import AxxbError

#: The method name of the automatic choice.
AUTO = "auto"
#: The paired candidate: its closed form starts the refinement (any of the paired
#: closed forms converges to the same refined answer; Park & Martin is the consensus'
#: own minimal solver and does not depend on the length unit).
PAIRED_CANDIDATE = "park"
#: Correspondence-free candidate.
FREE_CANDIDATE = "batch"
#: Cross-validation folds (fewer when there are fewer than 2 pairs per fold).
FOLDS = 5
#: At most this many training pairs per fold (evenly thinned; long recordings).
CV_MAX_TRAIN = 200
#: At most this many motions per set in a fold's batch answer (long recordings: the full
#: data's motions outside the fold, evenly thinned; see :func:`_batch_without`).
CV_MAX_MOTIONS = 100_000


@dataclass
class Choice:
    """The automatic choice.

    Attributes:
        method: the chosen method.
        reason: one sentence.
        criterion: what was compared.
        candidates: per candidate: ``method``, ``criterion`` (lower is better, None when
            not computed), held-out residual medians, or ``error``.
        paired: whether the streams could be paired in time.
    """

    method: str
    reason: str
    criterion: str
    candidates: list[dict[str, Any]] = field(default_factory=list)
    paired: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "reason": self.reason,
            "criterion": self.criterion,
            "candidates": self.candidates,
        }


def _folds(n: int, trajectories: bool) -> list[np.ndarray]:
    k = max(2, min(FOLDS, n // 2))
    if trajectories:
        edges = np.linspace(0, n, k + 1).round().astype(np.int64)
        return [np.arange(edges[f], edges[f + 1]) for f in range(k)]
    return [np.arange(f, n, k) for f in range(k)]


def fit_paired(
    P: np.ndarray,
    Q: np.ndarray,
    trajectories: bool,
    robust: bool,
    seed: int = 0,
    refine: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The paired answer (X, Y) on pose pairs: consensus on stations (``robust``), the
    closed form, and with ``refine`` the least-squares refinement of X and Y (a
    trajectory's on at most :data:`axxb_cli.pairs.REFINE_MAX_SAMPLES` evenly spread pairs,
    as :func:`axxb_cli.pairs.solve_pairs` refines a recording; stations by
    :func:`axxb_cli.core.stations.refine_stations`)."""
    from axxb_cli.core.refine import refine_poses
    from axxb_cli.core.stations import refine_stations
    from axxb_cli.pairs import REFINE_MAX_SAMPLES, closed_form

    keep = np.ones(P.shape[0], dtype=bool)
    if robust and not trajectories:
        keep = consensus_keep(P, Q, seed)
    used = np.flatnonzero(keep)
    if refine and trajectories:  # the closed form only starts the refinement
        used = _thin(keep, REFINE_MAX_SAMPLES)
    result = closed_form(PAIRED_CANDIDATE, P[used], Q[used])
    X, Y = result.X, result.Y
    if refine and used.shape[0] >= 3:
        if trajectories:
            refined = refine_poses(P[used], Q[used], X, Y)
            if refined.success and np.isfinite(refined.X).all():
                X, Y = refined.X, refined.Y
        else:
            X_s, Y_s, info = refine_stations(P[keep], Q[keep], X, Y)
            if info["success"] and np.isfinite(X_s).all():
                X, Y = X_s, Y_s
    return X, Y


def _thin(keep: np.ndarray, limit: int) -> np.ndarray:
    """Indices of the kept motions, evenly thinned to at most ``limit``."""
    index = np.flatnonzero(keep)
    if index.shape[0] > limit:
        index = index[np.linspace(0, index.shape[0] - 1, limit).round().astype(np.int64)]
    return index


def _batch_without(streams: Any, pairs: Any, test: np.ndarray, sets: Any = None) -> np.ndarray:
    """batch's X from the streams without the held-out pairs' samples.

    Trajectories: the held-out block's time span is cut out of both streams (the motion
    construction skips the gap); stations: the held-out stamps are dropped. Long
    trajectories (``sets``, the full data's motion sets with their times, holding more
    than :data:`CV_MAX_MOTIONS` motions in a set): the full data's motions outside the
    held-out span, evenly thinned to :data:`CV_MAX_MOTIONS` per set, instead of motions
    built again from the cut streams (the same construction but for the reference pose
    and the grid's phase after the gap; a fold's answer moves by a fraction of its own
    spread, and the cost no longer grows with the recording).
    """
    from axxb_cli.core.motions import build_motions
    from axxb_cli.core.solvers import solve

    a, b = streams.a, streams.b
    stamps = pairs.t[test]
    if pairs.trajectories:
        lo, hi = float(stamps.min()), float(stamps.max())
        if (
            sets is not None
            and sets.t_a is not None
            and sets.t_b is not None
            and max(len(sets.A), len(sets.B)) > CV_MAX_MOTIONS
        ):
            index_a = _thin((sets.t_a < lo) | (sets.t_a > hi), CV_MAX_MOTIONS)
            index_b = _thin((sets.t_b < lo) | (sets.t_b > hi), CV_MAX_MOTIONS)
            return solve(sets.A[index_a], sets.B[index_b], FREE_CANDIDATE, streams.options.fit).X

        def keep_of(t: np.ndarray) -> np.ndarray:
            return (t < lo) | (t > hi)

    else:

        def keep_of(t: np.ndarray) -> np.ndarray:
            return ~np.isin(t, stamps)

    a = a.replace(t=a.t[keep_of(a.t)], poses=a.poses[keep_of(a.t)])
    b = b.replace(t=b.t[keep_of(b.t)], poses=b.poses[keep_of(b.t)])
    sets = build_motions(a, b, streams.options.motions)
    return solve(sets.A, sets.B, FREE_CANDIDATE, streams.options.fit).X


def consensus_keep(P: np.ndarray, Q: np.ndarray, seed: int = 0) -> np.ndarray:
    """The consensus inliers of station pose pairs (all kept when it cannot run)."""
    from axxb_cli.core import consensus, handeye
    from axxb_cli.pairs import CONSENSUS_MAX_POSES, MIN_PAIRS

    keep = np.ones(P.shape[0], dtype=bool)
    if MIN_PAIRS <= P.shape[0] <= CONSENSUS_MAX_POSES:
        try:
            found = consensus.consensus_poses(P, Q, handeye.park, seed=seed)
        except ValueError:
            return keep
        keep = np.asarray(found.inliers, dtype=bool)
    return keep


def choose(
    streams: Any,
    pairs: Any,
    pair_error: str | None,
    batch_X: np.ndarray | None,
    keep: np.ndarray | None = None,
    batch_sets: Any = None,
) -> Choice:
    """The automatic choice on prepared streams (see the module docstring).

    ``pairs``: :class:`axxb_cli.pairs.PosePairs` or None with ``pair_error`` saying why;
    ``batch_X``: the correspondence-free answer on all the data (None when it failed);
    ``keep``: the consensus inliers of the pairs, when already known; ``batch_sets``:
    the motion sets of ``batch_X`` (long recordings: the folds' batch answers reuse them).
    """
    from axxb_cli.core.robotworld import pose_residuals, y_from_x

    criterion = "median normalised held-out pose residual, K-fold cross-validation on pose pairs"
    if streams.kind == "motions":
        return Choice(
            FREE_CANDIDATE,
            "the inputs are motion files, whose rows carry no time to pair them by: the "
            "correspondence-free batch method applies",
            "none (no pairs)",
            [{"method": FREE_CANDIDATE, "criterion": None}],
        )
    if pairs is None:
        return Choice(
            FREE_CANDIDATE,
            f"the streams cannot be paired in time ({pair_error}): the correspondence-free "
            "batch method applies",
            "none (no pairs)",
            [{"method": FREE_CANDIDATE, "criterion": None}],
        )
    robust = streams.options.robust is not False
    rejected = 0
    if robust and not pairs.trajectories:
        # gross outliers out once (consensus on all pairs); both candidates are judged on
        # the same inliers
        if keep is None:
            keep = consensus_keep(pairs.P, pairs.Q, streams.options.seed)
        rejected = int(np.count_nonzero(~keep))
        pairs = pairs.subset(keep)
    n = len(pairs)
    folds = _folds(n, pairs.trajectories)
    held: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {
        FREE_CANDIDATE: [],
        PAIRED_CANDIDATE: [],
    }
    errors: dict[str, str] = {}
    if batch_X is None:
        errors[FREE_CANDIDATE] = "the batch method failed on these streams"
    for test in folds:
        train = np.setdiff1d(np.arange(n), test)
        if train.shape[0] > CV_MAX_TRAIN:  # long recordings: thin the training pairs evenly
            train = train[np.linspace(0, train.shape[0] - 1, CV_MAX_TRAIN).round().astype(int)]
        P_tr, Q_tr = pairs.P[train], pairs.Q[train]
        P_te, Q_te = pairs.P[test], pairs.Q[test]
        if PAIRED_CANDIDATE not in errors:
            try:
                X, Y = fit_paired(P_tr, Q_tr, pairs.trajectories, False, refine=False)
                held[PAIRED_CANDIDATE].append(pose_residuals(P_te, Q_te, X, Y))
            except (AxxbError, ValueError, np.linalg.LinAlgError) as err:
                errors[PAIRED_CANDIDATE] = " ".join(str(err).split())
        if FREE_CANDIDATE not in errors:
            try:
                X = _batch_without(streams, pairs, test, batch_sets)
            except AxxbError as err:
                errors[FREE_CANDIDATE] = " ".join(str(err).split())
            else:
                Y = y_from_x(P_tr, Q_tr, X)
                held[FREE_CANDIDATE].append(pose_residuals(P_te, Q_te, X, Y))
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, parts in held.items():
        if name not in errors and parts:
            rows[name] = (
                np.concatenate([p[0] for p in parts]),
                np.concatenate([p[1] for p in parts]),
            )
    candidates: list[dict[str, Any]] = []
    if not rows:
        return Choice(
            FREE_CANDIDATE,
            "no candidate could be scored on the pairs: the correspondence-free batch method "
            "is the default",
            criterion,
            [{"method": m, "error": e} for m, e in errors.items()],
            paired=True,
        )
    tiny = np.finfo(np.float64).tiny
    s_r = max(float(np.median(np.concatenate([r[0] for r in rows.values()]))), tiny)
    s_t = max(float(np.median(np.concatenate([r[1] for r in rows.values()]))), tiny)
    scores: dict[str, float] = {}
    for name in (PAIRED_CANDIDATE, FREE_CANDIDATE):
        if name in errors:
            candidates.append({"method": name, "criterion": None, "error": errors[name]})
            continue
        rot, trans = rows[name]
        scores[name] = float(np.median((rot / s_r) ** 2 + (trans / s_t) ** 2))
        candidates.append(
            {
                "method": name,
                "answer": "refined" if name == PAIRED_CANDIDATE else "correspondence-free",
                "criterion": scores[name],
                "held_out_rotation_deg_median": float(np.median(rot)),
                "held_out_translation_median": float(np.median(trans)),
            }
        )
    fold_kind = "time blocks" if pairs.trajectories else "interleaved samples"
    if rejected:
        fold_kind += f", {rejected} consensus outliers left out"
    if FREE_CANDIDATE in scores and (
        PAIRED_CANDIDATE not in scores or scores[FREE_CANDIDATE] < scores[PAIRED_CANDIDATE]
    ):
        chosen = FREE_CANDIDATE
        why = (
            f"the correspondence-free batch answer fits the held-out pose pairs better "
            f"({_crit(scores, FREE_CANDIDATE)} vs {_crit(scores, PAIRED_CANDIDATE)}, "
            f"{len(folds)}-fold cross-validation over {fold_kind}, {n} pairs)"
        )
    else:
        chosen = PAIRED_CANDIDATE
        why = (
            f"the streams pair in time and the refined paired answer fits the held-out pose "
            f"pairs better ({_crit(scores, PAIRED_CANDIDATE)} vs "
            f"{_crit(scores, FREE_CANDIDATE)}, {len(folds)}-fold cross-validation over "
            f"{fold_kind}, {n} pairs)"
        )
    return Choice(chosen, why, criterion, candidates, paired=True)


def _crit(scores: dict[str, float], name: str) -> str:
    value = scores.get(name)
    if value is None or not math.isfinite(value):
        return f"{name}: failed"
    return f"{name} {value:.3g}"


__all__ = ["AUTO", "FOLDS", "FREE_CANDIDATE", "PAIRED_CANDIDATE", "Choice", "choose", "fit_paired"]

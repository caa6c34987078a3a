"""Outlier rejection and robust statistics for pose streams and motion sets.

Two complementary tests, both vectorised:

* :func:`temporal_outliers` (on a pose stream): a pose is compared with predictions
  from its neighbours (slerp / linear interpolation and extrapolation) at its own stamp.
  Real trackers (target detection, motion capture) produce isolated gross errors -- a
  flipped or mismatched detection -- that are obvious against their neighbours but may
  lie inside the range of the motion, where no distribution-level test can see them. A
  pose is rejected when its smallest deviation exceeds ``threshold`` times the stream's
  median (rotation and translation separately).
* :func:`mahalanobis_trim` (on a motion set, no time needed): a robust mean and
  covariance in the Lie algebra (a concentration-step / MCD-style estimator on
  xi_i = log^v(M^-1 A_i), Eq. 14b's coordinates), then rejection of the motions whose
  robust Mahalanobis distance exceeds ``factor`` times the median distance. The distance
  is invariant under the conjugation B = X^-1 A X (xi_B = Ad(X^-1) xi_A and
  Sigma_B = Ad(X^-1) Sigma_A Ad^T(X^-1)), so applying the same cut to both sets keeps
  their distributions conjugate, as the key equations (17)-(18) need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.interpolate import (
    entry_rows,
    quaternion_angle_rows,
    quaternion_rows,
    slerp_rows,
)
from axxb_cli.core.means import batch_mean
from axxb_cli.core.motions import MotionSets
from axxb_cli.core.stream import PoseStream

#: Row-major entries of the translation in a flattened 4 x 4 transform.
TRANSLATION_ENTRIES = se3.TRANSLATION_ENTRIES

#: Default rejection threshold of :func:`temporal_outliers`, in multiples of the median
#: neighbour deviation (rotation and translation separately).
TEMPORAL_THRESHOLD = 12.0
#: Neighbours farther apart than this many median sample periods do not predict a pose.
NEIGHBOUR_GAP_FACTOR = 3.0
#: Default cut of :func:`mahalanobis_trim`, in multiples of the median robust distance.
TRIM_FACTOR = 12.0
#: Fraction of motions the concentration steps start from (MCD's h / n).
MCD_FRACTION = 0.75


@dataclass
class Rejection:
    """Which samples a test kept, and a summary for reports."""

    keep: np.ndarray
    method: str
    threshold: float
    iterations: int = 0

    @property
    def n_rejected(self) -> int:
        return int((~self.keep).sum())

    def as_dict(self) -> dict[str, object]:
        return {
            "method": self.method,
            "threshold": float(self.threshold),
            "rejected": self.n_rejected,
            "kept": int(self.keep.sum()),
        }


#: The predictors of a pose from its neighbours: (offset, offset) of the two samples the
#: pose is interpolated (or extrapolated) from, and the standard deviation of white pose
#: noise in the deviation relative to that of (-1, +1) (sqrt((1 + a^2 + b^2) / 1.5)).
PREDICTORS = (
    ((-1, 1), 1.0),
    ((-2, 1), float(np.sqrt((1 + 1 / 9 + 4 / 9) / 1.5))),
    ((-1, 2), float(np.sqrt((1 + 4 / 9 + 1 / 9) / 1.5))),
    ((1, 2), 2.0),
    ((-1, -2), 2.0),
)


def _predictor_deviation(
    t: np.ndarray,
    poses: np.ndarray,
    offsets: tuple[int, int],
    max_gap: float,
    quaternions: np.ndarray | None = None,
    positions: np.ndarray | None = None,
    gaps: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation / translation deviation of each pose from the slerp / linear prediction
    through the samples at ``offsets``; valid where the span has no gap.

    The poses i = first .. last - 1 that have both neighbours are one contiguous range,
    and so are their neighbours i + offset: every array below is a slice of the
    per-stream rows (``quaternions`` (4, n) from
    :func:`~axxb_cli.core.interpolate.quaternion_rows`, ``positions`` (3, n), ``gaps``
    the running count of gaps), computed once per stream by the caller.
    """
    n = t.shape[0]
    rot = np.zeros(n)
    trans = np.zeros(n)
    lo_off, hi_off = offsets
    first = max(0, -min(offsets))
    last = n - max(0, max(offsets))
    valid = np.zeros(n, dtype=bool)
    if last - first < 1:
        return rot, trans, valid
    i = slice(first, last)
    lo = slice(first + lo_off, last + lo_off)
    hi = slice(first + hi_off, last + hi_off)
    low, high = min(0, lo_off, hi_off), max(0, lo_off, hi_off)
    if gaps is None:
        gaps = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap)])
    valid[i] = gaps[first + high : last + high] == gaps[first + low : last + low]
    t_lo = t[lo]
    alpha = (t[i] - t_lo) / (t[hi] - t_lo)
    # Slerp (and its extrapolation) on quaternions converted once per stream: the same
    # deviations as scipy's Rotation products to round-off, several times faster.
    q = quaternions if quaternions is not None else quaternion_rows(poses)
    rot[i] = quaternion_angle_rows(slerp_rows(q[:, lo], q[:, hi], alpha), q[:, i])
    p = positions if positions is not None else entry_rows(poses, TRANSLATION_ENTRIES)
    d = p[:, i] - ((1.0 - alpha) * p[:, lo] + alpha * p[:, hi])
    trans[i] = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    return rot, trans, valid


def neighbour_deviation(
    t: np.ndarray, poses: np.ndarray, max_gap: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each pose's smallest noise-normalised deviation over the :data:`PREDICTORS`.

    Returns (rot, trans, judged): rotation (rad) and translation deviations, scaled to
    the (-1, +1) predictor's noise level, of the predictor with the smallest deviation
    (rotation and translation each minimised on their own), and whether any predictor
    was available. An isolated gross error deviates from every predictor; a good pose
    next to one keeps a predictor that avoids it. The quaternions, positions and gap
    counts are computed once for all predictors (elementwise on rows, no per-pose work).
    """
    n = t.shape[0]
    rot = np.full(n, np.inf)
    trans = np.full(n, np.inf)
    judged = np.zeros(n, dtype=bool)
    if n == 0:
        return rot, trans, judged
    quaternions = quaternion_rows(poses)
    positions = entry_rows(poses, TRANSLATION_ENTRIES)
    gaps = np.concatenate([[0], np.cumsum(np.diff(t) > max_gap)])
    for offsets, factor in PREDICTORS:
        r, tr, valid = _predictor_deviation(
            t, poses, offsets, max_gap, quaternions, positions, gaps
        )
        rot = np.where(valid, np.minimum(rot, r / factor), rot)
        trans = np.where(valid, np.minimum(trans, tr / factor), trans)
        judged |= valid
    rot[~judged] = 0.0
    trans[~judged] = 0.0
    return rot, trans, judged


def temporal_outliers(stream: PoseStream, threshold: float = TEMPORAL_THRESHOLD) -> Rejection:
    """Isolated gross errors in a pose stream (see the module docstring).

    Each pose is predicted from its neighbours in five ways (:data:`PREDICTORS`: slerp /
    linear interpolation between (-1, +1), (-2, +1), (-1, +2), extrapolation from
    (+1, +2) and (-1, -2), never across a gap longer than NEIGHBOUR_GAP_FACTOR median
    periods); its score is the smallest noise-normalised deviation, relative to the
    stream's median score, rotation and translation separately. A pose is rejected when
    either score exceeds ``threshold``. One vectorised pass, no iteration: isolated
    errors and pairs of consecutive errors are caught, their good neighbours are not,
    and a stream end cannot be eaten away pose by pose. A pose alone between two gaps
    cannot be judged and is kept.
    """
    t, poses = stream.t, stream.poses
    n = t.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 5:
        return Rejection(keep, "temporal", threshold)
    max_gap = NEIGHBOUR_GAP_FACTOR * float(np.median(np.diff(t)))
    rot, trans, judged = neighbour_deviation(t, poses, max_gap)
    if judged.sum() < 5:
        return Rejection(keep, "temporal", threshold)
    scale_rot = max(float(np.median(rot[judged])), 1e-12)
    scale_trans = max(float(np.median(trans[judged])), 1e-12)
    score = np.maximum(rot / scale_rot, trans / scale_trans)
    keep = ~(judged & (score > threshold))
    return Rejection(keep, "temporal", threshold, 1)


def reject_temporal_outliers(
    stream: PoseStream, threshold: float = TEMPORAL_THRESHOLD
) -> tuple[PoseStream, Rejection]:
    """The stream without its :func:`temporal_outliers`, and the rejection record."""
    rejection = temporal_outliers(stream, threshold)
    if rejection.n_rejected == 0:
        return stream, rejection
    clean = stream.replace(t=stream.t[rejection.keep], poses=stream.poses[rejection.keep])
    clean.warnings.append(
        f"{rejection.n_rejected} pose(s) rejected as isolated outliers (deviation from "
        f"their neighbours > {threshold:g} x the median)"
    )
    return clean, rejection


@dataclass
class RobustStatistics:
    """A robust mean and covariance of a motion set and which motions were kept."""

    mean: np.ndarray
    covariance: np.ndarray
    distance: np.ndarray
    rejection: Rejection


def _mahalanobis_sq(xi: np.ndarray, cov: np.ndarray) -> np.ndarray:
    cov = cov + 1e-15 * np.trace(cov) * np.eye(cov.shape[0])
    sol = np.linalg.solve(cov, xi.T).T
    return np.einsum("ni,ni->n", xi, sol)


def _lie_coordinates(motions: np.ndarray, mean: np.ndarray) -> np.ndarray:
    return se3.log(se3.inverse(mean) @ motions)


def mahalanobis_trim(
    motions: np.ndarray,
    factor: float = TRIM_FACTOR,
    fraction: float = MCD_FRACTION,
    steps: int = 10,
) -> RobustStatistics:
    """Robust mean / covariance in the Lie algebra and rejection of gross outliers.

    1. the Eq. (14a) mean of all motions, xi_i = log^v(M^-1 A_i);
    2. concentration steps (as in the MCD estimator): keep the ``fraction`` of motions
       with the smallest Mahalanobis distance, recompute the mean (Eq. 14a) and the
       covariance (Eq. 14b) on them, repeat until the subset is stable;
    3. reject the motions whose robust distance exceeds ``factor`` times the median
       distance; mean and covariance are then recomputed on the kept motions.

    The cut is relative to the median, not a chi-square quantile: a recorded trajectory
    is far from Gaussian (on the ETH recordings legitimate motions reach 8 times the
    median distance), so a Gaussian quantile would trim its tails -- differently in A and
    B once noise is added, which biases X. Only gross errors are cut.
    """
    motions = np.asarray(motions, dtype=np.float64)
    n = motions.shape[0]
    dof = 6
    mean = batch_mean(motions).mean
    if n < 4 * dof:
        xi = _lie_coordinates(motions, mean)
        keep = np.ones(n, dtype=bool)
        return RobustStatistics(
            mean, xi.T @ xi / n, np.zeros(n), Rejection(keep, "mahalanobis", factor)
        )
    h = max(int(np.ceil(fraction * n)), dof + 1)
    subset = np.ones(n, dtype=bool)
    iterations = 0
    for iterations in range(1, steps + 1):  # noqa: B007 (reported below)
        xi = _lie_coordinates(motions, mean)
        sub = xi[subset]
        d2 = _mahalanobis_sq(xi, sub.T @ sub / sub.shape[0])
        new_subset = np.zeros(n, dtype=bool)
        new_subset[np.argsort(d2)[:h]] = True
        mean = batch_mean(motions[new_subset], initial=mean).mean
        if np.array_equal(new_subset, subset):
            break
        subset = new_subset
    xi = _lie_coordinates(motions, mean)
    sub = xi[subset]
    distance = np.sqrt(_mahalanobis_sq(xi, sub.T @ sub / sub.shape[0]))
    keep = distance <= factor * float(np.median(distance))
    mean = batch_mean(motions[keep], initial=mean).mean
    xi = _lie_coordinates(motions[keep], mean)
    rejection = Rejection(keep, "mahalanobis", factor, iterations)
    return RobustStatistics(mean, xi.T @ xi / xi.shape[0], distance, rejection)


def trim_motion_sets(sets: MotionSets, factor: float = TRIM_FACTOR) -> MotionSets:
    """Both motion sets without their gross outliers (:func:`mahalanobis_trim`).

    The result's ``info["rejected"]`` gives the counts per set.
    """
    out = []
    records = {}
    for label, motions, times in (("a", sets.A, sets.t_a), ("b", sets.B, sets.t_b)):
        keep = mahalanobis_trim(motions, factor).rejection.keep
        out.append((motions[keep], None if times is None else times[keep]))
        records[label] = int((~keep).sum())
    info = {**sets.info, "rejected": records, "n_a": len(out[0][0]), "n_b": len(out[1][0])}
    warnings = list(sets.warnings)
    if records["a"] or records["b"]:
        warnings.append(
            f"{records['a']} A and {records['b']} B motion(s) rejected as gross outliers "
            f"(robust Mahalanobis distance > {factor:g} x the median)"
        )
    return MotionSets(out[0][0], out[1][0], info, warnings, t_a=out[0][1], t_b=out[1][1])


def trim_motion_pairs(sets: MotionSets, factor: float = TRIM_FACTOR) -> MotionSets:
    """Corresponding pairs (A_i, B_i) without gross outliers, for kronecker.

    A and B are tested independently (:func:`mahalanobis_trim`) and a pair is dropped when
    either of its motions is cut, so the remaining rows still correspond. Sets of unequal
    length are returned unchanged (the solver refuses them with its own message).
    ``info["rejected"]`` holds the counts per set and of pairs.
    """
    if sets.A.shape[0] != sets.B.shape[0]:
        return sets
    keep_a = mahalanobis_trim(sets.A, factor).rejection.keep
    keep_b = mahalanobis_trim(sets.B, factor).rejection.keep
    keep = keep_a & keep_b
    rejected = {"a": int((~keep_a).sum()), "b": int((~keep_b).sum()), "pairs": int((~keep).sum())}
    info = {**sets.info, "rejected": rejected, "n_a": int(keep.sum()), "n_b": int(keep.sum())}
    warnings = list(sets.warnings)
    if rejected["pairs"]:
        warnings.append(
            f"{rejected['pairs']} motion pair(s) rejected as gross outliers (robust Mahalanobis "
            f"distance > {factor:g} x the median in A or B)"
        )
    return MotionSets(sets.A[keep], sets.B[keep], info, warnings)

"""Outlier rejection and robust statistics for pose streams and motion sets.

Two complementary tests, both vectorised:

* :func:`temporal_outliers` (on a pose stream): a pose is compared with the slerp /
  linear interpolation of its two neighbours at its own stamp. Real trackers (target
  detection, motion capture) produce isolated gross errors -- a flipped or mismatched
  detection -- that are obvious against their neighbours but may lie inside the range of
  the motion, where no distribution-level test can see them. A pose is rejected when its
  rotation or translation deviation exceeds ``threshold`` times the stream's median
  deviation; rejection is iterated (only local maxima each round, so one spike does not
  condemn its neighbours).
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
from scipy.spatial.transform import Rotation

from axxb_cli.core import se3
from axxb_cli.core.means import batch_mean
from axxb_cli.core.motions import MotionSets
from axxb_cli.core.stream import PoseStream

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


def neighbour_deviation(
    t: np.ndarray, poses: np.ndarray, max_gap: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation (rad) and translation deviation of each pose from its neighbours' interpolation.

    Returns (rot, trans, usable); ``usable`` is False for the first and last pose and
    where a neighbour is more than ``max_gap`` seconds away.
    """
    n = t.shape[0]
    rot = np.zeros(n)
    trans = np.zeros(n)
    usable = np.zeros(n, dtype=bool)
    if n < 3:
        return rot, trans, usable
    span = t[2:] - t[:-2]
    alpha = (t[1:-1] - t[:-2]) / span
    r_prev = Rotation.from_matrix(poses[:-2, :3, :3])
    r_next = Rotation.from_matrix(poses[2:, :3, :3])
    predicted = r_prev * Rotation.from_rotvec(alpha[:, None] * (r_prev.inv() * r_next).as_rotvec())
    rot[1:-1] = (predicted.inv() * Rotation.from_matrix(poses[1:-1, :3, :3])).magnitude()
    t_pred = (1.0 - alpha)[:, None] * poses[:-2, :3, 3] + alpha[:, None] * poses[2:, :3, 3]
    trans[1:-1] = np.linalg.norm(poses[1:-1, :3, 3] - t_pred, axis=1)
    usable[1:-1] = (t[1:-1] - t[:-2] <= max_gap) & (t[2:] - t[1:-1] <= max_gap)
    return rot, trans, usable


def temporal_outliers(
    stream: PoseStream, threshold: float = TEMPORAL_THRESHOLD, max_iterations: int = 20
) -> Rejection:
    """Isolated gross errors in a pose stream (see the module docstring).

    The median deviations are computed once, on all usable poses, and fixed: the scale
    then does not shrink as outliers go. Poses without two close neighbours (stream ends,
    gap edges) are judged against the single closest neighbour with twice the threshold.
    """
    t, poses = stream.t, stream.poses
    n = t.shape[0]
    keep = np.ones(n, dtype=bool)
    if n < 5:
        return Rejection(keep, "temporal", threshold)
    period = float(np.median(np.diff(t)))
    max_gap = NEIGHBOUR_GAP_FACTOR * period
    rot, trans, usable = neighbour_deviation(t, poses, max_gap)
    if usable.sum() < 5:
        return Rejection(keep, "temporal", threshold)
    scale_rot = max(float(np.median(rot[usable])), 1e-12)
    scale_trans = max(float(np.median(trans[usable])), 1e-12)
    iterations = 0
    for iterations in range(1, max_iterations + 1):  # noqa: B007 (reported below)
        idx = np.flatnonzero(keep)
        tk, pk = t[idx], poses[idx]
        rot, trans, usable = neighbour_deviation(tk, pk, max_gap)
        score = np.maximum(rot / scale_rot, trans / scale_trans)
        # one-sided check where two neighbours are not available
        d_prev = np.full(idx.shape[0], np.inf)
        d_next = np.full(idx.shape[0], np.inf)
        d_prev[1:] = tk[1:] - tk[:-1]
        d_next[:-1] = tk[1:] - tk[:-1]
        one_sided = ~usable & (np.minimum(d_prev, d_next) <= max_gap)
        if one_sided.any():
            j = np.flatnonzero(one_sided)
            nb = np.where(d_prev[j] <= d_next[j], j - 1, j + 1)
            rel = se3.inverse(pk[nb]) @ pk[j]
            r1 = se3.rotation_angle(rel[:, :3, :3])
            t1 = np.linalg.norm(pk[j, :3, 3] - pk[nb, :3, 3], axis=1)
            score[j] = 0.5 * np.maximum(r1 / scale_rot, t1 / scale_trans)
        padded = np.concatenate([[-np.inf], score, [-np.inf]])
        local_max = (score >= padded[:-2]) & (score >= padded[2:])
        flagged = (score > threshold) & local_max
        if not flagged.any():
            break
        keep[idx[flagged]] = False
    return Rejection(keep, "temporal", threshold, iterations)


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

"""Consensus over paired motions: gross outliers out before a paired solve.

:func:`consensus_motions` is a least-median-of-squares (LMedS) search, RANSAC's
threshold-free sibling (Rousseeuw 1984; breakdown point 50 %):

1. hypotheses from minimal samples: two motions whose rotation axes are at least
   :data:`MIN_AXIS_ANGLE_DEG` apart in both streams and whose angles exceed
   :data:`MIN_SAMPLE_ANGLE_DEG`, each solved in closed form (Park & Martin's rotation, the
   least-squares translation; batched over all hypotheses at once);
2. every hypothesis is scored (on all motions, or a seeded random subset of
   :data:`SCORE_MOTIONS` of them) by the rotation angle of
   ``(X B_i)^-1 A_i X`` and the translation residual ``||t(A_i X) - t(X B_i)||``, each divided
   by the smallest median over the hypotheses (so that neither unit dominates), squared and
   summed; the hypothesis with the least median of that sum wins;
3. the robust noise scales follow from the winner's median residuals (per component:
   median / 1.538, the median of a chi-3 norm, times Rousseeuw's small-sample factor
   1 + 5 / (n - 2));
4. a motion is an inlier when its rotation and translation residuals are both within
   :data:`INLIER_FACTOR` times the median of each (the noise scale without the chi-3
   factor); X is refitted on the inliers
   with ``solver`` and the classification repeated with the refitted X (scales from the
   inliers) until it no longer changes (at most :data:`MAX_ROUNDS` rounds).

Deterministic for a given ``seed``. :func:`consensus_poses` applies it to station data
(paired absolute poses): the motions are all pairs i < j, and a pose is rejected when most
of its motions are (a bad pose spoils every motion it is part of).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaincinv

from axxb_cli.core import se3
from axxb_cli.core.handeye import all_pairs, park
from axxb_cli.core.robotworld import pose_residuals, y_from_x

__all__ = [
    "HYPOTHESES",
    "INLIER_FACTOR",
    "MAX_ROUNDS",
    "MIN_AXIS_ANGLE_DEG",
    "MIN_SAMPLE_ANGLE_DEG",
    "POSE_INLIER_FRACTION",
    "SCORE_MOTIONS",
    "Consensus",
    "consensus_motions",
    "consensus_poses",
    "motion_residuals",
]

#: Number of minimal-sample hypotheses.
HYPOTHESES = 300
#: Hypotheses are scored on at most this many motions (a seeded random subset).
SCORE_MOTIONS = 256
#: Minimal samples need axes at least this far apart (deg), in both streams.
MIN_AXIS_ANGLE_DEG = 15.0
#: ... and rotation angles above this (deg).
MIN_SAMPLE_ANGLE_DEG = 2.0
#: Inlier test: a sample is an inlier when its rotation residual and its translation
#: residual are both at most this many times the (inliers') median of each. For isotropic
#: Gaussian noise the 99.9 % quantile of a 3-vector's norm is 2.6 times its median; 5 leaves
#: room for anisotropic noise (a camera's depth noise 3x its lateral noise: about 4.5) and
#: for the spread of motion residuals with the motions' size, while gross errors (degrees,
#: centimetres against noise of hundredths of a degree, millimetres) stay far outside.
INLIER_FACTOR = 5.0
#: Refit / reclassify rounds at most.
MAX_ROUNDS = 5
#: :func:`consensus_poses` keeps a pose when at least this fraction of its motions are inliers.
POSE_INLIER_FRACTION = 0.5
#: Median of the norm of a 3-vector of independent N(0, 1) components.
_CHI3_MEDIAN = float(np.sqrt(2.0 * gammaincinv(1.5, 0.5)))  # chi2.ppf(0.5, 3)

Solver = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class Consensus:
    """The consensus answer.

    Attributes:
        X: (4, 4) fitted on the inliers with the chosen solver.
        inliers: (n,) bool over the input samples (motions, or poses for
            :func:`consensus_poses`).
        rejected: indices of the rejected samples, ascending.
        rotation_residual_rad: (n,) per-sample rotation residual at X (motions: of A X vs
            X B; poses: of P X vs Y Q).
        translation_residual: (n,) per-sample translation residual (length units).
        sigma_rotation_rad, sigma_translation: the robust per-component noise scales.
        hypotheses: minimal-sample hypotheses scored.
        rounds: refit rounds run.
        Y: (4, 4) for :func:`consensus_poses` (:func:`y_from_x` on the inlier poses).
        info: extra diagnostics (the motion-level mask for poses, the LMedS score).
    """

    X: np.ndarray
    inliers: np.ndarray
    rejected: np.ndarray
    rotation_residual_rad: np.ndarray
    translation_residual: np.ndarray
    sigma_rotation_rad: float
    sigma_translation: float
    hypotheses: int
    rounds: int
    Y: np.ndarray | None = None
    info: dict[str, object] = field(default_factory=dict)


def motion_residuals(A: np.ndarray, B: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation angle (rad) and translation residual of ``A_i X`` vs ``X B_i``.

    ``X`` may be one transform (4, 4) or a stack of hypotheses (k, 4, 4); the results are
    (n,) or (k, n).
    """
    X = np.asarray(X, dtype=np.float64)
    single = X.ndim == 2
    Xs = X[None] if single else X
    R_x, t_x = Xs[:, :3, :3], Xs[:, :3, 3]
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    # R_err = (R_X R_B)^T (R_A R_X), for every hypothesis k and motion n
    left = np.einsum("kij,njl->knil", R_x, R_b)
    right = np.einsum("nij,kjl->knil", R_a, R_x)
    rot = se3.rotation_angle(np.swapaxes(left, -1, -2) @ right)
    t_ax = np.einsum("nij,kj->kni", R_a, t_x) + A[None, :, :3, 3]
    t_xb = np.einsum("kij,nj->kni", R_x, B[:, :3, 3]) + t_x[:, None, :]
    diff = t_ax - t_xb
    trans = np.sqrt(np.einsum("kni,kni->kn", diff, diff))
    return (rot[0], trans[0]) if single else (rot, trans)


def _hypothesis_residuals(
    A: np.ndarray, B: np.ndarray, Xs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`motion_residuals` for many hypotheses (k, 4, 4) at once, by BLAS products.

    The rotation angle comes from the trace only, ``tr(R_B^T R_X^T R_A R_X) =
    vec(R_A)^T (R_X (x) R_X) vec(R_B)`` (accurate to about 1e-8 rad near 0, ample for
    ranking hypotheses); (k, n) arrays.
    """
    n, k = A.shape[0], Xs.shape[0]
    R_x, t_x = Xs[:, :3, :3], Xs[:, :3, 3]
    K = np.einsum("kai,kbj->kabij", R_x, R_x).reshape(k, 9, 9)
    traces = np.einsum("knq,nq->kn", A[:, :3, :3].reshape(n, 9) @ K, B[:, :3, :3].reshape(n, 9))
    rot = np.arccos(np.clip(0.5 * (traces - 1.0), -1.0, 1.0))
    t_ax = (A[:, :3, :3].reshape(3 * n, 3) @ t_x.T).reshape(n, 3, k)  # R_A t_X
    t_xb = (R_x.reshape(3 * k, 3) @ B[:, :3, 3].T).reshape(k, 3, n)  # R_X t_B
    diff = t_ax.transpose(2, 0, 1) + A[None, :, :3, 3] - t_xb.transpose(0, 2, 1) - t_x[:, None, :]
    trans = np.sqrt(np.einsum("kni,kni->kn", diff, diff))
    return rot, trans


def _minimal_samples(
    A: np.ndarray, B: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` index pairs (i, j) of well-conditioned minimal samples."""
    omega_a = se3.so3_log(A[:, :3, :3])
    omega_b = se3.so3_log(B[:, :3, :3])
    angle_a = np.linalg.norm(omega_a, axis=1)
    angle_b = np.linalg.norm(omega_b, axis=1)
    usable = (angle_a > np.deg2rad(MIN_SAMPLE_ANGLE_DEG)) & (
        angle_b > np.deg2rad(MIN_SAMPLE_ANGLE_DEG)
    )
    candidates = np.flatnonzero(usable)
    if candidates.shape[0] < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    axis_a = omega_a / np.where(angle_a > 0, angle_a, 1.0)[:, None]
    axis_b = omega_b / np.where(angle_b > 0, angle_b, 1.0)[:, None]
    limit = np.sin(np.deg2rad(MIN_AXIS_ANGLE_DEG))
    total = candidates.shape[0] * (candidates.shape[0] - 1) // 2
    if total <= 4 * count:  # few motions: every pair, in a seeded order
        i, j = np.triu_indices(candidates.shape[0], k=1)
        order = rng.permutation(i.shape[0])
        i, j = candidates[i[order]], candidates[j[order]]
    else:
        draws = 8 * count
        i = rng.integers(0, candidates.shape[0], draws)
        j = rng.integers(0, candidates.shape[0] - 1, draws)
        j = np.where(j >= i, j + 1, j)
        i, j = candidates[i], candidates[j]
    sin_a = np.linalg.norm(np.cross(axis_a[i], axis_a[j]), axis=1)
    sin_b = np.linalg.norm(np.cross(axis_b[i], axis_b[j]), axis=1)
    good = (sin_a > limit) & (sin_b > limit)
    i, j = i[good][:count], j[good][:count]
    return i, j


def _minimal_solve(A: np.ndarray, B: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Park & Martin's closed form on the two-motion samples (i_k, j_k), batched: (k, 4, 4)."""
    alpha_i, alpha_j = se3.so3_log(A[i, :3, :3]), se3.so3_log(A[j, :3, :3])
    beta_i, beta_j = se3.so3_log(B[i, :3, :3]), se3.so3_log(B[j, :3, :3])
    Mt = np.einsum("ka,kb->kab", alpha_i, beta_i) + np.einsum("ka,kb->kab", alpha_j, beta_j)
    R = se3.project_to_so3(Mt)
    eye = np.eye(3)
    C_i, C_j = eye - A[i, :3, :3], eye - A[j, :3, :3]
    d_i = A[i, :3, 3] - np.einsum("kab,kb->ka", R, B[i, :3, 3])
    d_j = A[j, :3, 3] - np.einsum("kab,kb->ka", R, B[j, :3, 3])
    N = np.swapaxes(C_i, 1, 2) @ C_i + np.swapaxes(C_j, 1, 2) @ C_j
    g = np.einsum("kba,kb->ka", C_i, d_i) + np.einsum("kba,kb->ka", C_j, d_j)
    t = se3.stack_solve(N, g[..., None])[..., 0]
    return se3.make_transform(R, t)


def _scales(rot: np.ndarray, trans: np.ndarray, n_params: int = 2) -> tuple[float, float]:
    """Per-component noise scales from residual norms (median of chi-3 norms)."""
    n = rot.shape[0]
    factor = (1.0 + 5.0 / max(n - n_params, 1)) / _CHI3_MEDIAN
    return float(factor * np.median(rot)), float(factor * np.median(trans))


def _within(r: np.ndarray, s: np.ndarray, sr: float, st: float, floor_t: float) -> np.ndarray:
    """The inlier test: both residuals within INLIER_FACTOR medians (scales -> medians)."""
    median_r = max(sr * _CHI3_MEDIAN, 1e-12)
    median_t = max(st * _CHI3_MEDIAN, floor_t)
    return (r <= INLIER_FACTOR * median_r) & (s <= INLIER_FACTOR * median_t)


def consensus_motions(
    A: np.ndarray,
    B: np.ndarray,
    solver: Solver = park,
    *,
    hypotheses: int = HYPOTHESES,
    seed: int = 0,
) -> Consensus:
    """X by LMedS consensus over paired motions (n, 4, 4), then ``solver`` on the inliers.

    Raises ValueError when no well-conditioned minimal sample exists (single-axis or tiny
    rotations: see :func:`axxb_cli.core.handeye.axis_spread`).
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.ndim != 3 or A.shape != B.shape or A.shape[1:] != (4, 4):
        raise ValueError(f"A and B must be paired stacks (n, 4, 4); got {A.shape}, {B.shape}")
    n = A.shape[0]
    if n < 3:
        raise ValueError(f"consensus needs at least 3 paired motions, got {n}")
    rng = np.random.default_rng(seed)
    i, j = _minimal_samples(A, B, hypotheses, rng)
    if i.shape[0] == 0:
        raise ValueError(
            "no two motions with rotation axes at least "
            f"{MIN_AXIS_ANGLE_DEG:g} deg apart: X is not determined (single-axis motion?)"
        )
    candidates = _minimal_solve(A, B, i, j)
    # score on a seeded subset of at most SCORE_MOTIONS motions (the median of a random
    # subset estimates the median of all; the final classification uses every motion)
    scored = np.arange(n) if n <= SCORE_MOTIONS else np.sort(rng.choice(n, SCORE_MOTIONS, False))
    rot, trans = _hypothesis_residuals(A[scored], B[scored], candidates)
    tiny = np.finfo(np.float64).tiny
    med_r = np.median(rot, axis=1)
    med_t = np.median(trans, axis=1)
    s_r = max(float(np.min(med_r)), tiny)
    s_t = max(float(np.min(med_t)), tiny)
    with np.errstate(over="ignore"):  # exact data: s_r, s_t ~ 0; inf ranks last
        combined = (rot / s_r) ** 2 + (trans / s_t) ** 2
    score = np.median(combined, axis=1)
    best = int(np.argmin(score))
    X = candidates[best]
    rot_best, trans_best = motion_residuals(A, B, X)
    sigma_r, sigma_t = _scales(rot_best, trans_best)
    floor_t = 1e-12 * max(float(np.median(np.linalg.norm(A[:, :3, 3], axis=1))), tiny)

    def classify(r: np.ndarray, s: np.ndarray, sr: float, st: float) -> np.ndarray:
        return _within(r, s, sr, st, floor_t)

    mask = classify(rot_best, trans_best, sigma_r, sigma_t)
    rounds = 0
    for rounds in range(1, MAX_ROUNDS + 1):  # noqa: B007 - reported
        if np.count_nonzero(mask) < 2:
            break
        X = solver(A[mask], B[mask])
        r, s = motion_residuals(A, B, X)
        sigma_r, sigma_t = _scales(r[mask], s[mask], 0)
        new_mask = classify(r, s, sigma_r, sigma_t)
        if np.array_equal(new_mask, mask):
            break
        mask = new_mask
    r, s = motion_residuals(A, B, X)
    return Consensus(
        X=X,
        inliers=mask,
        rejected=np.flatnonzero(~mask),
        rotation_residual_rad=r,
        translation_residual=s,
        sigma_rotation_rad=sigma_r,
        sigma_translation=sigma_t,
        hypotheses=int(i.shape[0]),
        rounds=rounds,
        info={"lmeds_score": float(score[best]), "minimal_sample": [int(i[best]), int(j[best])]},
    )


def consensus_poses(
    P: np.ndarray,
    Q: np.ndarray,
    solver: Solver = park,
    *,
    hypotheses: int = HYPOTHESES,
    seed: int = 0,
) -> Consensus:
    """Station data: reject bad poses by consensus over all-pairs motions.

    Args:
        P: (n, 4, 4) hand poses in the base; Q: (n, 4, 4) eye poses in the target frame,
            paired (same stations).
        solver: paired hand-eye solver ``(A, B) -> X`` for the final fit.

    The motions are :func:`axxb_cli.core.handeye.all_pairs` (OpenCV's set); after
    :func:`consensus_motions`, pose k is kept when at least :data:`POSE_INLIER_FRACTION` of
    the motions it takes part in are inliers. X is refitted with ``solver`` on the motions
    between kept poses, Y by :func:`y_from_x` on the kept poses; the residuals are those of
    ``P_k X`` against ``Y Q_k`` (degrees converted to radians) for every pose.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    n = P.shape[0]
    if P.shape != Q.shape or n < 4:
        raise ValueError(f"consensus_poses needs paired stacks of at least 4 poses, got {n}")
    A, B = all_pairs(P, Q)
    i, j = np.triu_indices(n, k=1)
    motions = consensus_motions(A, B, solver, hypotheses=hypotheses, seed=seed)
    inlier_counts = np.bincount(i, motions.inliers, n) + np.bincount(j, motions.inliers, n)
    fraction = inlier_counts / (n - 1)
    keep = fraction >= POSE_INLIER_FRACTION
    if np.count_nonzero(keep) < 3:
        keep = np.ones(n, dtype=bool)
    tiny = np.finfo(np.float64).tiny
    floor_t = 1e-12 * max(float(np.median(np.linalg.norm(P[:, :3, 3], axis=1))), tiny)
    rounds = 0
    for rounds in range(1, MAX_ROUNDS + 1):  # noqa: B007 - reported
        A_kept, B_kept = all_pairs(P[keep], Q[keep])
        X = solver(A_kept, B_kept)
        Y = y_from_x(P[keep], Q[keep], X)
        rot_deg, trans = pose_residuals(P, Q, X, Y)
        rot = np.deg2rad(rot_deg)
        sigma_r, sigma_t = _scales(rot[keep], trans[keep], 0)
        new_keep = _within(rot, trans, sigma_r, sigma_t, floor_t)
        if np.count_nonzero(new_keep) < 3 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return Consensus(
        X=X,
        inliers=keep,
        rejected=np.flatnonzero(~keep),
        rotation_residual_rad=rot,
        translation_residual=trans,
        sigma_rotation_rad=sigma_r,
        sigma_translation=sigma_t,
        hypotheses=motions.hypotheses,
        rounds=rounds,
        Y=Y,
        info={
            "motion_inliers": motions.inliers,
            "pose_inlier_fraction": fraction,
            "lmeds_score": motions.info["lmeds_score"],
        },
    )

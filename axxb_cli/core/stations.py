"""Refinement of X and Y on station poses: robust first, then efficient (feasible GLS).

Station data (synchronous pose pairs ``(P_i, Q_i)``, ``P_i X = Y Q_i``): the residual of
sample i is ``e_i = (rotation vector, translation)`` of ``(Y Q_i)^-1 P_i X`` in the eye
frame (:func:`axxb_cli.core.paired.eye_frame_residuals`). To first order
``e_i = -xi_i + Ad(X^-1) eta_i`` for right-multiplied eye noise ``xi_i`` and hand noise
``eta_i`` (Eq. 16's adjoint), so with a camera whose noise is anisotropic in its own frame
the residuals share one covariance there, and the maximum-likelihood X and Y minimise
``sum_i e_i^T S^-1 e_i``. :func:`refine_stations` estimates it in three steps:

1. **robust**: :func:`axxb_cli.core.paired.refine_station_poses` (per-axis MAD scales,
   Huber loss at 3 sigma, scales re-estimated until they settle);
2. **rejection**: a sample with a component beyond :data:`REJECT_SIGMA` scales is a gross
   outlier and is left out (listed); the scale per component is the RMS with each
   squared residual clipped at (3 MAD scales)^2 (Huber's clipped second moment, bounded
   influence), so that a noisy MAD of few samples does not reject inliers;
3. **efficient**: on the kept samples, per-axis scales by Huber's Proposal 2
   (``s_k^2 = sum_i min(r_ik^2, (c s_k)^2) / ((n - 2) beta)``, its fixed point, c = 3,
   ``beta = E[min(z^2, c^2)]`` for standard normal z, so s_k is consistent for Gaussian
   noise) alternated with the weighted fit (Huber at 3 s_k) until the scales change by
   less than :data:`SETTLED` (feasible generalised least squares, diagonal S).

Why not the MAD scales throughout: the median of 10-20 residuals is a noisy scale (37 %
efficiency), and the fixed point of the MAD passes depends on the start, up to 1e-3 rad
in X between the closed forms' starts on 10 stations, as large as X's error. The
Proposal-2 scales settle to one fixed point (start dependence below 1e-4 rad, median
5e-7) and are 3-7 % more efficient on 10 stations (docs/math.md, "Measured"). Why not a
full 6x6 S: estimated from 10-50 samples it cost 7-29 % in X's RMS error (measured).
Why the rejection: Huber's loss bounds but does not remove a gross outlier's pull (one
5-30 deg outlier among 10 stations moved X by 2-60x its error); after the rejection X is
as good as on the inliers alone.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import norm

from axxb_cli.core import se3
from axxb_cli.core.paired import eye_frame_residuals, refine_station_poses, weighted_eye_fit

__all__ = ["HUBER", "REJECT_SIGMA", "proposal2_scales", "refine_stations"]

#: Huber threshold (scales) of the loss and of the scale estimate.
HUBER = 3.0
#: E[min(z^2, c^2)] for z ~ N(0, 1), c = HUBER: Proposal 2's consistency factor.
BETA = float(
    (2 * norm.cdf(HUBER) - 1) - 2 * HUBER * norm.pdf(HUBER) + HUBER**2 * 2 * norm.sf(HUBER)
)
#: A sample with a residual component beyond this many scales is rejected (step 2).
REJECT_SIGMA = 6.0
#: Step 3: no scale below this fraction of the equal-weights fit's residual scale.
SCALE_FLOOR = 0.5
#: Step 3 stops when no scale changes by more than this fraction.
SETTLED = 1e-3
#: At most this many fit passes in step 3.
MAX_PASSES = 10
#: Parameters per residual component (12 parameters over 6 components): the degrees of
#: freedom of a scale are n - 2.
PARAMS_PER_COMPONENT = 2


def clipped_scales(r: np.ndarray, scale: np.ndarray, dof: float | None = None) -> np.ndarray:
    """Per-column RMS of ``r`` (n, 6) with the squares clipped at ``(HUBER scale)^2``;
    ``dof`` defaults to n - :data:`PARAMS_PER_COMPONENT`."""
    if dof is None:
        dof = r.shape[0] - PARAMS_PER_COMPONENT
    clipped = np.minimum(r**2, (HUBER * scale) ** 2)
    return np.sqrt(np.sum(clipped, axis=0) / (max(dof, 1.0) * BETA))


def leverages(jac: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Leverages ``h = diag(J (J^T J)^-1 J^T)`` of the fit's residuals, shaped ``shape``
    and capped at 0.95: ``r / sqrt(1 - h)`` has the noise's variance (to first order), so
    scales from it do not collapse on a component the 12 parameters can fit exactly."""
    J = np.asarray(jac, dtype=np.float64)
    h = np.einsum("ij,ij->i", J @ np.linalg.pinv(J.T @ J), J)
    return np.clip(h, 0.0, 0.95).reshape(shape)


def proposal2_scales(
    r: np.ndarray, start: np.ndarray, floor: np.ndarray, dof: float | None = None
) -> np.ndarray:
    """Huber's Proposal 2 scale per column of ``r`` (n, 6): the fixed point of
    :func:`clipped_scales` from ``start`` (at most 50 iterations, floored)."""
    s = np.maximum(start, floor)
    for _ in range(50):
        new = np.maximum(clipped_scales(r, s, dof), floor)
        if np.all(np.abs(new - s) <= 1e-9 * s):
            return new
        s = new
    return s


def _pooled_fit_scales(
    P: np.ndarray, Q: np.ndarray, X1: np.ndarray, Y1: np.ndarray, s1: np.ndarray, floor: np.ndarray
) -> np.ndarray:
    """Per-component clipped scales of the residuals of the fit with one scale for the
    three rotation and one for the three translation components (their mean squares;
    three passes): a reference that does not depend on the start (unlike the MAD passes)
    for the scales' lower bound."""

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X1 @ se3.exp(p[:6]), Y1 @ se3.exp(p[6:])

    def pooled(scale: np.ndarray) -> np.ndarray:
        return np.repeat(np.sqrt([np.mean(scale[:3] ** 2), np.mean(scale[3:] ** 2)]), 3)

    p = np.zeros(12)
    s = np.maximum(pooled(s1), floor)
    for _ in range(3):

        def fun(q: np.ndarray, s: np.ndarray = s) -> np.ndarray:
            return (eye_frame_residuals(P, Q, *unpack(q)) / s).ravel()

        p = least_squares(
            fun, p, method="trf", loss="huber", f_scale=HUBER, x_scale="jac",
            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2400,
        ).x  # fmt: skip
        s = np.maximum(pooled(clipped_scales(eye_frame_residuals(P, Q, *unpack(p)), s)), floor)
    r = eye_frame_residuals(P, Q, *unpack(p))
    return clipped_scales(r, s)


def refine_stations(
    P: np.ndarray, Q: np.ndarray, X0: np.ndarray, Y0: np.ndarray, reject: bool = True
) -> tuple[np.ndarray, np.ndarray, dict[str, object]]:
    """X and Y on station pose pairs (module docstring): robust, rejection, efficient.

    ``reject=False`` skips step 2 (every sample is kept: ``--no-robust``).

    Returns (X, Y, info): ``sigma`` (the six scales used last: rotation rad, translation
    in length units), ``rejected`` (indices of the samples left out in step 2),
    ``success``, ``message``, ``passes`` (of step 3). When step 2 would leave fewer than
    half the samples (or fewer than 4), step 1's answer is returned (nothing rejected).
    """
    X1, Y1, info = refine_station_poses(P, Q, X0, Y0)
    sigma1 = np.asarray(info["sigma"], dtype=np.float64)
    n = P.shape[0]
    out: dict[str, object] = {**info, "rejected": [], "passes": 0, "stage": "robust"}
    if not info["success"] or not np.isfinite(X1).all():
        return X1, Y1, out
    spread = float(np.abs(P[:, :3, 3]).max() + np.abs(Q[:, :3, 3]).max())
    floor = np.r_[np.full(3, 1e-12), np.full(3, 1e-12 * max(spread, 1e-300))]
    r = eye_frame_residuals(P, Q, X1, Y1)
    s_reject = np.maximum(clipped_scales(r, sigma1), floor)
    keep = np.max(np.abs(r) / s_reject, axis=1) <= REJECT_SIGMA
    if not reject:
        keep[:] = True
    if keep.sum() < max(4, (n + 1) // 2):
        return X1, Y1, out
    Pk, Qk = P[keep], Q[keep]
    # no scale below a fraction of the scale the equal-weights fit leaves: with few
    # samples the weighted fit can drive one component's residuals towards zero and its
    # weight towards infinity (the likelihood with free scales is unbounded there)
    floor = np.maximum(floor, SCALE_FLOOR * _pooled_fit_scales(Pk, Qk, X1, Y1, sigma1, floor))

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X1 @ se3.exp(p[:6]), Y1 @ se3.exp(p[6:])

    p = np.zeros(12)
    r = eye_frame_residuals(Pk, Qk, X1, Y1)
    s = proposal2_scales(r, sigma1, floor)
    success, message, passes = True, "", 0
    for passes in range(1, MAX_PASSES + 1):  # noqa: B007 - reported
        fit, success, message = weighted_eye_fit(Pk, Qk, unpack, p, s, HUBER)
        p = fit.x
        r = eye_frame_residuals(Pk, Qk, *unpack(p)) / np.sqrt(1.0 - leverages(fit.jac, r.shape))
        new = proposal2_scales(r, s, floor, dof=r.shape[0])
        settled = bool(np.all(np.abs(new - s) <= SETTLED * s))
        s = new
        if settled or not success:
            break
    if not success:
        return X1, Y1, out
    X, Y = unpack(p)
    out.update(
        sigma=s,
        success=True,
        message=message,
        rejected=np.flatnonzero(~keep).tolist(),
        passes=passes,
        stage="efficient",
    )
    return X, Y, out

"""Registry adapters of the classical paired methods: closed forms -> :class:`Result`.

Hand-eye methods on paired motions (``A_i X = X B_i``, rows corresponding):
``tsai``, ``park``, ``horaud``, ``andreff``, ``daniilidis`` (:mod:`axxb_cli.core.handeye`:
Tsai & Lenz 1989, Park & Martin 1994, Horaud & Dornaika 1995, Andreff et al. 1999,
Daniilidis 1999). Robot-world methods on paired *absolute poses* (``P_i X = Y Q_i``):
``shah`` and ``li`` (:mod:`axxb_cli.core.robotworld`: Shah 2013, Li et al. 2010); they
return X and Y.

The rotation-axis spread (:func:`axxb_cli.core.handeye.axis_spread`) is checked by
:func:`check_spread`, which :func:`axxb_cli.core.solvers.solve` runs for every paired
method (kronecker too) and the robot-world adapters on their all-pairs motions: an
unusable spread (no rotation, a single axis) raises
:class:`~axxb_cli.errors.DegenerateMotionError`, a doubtful one (nearly parallel axes,
rotations below 1 deg) is a warning of the Result. The metrics are kronecker's residual
pair (``rotation_residual_rad``, ``translation_residual``: RMS over the pairs of the angle
between ``A_i X`` and ``X B_i`` and of the translation difference) plus ``axis_spread`` and
``rms_angle_rad``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from axxb_cli.core import handeye, robotworld, se3
from axxb_cli.core.kronecker import KRONECKER_RESIDUAL_WARN_RAD
from axxb_cli.core.likelihood import DEFAULT_FIT
from axxb_cli.core.result import Result
from axxb_cli.errors import DegenerateMotionError

__all__ = [
    "HANDEYE_METHODS",
    "ROBOTWORLD_METHODS",
    "check_spread",
    "motion_fit",
    "motion_indices",
    "pose_pair_fit",
    "poses_to_motions",
    "solve_handeye",
    "solve_robotworld",
    "weighted_eye_fit",
]

HANDEYE_METHODS = tuple(handeye.METHODS)
ROBOTWORLD_METHODS = tuple(robotworld.METHODS)
#: At most this many poses enter the all-pairs motion set (n (n - 1) / 2 motions); more
#: are paired by :func:`axxb_cli.core.motions.spread_pair_indices`.
ALL_PAIRS_MAX = 60


def poses_to_motions(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Paired motions from paired poses: all pairs (OpenCV's set) up to
    :data:`ALL_PAIRS_MAX` poses, else each pose with the poses n/2 and n/3 later."""
    if P.shape[0] <= ALL_PAIRS_MAX:
        return handeye.all_pairs(P, Q)
    from axxb_cli.core.motions import spread_pair_indices

    i, j = spread_pair_indices(P.shape[0])
    return se3.inverse(P)[i] @ P[j], se3.inverse(Q)[i] @ Q[j]


def motion_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The index pairs (f, s) of :func:`poses_to_motions`' motions ``P_f^-1 P_s`` on n poses,
    in its order (all pairs: f = j, s = i of :func:`axxb_cli.core.handeye.all_pairs`)."""
    if n <= ALL_PAIRS_MAX:
        i, j = np.triu_indices(n, k=1)
        return j, i
    from axxb_cli.core.motions import spread_pair_indices

    return spread_pair_indices(n)


def motion_fit(A: np.ndarray, B: np.ndarray, X: np.ndarray) -> dict[str, float]:
    """RMS rotation (rad) and translation residual of ``A_i X`` against ``X B_i``."""
    AX = A @ X
    XB = X @ B
    angle = se3.rotation_angle(np.swapaxes(XB[:, :3, :3], 1, 2) @ AX[:, :3, :3])
    trans = np.linalg.norm(AX[:, :3, 3] - XB[:, :3, 3], axis=1)
    return {
        "rotation_residual_rad": float(np.sqrt(np.mean(angle**2))),
        "translation_residual": float(np.sqrt(np.mean(trans**2))),
    }


def pose_pair_fit(P: np.ndarray, Q: np.ndarray, X: np.ndarray) -> dict[str, float]:
    """:func:`motion_fit` of :func:`poses_to_motions`' motions, from the poses.

    Up to :data:`ALL_PAIRS_MAX` poses (all pairs A = P_j^-1 P_i, B = Q_j^-1 Q_i, i < j)
    without forming the n (n - 1) / 2 motions; the same residuals to round-off. With
    U_i = R_Pi R_X, W_j = R_Qj R_X^T R_Pj^T and u_i = R_Pi t_X + t_Pi:

    * the rotation residual is the angle of (X B)^T-rotation times (A X)'s,
      R_B^T R_X^T R_A R_X = R_Qi^T W_j U_i, whose entries are bilinear in (W_j, the pair
      (R_Qi, U_i)): with :func:`axxb_cli.core.se3.rotation_angle`'s linear parts folded
      in, one (n x 9) @ (9 x 4n) product gives them for every (j, i);
    * the translation residual t(A X) - t(X B) = R_Pj^T u_i - R_X R_Qj^T t_Qi - c_j with
      c_j = R_Pj^T t_Pj - R_X R_Qj^T t_Qj + t_X: one (3n x 6) @ (6 x n) product.

    (The same expressions as A X and X B, multiplied out; no orthogonality is assumed.)
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    n = P.shape[0]
    if n > ALL_PAIRS_MAX:
        return motion_fit(*poses_to_motions(P, Q), X)
    j, pair_rows, pair_blocks = _pair_gathers(n)
    R_p, R_q, R_x = P[:, :3, :3], Q[:, :3, :3], X[:3, :3]
    t_p, t_q, t_x = P[:, :3, 3], Q[:, :3, 3], X[:3, 3]
    # rotation: parts[j, (i, p)] = sum_kl W_j[k, l] T_i[(k, l), p] with
    # T_i[(k, l), p] = sum_ab R_Qi[k, a] U_i[l, b] ANGLE[(a, b), p]
    U = (R_p.reshape(3 * n, 3) @ R_x).reshape(n, 3, 3)
    W = R_q @ U.transpose(0, 2, 1)
    outer = R_q[:, :, None, :, None] * U[:, None, :, None, :]  # [i, k, l, a, b]
    T = (outer.reshape(9 * n, 9) @ se3._ANGLE_PARTS).reshape(n, 9, 4).transpose(1, 0, 2)
    parts = (W.reshape(n, 9) @ T.reshape(9, 4 * n)).reshape(n * n, 4).take(pair_rows, axis=0)
    s = parts[:, :3]
    angle = np.arctan2(np.sqrt(se3.einsum("ni,ni->n", s, s)), parts[:, 3] - 0.5)
    # translation: rows (j, a) of [R_Pj^T | -R_X R_Qj^T] times the columns [u_i; t_Qi]
    L = np.empty((n, 3, 6))
    L[:, :, :3] = R_p.transpose(0, 2, 1)
    R_x_R_q_t = (R_q.reshape(3 * n, 3) @ R_x.T).reshape(n, 3, 3).transpose(0, 2, 1)
    np.negative(R_x_R_q_t, out=L[:, :, 3:])
    columns = np.empty((6, n))
    columns[:3] = (R_p.reshape(3 * n, 3) @ t_x).reshape(n, 3).T + t_p.T
    columns[3:] = t_q.T
    own = se3.einsum("jab,jb->ja", L, np.concatenate([t_p, t_q], axis=1)) + t_x  # c_j
    products = (L.reshape(3 * n, 6) @ columns).reshape(-1)
    difference = products.take(pair_blocks) - own[j]
    trans_sq = se3.einsum("ni,ni->n", difference, difference)
    return {
        "rotation_residual_rad": float(np.sqrt(np.mean(angle**2))),
        "translation_residual": float(np.sqrt(np.mean(trans_sq))),
    }


@functools.lru_cache(maxsize=8)
def _pair_gathers(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the pairs i < j of n poses (:func:`axxb_cli.core.handeye.all_pairs`' order): j,
    the flat indices j n + i of an (n, n) array, and (N, 3) of (j, a, i) in (n, 3, n)."""
    i, j = np.triu_indices(n, k=1)
    blocks = (3 * j[:, None] + np.arange(3)[None, :]) * n + i[:, None]
    for array in (i, j, blocks):
        array.flags.writeable = False
    return j, j * n + i, blocks


def check_spread(A: np.ndarray, B: np.ndarray, method: str) -> tuple[dict[str, float], list[str]]:
    """Axis-spread metrics and warnings; raises DegenerateMotionError when unusable."""
    spread = handeye.axis_spread(A, B)
    metrics = {"axis_spread": float(spread.spread), "rms_angle_rad": float(spread.rms_angle_rad)}
    if spread.level == "unusable":
        raise DegenerateMotionError(
            f"{method}: the motions rotate about a single axis or not at all, so X is "
            f"undetermined: {'; '.join(spread.reasons)}",
            hint="record motions about at least two non-parallel axes",
        )
    warnings = [f"{method}: {reason}" for reason in spread.reasons]
    return metrics, warnings


def _fit_warnings(metrics: dict[str, float], method: str) -> list[str]:
    rms = metrics["rotation_residual_rad"]
    if rms > KRONECKER_RESIDUAL_WARN_RAD:
        return [
            f"{method}: the pairs do not fit A_i X = X B_i: RMS rotation residual "
            f"{np.degrees(rms):.1f} deg (threshold {np.degrees(KRONECKER_RESIDUAL_WARN_RAD):.1f}"
            " deg); the pairs do not correspond: check --max-dt (max_dt) and the clock offset, or "
            "use a batch method"
        ]
    return []


def solve_handeye(method: str) -> Callable[..., Result]:
    """The registry function of a paired hand-eye method: ``(A, B, fit) -> Result``."""
    closed_form = handeye.METHODS[method]

    def function(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
        if A.shape[0] != B.shape[0]:
            raise DegenerateMotionError(
                f"{method} needs corresponding pairs, but there are {A.shape[0]} A and "
                f"{B.shape[0]} B motions; pair the streams by time or use a batch method"
            )
        X = closed_form(A, B)
        metrics = motion_fit(A, B, X)
        return Result(
            X=X,
            method=method,
            n_a=int(A.shape[0]),
            n_b=int(B.shape[0]),
            metrics=metrics,
            warnings=_fit_warnings(metrics, method),
        )

    function.__doc__ = f"{method} on paired motions (A_i, B_i): {closed_form.__doc__}"
    function.__name__ = f"solve_{method}"
    return function


def solve_robotworld(method: str) -> Callable[..., Result]:
    """The registry function of a robot-world method: ``(P, Q, fit) -> Result`` with Y.

    ``P`` (n, 4, 4) are the hand poses in A's reference frame and ``Q`` the eye poses in
    B's, paired by row (absolute poses, not motions).
    """
    closed_form = robotworld.METHODS[method]

    def function(P: np.ndarray, Q: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
        if P.shape[0] != Q.shape[0]:
            raise DegenerateMotionError(
                f"{method} needs paired absolute poses, but there are {P.shape[0]} A and "
                f"{Q.shape[0]} B poses; pair the streams by time"
            )
        A, B = poses_to_motions(P, Q)
        metrics, warnings = check_spread(A, B, method)
        X, Y = closed_form(P, Q)
        rot_deg, trans = robotworld.pose_residuals(P, Q, X, Y)
        metrics = {
            **pose_pair_fit(P, Q, X),
            "pose_rotation_residual_rad": float(np.sqrt(np.mean(np.deg2rad(rot_deg) ** 2))),
            "pose_translation_residual": float(np.sqrt(np.mean(trans**2))),
            **metrics,
        }
        return Result(
            X=X,
            method=method,
            n_a=int(P.shape[0]),
            n_b=int(Q.shape[0]),
            metrics=metrics,
            warnings=[*warnings, *_fit_warnings(metrics, method)],
            Y=Y,
        )

    function.__doc__ = f"{method} on paired poses (P_i, Q_i): {closed_form.__doc__}"
    function.__name__ = f"solve_{method}"
    return function


# --------------------------------------------------------------------------- refinement

#: Huber threshold in units of the per-axis noise scale (as :mod:`axxb_cli.core.refine`).
EYE_HUBER = 3.0
#: At most this many passes of scale re-estimation.
EYE_PASSES = 4


def eye_frame_residuals(P: np.ndarray, Q: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(n, 6) residuals of ``P_i X`` against ``Y Q_i`` in the eye frame: the rotation
    vector and the translation of ``(Y Q_i)^-1 P_i X``."""
    E = se3.inverse(Y @ Q) @ P @ X
    return np.concatenate([se3.so3_log(E[:, :3, :3]), E[:, :3, 3]], axis=1)


def weighted_eye_fit(
    P: np.ndarray,
    Q: np.ndarray,
    unpack: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    p0: np.ndarray,
    scales: np.ndarray,
    huber: float,
) -> tuple[Any, bool, str]:
    """One Huber least-squares fit of the eye-frame residuals divided by ``scales``
    (``unpack(p) -> (X, Y)``): ``(fit, success, message)``, ``fit.x`` the parameters."""
    from scipy.optimize import least_squares

    def fun(q: np.ndarray) -> np.ndarray:
        return (eye_frame_residuals(P, Q, *unpack(q)) / scales).ravel()

    fit = least_squares(
        fun, p0, method="trf", loss="huber", f_scale=huber, x_scale="jac",
        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=2400,
    )  # fmt: skip
    return fit, bool(fit.status > 0 and np.isfinite(fit.x).all()), str(fit.message)


def refine_station_poses(
    P: np.ndarray, Q: np.ndarray, X0: np.ndarray, Y0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict[str, object]]:
    """Refine X and Y on paired station poses, residuals in the eye frame, per axis.

    Like :func:`axxb_cli.core.refine.refine_poses` (right perturbations of X0 and Y0,
    Huber loss, robust scales re-estimated until they settle), but the residual
    ``(Y Q_i)^-1 P_i X`` is expressed in the eye (camera) frame and each of its six
    components gets its own robust scale (1.4826 median |r|). A camera's noise is
    anisotropic in its own frame (depth several times the lateral noise); per-axis scales
    there weight the samples close to their likelihood. Unit-free like the rest: lengths
    scaled by k scale the translation scales by k.

    Returns (X, Y, info) with ``sigma`` (the six scales) and ``success``.
    """

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X0 @ se3.exp(p[:6]), Y0 @ se3.exp(p[6:])

    p = np.zeros(12)
    r = eye_frame_residuals(P, Q, X0, Y0)
    spread = float(np.abs(P[:, :3, 3]).max() + np.abs(Q[:, :3, 3]).max())
    floor = np.r_[np.full(3, 1e-12), np.full(3, 1e-12 * max(spread, 1e-300))]
    sigma = np.maximum(1.4826 * np.median(np.abs(r), axis=0), floor)
    success = True
    message = ""
    for _ in range(EYE_PASSES):
        fit, success, message = weighted_eye_fit(P, Q, unpack, p, sigma, EYE_HUBER)
        p = fit.x
        r = eye_frame_residuals(P, Q, *unpack(p))
        new = np.maximum(1.4826 * np.median(np.abs(r), axis=0), floor)
        settled = bool(np.all(np.abs(new - sigma) <= 0.05 * sigma))
        sigma = new
        if settled:
            break
    X, Y = unpack(p)
    return X, Y, {"sigma": sigma, "success": success, "message": message}

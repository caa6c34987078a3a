"""Robot-world / hand-eye calibration on paired absolute poses: ``P_i X = Y Q_i``.

``P_i`` (n, 4, 4) is the hand in the robot base (stream A), ``Q_i`` (n, 4, 4) the eye in a
fixed world / target frame (stream B), taken at the same instants. X is the eye's pose in
the hand frame (as everywhere in axxb) and Y the pose of B's reference frame in A's
reference frame: the target (world) in the base for eye-in-hand; for eye-to-hand (A = base
in hand, B = camera in marker) X is the camera in the base and Y the marker in the hand.

The two closed forms are the estimators of OpenCV's ``cv2.calibrateRobotWorldHandEye``
written in its own formulation ``A_i X' = Z B_i`` with ``A_i = Q_i^-1`` (world in camera),
``B_i = P_i^-1`` (base in gripper), ``X' = Y^-1`` (base in world) and ``Z = X^-1`` (gripper in
camera), so that their least-squares problems, and hence their answers, are the same. The
code is our own.

:func:`y_from_x` gives the best Y for a known X, :func:`pose_residuals` and
:func:`summarize_residuals` the per-sample residuals of ``P_i X`` against ``Y Q_i``.
"""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.handeye import lstsq_stacked

__all__ = [
    "METHODS",
    "li",
    "li_from_solution",
    "li_system",
    "pose_residuals",
    "shah",
    "summarize_residuals",
    "y_from_x",
]

_EYE3 = np.eye(3)


def _check(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (4, 4) or P.shape != Q.shape:
        raise ValueError(f"P and Q must be paired stacks (n, 4, 4); got {P.shape} and {Q.shape}")
    if P.shape[0] < 3:
        raise ValueError(f"at least 3 paired poses are needed, got {P.shape[0]}")
    return P, Q


def _normalise_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation to ``sign(det M) M`` (a linear solution's rotation block)."""
    sign = 1.0 if np.linalg.det(M) >= 0 else -1.0
    return se3.project_to_so3(sign * M)


def _invert_pair(X_prime: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) = (Z^-1, X'^-1) from the A X' = Z B formulation."""
    return se3.inverse(Z), se3.inverse(X_prime)


def shah(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shah (2013), "Solving the robot-world/hand-eye calibration problem using the Kronecker
    product", J. Mechanisms and Robotics 5(3): 031007.

    In the paper's form ``A_i X' = Z B_i`` (A_i = Q_i^-1, B_i = P_i^-1): the rotations satisfy
    ``vec(R_Z) = (R_B (x) R_A) vec(R_X') `` for every i (column-major vec), so vec R_X' and
    vec R_Z are the right and left singular vectors of the largest singular value of
    ``K = sum_i R_B (x) R_A``; each is rescaled to det +1 and projected
    onto SO(3). The translations follow by linear least squares on
    ``-R_A t_X' + t_Z = t_A - R_Z t_B``.

    Returns:
        (X, Y): X the eye in the hand frame, Y B's reference frame in A's (``P_i X = Y Q_i``).
    """
    P, Q = _check(P, Q)
    A = se3.inverse(Q)
    B = se3.inverse(P)
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    n = P.shape[0]
    # kron(R_B, R_A)[(i,k),(j,l)] = R_B[i,j] R_A[k,l], summed over the stack (one product).
    K = (R_b.reshape(n, 9).T @ R_a.reshape(n, 9)).reshape(3, 3, 3, 3)
    K = K.transpose(0, 2, 1, 3).reshape(9, 9)
    U, _, Vt = np.linalg.svd(K)
    R_xp = _normalise_rotation(Vt[0].reshape(3, 3).T)  # column-major vec -> matrix
    R_z = _normalise_rotation(U[:, 0].reshape(3, 3).T)
    M = np.zeros((n, 3, 6))
    M[:, :, :3] = -R_a
    M[:, :, 3:] = _EYE3
    b = A[:, :3, 3] - B[:, :3, 3] @ R_z.T
    t = lstsq_stacked(M, b)
    return _invert_pair(se3.make_transform(R_xp, t[:3]), se3.make_transform(R_z, t[3:]))


def li(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Li, Wang & Wu (2010), "Simultaneous robot-world and hand-eye calibration using
    dual-quaternions and Kronecker product", Int. J. Physical Sciences 5(10): 1530-1536.

    The Kronecker form (their Eq. 19) in ``A_i X' = Z B_i`` (A_i = Q_i^-1, B_i = P_i^-1): one
    linear system in (vec R_X', vec R_Z, t_X', t_Z) (vec row-major),
    ``(R_A (x) I) vec R_X' - (I (x) R_B^T) vec R_Z = 0`` and
    ``(I (x) t_B^T) vec R_Z - R_A t_X' + t_Z = t_A``, solved by least squares over all poses;
    each rotation block is rescaled to det +1 and projected onto SO(3), the translations are
    the solution's (not re-solved). The weighting of the rotation and translation rows
    depends on the length unit, as in the paper.

    Returns:
        (X, Y) as :func:`shah`.
    """
    P, Q = _check(P, Q)
    return li_from_solution(lstsq_stacked(*li_system(P, Q)))


def li_system(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stacked system ``M_i x = b_i`` of :func:`li` ((n, 12, 24) and (n, 12))."""
    A = se3.inverse(Q)
    B = se3.inverse(P)
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    n = P.shape[0]
    M = np.zeros((n, 12, 24))
    # (R_A (x) I_3)[(i,k),(j,l)] = R_A[i,j] delta_kl and
    # -(I_3 (x) R_B^T)[(i,k),(j,l)] = -delta_ij R_B[l,k], block by block (the other entries
    # are zeros)
    kron_a = M[:, :9, :9].reshape(n, 3, 3, 3, 3)  # views (splitting axes): [n, i, k, j, l]
    kron_b = M[:, :9, 9:18].reshape(n, 3, 3, 3, 3)
    minus_b_t = -R_b.transpose(0, 2, 1)  # [n, k, l] = -R_B[l, k]
    for d in range(3):
        kron_a[:, :, d, :, d] = R_a
        kron_b[:, d, :, d, :] = minus_b_t
    t_b = B[:, :3, 3]
    for row in range(3):  # I_3 (x) t_B^T
        M[:, 9 + row, 9 + 3 * row : 12 + 3 * row] = t_b
    M[:, 9:, 18:21] = -R_a
    M[:, 9:, 21:24] = _EYE3
    b = np.zeros((n, 12))
    b[:, 9:] = A[:, :3, 3]
    return M, b


def li_from_solution(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of :func:`li` from the least-squares solution x (24,) of its system."""
    R_xp = _normalise_rotation(x[:9].reshape(3, 3))
    R_z = _normalise_rotation(x[9:18].reshape(3, 3))
    return _invert_pair(se3.make_transform(R_xp, x[18:21]), se3.make_transform(R_z, x[21:24]))


#: The robot-world solvers by name: ``(P, Q) -> (X, Y)``.
METHODS = {"shah": shah, "li": li}


def y_from_x(P: np.ndarray, Q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The best Y for a given X: ``argmin_Y sum_i ||P_i X - Y Q_i||_F^2`` (chordal).

    R_Y is the rotation nearest to ``sum_i R_{P_i} R_X R_{Q_i}^T`` (SO(3) projection of the
    mean of the per-sample estimates ``P_i X Q_i^-1``), and for that R_Y the least-squares
    translation is the mean of ``t(P_i X) - R_Y t_{Q_i}``. Exact when the data are.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    PX = P @ X
    R = se3.project_to_so3(np.einsum("nij,nkj->ik", PX[:, :3, :3], Q[:, :3, :3]))
    t = np.mean(PX[:, :3, 3] - Q[:, :3, 3] @ R.T, axis=0)
    return se3.make_transform(R, t)


def pose_residuals(
    P: np.ndarray, Q: np.ndarray, X: np.ndarray, Y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample residuals of ``P_i X`` against ``Y Q_i`` (both the eye in A's frame).

    Returns:
        rot_deg (n,): rotation angle of ``(Y Q_i)^-1 P_i X`` in degrees;
        trans (n,): ``||t(P_i X) - t(Y Q_i)||`` in the input's length unit.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    PX = P @ np.asarray(X, dtype=np.float64)
    YQ = np.asarray(Y, dtype=np.float64) @ Q
    R_err = np.einsum("nji,njk->nik", YQ[:, :3, :3], PX[:, :3, :3])
    rot_deg = np.rad2deg(se3.rotation_angle(R_err))
    trans = np.linalg.norm(PX[:, :3, 3] - YQ[:, :3, 3], axis=1)
    return rot_deg, trans


def summarize_residuals(
    rot_deg: np.ndarray,
    trans: np.ndarray,
    stamps: np.ndarray | None = None,
    worst: int = 5,
) -> dict[str, object]:
    """Median, 95th percentile and maximum of the residuals, and the worst samples.

    The worst samples are ranked by the larger of their two residuals, each divided by its
    median (so that neither unit dominates); ``worst_indices`` lists up to ``worst`` of them,
    worst first, and ``worst_stamps`` their stamps when ``stamps`` is given.
    """
    rot_deg = np.asarray(rot_deg, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    n = rot_deg.shape[0]
    out: dict[str, object] = {"n": int(n)}
    for name, values in (("rotation_deg", rot_deg), ("translation", trans)):
        out[name] = {
            "median": float(np.median(values)) if n else float("nan"),
            "p95": float(np.percentile(values, 95)) if n else float("nan"),
            "max": float(np.max(values)) if n else float("nan"),
        }
    if n == 0:
        out["worst_indices"] = []
        return out
    tiny = np.finfo(np.float64).tiny
    score = np.maximum(
        rot_deg / max(float(np.median(rot_deg)), tiny), trans / max(float(np.median(trans)), tiny)
    )
    order = np.argsort(-score, kind="stable")[: min(worst, n)]
    out["worst_indices"] = [int(i) for i in order]
    out["worst_rotation_deg"] = [float(rot_deg[i]) for i in order]
    out["worst_translation"] = [float(trans[i]) for i in order]
    if stamps is not None:
        stamps = np.asarray(stamps, dtype=np.float64)
        out["worst_stamps"] = [float(stamps[i]) for i in order]
    return out

"""Means and covariances of sets of rigid-body motions on SE(3).

* :func:`batch_mean` — the mean of Eq. (14a), sum_i log(M^-1 A_i) = 0, iterated to convergence.
* :func:`first_order_mean` — M^1 of Eqs. (31)-(34): the arithmetic mean of the 4x4 matrices,
  its rotation block projected onto SO(3).
* :func:`second_order_mean` — M^2: the root of Eq. (39) by the linearised update of
  Eqs. (40)-(42), started from M^1, then projected onto SE(3).
* :func:`covariance` — Eq. (14b) about any given mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from axxb_cli.core import se3

#: Step norm (in the Lie algebra) below which the Eq. (14a) iteration has converged.
BATCH_MEAN_TOLERANCE = 1e-14
#: Residual of Eq. (39), relative to the norm of the arithmetic mean, for convergence.
SECOND_ORDER_TOLERANCE = 1e-12


@dataclass
class MeanResult:
    """A mean on SE(3) with how it was obtained.

    Attributes:
        mean: (4, 4) rigid transform.
        iterations: iterations used (0 for closed forms).
        converged: whether the defining equation was solved to tolerance.
        residual: the final step norm (Eq. 14a) or equation residual (Eq. 39).
    """

    mean: np.ndarray
    iterations: int = 0
    converged: bool = True
    residual: float = 0.0


def first_order_mean(poses: np.ndarray) -> np.ndarray:
    """M^1 of Eqs. (31)-(34): SVD-projected mean rotation block, mean translation."""
    poses = np.asarray(poses, dtype=np.float64)
    mean_matrix = poses.mean(axis=-3)
    return se3.make_transform(se3.project_to_so3(mean_matrix[..., :3, :3]), mean_matrix[..., :3, 3])


def batch_mean(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = BATCH_MEAN_TOLERANCE,
    max_iterations: int = 200,
) -> MeanResult:
    """The mean of Eq. (14a): the M with sum_i log(M^-1 A_i) = 0.

    Fixed-point iteration ``M <- M exp(mean_i log(M^-1 A_i))``. It starts from M^1
    (Eqs. 31-34) unless ``initial`` is given: M^1 is equivariant under conjugation,
    so for B_j = X^-1 A_i X both sets converge to corresponding means (Eq. 17). Starting
    from a data element instead lets scrambled sets converge to non-corresponding roots.

    The iteration stops when the step norm falls below ``tolerance`` or stops decreasing
    (round-off floor); ``converged`` is True when the last step is below 1e-10.
    """
    poses = np.asarray(poses, dtype=np.float64)
    M = first_order_mean(poses) if initial is None else np.array(initial, dtype=np.float64)
    best_step = np.inf
    stalled = 0
    iterations = 0
    step_norm = np.inf
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        step = se3.log(se3.inverse(M) @ poses).mean(axis=0)
        step_norm = float(np.linalg.norm(step))
        M = M @ se3.exp(step)
        if step_norm < tolerance:
            break
        if step_norm < best_step * 0.999:
            best_step = step_norm
            stalled = 0
        else:
            stalled += 1
            if stalled >= 3 and step_norm < 1e-10:
                break
    # Re-orthonormalise the rotation: repeated products accumulate round-off.
    M = se3.make_transform(se3.project_to_so3(M[:3, :3]), M[:3, 3])
    return MeanResult(M, iterations, bool(step_norm < 1e-10), step_norm)


def second_order_residual(M: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Left-hand side of Eq. (39): 2/n sum A_i - 1/(2n) sum A_i M^-1 A_i - 3/2 M."""
    M_inv = np.linalg.inv(M)
    return (
        2.0 * poses.mean(axis=0)
        - 0.5 * np.einsum("nij,jk,nkl->il", poses, M_inv, poses) / poses.shape[0]
        - 1.5 * M
    )


def second_order_jacobian(M: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Jacobian (16 x 16) of Eq. (39) w.r.t. vec(Omega) for the update M <- M (I + Omega).

    Column-major vec. Derived here: with M^-1 -> (I - Omega) M^-1 (Eq. 41),
    d/dOmega [-1/(2n) sum A_i M^-1 A_i] = +1/(2n) sum A_i Omega M^-1 A_i and
    vec(P Omega Q) = (Q^T kron P) vec(Omega), so

        J = 1/(2n) sum_i (M^-1 A_i)^T kron A_i - 3/2 (I kron M).

    The paper's Eq. (43a) prints (M A_i)^T where the derivation gives (M^-1 A_i)^T, and
    Eq. (43b) prints A_i M A_i where Eq. (39) has A_i M^-1 A_i.
    """
    n = poses.shape[0]
    left = np.linalg.inv(M) @ poses  # (n, 4, 4): M^-1 A_i
    # sum_i kron(L_i^T, A_i)[4a+b, 4c+d] = sum_i L_i[c, a] A_i[b, d]
    kron_sum = np.einsum("nca,nbd->abcd", left, poses).reshape(16, 16)
    return kron_sum / (2.0 * n) - 1.5 * np.kron(np.eye(4), M)


# Entries of vec(Omega) (column-major) in the top three rows: the update keeps the
# bottom row of M equal to (0, 0, 0, 1), and the bottom row of Eq. (39) then vanishes.
_TOP_ROWS = np.array([4 * col + row for col in range(4) for row in range(3)])


def second_order_mean(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = SECOND_ORDER_TOLERANCE,
    max_iterations: int = 30,
) -> MeanResult:
    """M^2: solve Eq. (39) for M in R^{4x4} from M^1, then project onto SE(3).

    Newton iteration with the linearised update of Eqs. (40)-(42),
    ``M <- M (I + Omega)``, ``J vec(Omega) = -vec(F(M))`` with J from
    :func:`second_order_jacobian`, restricted to the 12 entries of the top three rows.
    Converged when ||F(M)||_F <= tolerance * max(1, ||mean_i A_i||_F). For some data
    Eq. (39) has no real root near M^1; then ``converged`` is False and ``mean`` is the
    projection of the best iterate found (callers must not use it silently).
    """
    poses = np.asarray(poses, dtype=np.float64)
    M = first_order_mean(poses) if initial is None else np.array(initial, dtype=np.float64)
    scale = max(1.0, float(np.linalg.norm(poses.mean(axis=0))))
    residual = second_order_residual(M, poses)
    res_norm = float(np.linalg.norm(residual))
    best = (res_norm, M)
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if res_norm <= tolerance * scale:
            iterations -= 1
            break
        J = second_order_jacobian(M, poses)[np.ix_(_TOP_ROWS, _TOP_ROWS)]
        b = -residual.reshape(16, order="F")[_TOP_ROWS]
        try:
            omega_top = np.linalg.solve(J, b)
        except np.linalg.LinAlgError:
            break
        omega = np.zeros(16)
        omega[_TOP_ROWS] = omega_top
        M_new = M @ (np.eye(4) + omega.reshape(4, 4, order="F"))
        if not np.all(np.isfinite(M_new)) or abs(np.linalg.det(M_new)) < 1e-12:
            break
        M = M_new
        residual = second_order_residual(M, poses)
        res_norm = float(np.linalg.norm(residual))
        if not np.isfinite(res_norm):
            break
        if res_norm < best[0]:
            best = (res_norm, M)
    res_norm, M = best
    converged = res_norm <= tolerance * scale
    projected = se3.make_transform(se3.project_to_so3(M[:3, :3]), M[:3, 3])
    return MeanResult(projected, iterations, bool(converged), res_norm / scale)


def covariance(poses: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Eq. (14b): Sigma = 1/n sum_i log^v(M^-1 A_i) log^v(M^-1 A_i)^T, (6, 6)."""
    xi = se3.log(se3.inverse(mean) @ np.asarray(poses, dtype=np.float64))
    return xi.T @ xi / xi.shape[0]

"""M^2 of Eqs. (39)-(43): the second-order mean of a set of rigid-body motions (batch2).

:func:`second_order_mean` solves Eq. (39), 2/n sum A_i - 1/(2n) sum A_i M^-1 A_i - 3/2 M = 0,
for M in R^{4x4} by the linearised update of Eqs. (40)-(42), started from M^1 (Eqs. 31-34,
:func:`axxb_cli.core.means.first_order_mean`), then projects it onto SE(3);
:func:`second_order_mean_stack` does S sets of equal size at once, each iterated
independently, bit for bit as alone.
"""

from __future__ import annotations

import math

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.means import MeanResult, StackMeans, _average

#: Residual of Eq. (39), relative to the norm of the arithmetic mean, for convergence.
SECOND_ORDER_TOLERANCE = 1e-12


def second_order_residual(M: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Left-hand side of Eq. (39): 2/n sum A_i - 1/(2n) sum A_i M^-1 A_i - 3/2 M."""
    M_inv = np.linalg.inv(M)
    return (
        2.0 * poses.mean(axis=0)
        - 0.5 * se3.einsum("nij,jk,nkl->il", poses, M_inv, poses) / poses.shape[0]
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
    kron_sum = se3.einsum("nca,nbd->abcd", left, poses).reshape(16, 16)
    return kron_sum / (2.0 * n) - 1.5 * np.kron(np.eye(4), M)


def second_order_sums(poses: np.ndarray) -> np.ndarray:
    """K_s[4i+j, 4k+l] = sum_i A_si[i, j] A_si[k, l] (S, 16, 16), one GEMM per set.

    Eq. (39)'s quadratic term and its Jacobian are linear in M^-1 through K
    (row-major vec): (sum_i A_i Y A_i)[i, l] = sum_jk K[4i+j, 4k+l] Y[j, k], so after
    forming K each Newton step costs O(1) in n.
    """
    S, n = poses.shape[:2]
    flat = poses.reshape(S, n, 16)
    return flat.swapaxes(1, 2) @ flat


# kron(P, I_4) for P (3, 3) as a linear map of P's row-major entries: (9,) -> (12, 12).
_KRON_I4_MAP = np.zeros((9, 144))
for _i in range(3):
    for _d in range(3):
        for _l in range(4):
            _KRON_I4_MAP[3 * _i + _d, 12 * (4 * _i + _l) + 4 * _d + _l] = 1.0

#: Iterates with |det M| below this are not invertible: the set stops there.
_SINGULAR_DET = 1e-12
_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])
#: Up to this many sets the Newton iteration's bookkeeping is in Python lists (numpy's
#: per-call cost dominates for few sets), above in numpy arrays; the iterates are the same.
LIST_BOOKKEEPING_MAX = 16


class _Eq39:
    """Eq. (39)'s residual, restricted Jacobian and Newton step for S sets, from the sums
    K formed once: the arithmetic of every iterate (the same whichever sets are stacked or
    still iterating; see :func:`second_order_mean_stack`)."""

    def __init__(self, poses: np.ndarray, mean_matrix: np.ndarray) -> None:
        S, n = poses.shape[:2]
        K5 = (second_order_sums(poses) / (2.0 * n)).reshape(S, 4, 4, 4, 4)  # [i, j, k, l]
        self.Q = K5.transpose(0, 1, 4, 2, 3).reshape(S, 16, 16)  # [(i, l), (j, k)]
        # [(i, l, d), m] = K[i, d, m, l] for i, d < 3: times M^-1^T gives J[(i, l), (d, c)]
        self.K_top = np.ascontiguousarray(K5[:, :3, :3].transpose(0, 1, 4, 2, 3)).reshape(S, 36, 4)
        self.twice_mean = 2.0 * mean_matrix
        # J of all S sets: K_top M^-1^T into one array, then -3/2 M[i, d] on its entries
        # (i, l), (d, l) through a view (the other entries of -3/2 M (x) I are zeros).
        self.J_all = np.empty((S, 144))
        self.J_all_product = self.J_all.reshape(S, 36, 4)
        self.J_all_diagonal = np.lib.stride_tricks.as_strided(
            self.J_all,
            shape=(S, 3, 3, 4),
            strides=tuple(self.J_all.itemsize * k for k in (144, 48, 4, 13)),
        )

    def residual(
        self, M_s: np.ndarray, sel: slice | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """F(M) of Eq. (39), M^-1, 3/2 M and ||F||_F^2 of the sets ``sel``."""
        M_inv = se3.stack_inv(M_s)
        F = self.twice_mean[sel] - (self.Q[sel] @ M_inv.reshape(-1, 16, 1)).reshape(-1, 4, 4)
        three_halves = 1.5 * M_s
        F -= three_halves
        return F, M_inv, three_halves, se3.einsum("sij,sij->s", F, F)

    def step(
        self,
        M: np.ndarray,
        M_inv: np.ndarray,
        three_halves: np.ndarray,
        F: np.ndarray,
        sel: slice | np.ndarray,
    ) -> np.ndarray:
        """M (I + Omega) for the sets ``sel`` of the iterates M (with their M^-1, 3/2 M, F).

        J[(i, l), (d, c)] = sum_m K[i, d, m, l] M^-1[c, m] - 3/2 M[i, d] delta_lc, and
        J omega = -F[:3] with Omega[d, c] = omega[4d + c], solved as J (-omega) = F[:3]
        (the same numbers negated); NaN where J is singular (the caller stops the set).
        """
        if isinstance(sel, slice):
            S = M.shape[0]
            J = np.matmul(self.K_top, M_inv.swapaxes(1, 2), out=self.J_all_product)
            self.J_all_diagonal -= three_halves[:, :3, :3, None]
            J = J.reshape(S, 144)
            M_act = M
        else:
            J = (self.K_top[sel] @ M_inv[sel].swapaxes(1, 2)).reshape(-1, 144)
            J -= three_halves[sel][:, :3, :3].reshape(-1, 9) @ _KRON_I4_MAP
            M_act = M[sel]
        minus_omega = se3.stack_solve(J.reshape(-1, 12, 12), F[sel][:, :3, :].reshape(-1, 12, 1))
        # M (I + Omega) = M + M[:, :3] Omega[:3, :]
        return M_act - M_act[:, :, :3] @ minus_omega.reshape(-1, 3, 4)


def second_order_mean_stack(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = SECOND_ORDER_TOLERANCE,
    max_iterations: int = 30,
) -> StackMeans:
    """M^2 for S sets at once, ``poses`` (S, n, 4, 4); see :func:`second_order_mean`.

    Each set follows exactly the iteration of :func:`second_order_mean`: Newton on
    Eq. (39) with the linearised update of Eqs. (40)-(42), M <- M (I + Omega),
    J vec(Omega) = -vec(F(M)) for Omega's top three rows (12 unknowns). A set stops when
    ||F||_F <= tolerance * max(1, ||mean A||_F), when J is singular, when the new iterate
    is not invertible (|det| < 1e-12) or not finite, or after ``max_iterations``; the
    result is the projection onto SE(3) of the iterate with the smallest ||F||.

    The sums over the samples are formed once (:func:`second_order_sums`); with row-major
    vec and Omega's top three rows as the 12 unknowns, F(M) = 2 mean(A) - 1/(2n) Q vec(M^-1)
    - 3/2 M with Q[(i,l), (j,k)] = K[(i,j), (k,l)], and the restricted Jacobian
    J[(i,l), (d,c)] = 1/(2n) sum_m M^-1[c, m] K[(i,d), (m,l)] - 3/2 M[i, d] delta_lc
    (the transpose of :func:`second_order_jacobian`'s column-major form). An iteration is
    then O(1) in n: one 4 x 4 inverse, one 12 x 12 solve and three small products per set.

    Where Eq. (39) has no root near M^1 the iterates wander (30 iterations, not
    converged) and round-off decides where: a change in the arithmetic of F, J, M^-1 or
    the update changes some of these sets' best residual, and a few of them even end on
    a root (a different converged / fallback decision). So every number of an iterate is
    computed by the same operations (:class:`_Eq39`) whatever the stack and whichever sets
    are still iterating; only the bookkeeping (which sets go on, the best iterate) differs,
    in Python lists up to :data:`LIST_BOOKKEEPING_MAX` sets, in numpy arrays above.

    ``initial`` (S, 4, 4), if given, must have the bottom rows (0, 0, 0, 1) (M^1 has, and
    the update keeps them). ``start`` of the result is the starting point.
    """
    poses = np.asarray(poses, dtype=np.float64)
    S = poses.shape[0]
    mean_matrix = _average(poses)
    if initial is None:
        M = se3.make_transform(se3.project_to_so3(mean_matrix[:, :3, :3]), mean_matrix[:, :3, 3])
    else:
        M = np.array(initial, dtype=np.float64)
        if not (M[:, 3] == _BOTTOM_ROW).all():
            raise ValueError("initial means must have the bottom row (0, 0, 0, 1)")
    scale = np.maximum(1.0, np.sqrt(se3.einsum("sij,sij->s", mean_matrix, mean_matrix)))
    threshold = tolerance * scale
    eq39 = _Eq39(poses, mean_matrix)
    iterate = _newton_lists if S <= LIST_BOOKKEEPING_MAX else _newton_masks
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        best_M, iterations, best = iterate(eq39, M, threshold, max_iterations)
    projected = se3.make_transform(se3.project_to_so3(best_M[:, :3, :3]), best_M[:, :3, 3])
    return StackMeans(projected, iterations, best <= threshold, best / scale, start=M)


def _newton_lists(
    eq39: _Eq39, start: np.ndarray, threshold_array: np.ndarray, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Newton iteration of :func:`second_order_mean_stack` from ``start`` with the
    bookkeeping in Python lists; returns the best iterates, iteration counts and the
    best ||F||."""
    S = start.shape[0]
    threshold = threshold_array.tolist()
    everything = slice(None)
    M = start
    F, M_inv, three_halves, squares = eq39.residual(M, everything)
    norms = [math.sqrt(v) for v in squares.tolist()]
    best_norm = list(norms)
    best_M = M.copy()
    iterations = [0] * S
    active = [True] * S
    for iteration in range(1, max_iterations + 1):
        # A set that has converged stops; it keeps the count of its last iteration.
        idx = []
        for s in range(S):
            if active[s]:
                if norms[s] <= threshold[s]:
                    active[s] = False
                else:
                    idx.append(s)
                    iterations[s] = iteration
        if not idx:
            break
        all_sets = len(idx) == S  # the common case: no index arrays
        sel = everything if all_sets else np.array(idx)
        M_new = eq39.step(M, M_inv, three_halves, F, sel)
        det = [abs(d) for d in se3.stack_det(M_new).tolist()]  # NaN if not finite
        F_new, M_inv_new, three_halves_new, squares = eq39.residual(M_new, sel)
        new_norms = [math.sqrt(v) for v in squares.tolist()]
        # A new iterate that is not invertible or not finite (then neither is ||F||)
        # stops the set; otherwise it is the set's state.
        kept = [
            d >= _SINGULAR_DET and math.isfinite(r) for d, r in zip(det, new_norms, strict=True)
        ]
        better = [k and r < best_norm[s] for k, r, s in zip(kept, new_norms, idx, strict=True)]
        if False not in better:
            best_M[sel] = M_new
            for s, r in zip(idx, new_norms, strict=True):
                best_norm[s] = r
        elif True in better:
            rows = [j for j in range(len(idx)) if better[j]]
            best_M[[idx[j] for j in rows]] = M_new[rows]
            for j in rows:
                best_norm[idx[j]] = new_norms[j]
        if all_sets and False not in kept:  # every set: take the new arrays
            M, M_inv, three_halves, F, norms = M_new, M_inv_new, three_halves_new, F_new, new_norms
            continue
        rows = [j for j in range(len(idx)) if kept[j]]
        for j, s in enumerate(idx):
            if kept[j]:
                norms[s] = new_norms[j]
            else:
                active[s] = False
        if rows:
            targets = [idx[j] for j in rows]
            M = M.copy() if M is start else M
            M[targets], M_inv[targets] = M_new[rows], M_inv_new[rows]
            F[targets], three_halves[targets] = F_new[rows], three_halves_new[rows]
    return best_M, np.array(iterations, dtype=np.int64), np.array(best_norm)


def _newton_masks(
    eq39: _Eq39, start: np.ndarray, threshold: np.ndarray, max_iterations: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_newton_lists` with the bookkeeping in numpy arrays (many sets)."""
    S = start.shape[0]
    everything = slice(None)
    M = start.copy()
    F, M_inv, three_halves, squares = eq39.residual(M, everything)
    norms = np.sqrt(squares)
    best_norm = norms.copy()
    best_M = M.copy()
    iterations = np.zeros(S, dtype=np.int64)
    active = np.ones(S, dtype=bool)
    for iteration in range(1, max_iterations + 1):
        active &= ~(norms <= threshold)
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        iterations[idx] = iteration
        sel: slice | np.ndarray = everything if idx.size == S else idx
        M_new = eq39.step(M, M_inv, three_halves, F, sel)
        F_new, M_inv_new, three_halves_new, squares = eq39.residual(M_new, sel)
        new_norms = np.sqrt(squares)
        kept = (np.abs(se3.stack_det(M_new)) >= _SINGULAR_DET) & np.isfinite(new_norms)
        better = kept & (new_norms < best_norm[idx])
        chosen = idx[better]
        best_norm[chosen] = new_norms[better]
        best_M[chosen] = M_new[better]
        active[idx[~kept]] = False
        if kept.all() and idx.size == S:
            M, M_inv, three_halves, F, norms = M_new, M_inv_new, three_halves_new, F_new, new_norms
            continue
        rows = idx[kept]
        M[rows], M_inv[rows] = M_new[kept], M_inv_new[kept]
        F[rows], three_halves[rows], norms[rows] = (
            F_new[kept],
            three_halves_new[kept],
            new_norms[kept],
        )
    return best_M, iterations, best_norm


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
    start = None if initial is None else np.asarray(initial, dtype=np.float64)[None]
    return second_order_mean_stack(poses[None], start, tolerance, max_iterations).result(0)

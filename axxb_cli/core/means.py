"""Means and covariances of sets of rigid-body motions on SE(3).

* :func:`batch_mean` — the mean of Eq. (14a), sum_i log(M^-1 A_i) = 0, solved to convergence.
* :func:`first_order_mean` — M^1 of Eqs. (31)-(34): the arithmetic mean of the 4x4 matrices,
  its rotation block projected onto SO(3).
* :func:`second_order_mean` — M^2: the root of Eq. (39) by the linearised update of
  Eqs. (40)-(42), started from M^1, then projected onto SE(3).
* :func:`covariance` — Eq. (14b) about any given mean.

Each iterative mean also has a *stacked* form (:func:`batch_mean_stack`,
:func:`second_order_mean_stack`) that works on S sets of equal size at once, an array
(S, n, 4, 4); the solvers use it to process A and B (and many trials) in one pass. Every
set is iterated independently (a set that has converged is frozen), so a set's result
does not depend on the sets stacked with it.
"""

from __future__ import annotations

import itertools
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


@dataclass
class StackMeans:
    """Means of S sets at once (the stacked form of :class:`MeanResult`).

    Attributes:
        mean: (S, 4, 4) rigid transforms.
        iterations: (S,) int.
        converged: (S,) bool.
        residual: (S,) float.
        twists: (S, 6, n) log^v(M^-1 A_i) at the returned means (Eq. 14b's summands,
            components as rows), or None when the method did not need them.
    """

    mean: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    twists: np.ndarray | None = None

    def result(self, index: int) -> MeanResult:
        """The :class:`MeanResult` of set ``index``."""
        return MeanResult(
            self.mean[index],
            int(self.iterations[index]),
            bool(self.converged[index]),
            float(self.residual[index]),
        )


def first_order_mean(poses: np.ndarray) -> np.ndarray:
    """M^1 of Eqs. (31)-(34): SVD-projected mean rotation block, mean translation.

    ``poses`` (..., n, 4, 4); leading dimensions are batched (one mean per set).
    """
    poses = np.asarray(poses, dtype=np.float64)
    mean_matrix = np.add.reduce(poses, axis=-3) / poses.shape[-3]  # poses.mean(axis=-3)
    return se3.make_transform(se3.project_to_so3(mean_matrix[..., :3, :3]), mean_matrix[..., :3, 3])


def relative_twists(poses: np.ndarray, means: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log^v(M_s^-1 A_si) and their rotation angles for stacks of sets.

    ``poses`` (S, n, 4, 4), ``means`` (S, 4, 4) -> twists (S, 6, n) (components as rows,
    the layout every consumer here wants) and angles (S, n).
    """
    return se3.relative_twists_soa(poses, means)


# ------------------------------------------------------------------ Eq. (14a), Newton

# ad(xi) = [[hat(omega), 0], [hat(v), hat(omega)]] as a linear map: ad(xi) = xi @ _AD_MAP.
_AD_MAP = np.zeros((6, 36))
for _block_row, _block_col, _offset in ((0, 0, 0), (1, 1, 0), (1, 0, 3)):
    for _row, _col, _k, _sign in se3.HAT_ENTRIES:
        _AD_MAP[_offset + _k, 6 * (3 * _block_row + _row) + 3 * _block_col + _col] = _sign

_EYE6 = np.eye(6)


def _jacobian_map() -> np.ndarray:
    """(42, 36): vec(H - I) = [vec(G) / n, mean twist] @ this, for the Jacobian of Eq. (14a).

    Used by :meth:`_NewtonPieces.mean_jacobian`.

    G (6 x 6) holds the weighted moments: P = G[:3, :3] = sum_i beta_i w_i w_i^T,
    X = G[:3, 3:] = sum_i beta_i w_i v_i^T and Y = G[3:, :3] = -2 sum_i alpha_2,i p_i w_i w_i^T;
    H's diagonal blocks are (P - tr(P) I) / n, its lower-left block
    (X + X^T + Y - (2 tr X + tr Y) I) / n, and -ad(mean twist) / 2 is added (row-major vec).
    """
    out = np.zeros((42, 36))

    def g(row: int, col: int) -> int:
        return 6 * row + col

    for a, b in itertools.product(range(3), range(3)):
        for offset in (0, 3):  # top-left and bottom-right blocks: P - tr(P) I
            h = g(offset + a, offset + b)
            out[g(a, b), h] += 1.0
            if a == b:
                for k in range(3):
                    out[g(k, k), h] -= 1.0
        h = g(3 + a, b)  # lower-left block: X + X^T + Y - (2 tr X + tr Y) I
        out[g(a, 3 + b), h] += 1.0
        out[g(b, 3 + a), h] += 1.0
        out[g(3 + a, b), h] += 1.0
        if a == b:
            for k in range(3):
                out[g(k, 3 + k), h] -= 2.0
                out[g(3 + k, k), h] -= 1.0
    out[36:] = -0.5 * _AD_MAP
    return out


_JACOBIAN_MAP = _jacobian_map()
#: Samples per block in the moment sums of the Jacobian (bounds the (S, 6, block) temporaries).
MOMENT_BLOCK = 1 << 14


def _inverse_jacobian_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """alpha_1, alpha_2 of J_l^-1(xi) = I - ad/2 + alpha_1 ad^2 + alpha_2 ad^4 on SE(3).

    ad(xi) satisfies ad (ad^2 + theta^2)^2 = 0 (theta = |omega|), so the series
    J_l^-1 = ad / (e^ad - I) = -ad/2 + g(ad^2), g(y) = (sqrt(y)/2) coth(sqrt(y)/2), is the
    Hermite interpolant of g at y = 0 (value) and y = -theta^2 (value and slope):
    with G = (theta/2) cot(theta/2) and G' = 1 / (8 sin^2(theta/2)) - cot(theta/2) / (4 theta),
    alpha_2 = (1 - G - G' theta^2) / theta^4 and alpha_1 = (2 - 2G - G' theta^2) / theta^2;
    series below theta = 0.1 (1/12 - theta^4/30240, -1/720 - theta^2/15120). Only the
    Newton direction depends on them, not the root.
    """
    t = np.maximum(theta, 0.1)
    half_tan = np.tan(0.5 * t)
    t2 = t * t
    G = 0.5 * t / half_tan
    G_slope = (1.0 + half_tan * half_tan) / (8.0 * half_tan * half_tan) - 0.25 / (t * half_tan)
    rest = 1.0 - G - G_slope * t2
    alpha_2 = rest / (t2 * t2)
    alpha_1 = (rest + 1.0 - G) / t2
    if theta.size and theta.min() < 0.1:
        small = theta < 0.1
        s2 = theta[small] ** 2
        alpha_1[small] = 1.0 / 12.0 - s2 * s2 / 30240.0
        alpha_2[small] = -1.0 / 720.0 - s2 / 15120.0
    return alpha_1, alpha_2


@dataclass
class _NewtonPieces:
    """J_l^-1 coefficients of every sample of a stack, for the Newton step of Eq. (14a)."""

    twists: np.ndarray  # (S, 6, n)
    theta: np.ndarray  # (S, n) rotation angles
    alpha_1: np.ndarray  # (S, n)
    alpha_2: np.ndarray

    def mean_jacobian(self, mean_twist: np.ndarray) -> np.ndarray:
        """(S, 6, 6): 1/n sum_i J_l^-1(xi_i), ``mean_twist`` = 1/n sum_i xi_i, in closed form.

        With ad(xi) = [[W, 0], [V, W]] (W = hat(w), V = hat(v), xi = (w, v)) and
        hat(a) hat(b) = b a^T - (a . b) I: W^2 = w w^T - theta^2 I, W^4 = -theta^2 W^2, and
        C = V W + W V = w v^T + v w^T - 2 p I with p = w . v, so ad^2 = [[W^2, 0], [C, W^2]],
        ad^4 = [[W^4, 0], [C W^2 + W^2 C, W^4]] with
        C W^2 + W^2 C = -2 p w w^T - theta^2 (w v^T + v w^T) + 4 p theta^2 I. Hence
        alpha_1 ad^2 + alpha_2 ad^4 has diagonal blocks beta (w w^T - theta^2 I),
        beta = alpha_1 - alpha_2 theta^2, and lower-left block
        beta (w v^T + v w^T) - 2 alpha_2 p w w^T - 2 p (alpha_1 - 2 alpha_2 theta^2) I:
        all sums over the samples come from one matrix product of the weighted rotation
        parts with the twists (the moments G of :func:`_jacobian_map`; theta^2 = |w|^2
        gives sum beta theta^2 = tr P and sum p (alpha_1 - 2 alpha_2 theta^2) = tr X + tr Y / 2).
        """
        S, _, n = self.twists.shape
        step = max(1, MOMENT_BLOCK // max(1, S))
        moments = None
        for lo in range(0, n, step):
            hi = min(n, lo + step)
            twists = self.twists[:, :, lo:hi]
            omega, theta = twists[:, :3], self.theta[:, lo:hi]
            alpha_1, alpha_2 = self.alpha_1[:, lo:hi], self.alpha_2[:, lo:hi]
            weights = np.empty((S, 2, 1, hi - lo))
            np.subtract(alpha_1, alpha_2 * theta * theta, out=weights[:, 0, 0])
            p = se3.einsum("sin,sin->sn", omega, twists[:, 3:])
            np.multiply(alpha_2, -2.0 * p, out=weights[:, 1, 0])
            part = (weights * omega[:, None]).reshape(S, 6, -1) @ twists.swapaxes(1, 2)
            moments = part if moments is None else moments + part
        flat = np.concatenate([moments.reshape(S, 36) / n, mean_twist], axis=1) @ _JACOBIAN_MAP
        return flat.reshape(S, 6, 6) + _EYE6

    def apply(self, delta: np.ndarray) -> np.ndarray:
        """(S, 6, n): J_l^-1(xi_i) delta_s for every sample, in closed form.

        -ad(xi) delta / 2 = ad(delta) xi / 2 (one product per set); with delta = (a, b) and
        the blocks of :meth:`mean_jacobian`, (alpha_1 ad^2 + alpha_2 ad^4) delta has
        rotation part beta (w (w . a) - theta^2 a) and translation part
        beta (w (v . a) + v (w . a) + w (w . b) - theta^2 b) - 2 alpha_2 p (w . a) w
        - 2 p (alpha_1 - 2 alpha_2 theta^2) a, from the dot products w . a, v . a, w . b.
        """
        S = self.twists.shape[0]
        omega, v = self.twists[:, :3], self.twists[:, 3:]
        a, b = delta[:, :3, None], delta[:, 3:, None]
        dots = (delta @ _APPLY_DOTS_MAP).reshape(S, 3, 6) @ self.twists  # w.a, v.a, w.b
        theta_sq = self.theta * self.theta
        alpha_2_theta_sq = self.alpha_2 * theta_sq
        beta = self.alpha_1 - alpha_2_theta_sq
        p = se3.einsum("sin,sin->sn", omega, v)
        beta_wa = beta * dots[:, 0]
        beta_theta_sq = (beta * theta_sq)[:, None]
        out = 0.5 * ((delta @ _AD_MAP).reshape(S, 6, 6) @ self.twists)
        out += delta[:, :, None]
        out[:, :3] += omega * beta_wa[:, None] - a * beta_theta_sq
        w_coefficient = beta * (dots[:, 1] + dots[:, 2]) - 2.0 * self.alpha_2 * p * dots[:, 0]
        out[:, 3:] += omega * w_coefficient[:, None] + v * beta_wa[:, None]
        out[:, 3:] -= a * (2.0 * p * (beta - alpha_2_theta_sq))[:, None] + b * beta_theta_sq
        return out


#: delta @ map = rows (a, 0), (0, a), (b, 0) of a (3, 6) matrix, delta = (a, b): times the
#: twists (w, v) it gives the dot products w . a, v . a and w . b.
_APPLY_DOTS_MAP = np.zeros((6, 18))
for _k in range(3):
    _APPLY_DOTS_MAP[_k, _k] = 1.0
    _APPLY_DOTS_MAP[_k, 6 + 3 + _k] = 1.0
    _APPLY_DOTS_MAP[3 + _k, 12 + _k] = 1.0


def _newton_pieces(twists: np.ndarray, angles: np.ndarray) -> _NewtonPieces:
    alpha_1, alpha_2 = _inverse_jacobian_coefficients(angles)
    return _NewtonPieces(twists, angles, alpha_1, alpha_2)


def mean_inverse_left_jacobian(twists: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(S, 6, 6): 1/n sum_i J_l^-1(xi_si), the Jacobian of Eq. (14a)'s left side.

    ``twists`` (S, 6, n) and ``angles`` (S, n) as from :func:`relative_twists`. For
    M <- M exp(delta): log(exp(-delta) exp(xi)) = xi - J_l^-1(xi) delta + O(delta^2), so
    mean_i log(M^-1 A_i) changes by -H delta with H this matrix.
    """
    return _newton_pieces(twists, angles).mean_jacobian(twists.mean(axis=2))


def _sample_mean(twists: np.ndarray) -> np.ndarray:
    """twists.mean(axis=2) (the same sum and division) without np.mean's wrapper."""
    return np.add.reduce(twists, axis=2) / twists.shape[2]


#: Newton steps shorter than this are applied without re-evaluating the logarithms: the
#: twists are updated by their linearisation, exact to O(|delta|^2) ~ 1e-17 (below round-off).
LINEARISED_FINAL_STEP = 1e-8
_LINEARISED_SQ = LINEARISED_FINAL_STEP**2


def batch_mean_stack(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = BATCH_MEAN_TOLERANCE,
    max_iterations: int = 200,
) -> StackMeans:
    """The mean of Eq. (14a) for S sets at once, ``poses`` (S, n, 4, 4).

    Newton's method on F(M) = 1/n sum_i log^v(M^-1 A_i) = 0 with the update
    M <- M exp(delta), H delta = F(M), H = 1/n sum_i J_l^-1(xi_i)
    (:func:`mean_inverse_left_jacobian`); the paper's fixed-point iteration
    M <- M exp(F(M)) is the same update with H replaced by I. Newton converges
    quadratically: 3 evaluations of F from M^1 instead of 12-20. A final step shorter
    than :data:`LINEARISED_FINAL_STEP` is applied with the twists updated by
    xi_i <- xi_i - J_l^-1(xi_i) delta instead of new logarithms (the error, O(|delta|^2),
    is below round-off). When a Newton step does not reduce |F| (far from the root),
    the set continues with the fixed-point iteration from the previous M.

    It starts from M^1 (Eqs. 31-34) unless ``initial`` (S, 4, 4) is given: M^1 is
    equivariant under conjugation, so for B_j = X^-1 A_i X both sets converge to
    corresponding means (Eq. 17); starting from a data element instead lets scrambled sets
    converge to non-corresponding roots.

    A set stops when |F| falls below ``tolerance`` or stops decreasing (round-off floor).
    ``residual`` is |F| of the returned twists, ``converged`` means residual < 1e-10,
    ``iterations`` counts evaluations of F, and ``twists`` are the xi_i at the returned
    mean (what Eq. 14b needs).
    """
    poses = np.asarray(poses, dtype=np.float64)
    S = poses.shape[0]
    M = first_order_mean(poses) if initial is None else np.array(initial, dtype=np.float64)
    twists, angles = relative_twists(poses, M)
    F = _sample_mean(twists)
    # Per-set bookkeeping in Python lists: S is small, and numpy calls on tiny arrays
    # would cost more than the arithmetic.
    residual = np.sqrt(se3.einsum("si,si->s", F, F)).tolist()
    iterations = [1] * S
    best = list(residual)
    stalled = [0] * S
    fixed_point = [False] * S
    active = [r >= tolerance for r in residual]
    while True:
        idx = [s for s in range(S) if active[s] and iterations[s] < max_iterations]
        if not idx:
            break
        sel = slice(None) if len(idx) == S else np.array(idx)
        F_act = F[sel]
        newton = [not fixed_point[s] for s in idx]
        pieces = None
        if all(newton):
            pieces = _newton_pieces(twists[sel], angles[sel])
            step = se3.stack_solve(pieces.mean_jacobian(F_act), F_act[:, :, None])[:, :, 0]
        else:
            step = F_act.copy()
            sub = [j for j, use in enumerate(newton) if use]
            if sub:
                rows = np.array(idx)[sub]
                H = mean_inverse_left_jacobian(twists[rows], angles[rows])
                step[sub] = se3.stack_solve(H, F_act[sub][:, :, None])[:, :, 0]
        # H singular: fixed-point steps for those sets (a sum that overflows checks rows)
        if not np.isfinite(np.add.reduce(step, axis=None)):
            for j in np.flatnonzero(~np.isfinite(step).all(axis=1)).tolist():
                step[j] = F_act[j]
                fixed_point[idx[j]] = True
                newton[j] = False
            pieces = None
        M_new = M[sel] @ se3.exp_polynomial(step)
        step_sq = se3.einsum("si,si->s", step, step).tolist()
        # A final Newton step (shorter than LINEARISED_FINAL_STEP) needs no new
        # logarithms: the twists move by their linearisation.
        short = [j for j in range(len(idx)) if pieces is not None and step_sq[j] < _LINEARISED_SQ]
        if short:
            rows = short if len(short) < len(idx) else slice(None)
            part = (
                pieces
                if len(short) == len(idx)
                else _NewtonPieces(
                    pieces.twists[rows],
                    pieces.theta[rows],
                    pieces.alpha_1[rows],
                    pieces.alpha_2[rows],
                )
            )
            twists_new = part.twists - part.apply(step[rows])
            F_new = _sample_mean(twists_new)
            targets = np.array(idx)[rows] if len(short) < len(idx) else sel
            M[targets], twists[targets], F[targets] = M_new[rows], twists_new, F_new
            new_res = np.sqrt(se3.einsum("si,si->s", F_new, F_new)).tolist()
            for j, r in zip(short, new_res, strict=True):
                residual[idx[j]] = r
                active[idx[j]] = False
            if len(short) == len(idx):
                continue
            keep = [j for j in range(len(idx)) if j not in short]
            idx = [idx[j] for j in keep]
            sel = np.array(idx)
            M_new, newton = M_new[keep], [newton[j] for j in keep]
        tw_new, ang_new = relative_twists(poses[sel], M_new)
        F_new = _sample_mean(tw_new)
        res_new = np.sqrt(se3.einsum("si,si->s", F_new, F_new)).tolist()
        accepted = []
        for j, s in enumerate(idx):
            iterations[s] += 1
            r = res_new[j]
            if newton[j] and r >= residual[s]:
                # A Newton step that does not reduce |F| (far from the root, or at the
                # round-off floor): discard it, continue with fixed-point steps from M.
                fixed_point[s] = True
                continue
            accepted.append(j)
            residual[s] = r
            if r < tolerance:
                active[s] = False
            elif r < best[s] * 0.999:
                best[s] = r
                stalled[s] = 0
            else:
                stalled[s] += 1
                if stalled[s] >= 3 and r < 1e-10:
                    active[s] = False
        if len(accepted) == len(idx):
            if isinstance(sel, slice):  # every set: take the new arrays, no copies
                M, twists, angles, F = M_new, tw_new, ang_new, F_new
            else:
                M[sel], twists[sel], angles[sel], F[sel] = M_new, tw_new, ang_new, F_new
        elif accepted:
            targets = np.array(idx)[accepted]
            M[targets], twists[targets] = M_new[accepted], tw_new[accepted]
            angles[targets], F[targets] = ang_new[accepted], F_new[accepted]
    # Many fixed-point products accumulate round-off in R; re-orthonormalise those.
    long_runs = [s for s in range(S) if iterations[s] > 10]
    if long_runs:
        M[long_runs] = se3.make_transform(
            se3.project_to_so3(M[long_runs, :3, :3]), M[long_runs, :3, 3]
        )
        twists[long_runs] = relative_twists(poses[long_runs], M[long_runs])[0]
    residual_arr = np.array(residual)
    return StackMeans(
        M, np.array(iterations, dtype=np.int64), residual_arr < 1e-10, residual_arr, twists
    )


def batch_mean(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = BATCH_MEAN_TOLERANCE,
    max_iterations: int = 200,
) -> MeanResult:
    """The mean of Eq. (14a): the M with sum_i log(M^-1 A_i) = 0.

    Newton's method on Eq. (14a) from M^1 (see :func:`batch_mean_stack`, of which this is
    the one-set case): M^1 is equivariant under conjugation, so for B_j = X^-1 A_i X both
    sets converge to corresponding means (Eq. 17). Starting from a data element instead
    lets scrambled sets converge to non-corresponding roots.

    The iteration stops when the step norm falls below ``tolerance`` or stops decreasing
    (round-off floor); ``converged`` is True when the last step is below 1e-10.
    """
    poses = np.asarray(poses, dtype=np.float64)
    start = None if initial is None else np.asarray(initial, dtype=np.float64)[None]
    return batch_mean_stack(poses[None], start, tolerance, max_iterations).result(0)


# ------------------------------------------------------------- Eq. (39), second order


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


# kron(P, I_4) for P (3, 3) as a linear map of P's row-major entries: (9,) -> (12, 12).
_KRON_I4_MAP = np.zeros((9, 144))
for _i in range(3):
    for _d in range(3):
        for _l in range(4):
            _KRON_I4_MAP[3 * _i + _d, 12 * (4 * _i + _l) + 4 * _d + _l] = 1.0


def second_order_sums(poses: np.ndarray) -> np.ndarray:
    """K_s[4i+j, 4k+l] = sum_i A_si[i, j] A_si[k, l] (S, 16, 16), one GEMM per set.

    Eq. (39)'s quadratic term and its Jacobian are linear in M^-1 through K
    (row-major vec): (sum_i A_i Y A_i)[i, l] = sum_jk K[4i+j, 4k+l] Y[j, k], so after
    forming K each Newton step costs O(1) in n.
    """
    S, n = poses.shape[:2]
    flat = poses.reshape(S, n, 16)
    return flat.swapaxes(1, 2) @ flat


def _every(mask: np.ndarray) -> bool:
    """``mask.all()`` for the small (S,) masks of the iterations, without numpy's reduction."""
    return False not in mask.tolist()


def second_order_mean_stack(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = SECOND_ORDER_TOLERANCE,
    max_iterations: int = 30,
) -> StackMeans:
    """M^2 for S sets at once, ``poses`` (S, n, 4, 4); see :func:`second_order_mean`.

    Each set follows exactly the iteration of :func:`second_order_mean` (same updates,
    stopping rules and best-iterate bookkeeping). The sums over the samples are formed
    once (:func:`second_order_sums`); with row-major vec and Omega's top three rows as
    the 12 unknowns, F(M) = 2 mean(A) - 1/(2n) Q vec(M^-1) - 3/2 M with
    Q[(i,l), (j,k)] = K[(i,j), (k,l)], and the restricted Jacobian
    J[(i,l), (d,c)] = 1/(2n) sum_m M^-1[c, m] K[(i,d), (m,l)] - 3/2 M[i, d] delta_lc
    (the transpose of :func:`second_order_jacobian`'s column-major form).
    """
    poses = np.asarray(poses, dtype=np.float64)
    S, n = poses.shape[:2]
    mean_matrix = np.add.reduce(poses, axis=1) / n  # poses.mean(axis=1)
    if initial is None:
        M = se3.make_transform(se3.project_to_so3(mean_matrix[:, :3, :3]), mean_matrix[:, :3, 3])
    else:
        M = np.array(initial, dtype=np.float64)
    scale = np.maximum(1.0, np.sqrt(se3.einsum("sij,sij->s", mean_matrix, mean_matrix)))
    threshold = tolerance * scale
    K5 = (second_order_sums(poses) / (2.0 * n)).reshape(S, 4, 4, 4, 4)  # [i, j, k, l]
    Q = K5.transpose(0, 1, 4, 2, 3).reshape(S, 16, 16)  # [(i, l), (j, k)]
    # [(i, l, d), m] = K[i, d, m, l] for i, d < 3: times M^-1^T gives J[(i, l), (d, c)].
    K_top = np.ascontiguousarray(K5[:, :3, :3].transpose(0, 1, 4, 2, 3)).reshape(S, 36, 4)
    twice_mean = 2.0 * mean_matrix

    def residual_of(M_s: np.ndarray, sel: slice | np.ndarray):
        M_inv = se3.stack_inv(M_s)
        F = twice_mean[sel] - (Q[sel] @ M_inv.reshape(-1, 16, 1)).reshape(-1, 4, 4)
        F -= 1.5 * M_s
        return F, M_inv, np.sqrt(se3.einsum("sij,sij->s", F, F))

    everything = slice(None)
    F, M_inv, res_norm = residual_of(M, everything)
    best_norm = res_norm.copy()
    best_M = M.copy()
    iterations = np.zeros(S, dtype=np.int64)
    active = np.ones(S, dtype=bool)
    for iteration in range(1, max_iterations + 1):
        # A set that has converged stops; it keeps the count of its last iteration.
        active &= ~(res_norm <= threshold)
        if _every(active):  # the common case: no index arrays
            sel = idx = everything
        else:
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            sel = idx
        iterations[sel] = iteration
        M_act = M[sel]
        # J[(i, l), (d, c)] = sum_m K[i, d, m, l] M^-1[c, m] - 3/2 M[i, d] delta_lc
        J = (K_top[sel] @ M_inv[sel].swapaxes(1, 2)).reshape(-1, 144)
        J -= (1.5 * M_act[:, :3, :3]).reshape(-1, 9) @ _KRON_I4_MAP
        # J omega = -F[:3] with Omega[d, c] = omega[4d + c], solved as J (-omega) = F[:3]
        # (the same numbers negated); NaN where J is singular (the set stops below).
        minus_omega = se3.stack_solve(J.reshape(-1, 12, 12), F[sel][:, :3, :].reshape(-1, 12, 1))
        # M (I + Omega) = M + M[:, :3] Omega[:3, :]
        M_new = M_act - M_act[:, :, :3] @ minus_omega.reshape(-1, 3, 4)
        if np.isfinite(np.add.reduce(M_new, axis=None)):  # inf/NaN anywhere makes it non-finite
            usable = np.abs(se3.stack_det(M_new)) >= 1e-12
        else:
            usable = np.isfinite(M_new).all(axis=(1, 2))
            usable[usable] = np.abs(se3.stack_det(M_new[usable])) >= 1e-12
        if not _every(usable):
            if isinstance(idx, slice):
                idx = np.arange(S)
            active[idx[~usable]] = False
            if not usable.any():
                continue
            idx, M_new = idx[usable], M_new[usable]
            sel = idx
        if isinstance(sel, slice):  # every set: take the new arrays, no copies
            M = M_new
            F, M_inv, res_norm = residual_of(M_new, sel)
            norm_new = res_norm
        else:
            M[sel] = M_new
            F_new, M_inv_new, norm_new = residual_of(M_new, sel)
            F[sel], M_inv[sel], res_norm[sel] = F_new, M_inv_new, norm_new
        better = norm_new < best_norm[sel]  # False where the norm is NaN
        if _every(better):
            best_norm[sel] = norm_new
            best_M[sel] = M_new
            continue
        if isinstance(idx, slice):
            idx = np.arange(S)
        finite = np.isfinite(norm_new)
        if not _every(finite):
            active[idx[~finite]] = False
        if True in better.tolist():
            chosen = idx[better]
            best_norm[chosen] = norm_new[better]
            best_M[chosen] = M_new[better]
    converged = best_norm <= threshold
    projected = se3.make_transform(se3.project_to_so3(best_M[:, :3, :3]), best_M[:, :3, 3])
    return StackMeans(projected, iterations, converged, best_norm / scale)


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


# ------------------------------------------------------------------------ covariance


def covariance_from_twists(twists: np.ndarray) -> np.ndarray:
    """Eq. (14b) from the twists xi_i = log^v(M^-1 A_i) as rows: (..., 6, n) -> (..., 6, 6)."""
    return twists @ twists.swapaxes(-1, -2) / twists.shape[-1]


def covariance(poses: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Eq. (14b): Sigma = 1/n sum_i log^v(M^-1 A_i) log^v(M^-1 A_i)^T, (6, 6)."""
    xi = se3.log(se3.inverse(mean) @ np.asarray(poses, dtype=np.float64))
    return xi.T @ xi / xi.shape[0]

"""Means and covariances of sets of rigid-body motions on SE(3).

* :func:`batch_mean` — the mean of Eq. (14a), sum_i log(M^-1 A_i) = 0, solved to convergence.
* :func:`first_order_mean` — M^1 of Eqs. (31)-(34): the arithmetic mean of the 4x4 matrices,
  its rotation block projected onto SO(3).
* M^2, the root of Eq. (39) (batch2), is in :mod:`axxb_cli.core.secondorder`.
* :func:`covariance` — Eq. (14b) about any given mean.

Each iterative mean also has a *stacked* form (:func:`batch_mean_stack`, and
:func:`axxb_cli.core.secondorder.second_order_mean_stack`) that works on S sets of equal
size at once, an array (S, n, 4, 4); the solvers use it to process A and B (and many
trials) in one pass. Every set is iterated independently (a set that has converged is
frozen), so a set's result does not depend on the sets stacked with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from axxb_cli.core import se3

#: |1/n sum_i omega_i| (rad) below which the Newton iteration on Eq. (14a)'s rotation part
#: stops (the translation part is then solved in closed form).
BATCH_MEAN_TOLERANCE = 1e-14
#: Eq. (14a) counts as solved when its rotation part is below this (rad) and its
#: translation part below this times max(1, the RMS of the translation parts v_i): their
#: closed form is exact up to round-off relative to the v_i, whatever the length unit.
BATCH_MEAN_CONVERGED = 1e-10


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
        start: (S, 4, 4) the starting points of the iteration (M^1 by default), or None.
    """

    mean: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    twists: np.ndarray | None = None
    start: np.ndarray | None = None

    def result(self, index: int) -> MeanResult:
        """The :class:`MeanResult` of set ``index``."""
        return MeanResult(
            self.mean[index],
            int(self.iterations[index]),
            bool(self.converged[index]),
            float(self.residual[index]),
        )


def _average(poses: np.ndarray) -> np.ndarray:
    """The arithmetic mean of the 4x4 matrices, (..., n, 4, 4) -> (..., 4, 4).

    The sum as one matrix-vector product per set (a reduction along the strided sample
    axis is 5-9 times slower for n >= 10^3), then divided by n.
    """
    n = poses.shape[-3]
    lead = poses.shape[:-3]
    flat = poses.reshape(-1, n, 16)
    return (np.ones(n) @ flat).reshape(*lead, 4, 4) / n


def first_order_mean(poses: np.ndarray) -> np.ndarray:
    """M^1 of Eqs. (31)-(34): SVD-projected mean rotation block, mean translation.

    ``poses`` (..., n, 4, 4); leading dimensions are batched (one mean per set).
    """
    poses = np.asarray(poses, dtype=np.float64)
    mean_matrix = _average(poses)
    return se3.make_transform(se3.project_to_so3(mean_matrix[..., :3, :3]), mean_matrix[..., :3, 3])


def weighted_first_order_mean(poses: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """M^1 (Eqs. 31-34) weighted by each row of ``weights`` (S, n), normalised to sum 1:
    (S, 4, 4). ``poses`` (S, n, 4, 4), or (1, n, 4, 4) shared by all rows. One
    matrix-vector product per row, so a row's numbers do not depend on the other rows."""
    S, n = weights.shape
    raw = np.matmul(weights[:, None, :], poses.reshape(-1, n, 16))[:, 0].reshape(S, 4, 4)
    return se3.make_transform(se3.project_to_so3(raw[:, :3, :3]), raw[:, :3, 3])


def relative_twists(poses: np.ndarray, means: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log^v(M_s^-1 A_si) and their rotation angles for stacks of sets.

    ``poses`` (S, n, 4, 4), ``means`` (S, 4, 4) -> twists (S, 6, n) (components as rows,
    the layout every consumer here wants) and angles (S, n).
    """
    return se3.relative_twists_soa(poses, means)


# ------------------------------------------------------------------ Eq. (14a), Newton
#
# Eq. (14a) splits into a rotation equation and a translation equation. With
# M^-1 A_i = (R^T R_i, R^T (t_i - t)) the twist xi_i = (omega_i, v_i) has
# omega_i = log^v(R^T R_i), which does not involve t, and v_i = V^-1(omega_i) R^T (t_i - t)
# with V^-1(w) = I - W/2 + d(theta) W^2 (W = hat(w), se3's inverse left Jacobian of SO(3)).
# So sum_i omega_i = 0 fixes R alone (the bi-invariant mean of the rotations), and then
# sum_i v_i = 0 is linear in t: (sum_i V^-1(omega_i)) R^T t = sum_i V^-1(omega_i) R^T t_i.
# The SE(3) Newton step has the block-triangular Jacobian [[H, 0], [*, H]] with
# H = 1/n sum_i V^-1(omega_i), so its rotation part is exactly the SO(3) Newton step
# below; solving for t in closed form at the end replaces the iterations' translation part.

#: [vec(G), mean omega, 1/n sum_i d_i theta_i^2] @ this = vec(H - I) for
#: H = I - hat(mean omega) / 2 + G - (1/n sum_i d_i theta_i^2) I, G = 1/n sum_i d_i w_i w_i^T.
_ROTATION_JACOBIAN_MAP = np.zeros((13, 9))
_ROTATION_JACOBIAN_MAP[:9] = np.eye(9)
_ROTATION_JACOBIAN_MAP[9:12] = -0.5 * se3._HAT_MAP
_ROTATION_JACOBIAN_MAP[12, [0, 4, 8]] = -1.0
_EYE3 = np.eye(3)


def mean_inverse_jacobian(
    omega: np.ndarray,
    theta: np.ndarray,
    d: np.ndarray,
    mean_omega: np.ndarray,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """(S, 3, 3): H = 1/n sum_i V^-1(omega_si), the Jacobian of Eq. (14a)'s rotation part.

    ``omega`` (3, S, n) rotation vectors, ``theta`` (S, n) their angles, ``d`` (S, n) the
    coefficients of V^-1 = I - W/2 + d W^2, ``mean_omega`` (S, 3). For R <- R exp(delta):
    log(exp(-delta) exp(w)) = w - V^-1(w) delta + O(delta^2), so 1/n sum_i omega_i changes
    by -H delta. With W^2 = w w^T - theta^2 I, H = I - hat(mean omega) / 2
    + 1/n sum_i d_i w_i w_i^T - (1/n sum_i d_i theta_i^2) I: one moment sum per set.
    H is also the normal matrix of the translation equation (see the section comment).
    With ``weights`` (S, n), normalised to sum 1 per set, the means are weighted.
    """
    S, n = theta.shape
    packed = np.empty((S, 13))
    dw = d if weights is None else d * weights
    packed[:, :9] = _moments(omega * dw, omega).reshape(S, 9)
    packed[:, 12] = np.add.reduce(dw * (theta * theta), axis=1)
    if weights is None:
        packed[:, :9] /= n
        packed[:, 12] /= n
    packed[:, 9:12] = mean_omega
    H = (packed @ _ROTATION_JACOBIAN_MAP).reshape(S, 3, 3)
    H += _EYE3
    return H


def apply_inverse_jacobian(
    omega: np.ndarray, theta: np.ndarray, d: np.ndarray, x: np.ndarray
) -> np.ndarray:
    """V^-1(omega_si) x_si for every sample, (3, S, n): x - w x x / 2 + d (w (w . x) - theta^2 x).

    ``x`` is (3, S, n) (one vector per sample) or (S, 3) (one vector per set).
    """
    if x.ndim == 2:  # w x y = -hat(y) w: one product per set
        dots = se3.einsum("isn,si->sn", omega, x)
        cross = se3.einsum("sij,jsn->isn", (x @ se3._HAT_MAP).reshape(-1, 3, 3), omega)
        x = x.T[:, :, None]
        out = 0.5 * cross + x
    else:
        dots = se3.einsum("isn,isn->sn", omega, x)
        out = x - 0.5 * se3._cross(omega, x)
    out += d * (omega * dots - (theta * theta) * x)
    return out


def _rotation_mean(omega: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """1/n sum_i omega_si (or sum_i w_si omega_si) as (S, 3) from (3, S, n)."""
    if weights is None:
        return (np.add.reduce(omega, axis=2) / omega.shape[2]).T
    return np.add.reduce(omega * weights, axis=2).T


def _moments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(S, 3, 3): sum_i a_si b_si^T for (3, S, n) arrays, one matrix product per set.

    (Sums over the samples are matrix products or reductions along the contiguous sample
    axis throughout: their last bits then do not depend on how many sets are stacked,
    which einsum's buffered loops do not guarantee for n > 8192.)"""
    return np.matmul(a.transpose(1, 0, 2), b.transpose(1, 2, 0))


def _norms(F: np.ndarray) -> list[float]:
    return np.sqrt(se3.einsum("si,si->s", F, F)).tolist()


#: Newton steps shorter than this are applied without re-evaluating the logarithms: the
#: rotation vectors are updated by their linearisation, exact to O(|delta|^2) ~ 1e-17
#: (below round-off).
LINEARISED_FINAL_STEP = 1e-8
_LINEARISED_SQ = LINEARISED_FINAL_STEP**2


def _rotation_newton(
    poses: np.ndarray,
    R: np.ndarray,
    tolerance: float,
    max_iterations: int,
    weights: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
    """Solve sum_i log^v(R_s^T R_si) = 0 for S sets by Newton's method from ``R`` (S, 3, 3).

    ``poses`` (S, n, 4, 4), or (1, n, 4, 4) shared by all sets: only their rotations R_si
    enter; ``weights`` as for :func:`batch_mean_stack`. The update is
    R <- R exp(delta), H delta = F(R) (:func:`mean_inverse_jacobian`); the paper's
    fixed-point iteration R <- R exp(F) is the same with H replaced by I. A step shorter
    than :data:`LINEARISED_FINAL_STEP` is applied with omega_i <- omega_i - V^-1(omega_i)
    delta instead of new logarithms. When a Newton step does not reduce |F| (far from the
    root, or where a sample's logarithm jumps as its angle crosses pi) it is discarded
    and the set takes one fixed-point step instead, then Newton again: on the paper's
    data with spreads up to 1.5 rad every set converges in at most 9 evaluations, where
    staying with fixed-point steps took 21-33 in 1 % of the sets. A set stops when |F|
    falls below ``tolerance`` or stops decreasing (round-off floor).

    Returns R (S, 3, 3), omega (3, S, n) and theta (S, n) at the returned R, and the
    number of evaluations of F per set.
    """
    S = R.shape[0]
    shared = poses.shape[0] == 1

    def subset(sel: slice | np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        w = None if weights is None else weights[sel]
        return (poses if shared else poses[sel]), w

    omega, theta = se3.relative_rotation_logs(poses, R)
    F = _rotation_mean(omega, weights)
    residual = _norms(F)
    iterations = [1] * S
    best = list(residual)
    stalled = [0] * S
    fixed_point = [False] * S
    active = [r >= tolerance for r in residual]
    # Per-set bookkeeping in Python lists: S is small, and numpy calls on tiny arrays
    # would cost more than the arithmetic.
    while True:
        idx = [s for s in range(S) if active[s] and iterations[s] < max_iterations]
        if not idx:
            break
        everything = len(idx) == S
        sel = slice(None) if everything else np.array(idx)
        F_act, om, th = F[sel], omega[:, sel], theta[sel]
        sub_poses, w = subset(sel)
        d = se3._inverse_left_jacobian_coefficient(th)
        newton = [not fixed_point[s] for s in idx]
        H = mean_inverse_jacobian(om, th, d, F_act, w)
        step = se3.stack_solve(H, F_act[:, :, None])[:, :, 0]
        # fixed-point steps where asked for or where H is singular (a sum that
        # overflows only costs the row check)
        if False in newton or not np.isfinite(np.add.reduce(step, axis=None)):
            finite = np.isfinite(step).all(axis=1).tolist()
            for j, s in enumerate(idx):
                if not finite[j]:
                    fixed_point[s] = True
                    newton[j] = False
                if not newton[j]:
                    step[j] = F_act[j]
        R_new = R[sel] @ se3.so3_exp_polynomial(step)
        step_sq = se3.einsum("si,si->s", step, step).tolist()
        short = [j for j in range(len(idx)) if newton[j] and step_sq[j] < _LINEARISED_SQ]
        if short:
            all_short = len(short) == len(idx)
            rows = slice(None) if all_short else np.array(short)
            targets = sel if all_short else np.array(idx)[rows]
            o = om[:, rows]
            om_new = o - apply_inverse_jacobian(o, th[rows], d[rows], step[rows])
            R[targets], omega[:, targets] = R_new[rows], om_new
            theta[targets] = np.sqrt(se3.einsum("isn,isn->sn", om_new, om_new))
            F_new = _rotation_mean(om_new, None if w is None else w[rows])
            F[targets] = F_new
            for j, r in zip(short, _norms(F_new), strict=True):
                residual[idx[j]] = r
                active[idx[j]] = False
            if all_short:
                continue
            keep = [j for j in range(len(idx)) if j not in short]
            idx, everything = [idx[j] for j in keep], False
            sel = np.array(idx)
            R_new, newton = R_new[keep], [newton[j] for j in keep]
            sub_poses, w = subset(sel)
        om_new, th_new = se3.relative_rotation_logs(sub_poses, R_new)
        F_new = _rotation_mean(om_new, w)
        accepted = []
        for j, (s, r) in enumerate(zip(idx, _norms(F_new), strict=True)):
            iterations[s] += 1
            if newton[j] and r >= residual[s]:
                # A Newton step that does not reduce |F| (far from the root, or a
                # sample's logarithm jumping at pi, or the round-off floor): discard it,
                # take a fixed-point step from R instead, then Newton again.
                fixed_point[s] = True
                continue
            fixed_point[s] = False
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
        if everything and len(accepted) == S:  # every set: take the new arrays, no copies
            R, omega, theta, F = R_new, om_new, th_new, F_new
        elif accepted:
            targets = np.array(idx)[accepted]
            R[targets], omega[:, targets] = R_new[accepted], om_new[:, accepted]
            theta[targets], F[targets] = th_new[accepted], F_new[accepted]
    # Many fixed-point products accumulate round-off in R; re-orthonormalise those.
    long_runs = [s for s in range(S) if iterations[s] > 10]
    if long_runs:
        R[long_runs] = se3.project_to_so3(R[long_runs])
        omega[:, long_runs], theta[long_runs] = se3.relative_rotation_logs(
            subset(np.array(long_runs))[0], R[long_runs]
        )
    return R, omega, theta, iterations


#: Flat indices of G = sum_i w_i u_i^T whose differences give sum_i w_i x u_i:
#: (G[1, 2] - G[2, 1], G[2, 0] - G[0, 2], G[0, 1] - G[1, 0]).
_CROSS_PLUS = np.array([5, 6, 1])
_CROSS_MINUS = np.array([7, 2, 3])


#: Samples (times sets) per block of the per-sample V^-1 products (bounds the temporaries).
APPLY_BLOCK = 1 << 16


def _translation_part(
    poses: np.ndarray,
    R: np.ndarray,
    omega: np.ndarray,
    theta: np.ndarray,
    weights: np.ndarray | None,
    out: np.ndarray,
) -> np.ndarray:
    """Eq. (14a)'s translation part for the rotation means R (S, 3, 3), in closed form.

    With u_i = R^T t_i and y = R^T t, v_i = V^-1(omega_i) (u_i - y), and sum_i v_i = 0 is
    H y = 1/n sum_i V^-1(omega_i) u_i (H from :func:`mean_inverse_jacobian`). The right
    side comes from sums, without forming V^-1(omega_i) u_i:
    1/n sum_i [u_i - w_i x u_i / 2 + d_i (w_i . u_i) w_i - d_i theta_i^2 u_i], the cross
    products from the moments sum_i w_i u_i^T. Returns y (S, 3) and writes the v_i into
    ``out`` (3, S, n), in blocks of samples. With ``weights`` (S, n) (normalised), every
    1/n sum_i becomes sum_i w_si.
    """
    S, n = theta.shape
    d = se3._inverse_left_jacobian_coefficient(theta)
    u = np.empty((3, S, n))
    np.matmul(R.transpose(0, 2, 1), poses[:, :, :3, 3].swapaxes(1, 2), out=u.transpose(1, 0, 2))
    weighted = omega if weights is None else omega * weights
    moments = _moments(weighted, u).reshape(S, 9)
    cross_sum = moments[:, _CROSS_PLUS] - moments[:, _CROSS_MINUS]
    coefficient = se3.einsum("isn,isn->sn", omega, u)  # w_i . u_i
    coefficient *= d
    coefficient_u = d * (theta * theta)
    if weights is None:
        rhs = np.add.reduce(u, axis=2).T
    else:
        rhs = np.add.reduce(u * weights, axis=2).T
        coefficient *= weights
        coefficient_u *= weights
    rhs -= 0.5 * cross_sum
    rhs += np.add.reduce(omega * coefficient, axis=2).T
    rhs -= np.add.reduce(u * coefficient_u, axis=2).T
    if weights is None:
        rhs /= n
    H = mean_inverse_jacobian(omega, theta, d, _rotation_mean(omega, weights), weights)
    y = se3.stack_solve(H, rhs[:, :, None])[:, :, 0]
    u -= y.T[:, :, None]
    step = max(1, APPLY_BLOCK // max(1, S))
    for lo in range(0, n, step):
        part = slice(lo, min(n, lo + step))
        out[:, :, part] = apply_inverse_jacobian(
            omega[:, :, part], theta[:, part], d[:, part], u[:, :, part]
        )
    return y


def batch_mean_stack(
    poses: np.ndarray,
    initial: np.ndarray | None = None,
    tolerance: float = BATCH_MEAN_TOLERANCE,
    max_iterations: int = 200,
    weights: np.ndarray | None = None,
) -> StackMeans:
    """The mean of Eq. (14a) for S sets at once, ``poses`` (S, n, 4, 4).

    Eq. (14a), F(M) = 1/n sum_i log^v(M^-1 A_i) = 0, in two parts (see the section
    comment): its rotation part by Newton's method (:func:`_rotation_newton`; quadratic
    convergence, 2-3 evaluations from M^1 instead of the paper's 12-20 fixed-point
    steps), then its translation part, linear in t, in closed form:
    t = R H^-1 (1/n sum_i V^-1(omega_i) R^T t_i) with H from :func:`mean_inverse_jacobian`.

    It starts from M^1 (Eqs. 31-34) unless ``initial`` (S, 4, 4) is given (only its
    rotation is used): M^1 is equivariant under conjugation, so for B_j = X^-1 A_i X both
    sets converge to corresponding means (Eq. 17); starting from a data element instead
    lets scrambled sets converge to non-corresponding roots.

    ``residual`` is |F| of the returned twists (its translation part in the length unit of
    the input), ``converged`` means F's rotation part is below
    :data:`BATCH_MEAN_CONVERGED` and its translation part below that times
    max(1, RMS |v_i|),
    ``iterations`` counts evaluations of the rotation logarithms, and ``twists``
    (S, 6, n) are the xi_i at the returned mean (what Eq. 14b needs).

    ``weights`` (S, n), non-negative with a positive sum per set: the weighted mean,
    sum_i w_si log^v(M_s^-1 A_i) = 0 (a bootstrap replicate's multiplicities). Then
    ``poses`` may be (1, n, 4, 4), shared by the S sets, and M^1 is weighted too.
    """
    poses = np.asarray(poses, dtype=np.float64)
    n = poses.shape[1]
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        totals = np.add.reduce(weights, axis=1)
        if not (totals > 0).all() or weights.min() < 0:
            raise ValueError("weights must be non-negative with a positive sum in every row")
        weights = weights / totals[:, None]
    S = poses.shape[0] if weights is None else weights.shape[0]
    if initial is not None:
        start = np.asarray(initial, dtype=np.float64)
    elif weights is None:
        start = first_order_mean(poses)
    else:
        start = weighted_first_order_mean(poses, weights)
    R, omega, theta, iterations = _rotation_newton(
        poses, start[:, :3, :3].copy(), tolerance, max_iterations, weights
    )
    twists = np.empty((S, 6, n))
    twists[:, :3] = omega.transpose(1, 0, 2)
    v = twists[:, 3:]
    y = _translation_part(poses, R, omega, theta, weights, v.transpose(1, 0, 2))
    M = se3.make_transform(R, (R @ y[:, :, None])[:, :, 0])
    if weights is None:
        F = np.add.reduce(twists, axis=2) / n
    else:
        F = np.add.reduce(twists * weights[:, None, :], axis=2)
    residual = np.sqrt(se3.einsum("si,si->s", F, F))
    parts = np.sqrt(se3.einsum("ski,ski->sk", F.reshape(S, 2, 3), F.reshape(S, 2, 3))).tolist()
    converged = [r < BATCH_MEAN_CONVERGED and t < BATCH_MEAN_CONVERGED for r, t in parts]
    for s_, (r, t) in enumerate(parts):
        if r < BATCH_MEAN_CONVERGED and not converged[s_]:  # large lengths: relative test
            spread = float(np.sqrt(np.add.reduce(v[s_] * v[s_], axis=None) / n))
            converged[s_] = t < BATCH_MEAN_CONVERGED * max(1.0, spread)
    return StackMeans(
        M, np.array(iterations, dtype=np.int64), np.array(converged), residual, twists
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

    The iteration stops when the rotation part of Eq. (14a)'s left side falls below
    ``tolerance`` or stops decreasing (round-off floor); ``converged`` as for
    :func:`batch_mean_stack`.
    """
    poses = np.asarray(poses, dtype=np.float64)
    start = None if initial is None else np.asarray(initial, dtype=np.float64)[None]
    return batch_mean_stack(poses[None], start, tolerance, max_iterations).result(0)


# ------------------------------------------------------------------------ covariance


def covariance_from_twists(twists: np.ndarray) -> np.ndarray:
    """Eq. (14b) from the twists xi_i = log^v(M^-1 A_i) as rows: (..., 6, n) -> (..., 6, 6)."""
    return twists @ twists.swapaxes(-1, -2) / twists.shape[-1]


def covariance(poses: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Eq. (14b): Sigma = 1/n sum_i log^v(M^-1 A_i) log^v(M^-1 A_i)^T, (6, 6)."""
    xi = se3.log(se3.inverse(mean) @ np.asarray(poses, dtype=np.float64))
    return xi.T @ xi / xi.shape[0]

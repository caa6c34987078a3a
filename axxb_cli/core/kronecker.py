"""Kronecker product method (Andreff, Horaud, Espiau 1999; the paper's ref. [10]).

Uses the pairs (A_i, B_i) as given: R_X from the null vector of the stacked
I_9 - R_A kron R_B, t_X by least squares. The correspondence baseline of the paper.
"""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.batch import StackedSets, raise_first
from axxb_cli.core.keyequations import (
    KEY_METRICS,
    SPECTRUM_MISMATCH_WARN,
    inverse_adjoints_rt,
    relative_eigengaps,
    spectrum_mismatches,
)
from axxb_cli.core.likelihood import DEFAULT_FIT
from axxb_cli.core.result import Result
from axxb_cli.errors import INVERSIONS, DegenerateMotionError, both_spellings

#: corresponding pairs with 0.1 rad noise stay below 0.26, scrambled ones give 1.1-2.0.
KRONECKER_RESIDUAL_WARN_RAD = 0.5
_EYE3 = np.eye(3)
_EYE9 = np.eye(9)


def _kronecker_warnings(metrics: dict[str, float]) -> list[str]:
    """Why kronecker's X should not be trusted: pairs that do not correspond, or streams
    whose spectra or covariances do not fit AX = XB (the same tests as the batch methods)."""
    out = []
    rms = metrics["rotation_residual_rad"]
    if rms > KRONECKER_RESIDUAL_WARN_RAD:
        out.append(
            f"kronecker: the pairs do not fit A_i X = X B_i: RMS rotation residual "
            f"{np.degrees(rms):.1f} deg (threshold {np.degrees(KRONECKER_RESIDUAL_WARN_RAD):.1f}"
            f" deg); the pairs do not correspond: check {both_spellings('max_dt')} and the clock "
            "offset, or "
            "use a batch method"
        )
    if metrics["spectrum_mismatch"] > SPECTRUM_MISMATCH_WARN:
        out.append(
            f"the streams do not fit AX = XB well: the rotation covariance spectra of A "
            f"and B differ by {metrics['spectrum_mismatch']:.0%} (Eq. 18 makes them equal; "
            f"threshold {SPECTRUM_MISMATCH_WARN:.0%}); check the stream choice, "
            f"{INVERSIONS}, noise and outliers"
        )
    return out


def many_kronecker(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    """Kronecker on k stacked problems; ``fit`` does not apply (it uses no covariance)."""
    k, n = A.shape[:2]
    if B.shape[1] != n:
        raise DegenerateMotionError(
            f"kronecker needs corresponding pairs, but there are {n} A and "
            f"{B.shape[1]} B motions; pair the streams by time or use a batch method"
        )
    R_a, R_b = A[:, :, :3, :3], B[:, :, :3, :3]
    # sum_i R_A kron R_B, entry [3i+k, 3j+l] = sum_n R_A[n, i, j] R_B[n, k, l]: one GEMM.
    outer = R_a.reshape(k, n, 9).swapaxes(1, 2) @ R_b.reshape(k, n, 9)
    kron_sum = outer.reshape(k, 3, 3, 3, 3).transpose(0, 1, 3, 2, 4).reshape(k, 9, 9)
    normal = 2.0 * n * _EYE9 - kron_sum - kron_sum.swapaxes(1, 2)
    eigenvalues, eigenvectors = se3.stack_eigh(normal)
    undetermined = eigenvalues[:, 1] <= 1e-10 * np.maximum(eigenvalues[:, -1], 1e-300)
    raise_first(
        [
            "kronecker: the rotation of X is undetermined: the motions rotate about a "
            "single axis; record motions about at least two non-parallel axes"
            if bad
            else None
            for bad in undetermined.tolist()
        ],
        k,
    )
    R_raw = eigenvectors[:, :, 0].reshape(k, 3, 3)
    R_raw = R_raw * np.where(se3.stack_det(R_raw) < 0, -1.0, 1.0)[:, None, None]
    R_x = se3.project_to_so3(R_raw)
    C = R_a - _EYE3
    # rhs_i = R_X t_B,i - t_A,i for all pairs with one product per problem.
    rhs = B[:, :, :3, 3] @ R_x.swapaxes(1, 2) - A[:, :, :3, 3]
    C_flat = C.reshape(k, 3 * n, 3)
    C_flat_t = C_flat.swapaxes(1, 2)
    normal_t = C_flat_t @ C_flat
    lam_t = se3.stack_eigvalsh(normal_t)
    raise_first(
        [
            "kronecker: the translation of X is undetermined: the motions' rotation axes "
            "are all parallel"
            if bad
            else None
            for bad in (lam_t[:, 0] * 1e12 < lam_t[:, -1]).tolist()
        ],
        k,
    )
    t_x = se3.stack_solve(normal_t, C_flat_t @ rhs.reshape(k, 3 * n, 1))[..., 0]
    X = se3.make_transform(R_x, t_x)
    # Residuals over the pairs: the angle between R_A R_X and R_X R_B, from the trace
    # and |vee| of (R_A R_X)^T (R_X R_B) = sum_r u_r w_r^T (rows u_r, w_r of the two
    # products): tr = sum_r u_r . w_r and |vee| = |sum_r u_r x w_r|, with the entries of
    # the rotations as rows over the pairs (each problem computed on its own).
    rows_a = np.ascontiguousarray(R_a.transpose(0, 2, 3, 1))  # [k, r, c, n] = R_A[k, n, r, c]
    rows_b = np.ascontiguousarray(R_b.transpose(0, 2, 3, 1))  # [k, c, j, n]
    u = R_x.swapaxes(1, 2)[:, None] @ rows_a  # [k, r, j, n]: rows of R_A R_X
    w = (R_x @ rows_b.reshape(k, 3, 3 * n)).reshape(k, 3, 3, n)  # rows of R_X R_B
    trace = (u * w).reshape(k, 9, n).sum(axis=1)
    vee = se3._cross(u[:, 0], w[:, 0], 1) + se3._cross(u[:, 1], w[:, 1], 1)
    vee += se3._cross(u[:, 2], w[:, 2], 1)
    res_rot = np.arctan2(0.5 * np.sqrt((vee * vee).sum(axis=1)), 0.5 * (trace - 1.0))
    res_t_vec = (C_flat @ t_x[:, :, None]).reshape(k, n, 3) - rhs
    res_t2 = se3.einsum("kni,kni->kn", res_t_vec, res_t_vec)
    sets = StackedSets(A, B)
    means = sets.first_order_means()
    covs = sets.covariances(means)
    mean_a, mean_b, cov_a, cov_b = means[:k], means[k:], covs[:k], covs[k:]
    lam = se3.stack_eigvalsh(covs[:, :3, :3])
    lam_a, lam_b = lam[:k], lam[k:]
    gaps = relative_eigengaps(lam)
    Ad = inverse_adjoints_rt(R_x, t_x[:, :, None])
    cov_gap = Ad @ cov_a @ Ad.transpose(0, 2, 1) - cov_b
    cov_res = np.sqrt(se3.einsum("kij,kij->k", cov_gap, cov_gap)) / np.maximum(
        np.sqrt(se3.einsum("kij,kij->k", cov_b, cov_b)), 1e-300
    )
    columns = (
        np.sqrt(np.mean(res_rot**2, axis=1)),
        np.sqrt(np.mean(res_t2, axis=1)),
        cov_res,
        gaps[:k],
        gaps[k:],
        spectrum_mismatches(lam_a, lam_b),
    )
    names = KEY_METRICS[:6]
    return [
        Result(
            X=X[p],
            method="kronecker",
            n_a=n,
            n_b=n,
            mean_a=mean_a[p],
            mean_b=mean_b[p],
            cov_a=cov_a[p],
            cov_b=cov_b[p],
            metrics=(metric := dict(zip(names, values, strict=True))),
            warnings=_kronecker_warnings(metric),
        )
        for p, values in enumerate(zip(*(c.tolist() for c in columns), strict=True))
    ]


def solve_kronecker(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Kronecker product method (Andreff et al.): needs pairs (A_i, B_i).

    Rotation: the null vector of the stacked (I_9 - R_A kron R_B) (row-major vec of R_X),
    found as the smallest eigenvector of the accumulated 9x9 normal matrix
    sum_i K_i^T K_i = 2 n I - sum_i (K_i + K_i^T) with K_i = R_A kron R_B orthogonal;
    scaled to det > 0 and projected onto SO(3). Translation: least squares on
    (R_A - I) t_X = R_X t_B - t_A via its 3x3 normal equations. ``fit`` (how the batch
    methods fit Eq. 18) does not apply.
    """
    if A.shape[0] != B.shape[0]:
        raise DegenerateMotionError(
            f"kronecker needs corresponding pairs, but there are {A.shape[0]} A and "
            f"{B.shape[0]} B motions; pair the streams by time or use a batch method"
        )
    return many_kronecker(A[None], B[None], fit)[0]

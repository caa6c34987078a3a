"""AX = XB solvers: the three batch methods, the Kronecker baseline and their registry.

The batch methods (Batch, Batch1, Batch2) need no correspondence between {A_i} and
{B_j}: each set is summarised by a mean M and covariance Sigma (Eq. 14b), and X solves
the key equations M_A X = X M_B (Eq. 17) and Ad(X^-1) Sigma_A Ad^T(X^-1) = Sigma_B (Eq. 18)
through the eigen-decompositions of Eqs. (19)-(21) and the translation of Eq. (20b).
They differ only in the mean: Eq. (14a), M^1 (Eqs. 31-34) or M^2 (Eqs. 39-43).

Kronecker (Andreff et al., the paper's ref. [10]) uses the pairs (A_i, B_i) as given.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.means import (
    MeanResult,
    batch_mean,
    covariance,
    first_order_mean,
    second_order_mean,
)
from axxb_cli.errors import AxxbError

#: Relative eigen-gap of a rotation covariance block below which R_X is undefined (refused).
EIGENGAP_REFUSE = 1e-6
#: Relative eigen-gap below which R_X is poorly determined (warning).
EIGENGAP_WARN = 1e-2
#: Relative mismatch of the two rotation-covariance spectra (Eq. 18) above which we warn.
SPECTRUM_MISMATCH_WARN = 0.2
#: Eq. (17) rotation residual (rad) above which the key equations are reported unsatisfied.
RESIDUAL_WARN_RAD = 0.1
#: Two Eq. (21) candidates whose Eq. (17) costs are within this ratio are "tied".
CANDIDATE_TIE_RATIO = 0.5
#: Tolerances for accepting an input matrix as a rigid transform.
RIGID_TOLERANCE = 1e-6


@dataclass
class Result:
    """The solution of AX = XB and everything needed to judge it.

    Attributes:
        X: (4, 4) pose of the eye (B's body) in the hand (A's body) frame.
        method: registry name of the solver used.
        n_a, n_b: number of motions used.
        mean_a, mean_b, cov_a, cov_b: the means (4, 4) and covariances (6, 6) the key
            equations were solved with (first-order ones for kronecker's spectral metrics).
        metrics: residual of Eq. (17) (``rotation_residual_rad``, ``translation_residual``),
            of Eq. (18) (``covariance_residual``, relative Frobenius), the smallest relative
            eigen-gaps of the rotation covariance blocks (``eigengap_a``, ``eigengap_b``),
            the relative mismatch of their spectra (``spectrum_mismatch``) and the ratio of
            the best to the second-best Eq. (21) candidate's cost (``candidate_ratio``,
            0 = unambiguous, 1 = indistinguishable).
        convergence: per set, iterations / converged / residual of the mean iteration.
        warnings: human-readable reasons to distrust X; empty when all is well.
    """

    X: np.ndarray
    method: str
    n_a: int
    n_b: int
    mean_a: np.ndarray | None = None
    mean_b: np.ndarray | None = None
    cov_a: np.ndarray | None = None
    cov_b: np.ndarray | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    convergence: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class SolverSpec:
    """One entry of the solver registry."""

    name: str
    function: Callable[..., Result]
    min_motions: int
    needs_correspondence: bool
    summary: str


# --------------------------------------------------------------------------- validation


def validate_motions(motions: np.ndarray, label: str) -> np.ndarray:
    """Check a motion set (n, 4, 4): finite, rigid, bottom row (0, 0, 0, 1)."""
    arr = np.asarray(motions, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise AxxbError(f"{label}: expected an array of shape (n, 4, 4), got {arr.shape}")
    finite = np.isfinite(arr).all(axis=(1, 2))
    if not finite.all():
        i = int(np.argmin(finite))
        raise AxxbError(f"{label}[{i}] contains NaN or infinite values")
    R = arr[:, :3, :3]
    ortho = np.linalg.norm(np.swapaxes(R, 1, 2) @ R - np.eye(3), axis=(1, 2))
    det = np.linalg.det(R)
    bottom = np.abs(arr[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = (ortho > RIGID_TOLERANCE) | (det <= 0) | (bottom > RIGID_TOLERANCE)
    if bad.any():
        i = int(np.argmax(bad))
        raise AxxbError(
            f"{label}[{i}] is not a rigid transform: |R^T R - I| = {ortho[i]:.3g}, "
            f"det R = {det[i]:.6g}, bottom row deviates by {bottom[i]:.3g} "
            f"(tolerance {RIGID_TOLERANCE:g})"
        )
    return arr


def _check_count(motions: np.ndarray, label: str, spec: SolverSpec) -> None:
    if motions.shape[0] < spec.min_motions:
        raise AxxbError(
            f"{label}: {motions.shape[0]} motions, but {spec.name} needs at least "
            f"{spec.min_motions}; record more motions"
        )


# ----------------------------------------------------------------- key-equation solve


def relative_eigengap(eigenvalues: np.ndarray) -> float:
    """Smallest gap between sorted eigenvalues, relative to the largest (0 if all vanish)."""
    lam = np.sort(eigenvalues)
    top = lam[-1]
    if top <= 0:
        return 0.0
    return float(np.min(np.diff(lam)) / top)


def spectrum_mismatch(lambda_a: np.ndarray, lambda_b: np.ndarray) -> float:
    """||lambda_A - lambda_B|| / ||lambda_A||: zero under AX = XB (Eq. 18 is a conjugation)."""
    return float(np.linalg.norm(lambda_a - lambda_b) / max(np.linalg.norm(lambda_a), 1e-300))


def _rotation_candidates(cov_a: np.ndarray, cov_b: np.ndarray) -> tuple[list[np.ndarray], dict]:
    """The four R_X = Q_A D Q_B^T of Eq. (21) with D = diag(+-1) and det R_X = +1."""
    lam_a, Q_a = np.linalg.eigh(cov_a[:3, :3])
    lam_b, Q_b = np.linalg.eigh(cov_b[:3, :3])
    candidates = []
    for signs in itertools.product((1.0, -1.0), repeat=3):
        R = Q_a @ np.diag(signs) @ Q_b.T
        if np.linalg.det(R) > 0:
            candidates.append(R)
    spectra = {"lambda_a": lam_a, "lambda_b": lam_b}
    return candidates, spectra


def translation_from_covariances(R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray) -> np.ndarray:
    """t_X from Eq. (20b) in the least-squares sense.

    With u = R^T t and S = R^T Sigma_A^1 R, Eq. (20b) reads S hat(u) = C with
    C = Sigma_B^2 - R^T Sigma_A^2 R. Column k gives -S hat(e_k) u = C e_k; the nine
    equations are solved for the three entries of u by least squares.
    """
    S = R.T @ cov_a[:3, :3] @ R
    C = cov_b[:3, 3:] - R.T @ cov_a[:3, 3:] @ R
    basis_hats = se3.so3_hat(np.eye(3))  # (3, 3, 3): hat(e_k)
    system = -np.einsum("ij,kjl->kil", S, basis_hats).reshape(9, 3)
    rhs = C.T.reshape(9)  # column k of C stacked
    u, *_ = np.linalg.lstsq(system, rhs, rcond=None)
    return R @ u


def _eq17_residuals(X: np.ndarray, mean_a: np.ndarray, mean_b: np.ndarray) -> tuple[float, float]:
    """Rotation (rad) and translation residuals of M_A X = X M_B (Eq. 17)."""
    lhs = mean_a @ X
    rhs = X @ mean_b
    rot = float(se3.rotation_angle(lhs[:3, :3] @ rhs[:3, :3].T))
    trans = float(np.linalg.norm(lhs[:3, 3] - rhs[:3, 3]))
    return rot, trans


def solve_key_equations(
    mean_a: np.ndarray, cov_a: np.ndarray, mean_b: np.ndarray, cov_b: np.ndarray
) -> tuple[np.ndarray, dict[str, float], list[str]]:
    """X from the key equations (17)-(18) via Eqs. (19)-(21) and (20b).

    Candidate choice: each of the four rotations of Eq. (21) gets its translation from
    Eq. (20b) and is scored by the Eq. (17) rotation residual ||R_MA R - R R_MB||_F. The
    lowest wins unless the runner-up's score is within a factor CANDIDATE_TIE_RATIO
    (this happens when the mean rotations are near the identity, where Eq. (17)'s rotation
    part cannot tell the candidates apart); then the tied candidates are ranked by the
    Eq. (17) translation residual, and if that ties as well a warning says X is ambiguous.

    Raises AxxbError when a rotation covariance block has (nearly) coinciding eigenvalues,
    so that its eigenvectors, and hence R_X, are undefined.
    """
    warnings: list[str] = []
    candidates, spectra = _rotation_candidates(cov_a, cov_b)
    gap_a = relative_eigengap(spectra["lambda_a"])
    gap_b = relative_eigengap(spectra["lambda_b"])
    for label, gap in (("A", gap_a), ("B", gap_b)):
        if gap < EIGENGAP_REFUSE:
            raise AxxbError(
                f"the rotations of the {label} motions span too few axes: the relative "
                f"eigen-gap of their rotation covariance is {gap:.2e} (< {EIGENGAP_REFUSE:g}), "
                "so R_X is undefined (Eqs. 19-21); record motions that rotate about at "
                "least two different axes by different amounts"
            )
        if gap < EIGENGAP_WARN:
            warnings.append(
                f"X is poorly determined: two eigenvalues of the {label} rotation covariance "
                f"nearly coincide (relative eigen-gap {gap:.2e} < {EIGENGAP_WARN:g}); rotate "
                "about the axes unequally"
            )
    lam_a, lam_b = spectra["lambda_a"], spectra["lambda_b"]
    mismatch = spectrum_mismatch(lam_a, lam_b)
    if mismatch > SPECTRUM_MISMATCH_WARN:
        warnings.append(
            f"the streams do not fit AX = XB well: the rotation covariance spectra of A and B "
            f"differ by {mismatch:.0%} (Eq. 18 makes them equal; threshold "
            f"{SPECTRUM_MISMATCH_WARN:.0%}); check the stream choice, --invert-a/--invert-b, "
            "noise and outliers"
        )

    scored = []
    R_ma, R_mb = mean_a[:3, :3], mean_b[:3, :3]
    for R in candidates:
        t = translation_from_covariances(R, cov_a, cov_b)
        X = se3.make_transform(R, t)
        rot_cost = float(np.linalg.norm(R_ma @ R - R @ R_mb))
        _, trans_cost = _eq17_residuals(X, mean_a, mean_b)
        scored.append((rot_cost, trans_cost, X))
    scored.sort(key=lambda item: item[0])
    best_rot, second_rot = scored[0][0], scored[1][0]
    candidate_ratio = best_rot / second_rot if second_rot > 0 else 1.0
    chosen = scored[0]
    if candidate_ratio > CANDIDATE_TIE_RATIO:
        tied = [s for s in scored if s[0] <= best_rot / CANDIDATE_TIE_RATIO]
        tied.sort(key=lambda item: item[1])
        chosen = tied[0]
        trans_ratio = tied[0][1] / tied[1][1] if tied[1][1] > 0 else 1.0
        candidate_ratio = min(candidate_ratio, trans_ratio)
        if trans_ratio > CANDIDATE_TIE_RATIO:
            angle = float(
                np.degrees(se3.rotation_angle(tied[0][2][:3, :3].T @ tied[1][2][:3, :3]))
            )
            warnings.append(
                "X is ambiguous: two sign choices in Eq. (21) satisfy Eq. (17) about equally "
                f"well (cost ratio {trans_ratio:.2f}) and differ by {angle:.0f} deg; the mean "
                "motions are too close to the identity or the data too noisy"
            )
    X = chosen[2]
    rot_res, trans_res = _eq17_residuals(X, mean_a, mean_b)
    if rot_res > RESIDUAL_WARN_RAD:
        warnings.append(
            f"the key equation M_A X = X M_B (Eq. 17) is not satisfied: its rotation residual "
            f"is {np.degrees(rot_res):.1f} deg (threshold {np.degrees(RESIDUAL_WARN_RAD):.1f} "
            "deg); the two sets do not sample conjugate distributions (too few or too "
            "different motions, wrong stream, noise)"
        )
    Ad = se3.adjoint(se3.inverse(X))
    cov_pred = Ad @ cov_a @ Ad.T
    cov_res = float(np.linalg.norm(cov_pred - cov_b) / max(np.linalg.norm(cov_b), 1e-300))
    metrics = {
        "rotation_residual_rad": rot_res,
        "translation_residual": trans_res,
        "covariance_residual": cov_res,
        "eigengap_a": gap_a,
        "eigengap_b": gap_b,
        "spectrum_mismatch": mismatch,
        "candidate_ratio": float(candidate_ratio),
    }
    return X, metrics, warnings


# --------------------------------------------------------------------------- solvers


def _convergence_entry(result: MeanResult) -> dict[str, Any]:
    return {
        "iterations": result.iterations,
        "converged": result.converged,
        "residual": result.residual,
    }


def _solve_with_means(
    A: np.ndarray, B: np.ndarray, method: str, mean_a: MeanResult, mean_b: MeanResult
) -> Result:
    cov_a = covariance(A, mean_a.mean)
    cov_b = covariance(B, mean_b.mean)
    X, metrics, warnings = solve_key_equations(mean_a.mean, cov_a, mean_b.mean, cov_b)
    return Result(
        X=X,
        method=method,
        n_a=A.shape[0],
        n_b=B.shape[0],
        mean_a=mean_a.mean,
        mean_b=mean_b.mean,
        cov_a=cov_a,
        cov_b=cov_b,
        metrics=metrics,
        convergence={"a": _convergence_entry(mean_a), "b": _convergence_entry(mean_b)},
        warnings=warnings,
    )


def solve_batch(A: np.ndarray, B: np.ndarray) -> Result:
    """Batch: the mean of Eq. (14a), iterated to convergence from M^1, and Eqs. (17)-(21)."""
    mean_a, mean_b = batch_mean(A), batch_mean(B)
    result = _solve_with_means(A, B, "batch", mean_a, mean_b)
    for label, mean in (("A", mean_a), ("B", mean_b)):
        if not mean.converged:
            result.warnings.append(
                f"batch: the Eq. (14a) mean of the {label} motions did not converge "
                f"(last step {mean.residual:.2e} after {mean.iterations} iterations); "
                "the motions may be too spread (rotations near 180 deg)"
            )
    return result


def solve_batch1(A: np.ndarray, B: np.ndarray) -> Result:
    """Batch1: the first-order mean M^1 of Eqs. (31)-(34) and Eqs. (17)-(21)."""
    return _solve_with_means(
        A, B, "batch1", MeanResult(first_order_mean(A)), MeanResult(first_order_mean(B))
    )


def solve_batch2(A: np.ndarray, B: np.ndarray) -> Result:
    """Batch2: the second-order mean M^2 of Eqs. (39)-(43) and Eqs. (17)-(21).

    Eq. (39) has no real root near M^1 for some data sets. When either set's iteration
    fails to converge, both sets fall back to M^1 (so A and B keep the same mean
    definition, as Eq. (17) requires) and a warning says so.
    """
    mean_a, mean_b = second_order_mean(A), second_order_mean(B)
    if mean_a.converged and mean_b.converged:
        return _solve_with_means(A, B, "batch2", mean_a, mean_b)
    failed = [
        f"{label} (relative residual {m.residual:.1e} after {m.iterations} iterations)"
        for label, m in (("A", mean_a), ("B", mean_b))
        if not m.converged
    ]
    result = _solve_with_means(
        A, B, "batch2", MeanResult(first_order_mean(A)), MeanResult(first_order_mean(B))
    )
    result.convergence = {
        "a": _convergence_entry(mean_a),
        "b": _convergence_entry(mean_b),
        "fallback": "first_order_mean",
    }
    result.warnings.append(
        "batch2: Eq. (39) has no root near the first-order mean for "
        + " and ".join(failed)
        + "; both sets fell back to the first-order mean M^1 (the batch1 result)"
    )
    return result


def solve_kronecker(A: np.ndarray, B: np.ndarray) -> Result:
    """Kronecker product method (Andreff et al.): needs pairs (A_i, B_i).

    Rotation: the null vector of the stacked (I_9 - R_A kron R_B) (row-major vec of R_X),
    found as the smallest eigenvector of the accumulated 9x9 normal matrix
    sum_i K_i^T K_i = 2 n I - sum_i (K_i + K_i^T) with K_i = R_A kron R_B orthogonal;
    scaled to det > 0 and projected onto SO(3). Translation: least squares on
    (R_A - I) t_X = R_X t_B - t_A via its 3x3 normal equations.
    """
    if A.shape[0] != B.shape[0]:
        raise AxxbError(
            f"kronecker needs corresponding pairs, but there are {A.shape[0]} A and "
            f"{B.shape[0]} B motions; pair the streams by time or use a batch method"
        )
    n = A.shape[0]
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    kron_sum = np.einsum("nij,nkl->ikjl", R_a, R_b).reshape(9, 9)
    normal = 2.0 * n * np.eye(9) - kron_sum - kron_sum.T
    eigenvalues, eigenvectors = np.linalg.eigh(normal)
    if eigenvalues[1] <= 1e-10 * max(eigenvalues[-1], 1e-300):
        raise AxxbError(
            "kronecker: the rotation of X is undetermined: the motions rotate about a "
            "single axis; record motions about at least two non-parallel axes"
        )
    R_raw = eigenvectors[:, 0].reshape(3, 3)
    if np.linalg.det(R_raw) < 0:
        R_raw = -R_raw
    R_x = se3.project_to_so3(R_raw)
    C = R_a - np.eye(3)
    rhs = np.einsum("ij,nj->ni", R_x, B[:, :3, 3]) - A[:, :3, 3]
    normal_t = np.einsum("nji,njk->ik", C, C)
    if np.linalg.cond(normal_t) > 1e12:
        raise AxxbError(
            "kronecker: the translation of X is undetermined: the motions' rotation axes "
            "are all parallel"
        )
    t_x = np.linalg.solve(normal_t, np.einsum("nji,nj->i", C, rhs))
    X = se3.make_transform(R_x, t_x)
    # Residuals over the pairs, and spectral diagnostics from first-order statistics.
    res_rot = se3.rotation_angle(R_a @ R_x @ np.swapaxes(R_x @ R_b, 1, 2))
    res_t = np.linalg.norm(np.einsum("nij,j->ni", C, t_x) - rhs, axis=1)
    mean_a, mean_b = first_order_mean(A), first_order_mean(B)
    cov_a, cov_b = covariance(A, mean_a), covariance(B, mean_b)
    lam_a, lam_b = np.linalg.eigvalsh(cov_a[:3, :3]), np.linalg.eigvalsh(cov_b[:3, :3])
    Ad = se3.adjoint(se3.inverse(X))
    metrics = {
        "rotation_residual_rad": float(np.sqrt(np.mean(res_rot**2))),
        "translation_residual": float(np.sqrt(np.mean(res_t**2))),
        "covariance_residual": float(
            np.linalg.norm(Ad @ cov_a @ Ad.T - cov_b) / max(np.linalg.norm(cov_b), 1e-300)
        ),
        "eigengap_a": relative_eigengap(lam_a),
        "eigengap_b": relative_eigengap(lam_b),
        "spectrum_mismatch": spectrum_mismatch(lam_a, lam_b),
    }
    return Result(
        X=X,
        method="kronecker",
        n_a=n,
        n_b=n,
        mean_a=mean_a,
        mean_b=mean_b,
        cov_a=cov_a,
        cov_b=cov_b,
        metrics=metrics,
    )


SOLVERS: dict[str, SolverSpec] = {
    spec.name: spec
    for spec in (
        SolverSpec("batch", solve_batch, 3, False, "mean of Eq. (14a), converged"),
        SolverSpec("batch1", solve_batch1, 3, False, "first-order mean, Eqs. (31)-(34)"),
        SolverSpec("batch2", solve_batch2, 3, False, "second-order mean, Eqs. (39)-(43)"),
        SolverSpec("kronecker", solve_kronecker, 2, True, "Kronecker product, needs pairs"),
    )
}

DEFAULT_METHOD = "batch"


def solve(A: np.ndarray, B: np.ndarray, method: str = DEFAULT_METHOD, **options: Any) -> Result:
    """Solve AX = XB for X from motion sets A (n_a, 4, 4) and B (n_b, 4, 4).

    ``method`` is a key of :data:`SOLVERS`. The batch methods accept n_a != n_b and any
    order of the motions; kronecker needs A[i] and B[i] to correspond.
    Raises AxxbError for unknown methods and unusable input.
    """
    spec = SOLVERS.get(method)
    if spec is None:
        raise AxxbError(f"unknown method {method!r}; choose one of {', '.join(SOLVERS)}")
    A = validate_motions(A, "A")
    B = validate_motions(B, "B")
    _check_count(A, "A", spec)
    _check_count(B, "B", spec)
    return spec.function(A, B, **options)

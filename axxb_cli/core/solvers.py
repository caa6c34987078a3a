"""AX = XB solvers: the three batch methods, the Kronecker baseline and their registry.

The batch methods (Batch, Batch1, Batch2) need no correspondence between {A_i} and
{B_j}: each set is summarised by a mean M and covariance Sigma (Eq. 14b), and X solves
the key equations M_A X = X M_B (Eq. 17) and Ad(X^-1) Sigma_A Ad^T(X^-1) = Sigma_B (Eq. 18)
through the eigen-decompositions of Eqs. (19)-(21), and t_X from Eq. (18)'s Gaussian
likelihood (:mod:`axxb_cli.core.likelihood`; the paper's Eq. (20b) with ``fit="paper"``).
They differ only in the mean: Eq. (14a), M^1 (Eqs. 31-34) or M^2 (Eqs. 39-43).

Kronecker (Andreff et al., the paper's ref. [10]) uses the pairs (A_i, B_i) as given.

Every solver runs on *stacks* of problems, arrays (k, n, 4, 4), with no Python loop over
motions and, except for assembling the k Results, none over problems either: A and B
(and the k problems of :func:`solve_many`) share each numpy call. :func:`solve` is the
k = 1 case of :func:`solve_many`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.likelihood import (
    DEFAULT_FIT,
    FITS,
    FREE_ANGLE_MIN_ERROR,
    free_angle_error,
    likelihood_joint,
    refine_free_angle,
)
from axxb_cli.core.means import (
    MeanResult,
    StackMeans,
    batch_mean_stack,
    covariance_from_twists,
    first_order_mean,
    relative_twists,
    second_order_mean_stack,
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
#: Relative Eq. (18) covariance residual above which the key equations are reported
#: unsatisfied. Calibrated on the paper's generators with noise up to 0.3 and 30 %
#: scrambling: no X within 0.2 rad of the truth exceeded it, forgotten --invert-b streams
#: give 0.27-0.41 (their spectra still agree, since log R^-1 = -log R).
COVARIANCE_RESIDUAL_WARN = 0.25
#: RMS rotation residual (rad) of kronecker's pairs above which they do not correspond:
#: corresponding pairs with 0.1 rad noise stay below 0.26, scrambled ones give 1.1-2.0.
KRONECKER_RESIDUAL_WARN_RAD = 0.5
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
        fit: how X was fitted to Eq. (18) (batch methods, :mod:`axxb_cli.core.likelihood`):
            ``likelihood``, or ``paper`` when asked for or when the likelihood is undefined
            (a singular covariance); None for kronecker.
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
    fit: str | None = None


@dataclass(frozen=True)
class SolverSpec:
    """One entry of the solver registry.

    ``function(A, B, fit=...)`` solves one problem; ``many(A_sets, B_sets, fit)``, when
    given, solves a stack of k problems (arrays (k, n_a, 4, 4), (k, n_b, 4, 4)) and returns
    k Results equal to ``function``'s (see :func:`solve_many`). A new method needs only
    ``function``; ``fit`` (how the batch methods fit Eq. 18, :data:`FITS`) may be ignored
    by methods that do not use the covariances.
    """

    name: str
    function: Callable[..., Result]
    min_motions: int
    needs_correspondence: bool
    summary: str
    many: Callable[[np.ndarray, np.ndarray, str], list[Result]] | None = None


# --------------------------------------------------------------------------- validation


def _rigid_defects(
    arr: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """|R^T R - I|_F, det R, bottom-row deviation and the flag of each matrix (..., 4, 4)."""
    R = arr[..., :3, :3]
    gram = np.swapaxes(R, -1, -2) @ R - _EYE3
    ortho = np.sqrt(se3.einsum("...ij,...ij->...", gram, gram))
    det = se3.stack_det(R)
    bottom = np.abs(arr[..., 3, :] - _BOTTOM_ROW).max(axis=-1)
    bad = (ortho > RIGID_TOLERANCE) | (det <= 0) | (bottom > RIGID_TOLERANCE)
    return ortho, det, bottom, bad


_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)
_EYE4 = np.eye(4)
_EYE9 = np.eye(9)


#: Entries (row-major in a 4 x 4) R[1, c], R[2, c] for c = 1, 2, 0, 1: cyc[i] * cyc[5 + i] -
#: cyc[1 + i] * cyc[4 + i] (i < 3) is (r1 x r2)_i.
_DET_ROWS = np.array([5, 6, 4, 5, 9, 10, 8, 9])
#: Matrices per block when validating large inputs (bounds the temporaries).
_VALIDATE_BLOCK = 1 << 15


def _all_rigid(arr: np.ndarray) -> bool:
    """True when every matrix of ``arr`` (..., 4, 4) passes :func:`validate_motions`.

    One pass over blocks of the flattened matrices, each transposed so that every entry is
    a contiguous row: |R R^T - I|_F^2 (equal to |R^T R - I|_F^2) from the row dot
    products (one einsum), det R as the triple product r0 . (r1 x r2), the bottom row
    directly.
    """
    flat = arr.reshape(-1, 16)
    tol2 = RIGID_TOLERANCE**2
    for lo in range(0, flat.shape[0], _VALIDATE_BLOCK):
        e = np.ascontiguousarray(flat[lo : lo + _VALIDATE_BLOCK].T)
        if not math.isfinite(np.add.reduce(e, axis=None)):  # (an overflow only costs the
            return False  # slow path of _validate_stack, which then accepts)
        rows = e[:12].reshape(3, 4, -1)[:, :3]  # rows[r, c] = R[r, c] of every matrix
        gram = se3.einsum("rcm,scm->rsm", rows, rows)  # R R^T
        gram -= _EYE3[:, :, None]
        if se3.einsum("rsm,rsm->m", gram, gram).max() > tol2:
            return False
        cyc = e.take(_DET_ROWS, 0)  # rows 1 and 2 of R, components cycled (se3._cross)
        det = se3.einsum("cm,cm->m", e[0:3], cyc[0:3] * cyc[5:8] - cyc[1:4] * cyc[4:7])
        if det.min() <= 0:
            return False
        bottom = np.abs(e[12:16] - _BOTTOM_ROW[:, None]).max()
        if bottom > RIGID_TOLERANCE:
            return False
    return True


def validate_motions(motions: np.ndarray, label: str) -> np.ndarray:
    """Check a motion set (n, 4, 4): finite, rigid, bottom row (0, 0, 0, 1)."""
    arr = np.asarray(motions, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise AxxbError(f"{label}: expected an array of shape (n, 4, 4), got {arr.shape}")
    if not np.isfinite(arr).all():
        finite = np.isfinite(arr).all(axis=(1, 2))
        i = int(np.argmin(finite))
        raise AxxbError(f"{label}[{i}] contains NaN or infinite values")
    ortho, det, bottom, bad = _rigid_defects(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise AxxbError(
            f"{label}[{i}] is not a rigid transform: |R^T R - I| = {ortho[i]:.3g}, "
            f"det R = {det[i]:.6g}, bottom row deviates by {bottom[i]:.3g} "
            f"(tolerance {RIGID_TOLERANCE:g})"
        )
    return arr


def _validate_stack(arr: np.ndarray, labels: Sequence[str]) -> None:
    """Validate S motion sets at once, ``arr`` (S, n, 4, 4); errors name ``labels[s]``.

    One pass over all sets; only when something is wrong are the sets re-checked one by
    one (in order), so that the error is the one :func:`validate_motions` would raise.
    """
    if arr.size and _all_rigid(arr):
        return
    for s, label in enumerate(labels):
        validate_motions(arr[s], label)


def _check_count(motions: np.ndarray, label: str, spec: SolverSpec) -> None:
    if motions.shape[-3] < spec.min_motions:
        raise AxxbError(
            f"{label}: {motions.shape[-3]} motions, but {spec.name} needs at least "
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


def _relative_eigengaps(lam: np.ndarray) -> np.ndarray:
    """:func:`relative_eigengap` of each row of ascending eigenvalues (k, 3)."""
    top = lam[:, 2]
    steps = lam[:, 1:] - lam[:, :2]
    gaps = np.minimum(steps[:, 0], steps[:, 1])
    if top.min() > 0:
        return gaps / top
    positive = top > 0
    return np.where(positive, gaps / np.where(positive, top, 1.0), 0.0)


#: Up to this many rows, :func:`_relative_eigengap_list` works on Python floats (a few
#: numpy calls cost more than the arithmetic); the results are the same bit for bit.
_SCALAR_GAP_ROWS = 64


def _relative_eigengap_list(lam: np.ndarray) -> list[float]:
    """:func:`_relative_eigengaps` as a list, the same numbers.

    Few rows: the same IEEE operations on Python floats (min(l2 - l1, l3 - l2) / l3, or
    0 unless l3 > 0), with np.minimum's NaN propagation.
    """
    if lam.shape[0] > _SCALAR_GAP_ROWS:
        return _relative_eigengaps(lam).tolist()
    out = []
    for low, mid, top in lam.tolist():
        lower, upper = mid - low, top - mid
        gap = lower if lower <= upper or lower != lower else upper
        out.append(gap / top if top > 0 else 0.0)
    return out


def spectrum_mismatch(lambda_a: np.ndarray, lambda_b: np.ndarray) -> float:
    """||lambda_A - lambda_B|| / ||lambda_A||: zero under AX = XB (Eq. 18 is a conjugation)."""
    return float(np.linalg.norm(lambda_a - lambda_b) / max(np.linalg.norm(lambda_a), 1e-300))


def _spectrum_mismatches(lam_a: np.ndarray, lam_b: np.ndarray) -> np.ndarray:
    diff = lam_a - lam_b
    norm_a = np.sqrt(se3.einsum("ki,ki->k", lam_a, lam_a))
    return np.sqrt(se3.einsum("ki,ki->k", diff, diff)) / np.maximum(norm_a, 1e-300)


#: The sign choices D = diag(s) of Eq. (21), in the order of itertools.product, split by
#: det D: R = Q_A D Q_B^T has det R = det(Q_A) det(D) det(Q_B), so the four candidates
#: with det R = +1 are the rows of _SIGNS_POS (det Q_A det Q_B = +1) or _SIGNS_NEG.
_SIGNS = np.array(list(itertools.product((1.0, -1.0), repeat=3)))
_SIGNS_POS = _SIGNS[np.prod(_SIGNS, axis=1) > 0]
_SIGNS_NEG = _SIGNS[np.prod(_SIGNS, axis=1) < 0]
#: d_i d_j of each candidate (4, 3, 3).
_SIGN_OUTER_POS = _SIGNS_POS[:, :, None] * _SIGNS_POS[:, None, :]
_SIGN_OUTER_NEG = _SIGNS_NEG[:, :, None] * _SIGNS_NEG[:, None, :]
#: Component x of vee(Y - Y^T) is Y[2, 1] - Y[1, 2], and cyclically: (i, j) = (2, 1),
#: (0, 2), (1, 0), and the entries Y[i, j] / Y[j, i] of a row-major flattened 3 x 3.
_CYCLE_I = np.array([2, 0, 1])
_CYCLE_J = np.array([1, 2, 0])
_FLAT_IJ = 3 * _CYCLE_I + _CYCLE_J
_FLAT_JI = 3 * _CYCLE_J + _CYCLE_I
#: Both at once: [l_i, l_j] of an eigenvalue row, [Y_ij, Y_ji] of a flattened 3 x 3.
_CYCLE_UV = np.concatenate([_CYCLE_I, _CYCLE_J])
_FLAT_UV = np.concatenate([_FLAT_IJ, _FLAT_JI])
_SIGN_OUTER_UV_POS = _SIGN_OUTER_POS.reshape(4, 9)[:, _FLAT_UV]
_SIGN_OUTER_UV_NEG = _SIGN_OUTER_NEG.reshape(4, 9)[:, _FLAT_UV]


def _inverse_adjoints_rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Ad(X^-1) (k, 6, 6) of Eq. (16), [[R^T, 0], [hat(-R^T t) R^T, R^T]], for X = (R, t)
    given as R (k, 3, 3) and t (k, 3, 1)."""
    R_t = R.transpose(0, 2, 1)
    p = R_t @ t
    out = np.zeros((R.shape[0], 6, 6))
    out[:, :3, :3] = R_t
    out[:, 3:, 3:] = R_t
    # hat(-p) R^T, straight into its block
    np.matmul((p[..., 0] @ _MINUS_HAT_MAP).reshape(-1, 3, 3), R_t, out=out[:, 3:, :3])
    return out


_MINUS_HAT_MAP = -se3._HAT_MAP


@dataclass
class _KeySolution:
    """Stacked output of :func:`_solve_key_equations_stack` for k problems."""

    X: np.ndarray  # (k, 4, 4)
    fit: list[str]  # how each problem's X was fitted to Eq. (18)
    metrics: list[dict[str, float]]
    warnings: list[list[str]]
    errors: list[str | None]  # a refusal message per problem, or None


def _solve_key_equations_stack(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    fit: str = DEFAULT_FIT,
) -> _KeySolution:
    """:func:`solve_key_equations` for k problems at once (arrays with a leading k).

    Problems that must be refused get an error message instead of raising, so that one
    degenerate problem does not stop the others; their X is meaningless.
    """
    return _solve_key_equations_joint(
        np.concatenate([mean_a, mean_b]), np.concatenate([cov_a, cov_b]), fit
    )


def _candidate_translations(
    blocks: np.ndarray,
    lam_a: np.ndarray,
    sign_outer_uv: np.ndarray,
    signs: np.ndarray,
    det_b: np.ndarray,
) -> np.ndarray:
    """D u' (k, 4, 3) of every candidate: Eq. (20b) in B's eigenbasis (see
    :func:`_solve_key_equations_joint`), t = Q_A D u'.

    Only the entries C'_ij, C'_ji of the three cyclic pairs (i, j) enter u': those six of
    every Q^T Sigma^2 Q (``blocks[:, 1]``), and of Lambda_A as [l_i, l_j].
    """
    k = lam_a.shape[0]
    cross_uv = blocks[:, 1].reshape(-1, 9).take(_FLAT_UV, 1)  # (2k, 6)
    C_uv = cross_uv[k:, None] - sign_outer_uv * cross_uv[:k, None]  # (k, 4, 6)
    lam_uv = lam_a.take(_CYCLE_UV, 1)[:, None]  # (k, 1, 6)
    weighted = lam_uv * C_uv
    squares = lam_uv * lam_uv
    u = (weighted[..., :3] - weighted[..., 3:]) / np.maximum(
        squares[..., :3] + squares[..., 3:], 1e-300
    )  # (k, 4, 3); the floor only matters for refused (degenerate) problems
    # hat(Q^T u) = det(Q) Q^T hat(u) Q: eigh's Q_B may have det -1.
    return signs * (u * det_b[:, None, None])


def _translation_costs(
    du: np.ndarray, P: np.ndarray, rotated: np.ndarray, signs: np.ndarray
) -> list[list[float]]:
    """The Eq. (17) translation cost of every candidate, (k, 4) as lists:
    Q_A^T (R_MA t + t_MA - R t_MB - t) = P D u' + Q_A^T t_MA - D Q_B^T t_MB - D u'."""
    k = P.shape[0]
    trans_gap = du @ P.transpose(0, 2, 1) - du
    trans_gap += rotated[:k, None, :, 6]
    trans_gap -= signs * rotated[k:, None, :, 6]
    return np.sqrt(se3.einsum("kci,kci->kc", trans_gap, trans_gap)).tolist()


def _solve_key_equations_joint(
    means: np.ndarray, covs: np.ndarray, fit: str = DEFAULT_FIT
) -> _KeySolution:
    """:func:`_solve_key_equations_stack` with A and B in one stack each.

    ``means`` (2k, 4, 4) and ``covs`` (2k, 6, 6) hold the k A problems, then the k B
    problems, so that every step of Eqs. (17)-(21) treats both sides with one numpy call.
    """
    k = means.shape[0] // 2
    lam, Q = se3.stack_eigh(covs[:, :3, :3])
    lam_a, lam_b, Q_a = lam[:k], lam[k:], Q[:k]
    gaps = _relative_eigengap_list(lam)
    gaps_a, gaps_b = gaps[:k], gaps[k:]
    mismatches = _spectrum_mismatches(lam_a, lam_b).tolist()
    det_q = se3.stack_det(Q)
    det_b = det_q[k:]
    dets = det_q.tolist()
    same = [a * b > 0 for a, b in zip(dets[:k], dets[k:], strict=True)]
    uniform = all(same) or not any(same)
    if uniform:  # one sign table (4, 3) for every problem, broadcast over them
        positive = same[0]
        signs = _SIGNS_POS if positive else _SIGNS_NEG
        sign_outer = _SIGN_OUTER_POS if positive else _SIGN_OUTER_NEG
        sign_outer_uv = _SIGN_OUTER_UV_POS if positive else _SIGN_OUTER_UV_NEG
    else:
        signs = np.where(np.array(same)[:, None, None], _SIGNS_POS, _SIGNS_NEG)  # (k, 4, 3)
        sign_outer = signs[:, :, :, None] * signs[:, :, None, :]  # (k, 4, 3, 3): d_i d_j
        sign_outer_uv = sign_outer.reshape(k, 4, 9).take(_FLAT_UV, 2)

    # Everything below works in the eigenbases: with R = Q_A D Q_B^T (Eq. 21) and
    # Sigma_A^1 = Q_A Lambda_A Q_A^T, Eq. (20b) in B's eigenbasis (u' = Q_B^T R^T t) reads
    # Lambda_A hat(u') = C' with C' = Q_B^T Sigma_B^2 Q_B - D (Q_A^T Sigma_A^2 Q_A) D, whose
    # least-squares solution decouples per component (the normal matrix
    # tr(Lambda^2) I - Lambda^2 is diagonal):
    # u'_x = (l_z C'_zy - l_y C'_yz) / (l_y^2 + l_z^2) and cyclically (times det Q_B);
    # t = Q_A D u'.
    # The Eq. (17) costs are rotation invariant: |R_MA R - R R_MB| = |P D - D P'| with
    # P = Q_A^T R_MA Q_A, P' = Q_B^T R_MB Q_B, and likewise for the translation.
    # Q^T [R_M, Sigma^2, t_M] for both sides in one product, then the two 3 x 3 blocks
    # times Q in another: blocks[:, 0] = Q^T R_M Q (P, P'), blocks[:, 1] = Q^T Sigma^2 Q.
    Q_t = Q.transpose(0, 2, 1)
    rotated = Q_t @ np.concatenate([means[:, :3, :3], covs[:, :3, 3:], means[:, :3, 3:]], axis=2)
    blocks = rotated[:, :, :6].reshape(-1, 3, 2, 3).transpose(0, 2, 1, 3) @ Q[:, None]
    P, P_b = blocks[:k, 0], blocks[k:, 0]
    rot_gap = P[:, None] - sign_outer * P_b[:, None]  # (P D - D P')_ij = d_j (P - d_i d_j P')
    rot_costs = np.sqrt(se3.einsum("kcij,kcij->kc", rot_gap, rot_gap)).tolist()
    # Eq. (20b)'s translations and the Eq. (17) translation costs only where needed: the
    # likelihood replaces the former, and only tied candidates need the latter.
    cache: dict[str, Any] = {}

    def candidate_du() -> np.ndarray:
        if "du" not in cache:
            cache["du"] = _candidate_translations(blocks, lam_a, sign_outer_uv, signs, det_b)
        return cache["du"]

    def translation_costs(p: int) -> list[float]:
        if "trans" not in cache:
            cache["trans"] = _translation_costs(candidate_du(), P, rotated, signs)
        return cache["trans"][p]

    chosen: list[int] = []
    ratios: list[float] = []
    warnings: list[list[str]] = []
    errors: list[str | None] = []
    for p, (gap_a, gap_b, mismatch, rots) in enumerate(
        zip(gaps_a, gaps_b, mismatches, rot_costs, strict=True)
    ):
        problem_warnings: list[str] = []
        warnings.append(problem_warnings)
        error = None
        for label, gap in (("A", gap_a), ("B", gap_b)):
            if gap < EIGENGAP_REFUSE:
                error = (
                    f"the rotations of the {label} motions span too few axes: the relative "
                    f"eigen-gap of their rotation covariance is {gap:.2e} "
                    f"(< {EIGENGAP_REFUSE:g}), so R_X is undefined (Eqs. 19-21); record "
                    "motions that rotate about at least two different axes by different "
                    "amounts"
                )
                break
            if gap < EIGENGAP_WARN:
                problem_warnings.append(
                    f"X is poorly determined: two eigenvalues of the {label} rotation "
                    f"covariance nearly coincide (relative eigen-gap {gap:.2e} < "
                    f"{EIGENGAP_WARN:g}); rotate about the axes unequally"
                )
        errors.append(error)
        if error is not None:
            chosen.append(0)
            ratios.append(0.0)
            continue
        if mismatch > SPECTRUM_MISMATCH_WARN:
            problem_warnings.append(
                f"the streams do not fit AX = XB well: the rotation covariance spectra of A "
                f"and B differ by {mismatch:.0%} (Eq. 18 makes them equal; threshold "
                f"{SPECTRUM_MISMATCH_WARN:.0%}); check the stream choice, "
                "--invert-a/--invert-b, noise and outliers"
            )
        # Stable sort by the Eq. (17) rotation cost, ties broken by translation cost.
        order = sorted(range(len(rots)), key=rots.__getitem__)
        best_rot, second_rot = rots[order[0]], rots[order[1]]
        candidate_ratio = best_rot / second_rot if second_rot > 0 else 1.0
        pick = order[0]
        if candidate_ratio > CANDIDATE_TIE_RATIO:
            tied = [c for c in order if rots[c] <= best_rot / CANDIDATE_TIE_RATIO]
            transs = translation_costs(p)
            tied.sort(key=transs.__getitem__)
            pick = tied[0]
            first_t, second_t = transs[tied[0]], transs[tied[1]]
            trans_ratio = first_t / second_t if second_t > 0 else 1.0
            candidate_ratio = min(candidate_ratio, trans_ratio)
            if trans_ratio > CANDIDATE_TIE_RATIO:
                R_tied = [
                    Q_a[p] * (signs[c] if uniform else signs[p, c]) @ Q_t[k + p] for c in tied[:2]
                ]
                angle = float(np.degrees(se3.rotation_angle(R_tied[0].T @ R_tied[1])))
                problem_warnings.append(
                    "X is ambiguous: two sign choices in Eq. (21) satisfy Eq. (17) about "
                    f"equally well (cost ratio {trans_ratio:.2f}) and differ by {angle:.0f} "
                    "deg; the mean motions are too close to the identity or the data too "
                    "noisy"
                )
        chosen.append(pick)
        ratios.append(candidate_ratio)

    picks = np.array(chosen)
    X = np.zeros((k, 4, 4))
    R = X[:, :3, :3]
    np.matmul(
        Q_a * (signs[picks] if uniform else signs[np.arange(k), picks])[:, None, :], Q_t[k:], out=R
    )
    t = None  # Eq. (20b), t = Q_A D u': only where the likelihood does not replace it
    estimators = [fit] * k
    free_angle = [0.0] * k
    if fit == "likelihood":  # the candidate stays the one Eq. (17) chose
        t, used_list = likelihood_joint(R, covs)
        if t is None or False in used_list:
            t_paper = (Q_a @ candidate_du()[np.arange(k), picks][:, :, None])[:, :, 0]
            t = t_paper if t is None else np.where(np.array(used_list)[:, None], t, t_paper)
            estimators = ["likelihood" if u else "paper" for u in used_list]
            for p in range(k):
                if not used_list[p] and errors[p] is None:
                    warnings[p].append(
                        "the likelihood fit of Eq. (18) is undefined: a motion covariance "
                        "is (nearly) singular (motions without spread in some direction), "
                        "so X comes from the paper's Eqs. (20b)-(21) as with --fit paper"
                    )
        # gaps below EIGENGAP_WARN (and so its warning) with Eq. (21) noisy in the pair
        candidates = [
            p
            for p in range(k)
            if min(gaps_a[p], gaps_b[p]) < EIGENGAP_WARN and errors[p] is None and used_list[p]
        ]
        if candidates:
            noisy = free_angle_error(lam_a[candidates], lam_b[candidates]) > FREE_ANGLE_MIN_ERROR
            candidates = [p for p, keep in zip(candidates, noisy.tolist(), strict=True) if keep]
        for p in candidates:
            refined = refine_free_angle(
                R[p], means[p], covs[p], means[k + p], covs[k + p], CANDIDATE_TIE_RATIO
            )
            if refined is None:
                continue
            R[p], t[p], free_angle[p] = refined.R, refined.t, refined.moved_rad
            warnings[p].append(
                "the angle about the distinct eigenvector, which Eqs. (19)-(21) leave "
                "(nearly) free, was fitted by the likelihood of Eq. (18): R_X turned by "
                f"{np.degrees(refined.moved_rad):.2f} deg from the Eq. (21) choice "
                "(--fit paper keeps it)"
            )
    else:
        t = (Q_a @ candidate_du()[np.arange(k), picks][:, :, None])[:, :, 0]
    X[:, :3, 3] = t
    X[:, 3, 3] = 1.0
    # Eq. (17) residuals: M_A X - X M_B; the rotation one as in se3.rotation_angle.
    lhs = means[:k] @ X
    rhs = X @ means[k:]
    angle_parts = (lhs[:, :3, :3] @ rhs[:, :3, :3].transpose(0, 2, 1)).reshape(k, 9) @ (
        se3._ANGLE_PARTS
    )
    s = angle_parts[:, :3]
    rot_res = np.arctan2(np.sqrt(se3.einsum("ki,ki->k", s, s)), angle_parts[:, 3] - 0.5)
    trans_diff = lhs[:, :3, 3] - rhs[:, :3, 3]
    trans_res = np.sqrt(se3.einsum("ki,ki->k", trans_diff, trans_diff))
    # Eq. (18) residual: Ad(X^-1) Sigma_A Ad^T(X^-1) - Sigma_B, relative to |Sigma_B|.
    Ad = _inverse_adjoints_rt(R, X[:, :3, 3:])
    cov_a, cov_b = covs[:k], covs[k:]
    cov_gap = Ad @ cov_a @ Ad.transpose(0, 2, 1)
    cov_gap -= cov_b
    cov_res = np.sqrt(
        se3.einsum("kij,kij->k", cov_gap, cov_gap)
        / np.maximum(se3.einsum("kij,kij->k", cov_b, cov_b), 1e-300)
    )
    metrics = []
    for p, values in enumerate(
        zip(
            rot_res.tolist(),
            trans_res.tolist(),
            cov_res.tolist(),
            gaps_a,
            gaps_b,
            mismatches,
            ratios,
            strict=True,
        )
    ):
        metric = dict(zip(_KEY_METRICS, values, strict=True))
        metric["free_angle_rad"] = float(free_angle[p])
        metrics.append(metric)
        if errors[p] is None and values[0] > RESIDUAL_WARN_RAD:
            warnings[p].append(
                "the key equation M_A X = X M_B (Eq. 17) is not satisfied: its rotation "
                f"residual is {np.degrees(values[0]):.1f} deg (threshold "
                f"{np.degrees(RESIDUAL_WARN_RAD):.1f} deg); the two sets do not sample "
                "conjugate distributions (too few or too different motions, wrong stream, "
                "noise)"
            )
        if errors[p] is None and values[2] > COVARIANCE_RESIDUAL_WARN:
            warnings[p].append(_covariance_warning(values[2]))
    return _KeySolution(X, estimators, metrics, warnings, errors)


def _covariance_warning(residual: float) -> str:
    return (
        "the key equation Ad(X^-1) Sigma_A Ad^T(X^-1) = Sigma_B (Eq. 18) is not satisfied: "
        f"its relative covariance residual is {residual:.2f} (threshold "
        f"{COVARIANCE_RESIDUAL_WARN:g}); check --invert-a/--invert-b, the stream choice "
        "and the noise"
    )


def _kronecker_warnings(metrics: dict[str, float]) -> list[str]:
    """Why kronecker's X should not be trusted: pairs that do not correspond, or streams
    whose spectra or covariances do not fit AX = XB (the same tests as the batch methods)."""
    out = []
    rms = metrics["rotation_residual_rad"]
    if rms > KRONECKER_RESIDUAL_WARN_RAD:
        out.append(
            f"kronecker: the pairs do not fit A_i X = X B_i: RMS rotation residual "
            f"{np.degrees(rms):.1f} deg (threshold {np.degrees(KRONECKER_RESIDUAL_WARN_RAD):.1f}"
            " deg); the pairs do not correspond: check --max-dt and the clock offset, or "
            "use a batch method"
        )
    if metrics["spectrum_mismatch"] > SPECTRUM_MISMATCH_WARN:
        out.append(
            f"the streams do not fit AX = XB well: the rotation covariance spectra of A "
            f"and B differ by {metrics['spectrum_mismatch']:.0%} (Eq. 18 makes them equal; "
            f"threshold {SPECTRUM_MISMATCH_WARN:.0%}); check the stream choice, "
            "--invert-a/--invert-b, noise and outliers"
        )
    return out


_KEY_METRICS = (
    "rotation_residual_rad",
    "translation_residual",
    "covariance_residual",
    "eigengap_a",
    "eigengap_b",
    "spectrum_mismatch",
    "candidate_ratio",
)


def solve_key_equations(
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    fit: str = DEFAULT_FIT,
) -> tuple[np.ndarray, dict[str, float], list[str]]:
    """X from the key equations (17)-(18): R_X by Eqs. (19)-(21), t_X by ``fit``.

    ``fit``: ``likelihood`` (default; t_X, and R_X's free angle where Eq. (21) leaves
    one, from the Gaussian likelihood of all of Eq. (18): :mod:`axxb_cli.core.likelihood`)
    or ``paper`` (Eqs. 19-21 and 20b as printed).
    Candidate choice: each of the four rotations of Eq. (21) gets its translation from
    Eq. (20b) and is scored by the Eq. (17) rotation residual ||R_MA R - R R_MB||_F. The
    lowest wins unless the runner-up's score is within a factor CANDIDATE_TIE_RATIO
    (this happens when the mean rotations are near the identity, where Eq. (17)'s rotation
    part cannot tell the candidates apart); then the tied candidates are ranked by the
    Eq. (17) translation residual, and if that ties as well a warning says X is ambiguous.

    Raises AxxbError when a rotation covariance block has (nearly) coinciding eigenvalues,
    so that its eigenvectors, and hence R_X, are undefined.
    """
    solution = _solve_key_equations_stack(
        np.asarray(mean_a, dtype=np.float64)[None],
        np.asarray(cov_a, dtype=np.float64)[None],
        np.asarray(mean_b, dtype=np.float64)[None],
        np.asarray(cov_b, dtype=np.float64)[None],
        _checked_fit(fit),
    )
    if solution.errors[0] is not None:
        raise AxxbError(solution.errors[0])
    return solution.X[0], solution.metrics[0], solution.warnings[0]


# --------------------------------------------------------------------------- solvers


def _convergence_entry(result: MeanResult) -> dict[str, Any]:
    return {
        "iterations": result.iterations,
        "converged": result.converged,
        "residual": result.residual,
    }


def _stack_entry(means: StackMeans, index: int) -> dict[str, Any]:
    return {
        "iterations": int(means.iterations[index]),
        "converged": bool(means.converged[index]),
        "residual": float(means.residual[index]),
    }


def _raise_first(errors: Sequence[str | None], k: int) -> None:
    for p, error in enumerate(errors):
        if error is not None:
            raise AxxbError(error if k == 1 else f"problem {p}: {error}")


#: Largest set size for which A and B are processed as one stack.
_JOINT_MAX = 1 << 14


def _adjacent(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """The (2k, n, 4, 4) array of which A and B are the two halves, if they are (no copy)."""
    base = A.base
    if base is None or base is not B.base or not isinstance(base, np.ndarray):
        return None
    if base.shape != (2 * A.shape[0], *A.shape[1:]) or not base.flags.c_contiguous:
        return None
    if not (A.flags.c_contiguous and B.flags.c_contiguous):
        return None
    # Both lie inside base, which is exactly their size: B right after A means A starts
    # where base does.
    if B.__array_interface__["data"][0] != A.__array_interface__["data"][0] + A.nbytes:
        return None
    return base


class _Sets:
    """The A and B stacks of k problems, and (when n_a == n_b) both as one (2k, n) stack."""

    def __init__(self, A: np.ndarray, B: np.ndarray) -> None:
        self.A, self.B = A, B
        self.k = A.shape[0]
        # One joint stack for A and B halves the number of array operations; for large
        # sets the operations are long anyway and the copy is not worth it.
        self.joint = None
        if A.shape == B.shape and A.shape[1] <= _JOINT_MAX:
            self.joint = _adjacent(A, B)
            if self.joint is None:
                self.joint = np.concatenate([A, B])

    def first_order_means(self) -> np.ndarray:
        """M^1 (Eqs. 31-34) of every A set, then every B set: (2k, 4, 4)."""
        if self.joint is not None:
            return first_order_mean(self.joint)
        return np.concatenate([first_order_mean(self.A), first_order_mean(self.B)])

    def iterate(self, engine: Callable[[np.ndarray], StackMeans]) -> tuple[StackMeans, ...]:
        """Run a stacked mean ``engine`` on A and B; returns (means_a, means_b)."""
        if self.joint is not None:
            both = engine(self.joint)
            return _split(both, self.k)
        return engine(self.A), engine(self.B)

    def covariances(self, means: np.ndarray) -> np.ndarray:
        """Eq. (14b) of every A set, then every B set, about ``means`` (2k, 4, 4) in that
        order: log^v(M^-1 A_i) and their second moments, (2k, 6, 6)."""
        if self.joint is not None:
            return covariance_from_twists(relative_twists(self.joint, means)[0])
        k = self.k
        return np.concatenate(
            [
                covariance_from_twists(relative_twists(self.A, means[:k])[0]),
                covariance_from_twists(relative_twists(self.B, means[k:])[0]),
            ]
        )


def _split(means: StackMeans, k: int) -> tuple[StackMeans, StackMeans]:
    def part(sl: slice) -> StackMeans:
        twists = None if means.twists is None else means.twists[sl]
        return StackMeans(
            means.mean[sl], means.iterations[sl], means.converged[sl], means.residual[sl], twists
        )

    return part(slice(0, k)), part(slice(k, 2 * k))


def _results(
    method: str,
    sets: _Sets,
    means: np.ndarray,
    covs: np.ndarray,
    convergence: Callable[[int], dict[str, Any]],
    fit: str,
) -> list[Result]:
    """Solve the key equations for the means (2k, 4, 4) and covariances (2k, 6, 6) of the
    k A sets then the k B sets, and assemble the k Results."""
    key = _solve_key_equations_joint(means, covs, fit)
    k = sets.k
    _raise_first(key.errors, k)
    n_a, n_b = sets.A.shape[1], sets.B.shape[1]
    return [
        Result(
            X=key.X[p],
            method=method,
            n_a=n_a,
            n_b=n_b,
            mean_a=means[p],
            mean_b=means[k + p],
            cov_a=covs[p],
            cov_b=covs[k + p],
            metrics=key.metrics[p],
            convergence=convergence(p),
            warnings=key.warnings[p],
            fit=key.fit[p],
        )
        for p in range(k)
    ]


def _stack_covariances(means_a: StackMeans, means_b: StackMeans) -> np.ndarray:
    """Eq. (14b) of the A sets then the B sets (2k, 6, 6) from the twists at their means."""
    return np.concatenate(
        [covariance_from_twists(means_a.twists), covariance_from_twists(means_b.twists)]
    )


def _many_batch(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = _Sets(A, B)
    means_a, means_b = sets.iterate(batch_mean_stack)
    results = _results(
        "batch",
        sets,
        np.concatenate([means_a.mean, means_b.mean]),
        _stack_covariances(means_a, means_b),
        lambda p: {"a": _stack_entry(means_a, p), "b": _stack_entry(means_b, p)},
        fit,
    )
    converged = (means_a.converged.tolist(), means_b.converged.tolist())
    if False in converged[0] or False in converged[1]:
        for p, result in enumerate(results):
            for label, means, flags in zip("AB", (means_a, means_b), converged, strict=True):
                if not flags[p]:
                    result.warnings.append(
                        f"batch: the Eq. (14a) mean of the {label} motions did not converge "
                        f"(residual {means.residual[p]:.2e} after {means.iterations[p]} "
                        "iterations); the motions may be too spread (rotations near 180 deg)"
                    )
    return results


def _many_batch1(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = _Sets(A, B)
    means = sets.first_order_means()
    done = _convergence_entry(MeanResult(_EYE4))
    return _results(
        "batch1",
        sets,
        means,
        sets.covariances(means),
        lambda p: {"a": dict(done), "b": dict(done)},
        fit,
    )


def _many_batch2(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = _Sets(A, B)
    means_a, means_b = sets.iterate(second_order_mean_stack)
    both = means_a.converged & means_b.converged
    means = np.concatenate([means_a.mean, means_b.mean])
    # Where either set's Eq. (39) iteration failed, both sets use M^1 (the batch1 result).
    if False in both.tolist():
        fallback = np.concatenate([~both, ~both])
        means[fallback] = sets.first_order_means()[fallback]

    def convergence(p: int) -> dict[str, Any]:
        entry = {"a": _stack_entry(means_a, p), "b": _stack_entry(means_b, p)}
        if not both[p]:
            entry["fallback"] = "first_order_mean"
        return entry

    results = _results("batch2", sets, means, sets.covariances(means), convergence, fit)
    for p in np.flatnonzero(~both).tolist():
        failed = [
            f"{label} (relative residual {m.residual[p]:.1e} after {m.iterations[p]} iterations)"
            for label, m in (("A", means_a), ("B", means_b))
            if not m.converged[p]
        ]
        results[p].warnings.append(
            "batch2: Eq. (39) has no root near the first-order mean for "
            + " and ".join(failed)
            + "; both sets fell back to the first-order mean M^1 (the batch1 result)"
        )
    return results


def _many_kronecker(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    """Kronecker on k stacked problems; ``fit`` does not apply (it uses no covariance)."""
    k, n = A.shape[:2]
    if B.shape[1] != n:
        raise AxxbError(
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
    _raise_first(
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
    _raise_first(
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
    sets = _Sets(A, B)
    means = sets.first_order_means()
    covs = sets.covariances(means)
    mean_a, mean_b, cov_a, cov_b = means[:k], means[k:], covs[:k], covs[k:]
    lam = se3.stack_eigvalsh(covs[:, :3, :3])
    lam_a, lam_b = lam[:k], lam[k:]
    gaps = _relative_eigengaps(lam)
    Ad = _inverse_adjoints_rt(R_x, t_x[:, :, None])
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
        _spectrum_mismatches(lam_a, lam_b),
    )
    names = _KEY_METRICS[:6]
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


def solve_batch(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch: the mean of Eq. (14a), iterated to convergence from M^1, and Eqs. (17)-(21)."""
    return _many_batch(A[None], B[None], fit)[0]


def solve_batch1(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch1: the first-order mean M^1 of Eqs. (31)-(34) and Eqs. (17)-(21)."""
    return _many_batch1(A[None], B[None], fit)[0]


def solve_batch2(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch2: the second-order mean M^2 of Eqs. (39)-(43) and Eqs. (17)-(21).

    Eq. (39) has no real root near M^1 for some data sets. When either set's iteration
    fails to converge, both sets fall back to M^1 (so A and B keep the same mean
    definition, as Eq. (17) requires) and a warning says so.
    """
    return _many_batch2(A[None], B[None], fit)[0]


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
        raise AxxbError(
            f"kronecker needs corresponding pairs, but there are {A.shape[0]} A and "
            f"{B.shape[0]} B motions; pair the streams by time or use a batch method"
        )
    return _many_kronecker(A[None], B[None], fit)[0]


SOLVERS: dict[str, SolverSpec] = {
    spec.name: spec
    for spec in (
        SolverSpec("batch", solve_batch, 3, False, "mean of Eq. (14a), converged", _many_batch),
        SolverSpec(
            "batch1", solve_batch1, 3, False, "first-order mean, Eqs. (31)-(34)", _many_batch1
        ),
        SolverSpec(
            "batch2", solve_batch2, 3, False, "second-order mean, Eqs. (39)-(43)", _many_batch2
        ),
        SolverSpec(
            "kronecker", solve_kronecker, 2, True, "Kronecker product, needs pairs", _many_kronecker
        ),
    )
}

DEFAULT_METHOD = "batch"


def _spec(method: str) -> SolverSpec:
    spec = SOLVERS.get(method)
    if spec is None:
        raise AxxbError(f"unknown method {method!r}; choose one of {', '.join(SOLVERS)}")
    return spec


def _checked_fit(fit: str) -> str:
    if fit not in FITS:
        raise AxxbError(f"unknown fit {fit!r}; choose one of " + ", ".join(FITS))
    return fit


def solve(
    A: np.ndarray,
    B: np.ndarray,
    method: str = DEFAULT_METHOD,
    fit: str = DEFAULT_FIT,
) -> Result:
    """Solve AX = XB for X from motion sets A (n_a, 4, 4) and B (n_b, 4, 4).

    ``method`` is a key of :data:`SOLVERS`. The batch methods accept n_a != n_b and any
    order of the motions; kronecker needs A[i] and B[i] to correspond. ``fit`` is how the
    batch methods fit Eq. (18) (:data:`FITS`).
    Raises AxxbError for unknown methods and unusable input.
    """
    spec = _spec(method)
    _checked_fit(fit)
    A_arr = np.asarray(A, dtype=np.float64)
    B_arr = np.asarray(B, dtype=np.float64)
    if (
        A_arr.shape == B_arr.shape
        and A_arr.ndim == 3
        and A_arr.shape[1:] == (4, 4)
        and A_arr.shape[0] <= _JOINT_MAX
    ):
        joint = np.empty((2, *A_arr.shape))
        joint[0] = A_arr
        joint[1] = B_arr
        _validate_stack(joint, ("A", "B"))
        A_arr, B_arr = joint[0], joint[1]  # halves of one array: the solvers reuse it
    else:
        validate_motions(A_arr, "A")
        validate_motions(B_arr, "B")
    _check_count(A_arr, "A", spec)
    _check_count(B_arr, "B", spec)
    return spec.function(A_arr, B_arr, fit=fit)


def solve_many(
    A_sets: np.ndarray | Sequence[np.ndarray],
    B_sets: np.ndarray | Sequence[np.ndarray],
    method: str = DEFAULT_METHOD,
    fit: str = DEFAULT_FIT,
) -> list[Result]:
    """Solve k problems AX = XB at once: ``A_sets`` (k, n_a, 4, 4), ``B_sets`` (k, n_b, 4, 4).

    Contract:

    * Returns a list of k :class:`Result`, the p-th equal to ``solve(A_sets[p],
      B_sets[p], method)`` bit for bit: every problem is computed independently of the
      others stacked with it, by the same code, with matrix products blocked the same way
      whatever the stack (``se3.PRODUCT_BLOCK``) and sums over the samples that do not
      depend on it either (tests up to n = 9000 and n_a != n_b).
    * Inputs are validated like :func:`solve`; problem sizes must be equal within each
      side (n_a for every A set, n_b for every B set; the two may differ). Sequences of
      arrays with differing sizes are accepted and solved one by one with :func:`solve`.
    * If any problem is invalid or must be refused (e.g. a degenerate rotation spectrum),
      AxxbError is raised for the first such problem, its message prefixed with
      ``problem p:`` when k > 1; no partial results are returned. Callers that want to
      skip bad problems can catch it and fall back to :func:`solve` per problem.
    * Cost: one vectorised pass per side for all k problems (A and B share it when
      n_a == n_b); use it for bootstrap replicates and parameter sweeps.
    """
    spec = _spec(method)
    _checked_fit(fit)
    try:
        A_arr = np.asarray(A_sets, dtype=np.float64)
        B_arr = np.asarray(B_sets, dtype=np.float64)
    except ValueError:  # ragged sequences
        return [solve(a, b, method, fit) for a, b in zip(A_sets, B_sets, strict=True)]
    for label, arr in (("A_sets", A_arr), ("B_sets", B_arr)):
        if arr.ndim != 4 or arr.shape[2:] != (4, 4):
            raise AxxbError(f"{label}: expected an array of shape (k, n, 4, 4), got {arr.shape}")
    k = A_arr.shape[0]
    if B_arr.shape[0] != k:
        raise AxxbError(f"solve_many: {k} A sets but {B_arr.shape[0]} B sets; pass one B per A")
    if k == 0:
        return []
    labels_a = ["A" if k == 1 else f"problem {p}: A" for p in range(k)]
    labels_b = ["B" if k == 1 else f"problem {p}: B" for p in range(k)]
    if A_arr.shape == B_arr.shape:
        _validate_stack(np.concatenate([A_arr, B_arr]), labels_a + labels_b)
    else:
        _validate_stack(A_arr, labels_a)
        _validate_stack(B_arr, labels_b)
    _check_count(A_arr, labels_a[0] if k == 1 else "A_sets", spec)
    _check_count(B_arr, labels_b[0] if k == 1 else "B_sets", spec)
    if spec.many is None:
        return [spec.function(A_arr[p], B_arr[p], fit=fit) for p in range(k)]
    return spec.many(A_arr, B_arr, fit)

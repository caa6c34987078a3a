"""The key equations (17)-(18) solved for X from two means and covariances (Eqs. 19-21).

R_X by the eigen-decompositions of Eqs. (19)-(21) (four sign candidates, chosen by the
Eq. (17) residual), t_X by the Gaussian likelihood of Eq. (18)
(:mod:`axxb_cli.core.likelihood`) or the paper's Eq. (20b) (``fit="paper"``). R_X's
angle about the distinct eigenvector is refitted by the likelihood (phi*) where the
eigen-gap is below 1e-2 (``likelihood`` and the gated fits) or, for ``gated`` (and
``windows`` / ``halves``, which are ``gated`` here: their time windows are applied by
:mod:`axxb_cli.core.windows`), where J at Eq. (21)'s R_X exceeds FREE_ANGLE_GATE_RATIO
times J at phi*. Stacked over k problems, A and B in one array each, so that every step
is one numpy call.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.likelihood import (
    DEFAULT_FIT,
    FITS,
    FREE_ANGLE_MIN_ERROR,
    GATE_MAX_TURN_RAD,
    GATED_FITS,
    WINDOW_FITS,
    free_angle_error,
    gate_fires,
    likelihood_joint,
    refine_free_angle,
)
from axxb_cli.errors import INVERSIONS, DegenerateMotionError, UsageError, both_spellings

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
#: Two Eq. (21) candidates whose Eq. (17) costs are within this ratio are "tied".
CANDIDATE_TIE_RATIO = 0.5


def relative_eigengap(eigenvalues: np.ndarray) -> float:
    """Smallest gap between sorted eigenvalues, relative to the largest (0 if all vanish)."""
    lam = np.sort(eigenvalues)
    top = lam[-1]
    if top <= 0:
        return 0.0
    return float(np.min(np.diff(lam)) / top)


def relative_eigengaps(lam: np.ndarray) -> np.ndarray:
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
    """:func:`relative_eigengaps` as a list, the same numbers.

    Few rows: the same IEEE operations on Python floats (min(l2 - l1, l3 - l2) / l3, or
    0 unless l3 > 0), with np.minimum's NaN propagation.
    """
    if lam.shape[0] > _SCALAR_GAP_ROWS:
        return relative_eigengaps(lam).tolist()
    out = []
    for low, mid, top in lam.tolist():
        lower, upper = mid - low, top - mid
        gap = lower if lower <= upper or lower != lower else upper
        out.append(gap / top if top > 0 else 0.0)
    return out


def spectrum_mismatch(lambda_a: np.ndarray, lambda_b: np.ndarray) -> float:
    """||lambda_A - lambda_B|| / ||lambda_A||: zero under AX = XB (Eq. 18 is a conjugation)."""
    norm_a = float(np.linalg.norm(lambda_a))
    return float(np.linalg.norm(lambda_a - lambda_b)) / max(norm_a, 1e-300)


def spectrum_mismatches(lam_a: np.ndarray, lam_b: np.ndarray) -> np.ndarray:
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


def inverse_adjoints_rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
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
    return solve_key_equations_joint(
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
    :func:`solve_key_equations_joint`), t = Q_A D u'.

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


def solve_key_equations_joint(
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
    mismatches = spectrum_mismatches(lam_a, lam_b).tolist()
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
                f"{INVERSIONS}, noise and outliers"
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
    # the window fits need the motions' times (core.windows); here they are "gated"
    estimators = ["gated" if fit in WINDOW_FITS else fit] * k
    free_angle = [0.0] * k
    if fit != "paper":  # likelihood, gated, halves: the candidate Eq. (17) chose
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
                        "so X comes from the paper's Eqs. (20b)-(21) as with "
                        f"{both_spellings('fit', 'paper')}"
                    )
        # gaps below EIGENGAP_WARN (and so its warning) with Eq. (21) noisy in the pair
        # (the rotation spectra's mismatch is zero on exact data, for every mean, while J
        # is not for batch1 / batch2, whose translations are not equivariant)
        usable = [p for p in range(k) if errors[p] is None and used_list[p]]
        if usable:
            noisy = free_angle_error(lam_a[usable], lam_b[usable]) > FREE_ANGLE_MIN_ERROR
            usable = [p for p, keep in zip(usable, noisy.tolist(), strict=True) if keep]
        near = [p for p in usable if min(gaps_a[p], gaps_b[p]) < EIGENGAP_WARN]
        # fit="gated" (and the window fits, whose start it is): phi* about the distinct
        # eigenvector for every noisy problem, adopted by the gap rule above or where
        # Eq. (21)'s R_X fits Eq. (18) more than FREE_ANGLE_GATE_RATIO times worse than phi*
        candidates = usable if fit in GATED_FITS else near
        for p in candidates:
            by_gap = p in near
            # by the gate alone (a clear eigen-gap): only the turn nearest Eq. (21)'s R_X,
            # whose sign choice Eqs. (21) and (17) fix there
            refined = refine_free_angle(
                R[p],
                means[p],
                covs[p],
                means[k + p],
                covs[k + p],
                CANDIDATE_TIE_RATIO,
                None if by_gap else GATE_MAX_TURN_RAD,
            )
            if refined is None:
                continue
            if not by_gap:
                if gate_fires(refined.divergence_before, refined.divergence):
                    # not a reason to distrust X: metrics.free_angle_rad says it turned
                    R[p], t[p], free_angle[p] = refined.R, refined.t, refined.moved_rad
                continue
            R[p], t[p], free_angle[p] = refined.R, refined.t, refined.moved_rad
            warnings[p].append(
                "the angle about the distinct eigenvector, which Eqs. (19)-(21) leave "
                "(nearly) free, was fitted by the likelihood of Eq. (18): R_X turned by "
                f"{np.degrees(refined.moved_rad):.2f} deg from the Eq. (21) choice "
                f"({both_spellings('fit', 'paper')} keeps it)"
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
    Ad = inverse_adjoints_rt(R, X[:, :3, 3:])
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
        metric = dict(zip(KEY_METRICS, values, strict=True))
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
        f"{COVARIANCE_RESIDUAL_WARN:g}); check {INVERSIONS}, the stream choice "
        "and the noise"
    )


KEY_METRICS = (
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

    ``fit``: ``likelihood`` (t_X, and R_X's free angle where Eq. (21) leaves one, from the
    Gaussian likelihood of all of Eq. (18): :mod:`axxb_cli.core.likelihood`), ``gated``
    (also the angle that the likelihood gate rejects; ``windows``, the default, and
    ``halves`` are ``gated`` here, as they need the motions' times:
    :mod:`axxb_cli.core.windows`) or ``paper`` (Eqs. 19-21 and 20b as printed).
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
        check_fit(fit),
    )
    if solution.errors[0] is not None:
        raise DegenerateMotionError(solution.errors[0])
    return solution.X[0], solution.metrics[0], solution.warnings[0]


def check_fit(fit: str) -> str:
    """``fit`` if it is one of :data:`~axxb_cli.core.likelihood.FITS`, else UsageError."""
    if fit not in FITS:
        raise UsageError(f"unknown fit {fit!r}; choose one of " + ", ".join(FITS))
    return fit

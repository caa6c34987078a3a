"""Fitting X to the covariances of Eq. (18) by their Gaussian likelihood.

With the B covariance rotated into A's frame, Sigma'_B = Ad(R) Sigma_B Ad(R)^T, Eq. (18)
reads Sigma'_B = T Sigma_A T^T with T = Ad(trans(-t)) = [[I, 0], [-hat(t), I]]
((omega, v) order, Eq. 16). Its three blocks give

* the rotation block Sigma'^1_B = Sigma^1_A: Eqs. (19)-(21), which fix R_X up to the
  four sign candidates (chosen by Eq. 17);
* the cross block Sigma'^2_B = Sigma^1_A hat(t) + Sigma^2_A: Eq. (20b), nine linear
  equations in t (:func:`translation_eq20b`);
* the translation block Sigma'^3_B, quadratic in t, which the paper does not use.

The likelihood uses all of Eq. (18). It is the symmetrised Kullback-Leibler (Jeffreys)
divergence between N(0, T Sigma_A T^T) and N(0, Sigma'_B),

    J(R, t) = tr(Sigma'_B^-1 T Sigma_A T^T) + tr(Sigma_A^-1 T^-1 Sigma'_B T^-T) - 12

(:func:`jeffreys_divergence`). Each term is the Gaussian log-likelihood of one set's
covariance given the other's, up to terms that do not depend on X (det T = det Ad(R) = 1),
so J weighs every entry by its own scale: it does not depend on the length unit, and it
treats A and B alike (solving BX' = X'A gives X' = X^-1 exactly).

* t_X (:func:`translation_likelihood`): T and T^-1 = [[I, 0], [hat(t), I]] are affine in
  t, so J is a quadratic in t whose minimiser is one 3 x 3 linear solve.
* R_X where Eq. (21) leaves an angle free (:func:`refine_free_angle`): when two
  eigenvalues of the rotation covariance (nearly) coincide, every rotation by an angle
  phi about the third eigenvector satisfies Eq. (19) as well, and Eq. (21)'s eigenvectors
  pick phi by noise. phi is then chosen by minimising J over it.
* The gate (``fit="gated"``, :func:`gate_fires`): phi* is computed for every problem whose
  spectra mismatch and adopted also where J at Eq. (21)'s R_X exceeds
  FREE_ANGLE_GATE_RATIO times J at phi*: a small systematic perturbation of Sigma_B turns
  the eigenvectors of a near-equal (not only an equal) pair by dSigma_12 / (l_2 - l_1), and
  the cross and translation blocks of Eq. (18) then reject Eq. (21)'s angle. On exact data
  J at Eq. (21) is zero and the gate never fires.

Where Sigma_A or Sigma_B is singular (motions without spread in some direction) J is
undefined and the paper's Eqs. (20b) / (21) are kept.

Every function works on stacks: R (m, 3, 3), covariances (m, 6, 6); returns t (m, 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from axxb_cli.core import se3

#: Covariances whose scale-free condition number (of the correlation matrix) exceeds this
#: fall back to the paper's Eqs. (20b) and (21).
LIKELIHOOD_MAX_CONDITION = 1e12

#: How the batch methods fit X to Eq. (18): ``likelihood`` (t_X and R_X's free angle by
#: J) or ``paper`` (Eqs. 19-21 and 20b as printed).
#: ``windows`` (the default): ``gated``, and where the gate adopts phi* R_X from the
#: rotation covariances of time windows (:mod:`axxb_cli.core.windows`, needs the motions'
#: times); ``gated``: phi* wherever the gate says so; ``halves``: R_X from two time windows
#: everywhere; ``likelihood``: phi* only below the 1e-2 eigen-gap; ``paper``: Eqs. 20b-21.
FITS = ("windows", "gated", "halves", "likelihood", "paper")
DEFAULT_FIT = "windows"
#: The fits that compute the likelihood-optimal free angle phi* for every problem and
#: adopt it where the gate (:func:`gate_fires`) or the gap rule says so; the window fits
#: are ``gated`` where the motions' times are not known.
GATED_FITS = ("windows", "gated", "halves")
#: The fits that use time windows (:mod:`axxb_cli.core.windows`).
WINDOW_FITS = ("windows", "halves")
#: The gate of ``fit="gated"``: phi* replaces Eq. (21)'s angle when J at Eq. (21)'s R_X
#: exceeds this multiple of J at phi* (docs/math.md: chosen from simulation).
FREE_ANGLE_GATE_RATIO = 1.2
#: Where only the gate (not the eigen-gap rule) adopts phi*, the turn from Eq. (21)'s R_X
#: is limited to this (rad): with a clear gap Eqs. (21) and (17) fix the sign choice.
GATE_MAX_TURN_RAD = 0.5 * math.pi
#: First-order error (rad) of the eigenvectors of a near-degenerate pair above which
#: their angle is fitted by J: |lambda_A - lambda_B| / (lambda_2 - lambda_1), the spectra's
#: mismatch (which Eq. 18 makes zero, so it measures their noise) over the pair's gap.
FREE_ANGLE_MIN_ERROR = 1e-3
#: Grid of the free-angle search over the full circle, and of its polish around a minimum.
FREE_ANGLE_STEPS = 360
FREE_ANGLE_POLISH_STEPS = 33

_BASIS_HATS = se3.so3_hat(np.eye(3))  # (3, 3, 3): hat(e_k)
_EYE3 = np.eye(3)
_DIAG = np.arange(6)


def translation_eq20b(R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray) -> np.ndarray:
    """t from Eq. (20b), Sigma^1_A hat(t) = Sigma'^2_B - Sigma^2_A, by least squares.

    Column k of hat(t) gives -Sigma^1_A hat(e_k) t = (Sigma'^2_B - Sigma^2_A) e_k; the nine
    equations are solved for the three entries of t.
    """
    cross_b = R @ cov_b[:, :3, 3:] @ np.swapaxes(R, -1, -2)
    rhs = np.swapaxes(cross_b - cov_a[:, :3, 3:], -1, -2).reshape(-1, 9)  # columns stacked
    system = -se3.einsum("mij,kjl->mkil", cov_a[:, :3, :3], _BASIS_HATS).reshape(-1, 9, 3)
    normal = np.swapaxes(system, -1, -2) @ system
    return se3.stack_solve(normal, (np.swapaxes(system, -1, -2) @ rhs[..., None]))[..., 0]


def _quadratic_map() -> np.ndarray:
    """(324, 12): [vec G, h] = vec(outer([P^2, P^3], [S^1, S^2])) @ this (:func:`_quadratic_terms`).

    G_kl = tr(P^3 hat(e_k) S^1 hat(e_l)^T) = sum P^3_ij S^1_lq hat(e_k)_jl hat(e_l)_iq and
    h_k = tr(P^2 hat(e_k) S^1) + tr(P^3 hat(e_k) S^2) = sum P_ij S_li hat(e_k)_jl.
    Rows: (P block, i, j, S block, l, q) with P blocks (P^2, P^3), S blocks (S^1, S^2).
    """
    out = np.zeros((2, 3, 3, 2, 3, 3, 12))
    H = _BASIS_HATS
    eye = np.eye(3)
    # G from (P^3, S^1): hat(e_k)[j, l] hat(e_n)[i, q]
    out[1, :, :, 0, :, :, :9] = se3.einsum("kjl,niq->ijlqkn", H, H).reshape(3, 3, 3, 3, 9)
    # h from (P^2, S^1) and (P^3, S^2): hat(e_k)[j, l] delta(q, i)
    h_part = se3.einsum("kjl,qi->ijlqk", H, eye)
    out[0, :, :, 0, :, :, 9:] = h_part
    out[1, :, :, 1, :, :, 9:] = h_part
    return out.reshape(324, 12)


_QUADRATIC_MAP = _quadratic_map()


def _quadratic_terms(P: np.ndarray, S: np.ndarray) -> np.ndarray:
    """(m, 12) = [vec G, h] with tr(P U S U^T) = const + t^T G t + 2 s h^T t.

    U = [[I, 0], [s hat(t), I]] and P, S symmetric 6 x 6 in (omega, v) blocks, of which
    only P^2, P^3, S^1, S^2 enter: given as P (m, 2, 3, 3) = [P^2, P^3] and
    S (m, 2, 3, 3) = [S^1, S^2]. G_kl = tr(P^3 hat(e_k) S^1 hat(e_l)^T) and
    h_k = tr(P^2 hat(e_k) S^1) + tr(P^3 hat(e_k) S^2), contracted with one constant map
    (:func:`_quadratic_map`). t^T G t = |P3^(1/2) hat(t) S1^(1/2)|_F^2, so G is positive
    definite with P^3 and S^1.
    """
    m = P.shape[0]
    outer = P.reshape(m, 18, 1) * S.reshape(m, 1, 18)
    return outer.reshape(m, 324) @ _QUADRATIC_MAP


def _v_columns(cov: np.ndarray) -> np.ndarray:
    """[C^2, C^3] (m, 2, 3, 3): the v columns of (m, 6, 6) in (omega, v) order."""
    return cov[:, :, 3:].reshape(-1, 2, 3, 3)


def _omega_rows(cov: np.ndarray) -> np.ndarray:
    """[C^1, C^2] (m, 2, 3, 3): the omega rows of (m, 6, 6) in (omega, v) order."""
    return cov[:, :3, :].reshape(-1, 3, 2, 3).swapaxes(1, 2)


def translation_likelihood(R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray) -> np.ndarray:
    """t minimising the Jeffreys divergence of Eq. (18)'s two sides (module docstring).

    Problems with a (near-)singular covariance get the Eq. (20b) solution.
    """
    return likelihood_with_fallback(R, cov_a, cov_b, translation_eq20b(R, cov_a, cov_b))[0]


def likelihood_with_fallback(
    R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray, t_fallback: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(t, used): the likelihood translation, and ``t_fallback`` where ``used`` is False
    (a covariance with condition number above :data:`LIKELIHOOD_MAX_CONDITION`)."""
    return likelihood_with_fallback_joint(R, np.concatenate([cov_a, cov_b]), t_fallback)


def _well_conditioned(covs: np.ndarray, inverses: np.ndarray) -> np.ndarray:
    """Whether each covariance's scale-free condition number is below the limit.

    The condition number of the correlation matrix C = D^-1/2 S D^-1/2 (D = diag S), as
    cond_F = |C|_F |C^-1|_F >= cond_2(C), with C^-1 = D^1/2 S^-1 D^1/2: unlike S's own, it
    does not depend on the length unit (S mixes rad^2 and length^2). False where it is NaN
    or inf (a singular S or a zero variance).
    """
    variances = covs.reshape(-1, 36)[:, ::7]  # the diagonals
    scales = variances[:, :, None] * variances[:, None, :]  # D_ii D_jj
    norms = se3.einsum("kij,kij->k", covs * covs, 1.0 / scales)
    norms *= se3.einsum("kij,kij->k", inverses * inverses, scales)
    return norms < LIKELIHOOD_MAX_CONDITION**2


def likelihood_with_fallback_joint(
    R: np.ndarray, covs: np.ndarray, t_fallback: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`likelihood_with_fallback` with ``covs`` (2m, 6, 6) = [Sigma_A; Sigma_B]."""
    t, ok_list = likelihood_joint(R, covs)
    ok = np.array(ok_list, dtype=bool)
    if t is None:
        return t_fallback, ok
    if False not in ok_list:
        return t, ok
    return np.where(ok[:, None], t, t_fallback), ok


def _normal_equations(
    R: np.ndarray, covs: np.ndarray, inverses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(G_f + G_r (m, 3, 3), h_f - h_r (m, 3, 1)): J(R, t) = J(R, 0) + t^T G t - 2 h^T t.

    ``covs`` (2m, 6, 6) = [Sigma_A; Sigma_B] and their ``inverses``.
    """
    m = R.shape[0]
    # Only [P^2; P^3] (the v columns of P) and [S^1, S^2] (the omega rows of S) enter:
    # parts[:, :2] = those of Sigma^-1, parts[:, 2:] = those of Sigma, for every set. The
    # B ones rotated into A's frame: Ad(R) S Ad(R)^T has blocks R S_ij R^T, all four at once.
    parts = np.concatenate(  # (2m, 4, 3, 3): _v_columns(inverses), _omega_rows(covs)
        [
            inverses[:, :, 3:].reshape(-1, 2, 3, 3),
            covs[:, :3, :].reshape(-1, 3, 2, 3).swapaxes(1, 2),
        ],
        1,
    )
    parts[m:] = R[:, None] @ parts[m:] @ R.transpose(0, 2, 1)[:, None]
    # forward: P = Sigma'_B^-1, S = Sigma_A, U = T (s = -1);
    # reverse: P = Sigma_A^-1, S = Sigma'_B, U = T^-1 (s = +1). Both terms in one stack:
    # the reverse ones first (P of the A sets), then the forward ones.
    S = parts[:, 2:].reshape(2, m, 2, 3, 3)[::-1].reshape(2 * m, 2, 3, 3)
    terms = _quadratic_terms(parts[:, :2], S)  # (2m, 12)
    normal = (terms[m:, :9] + terms[:m, :9]).reshape(m, 3, 3)
    rhs = (terms[m:, 9:] - terms[:m, 9:])[..., None]
    return normal, rhs


def likelihood_joint(R: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray | None, list[bool]]:
    """(t, ok): the likelihood translations (m, 3) where ``ok`` (m booleans), meaningless
    elsewhere (:func:`likelihood_with_fallback_joint` puts the fallback there); t is None
    when no problem is ok. ``covs`` (2m, 6, 6) = [Sigma_A; Sigma_B]."""
    m = R.shape[0]
    inverses = se3.stack_inv(covs)
    well = se3._quiet_call(_well_conditioned, covs, inverses).tolist()
    ok_list = [a and b for a, b in zip(well[:m], well[m:], strict=True)]
    if True not in ok_list:
        return None, ok_list
    normal, rhs = _normal_equations(R, covs, inverses)
    if False not in ok_list:  # the common case
        t = se3.stack_solve(normal, rhs)[..., 0]
        if math.isfinite(np.add.reduce(t, axis=None)):
            return t, ok_list
    ok = np.array(ok_list, dtype=bool)
    t = se3.stack_solve(np.where(ok[:, None, None], normal, _EYE3), rhs)[..., 0]
    return t, (ok & np.isfinite(t).all(axis=1)).tolist()


def jeffreys_divergence(
    R: np.ndarray, t: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray
) -> np.ndarray:
    """J(R, t) of the module docstring for stacks R (m, 3, 3), t (m, 3); (m,)."""
    m = R.shape[0]
    T = np.zeros((m, 6, 6))
    T[:, _DIAG, _DIAG] = 1.0
    T[:, 3:, :3] = -se3.so3_hat(t)
    Ad = np.zeros((m, 6, 6))
    Ad[:, :3, :3] = R
    Ad[:, 3:, 3:] = R
    model = T @ cov_a @ np.swapaxes(T, -1, -2)
    target = Ad @ cov_b @ np.swapaxes(Ad, -1, -2)
    both = se3.stack_solve(np.concatenate([target, model]), np.concatenate([model, target]))
    return np.trace(both[:m], axis1=-2, axis2=-1) + np.trace(both[m:], axis1=-2, axis2=-1) - 12.0


def gate_fires(divergence_eq21: float, divergence_best: float) -> bool:
    """Whether ``fit="gated"`` adopts phi*: J(Eq. 21) > FREE_ANGLE_GATE_RATIO J(phi*).

    On exact data both are zero (Eq. 21 is exact) and the gate never fires.
    """
    return divergence_eq21 > FREE_ANGLE_GATE_RATIO * divergence_best


def _closest_pair(lam_a: np.ndarray, lam_b: np.ndarray) -> np.ndarray:
    """Index (0: eigenvalues 1-2, 1: eigenvalues 2-3) of the closest pair, (k,)."""
    gaps = np.diff(lam_a, axis=-1) / lam_a[..., -1:] + np.diff(lam_b, axis=-1) / lam_b[..., -1:]
    return (gaps[..., 1] < gaps[..., 0]).astype(np.int64)


def free_angle_error(lam_a: np.ndarray, lam_b: np.ndarray) -> np.ndarray:
    """First-order error (rad) of Eq. (21)'s eigenvectors in the closest pair, (k,).

    lam_a, lam_b (k, 3) ascending eigenvalues of the two rotation covariance blocks.
    Eigenvector perturbation theory: a perturbation E of a symmetric matrix turns the
    eigenvectors of a pair with gap g by about |E| / g. Eq. (18) makes the two spectra
    equal, so their difference in the pair estimates |E|. Exact data gives 0.
    """
    with np.errstate(divide="ignore", invalid="ignore"):  # vanishing spectra: refused
        pair = _closest_pair(lam_a, lam_b)
        rows = np.arange(lam_a.shape[0])
        low, high = pair, pair + 1
        gap = 0.5 * (lam_a[rows, high] - lam_a[rows, low] + lam_b[rows, high] - lam_b[rows, low])
        mismatch = np.maximum(
            np.abs(lam_a[rows, low] - lam_b[rows, low]),
            np.abs(lam_a[rows, high] - lam_b[rows, high]),
        )
        return np.where(gap > 0, mismatch / np.where(gap > 0, gap, 1.0), np.inf)


@dataclass
class FreeAngleFit:
    """The result of :func:`refine_free_angle` for one problem."""

    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,)
    moved_rad: float  # angle between this R and the Eq. (21) one
    divergence: float  # J at (R, t)
    divergence_before: float  # J at the Eq. (21) R with its likelihood t


#: Angles at which the profile of J over the free angle is sampled (:class:`_AngleProfile`).
_PROFILE_SAMPLES = np.arange(5) * (2.0 * np.pi / 5)


def _angle_basis(phi: np.ndarray) -> np.ndarray:
    """(..., 5): 1, cos phi, sin phi, cos 2 phi, sin 2 phi."""
    return np.stack(
        [np.ones_like(phi), np.cos(phi), np.sin(phi), np.cos(2 * phi), np.sin(2 * phi)], -1
    )


class _AngleProfile:
    """J(R(phi), t(phi)) minimised over t, in closed form for all phi at once.

    R(phi) = Q_A Rot_k(phi) W Q_B^T has entries in span{1, cos phi, sin phi}, so every
    entry of Ad(R) Sigma_B Ad(R)^T and of its inverse, and with them J(R, 0), G and h of
    :func:`_normal_equations` (linear in those), are trigonometric polynomials of degree 2
    in phi: five samples per family determine them exactly. The profile is then
    J*(phi) = J(R, 0) - h^T G^-1 h, one 3 x 3 solve per angle.
    """

    def __init__(self, rotations, cov_a: np.ndarray, cov_b: np.ndarray) -> None:
        samples = np.broadcast_to(_PROFILE_SAMPLES, (2, 5))
        R = rotations(samples).reshape(10, 3, 3)
        ca, cb = np.broadcast_to(cov_a, (10, 6, 6)), np.broadcast_to(cov_b, (10, 6, 6))
        covs = np.concatenate([ca, cb])
        inverses = se3.stack_inv(covs)
        well = se3._quiet_call(_well_conditioned, covs[[0, 10]], inverses[[0, 10]])
        # J is a divergence (>= 0) only for positive definite covariances; linearized
        # bootstrap replicates can be slightly indefinite
        definite = np.linalg.eigvalsh(np.stack([cov_a, cov_b]))[:, 0] > 0
        self.ok = bool(well.all() and definite.all())
        normal, rhs = _normal_equations(R, covs, inverses)
        c = jeffreys_divergence(R, np.zeros((10, 3)), ca, cb)
        values = np.concatenate([c[:, None], normal.reshape(10, 9), rhs.reshape(10, 3)], 1)
        self.coefficients = np.linalg.solve(
            _angle_basis(_PROFILE_SAMPLES), values.reshape(2, 5, 13)
        )

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        """J* at angles phi (2, n) of the two families, (2, n)."""
        values = _angle_basis(phi) @ self.coefficients  # (2, n, 13)
        G = values[..., 1:10].reshape(*phi.shape, 3, 3)
        h = values[..., 10:, None]
        return values[..., 0] - (np.swapaxes(h, -1, -2) @ se3.stack_solve(G, h))[..., 0, 0]


def _profile(R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray) -> tuple[np.ndarray, ...]:
    """(t, J) with t the likelihood translation of each R (m, 3, 3) for one problem."""
    m = R.shape[0]
    ca = np.broadcast_to(cov_a, (m, 6, 6))
    cb = np.broadcast_to(cov_b, (m, 6, 6))
    t, ok = likelihood_joint(R, np.concatenate([ca, cb]))
    if t is None or False in ok:  # J undefined: refine_free_angle gives up
        return np.zeros((m, 3)), np.full(m, np.nan)
    return t, jeffreys_divergence(R, t, ca, cb)


def refine_free_angle(
    R0: np.ndarray,
    mean_a: np.ndarray,
    cov_a: np.ndarray,
    mean_b: np.ndarray,
    cov_b: np.ndarray,
    tie_ratio: float = 0.5,
    max_turn: float | None = None,
) -> FreeAngleFit | None:
    """R_X with the angle that Eqs. (19)-(21) leave free chosen by the likelihood J.

    For one problem whose rotation covariance has two (nearly) equal eigenvalues (the
    solvers call it where the relative eigen-gap is below EIGENGAP_WARN and
    :func:`free_angle_error` exceeds :data:`FREE_ANGLE_MIN_ERROR`).
    Candidates: R(phi) = Q_A Rot_k(phi) W Q_B^T with Q_A, Q_B the eigenvectors, k the
    distinct eigenvector, W = Q_A^T R0 Q_B (the Eq. 21 sign choice) or W with the signs of
    axis k and one other flipped (R0 turned by pi about the third eigenvector: the two
    families of Eq. (21) candidates not related by a rotation about axis k). J is searched
    over phi on a grid of the full circle for both families, and polished. For symmetric
    distributions J hardly distinguishes phi from phi + pi, so each family gives two
    candidates, its minimum and the best phi at least a quarter turn away; among the four
    those with J no larger than R0's are admissible, and among them the Eq. (17) rotation
    residual |R_MA R - R R_MB| decides, then (within ``tie_ratio``, as in Eq. 21's choice)
    the Eq. (17) translation residual. The result's J is never larger than R0's.

    ``max_turn`` (rad), when given, admits only candidates at most that far from R0.

    Returns None when no candidate lowers J by more than round-off (then Eq. (21)'s R0
    stands: on exact data it already makes J zero) or when J is undefined.
    """
    lam_a, Q_a = np.linalg.eigh(cov_a[:3, :3])
    lam_b, Q_b = np.linalg.eigh(cov_b[:3, :3])
    k = 0 if _closest_pair(lam_a[None], lam_b[None])[0] else 2  # the distinct eigenvector
    other = 0 if k == 2 else 1
    axis = np.zeros(3)
    axis[k] = 1.0
    W0 = Q_a.T @ R0 @ Q_b  # the Eq. (21) sign choice: R(0) = R0
    flip = np.ones(3)
    flip[[k, other]] = -1.0
    families = np.stack([W0, W0 * flip])  # (2, 3, 3); the second is R0 turned by pi

    def rotations(phi: np.ndarray) -> np.ndarray:  # phi (2, n) -> R (2, n, 3, 3)
        turn = se3.so3_exp(phi.reshape(-1, 1) * axis).reshape(*phi.shape, 3, 3)
        return Q_a @ turn @ families[:, None] @ Q_b.T

    step = 2.0 * np.pi / FREE_ANGLE_STEPS
    grid = np.broadcast_to(np.arange(FREE_ANGLE_STEPS) * step - np.pi, (2, FREE_ANGLE_STEPS))
    profile = _AngleProfile(rotations, cov_a, cov_b)
    if not profile.ok:
        return None
    J = profile(grid)
    if not np.isfinite(J).all():
        return None
    best = np.argmin(J, axis=1)
    # the best phi at least a quarter turn from each family's minimum
    distance = np.abs((grid - grid[[0, 1], best][:, None] + np.pi) % (2 * np.pi) - np.pi)
    opposite = np.argmin(np.where(distance > np.pi / 2, J, np.inf), axis=1)
    centres = np.stack([grid[[0, 1], best], grid[[0, 1], opposite]], 1)  # (2, 2)
    # polish: a finer grid of +-1 step around each, then a parabola through the best three
    offsets = np.linspace(-step, step, FREE_ANGLE_POLISH_STEPS)
    fine = centres[..., None] + offsets  # (2, 2, P)
    J_fine = profile(fine.reshape(2, -1)).reshape(2, 2, -1)
    i = np.clip(np.argmin(J_fine, axis=2), 1, FREE_ANGLE_POLISH_STEPS - 2)
    left, mid, right = (
        np.take_along_axis(J_fine, (i + d)[..., None], 2)[..., 0] for d in (-1, 0, 1)
    )
    curvature = left - 2.0 * mid + right
    h = offsets[1] - offsets[0]
    shift = np.where(
        curvature > 0, 0.5 * h * (left - right) / np.where(curvature > 0, curvature, 1.0), 0.0
    )
    phi = np.take_along_axis(fine, i[..., None], 2)[..., 0] + np.clip(shift, -h, h)
    R = rotations(phi).reshape(4, 3, 3)
    t, J_best = _profile(R, cov_a, cov_b)
    _, J0 = _profile(R0[None], cov_a, cov_b)
    if not np.isfinite(J_best).all() or not J0[0] - J_best.min() > 1e-9 * (1.0 + abs(J0[0])):
        return None
    # Eq. (17) decides between the candidates J cannot tell apart; only candidates that fit
    # Eq. (18) at least as well as R0 are admissible, so the result never has a larger J.
    admissible = J_best <= J0[0]
    if max_turn is not None:  # only turns of at most max_turn from R0
        admissible &= se3.rotation_angle(R0.T[None] @ R) <= max_turn
    admissible = np.flatnonzero(admissible)
    if admissible.size == 0:
        return None
    R, t, J_best = R[admissible], t[admissible], J_best[admissible]
    X = se3.make_transform(R, t)
    rot_cost = np.linalg.norm(mean_a[:3, :3] @ R - R @ mean_b[:3, :3], axis=(1, 2))
    trans_cost = np.linalg.norm((mean_a @ X - X @ mean_b)[:, :3, 3], axis=1)
    order = np.argsort(rot_cost, kind="stable")
    pick = int(order[0])
    if len(order) > 1 and rot_cost[order[0]] > tie_ratio * rot_cost[order[1]]:
        tied = [int(c) for c in order if rot_cost[c] <= rot_cost[order[0]] / tie_ratio]
        pick = min(tied, key=lambda c: (trans_cost[c], J_best[c]))
    moved = float(se3.rotation_angle((R0.T @ R[pick])[None])[0])
    return FreeAngleFit(R[pick], t[pick], moved, float(J_best[pick]), float(J0[0]))

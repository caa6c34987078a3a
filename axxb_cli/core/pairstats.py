"""Sufficient statistics of the paired closed forms: a weighted replicate is a weighted sum.

Every paired closed form of :mod:`axxb_cli.core.handeye` and :mod:`axxb_cli.core.robotworld`
depends on its motions (or poses) only through *sums of per-motion terms*, followed by a
small solve:

- Park & Martin (1994): ``M^T = sum alpha_i beta_i^T`` (polar factor), Tsai & Lenz (1989):
  the normal equations ``sum skew(s_i)^T skew(s_i)``, ``sum skew(s_i)^T d_i`` of their
  Eq. 12, Horaud & Dornaika (1995): ``C = sum q_A q_B^T`` (their 4x4 quadratic form);
- their common translation (Tsai-Lenz Eq. 15): ``N = sum (I - R_A)^T (I - R_A)`` and
  ``g = sum (I - R_A)^T (t_A - R_X t_B)``. The right-hand side needs R_X, but it is linear
  in it: ``g = sum (I - R_A)^T t_A - G vec(R_X)`` with the 3x9 sum
  ``G[i, (r, c)] = sum (I - R_A)^T[i, r] t_B[c]``, so it is summed once (exact);
- Andreff et al. (1999), Shah (2013), Li et al. (2010): the normal matrices of their linear
  least-squares systems (Shah's translation right-hand side linear in R_Z as above);
- Daniilidis (1999): the 8x8 Gram matrix ``T^T T`` of the 6n x 8 system of Eq. 31.

:func:`motion_features` / :func:`pose_features` give these terms per motion (per pose for
shah / li) as rows of a matrix F; for non-negative weights w, :func:`solve_sums` on
``w @ F`` is the closed form on the motion set in which motion i appears w_i times (exactly,
up to round-off: the same sums in another order; tested against the closed forms on
repeated sets). Tsai's selection of motions by angle (:data:`handeye.TSAI_P_RANGE`) is per
motion, and its fall-back to all motions depends on the weighted count of selected ones,
so both sums are kept.

:func:`cell_sums` sums the terms of the motions of a pose set over *cells*: the motions
whose two poses fall in the same two resampling units (blocks of time, or single poses).
A bootstrap replicate that gives every unit a weight gives each cell the product of its two
units' weights, so all replicates cost one (N x cells) @ (cells x terms) product and N small
solves, whatever the number of poses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from axxb_cli.core import handeye, robotworld, se3

__all__ = [
    "SOLVERS",
    "Cells",
    "cell_sums",
    "motion_features",
    "pose_features",
    "replicate_sums",
    "solve_sums",
]

_EYE3 = np.eye(3)
#: Motions (or poses) per chunk of the feature computation (bounds the memory).
CHUNK = 8192
#: Replicates x cells per chunk of :func:`replicate_sums`.
CHUNK_ELEMENTS = 1 << 22


def _outer(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n, a * b) row-wise outer products of (n, a) and (n, b)."""
    return (x[:, :, None] * y[:, None, :]).reshape(x.shape[0], -1)


# ----------------------------------------------------------------------- the terms


def _translation_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, 40): 1, R_A (9), (I - R_A)^T t_A (3), (I - R_A)^T (x) t_B (27)."""
    m = A.shape[0]
    R_a = A[:, :3, :3]
    I_Rt = _EYE3 - np.swapaxes(R_a, 1, 2)
    g0 = np.einsum("nir,nr->ni", I_Rt, A[:, :3, 3])
    G = (I_Rt[:, :, :, None] * B[:, None, None, :3, 3]).reshape(m, 27)
    return np.concatenate([np.ones((m, 1)), R_a.reshape(m, 9), g0, G], axis=1)


def _translation(s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """t_X of :func:`handeye.translation_lsq` from summed :func:`_translation_terms`."""
    count, S, g0, G = s[0], s[1:10].reshape(3, 3), s[10:13], s[13:40].reshape(3, 9)
    N = 2.0 * count * _EYE3 - S - S.T
    return handeye._solve_normal(N, g0 - G @ R.reshape(9))


def _park_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    alpha = se3.so3_log(A[:, :3, :3])
    beta = se3.so3_log(B[:, :3, :3])
    return np.concatenate([_outer(alpha, beta), _translation_terms(A, B)], axis=1)


def _park(s: np.ndarray) -> np.ndarray:
    R = se3.project_to_so3(s[:9].reshape(3, 3))
    return se3.make_transform(R, _translation(s[9:], R))


def _tsai_rotation_terms(p_a: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    s_ab, d_ab = p_a + p_b, p_b - p_a
    return np.concatenate([_outer(s_ab, s_ab), np.cross(d_ab, s_ab)], axis=1)


def _tsai_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, 106): all motions' rotation (12) and translation (40) terms, the selected
    motions' (the same, times the selection), the selection and its complement."""
    p_a = 2.0 * handeye.quaternions(A[:, :3, :3])[:, 1:]
    p_b = 2.0 * handeye.quaternions(B[:, :3, :3])[:, 1:]
    low, high = handeye.TSAI_P_RANGE
    norm_a = np.sqrt(np.einsum("ni,ni->n", p_a, p_a))
    norm_b = np.sqrt(np.einsum("ni,ni->n", p_b, p_b))
    keep = ((norm_a >= low) & (norm_b >= low) & (norm_a <= high) & (norm_b <= high)).astype(
        np.float64
    )[:, None]
    every = np.concatenate([_tsai_rotation_terms(p_a, p_b), _translation_terms(A, B)], axis=1)
    return np.concatenate([every, every * keep, keep, 1.0 - keep], axis=1)


def _tsai(s: np.ndarray) -> np.ndarray:
    kept, dropped = s[104], s[105]
    part = s[52:104] if kept >= 2.0 and dropped > 0.0 else s[:52]
    S, cross = part[:9].reshape(3, 3), part[9:12]
    p_prime = handeye._solve_normal(np.trace(S) * _EYE3 - S, cross)
    p_x = 2.0 * p_prime / np.sqrt(1.0 + p_prime @ p_prime)
    half = 0.5 * p_x
    w = np.sqrt(max(0.0, 1.0 - half @ half))
    R = handeye._quaternion_to_rotation(np.concatenate([[w], half]))
    return se3.make_transform(R, _translation(part[12:], R))


def _horaud_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    q_a = handeye.quaternions(A[:, :3, :3])
    q_b = handeye.quaternions(B[:, :3, :3])
    return np.concatenate([_outer(q_a, q_b), _translation_terms(A, B)], axis=1)


def _horaud(s: np.ndarray) -> np.ndarray:
    M = np.einsum("ij,ijkl->kl", s[:16].reshape(4, 4), handeye._LR_BASIS)
    S = 2.0 * s[16] * np.eye(4) - M - M.T
    _, vectors = np.linalg.eigh(S)
    R = handeye._quaternion_to_rotation(vectors[:, 0])
    return se3.make_transform(R, _translation(s[16:], R))


def _andreff_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, 145): R_A (x) R_B (81), t_B t_B^T (9), t_B (3), t_B R_A (27), R_A (9), 1,
    t_A t_B^T (9), t_A (3), R_A^T t_A (3): the terms of :func:`handeye.andreff`'s sums."""
    m = A.shape[0]
    R_a = A[:, :3, :3].reshape(m, 9)
    R_b = B[:, :3, :3].reshape(m, 9)
    t_a, t_b = A[:, :3, 3], B[:, :3, 3]
    return np.concatenate(
        [
            _outer(R_a, R_b),
            _outer(t_b, t_b),
            t_b,
            _outer(t_b, R_a),
            R_a,
            np.ones((m, 1)),
            _outer(t_a, t_b),
            t_a,
            np.einsum("nji,nj->ni", A[:, :3, :3], t_a),
        ],
        axis=1,
    )


def _andreff(s: np.ndarray) -> np.ndarray:
    C = s[:81].reshape(3, 3, 3, 3)
    tbtb, tb, tbRa = s[81:90].reshape(3, 3), s[90:93], s[93:120].reshape(3, 9)
    S_a, n, tatb, ta, Rata = s[120:129].reshape(3, 3), s[129], s[130:139], s[139:142], s[142:145]
    K = C.transpose(0, 2, 1, 3).reshape(9, 9)
    N = np.empty((12, 12))
    N[:9, :9] = 2.0 * n * np.eye(9) - K - K.T + np.kron(_EYE3, tbtb)
    cross = np.einsum("c,rm->rcm", tb, _EYE3) - tbRa.reshape(3, 3, 3).transpose(1, 0, 2)
    N[:9, 9:] = cross.reshape(9, 3)
    N[9:, :9] = N[:9, 9:].T
    N[9:, 9:] = 2.0 * n * _EYE3 - S_a - S_a.T
    g = np.concatenate([tatb, ta - Rata])
    x = handeye._solve_normal(N, g)
    R = handeye._normalise_rotation(x[:9].reshape(3, 3))
    return se3.make_transform(R, x[9:])


def _daniilidis_terms(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    m = A.shape[0]
    a, a_dual = handeye._dual_quaternions(A)
    b, b_dual = handeye._dual_quaternions(B)
    U = handeye._skew_block(a[:, 1:] - b[:, 1:], a[:, 1:] + b[:, 1:])
    V = handeye._skew_block(a_dual[:, 1:] - b_dual[:, 1:], a_dual[:, 1:] + b_dual[:, 1:])
    UU = np.einsum("nri,nrj->nij", U, U).reshape(m, 16)
    VV = np.einsum("nri,nrj->nij", V, V).reshape(m, 16)
    VU = np.einsum("nri,nrj->nij", V, U).reshape(m, 16)
    return np.concatenate([UU, VV, VU], axis=1)


def _daniilidis(s: np.ndarray) -> np.ndarray:
    UU, VV, VU = s[:16].reshape(4, 4), s[16:32].reshape(4, 4), s[32:48].reshape(4, 4)
    G = np.empty((8, 8))
    G[:4, :4] = UU + VV
    G[:4, 4:] = VU
    G[4:, :4] = VU.T
    G[4:, 4:] = UU
    return handeye.daniilidis_from_gram(G)


def _shah_terms(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(n, 136): R_B (x) R_A (81), R_A^T R_A (9), R_A (9), 1, R_A^T t_A (3),
    R_A^T (x) t_B (27), t_A (3), t_B (3), with A = Q^-1, B = P^-1 (:func:`robotworld.shah`)."""
    n = P.shape[0]
    A, B = se3.inverse(Q), se3.inverse(P)
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    t_a, t_b = A[:, :3, 3], B[:, :3, 3]
    R_at = np.swapaxes(R_a, 1, 2)
    return np.concatenate(
        [
            np.einsum("nij,nkl->nikjl", R_b, R_a).reshape(n, 81),
            (R_at @ R_a).reshape(n, 9),
            R_a.reshape(n, 9),
            np.ones((n, 1)),
            np.einsum("nir,nr->ni", R_at, t_a),
            (R_at[:, :, :, None] * t_b[:, None, None, :]).reshape(n, 27),
            t_a,
            t_b,
        ],
        axis=1,
    )


def _shah(s: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(s[:81].reshape(9, 9))
    R_xp = robotworld._normalise_rotation(Vt[0].reshape(3, 3).T)
    R_z = robotworld._normalise_rotation(U[:, 0].reshape(3, 3).T)
    RtR, S, n = s[81:90].reshape(3, 3), s[90:99].reshape(3, 3), s[99]
    Rata, H, ta, tb = s[100:103], s[103:130].reshape(3, 9), s[130:133], s[133:136]
    N = np.empty((6, 6))
    N[:3, :3], N[:3, 3:], N[3:, :3], N[3:, 3:] = RtR, -S.T, -S, n * _EYE3
    g = np.concatenate([H @ R_z.reshape(9) - Rata, ta - R_z @ tb])
    t = handeye._solve_normal(N, g)
    X_prime, Z = se3.make_transform(R_xp, t[:3]), se3.make_transform(R_z, t[3:])
    return robotworld._invert_pair(X_prime, Z)[0]


def _li_terms(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(n, 600): M_i^T M_i (576) and M_i^T b_i (24) of :func:`robotworld.li_system`."""
    M, b = robotworld.li_system(P, Q)
    n = P.shape[0]
    return np.concatenate(
        [np.einsum("nri,nrj->nij", M, M).reshape(n, 576), np.einsum("nri,nr->ni", M, b)], axis=1
    )


def _li(s: np.ndarray) -> np.ndarray:
    x = handeye._solve_normal(s[:576].reshape(24, 24), s[576:600])
    return robotworld.li_from_solution(x)[0]


_MOTION_TERMS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "park": _park_terms,
    "tsai": _tsai_terms,
    "horaud": _horaud_terms,
    "andreff": _andreff_terms,
    "daniilidis": _daniilidis_terms,
}
_POSE_TERMS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "shah": _shah_terms,
    "li": _li_terms,
}
SOLVERS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "park": _park,
    "tsai": _tsai,
    "horaud": _horaud,
    "andreff": _andreff,
    "daniilidis": _daniilidis,
    "shah": _shah,
    "li": _li,
}


def motion_features(method: str, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(m, d) per-motion terms of a hand-eye closed form (module docstring)."""
    return _MOTION_TERMS[method](np.asarray(A, np.float64), np.asarray(B, np.float64))


def pose_features(method: str, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(n, d) per-pose terms of a robot-world closed form (shah, li)."""
    return _POSE_TERMS[method](np.asarray(P, np.float64), np.asarray(Q, np.float64))


def solve_sums(method: str, s: np.ndarray) -> np.ndarray:
    """X (4, 4) of ``method``'s closed form from its summed terms ``s`` (d,)."""
    return SOLVERS[method](np.asarray(s, np.float64))


# ----------------------------------------------------------------------- cells


@dataclass
class Cells:
    """Summed terms of a paired motion set (or pose set) per cell of resampling units.

    Attributes:
        sums: (C, d) the terms summed over each cell's motions (poses).
        first, second: (C,) the two units of each cell (motions between poses of unit
            ``first`` and unit ``second``); ``second`` is None for per-pose terms.
    """

    sums: np.ndarray
    first: np.ndarray
    second: np.ndarray | None


def _add_rows(total: np.ndarray, rows: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``total[rows[k]] += F[k]`` for every k (a sparse (C x m) indicator times F)."""
    from scipy.sparse import csr_matrix

    if total.shape[1] == 0:
        total = np.zeros((total.shape[0], F.shape[1]))
    m = rows.shape[0]
    indicator = csr_matrix((np.ones(m), (rows, np.arange(m))), shape=(total.shape[0], m))
    total += indicator @ F
    return total


def cell_sums(
    method: str,
    P: np.ndarray,
    Q: np.ndarray,
    unit: np.ndarray,
    first: np.ndarray | None = None,
    second: np.ndarray | None = None,
) -> Cells:
    """The terms of ``method`` on the pose pairs (P_i, Q_i), summed per cell of units.

    ``unit`` (n,): the resampling unit of each pose (integers 0..K-1). Hand-eye methods:
    the motions ``A = P_first^-1 P_second``, ``B = Q_first^-1 Q_second`` of the index pairs
    ``first``, ``second`` (:func:`axxb_cli.core.paired.motion_indices`); robot-world methods
    (shah, li): the poses themselves. Computed in chunks of :data:`CHUNK`.
    """
    P = np.asarray(P, np.float64)
    Q = np.asarray(Q, np.float64)
    unit = np.asarray(unit, np.int64)
    K = int(unit.max()) + 1 if unit.size else 0
    if method in _POSE_TERMS:
        total = np.zeros((K, 0))
        for lo in range(0, P.shape[0], CHUNK):
            F = pose_features(method, P[lo : lo + CHUNK], Q[lo : lo + CHUNK])
            total = _add_rows(total, unit[lo : lo + CHUNK], F)
        return Cells(total, np.arange(K), None)
    if first is None or second is None:
        raise ValueError("hand-eye terms need the motions' index pairs")
    ids = unit[first] * K + unit[second]
    cells, inverse = np.unique(ids, return_inverse=True)
    inverse = inverse.reshape(-1)
    P_inv, Q_inv = se3.inverse(P), se3.inverse(Q)
    total = np.zeros((cells.shape[0], 0))
    for lo in range(0, first.shape[0], CHUNK):
        i, j = first[lo : lo + CHUNK], second[lo : lo + CHUNK]
        F = motion_features(method, P_inv[i] @ P[j], Q_inv[i] @ Q[j])
        total = _add_rows(total, inverse[lo : lo + CHUNK], F)
    return Cells(total, cells // K, cells % K)


def replicate_sums(cells: Cells, unit_weights: np.ndarray) -> np.ndarray:
    """(N, d) summed terms of N replicates that weight the units by ``unit_weights``
    (N, K): a cell weighs the product of its two units' weights (one unit's for poses)."""
    out = np.empty((unit_weights.shape[0], cells.sums.shape[1]))
    step = max(1, CHUNK_ELEMENTS // max(1, cells.first.shape[0]))
    for lo in range(0, unit_weights.shape[0], step):
        rows = unit_weights[lo : lo + step]
        w = rows[:, cells.first]
        if cells.second is not None:
            w = w * rows[:, cells.second]
        out[lo : lo + step] = w @ cells.sums
    return out

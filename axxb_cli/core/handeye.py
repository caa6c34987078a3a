"""Classical hand-eye calibration AX = XB on *paired* motions.

Every solver takes corresponding motion stacks ``A`` (n, 4, 4) and ``B`` (n, 4, 4), with
``A_i X = X B_i`` (A_i the hand's motion, B_i the eye's, X the eye's pose in the hand
frame; see docs/conventions.md), and returns X (4, 4). All of them are vectorised over the
stack: the per-motion quantities (rotation vectors, quaternions, Kronecker blocks) are
computed for the whole stack at once and summed into small normal matrices (3x3, 4x4,
8x8, 12x12), so the cost is a few numpy passes over the stack.

Two families:

- rotation first, then translation by linear least squares on
  ``(I - R_A) t_X = t_A - R_X t_B`` (Tsai-Lenz Eq. 15's system): :func:`tsai`,
  :func:`park`, :func:`horaud`;
- rotation and translation together: :func:`andreff` (one linear system in vec(R_X) and
  t_X), :func:`daniilidis` (dual quaternions, one SVD).

The estimators are the ones of OpenCV's ``cv2.calibrateHandEye`` (same equations, same
weighting, same normalisation; checked against OpenCV 5.1, whose Tsai keeps only motions
of 17-116 deg, see :data:`TSAI_P_RANGE`), so that fed the same motions they agree to
rounding; the code is our own. Quaternions are taken with a non-negative scalar part for
*every* motion (older OpenCV releases took the sign from the largest diagonal entry once
the angle exceeded 120 deg, which can give A and B opposite signs and breaks Horaud and
Daniilidis there; current OpenCV flips to w >= 0 as well), and every rotation returned is
projected onto SO(3) with det +1.

OpenCV's motions: from absolute poses (hand in base P_i, target in camera T_i = Q_i^-1)
it forms all pairs i < j with ``A = P_j^-1 P_i`` and ``B = T_j T_i^-1 = Q_j^-1 Q_i``;
:func:`all_pairs` builds exactly these.

:func:`axis_spread` is the degeneracy measure shared by every paired method (and usable on
any motion set): X is determined only when the rotation axes of the motions span at least
two directions.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from axxb_cli.core import se3

__all__ = [
    "ALL_PAIRS_PRODUCT_MAX",
    "DOUBTFUL_SPREAD",
    "METHODS",
    "MIN_RMS_ANGLE_RAD",
    "TSAI_P_RANGE",
    "UNUSABLE_ANGLE_RAD",
    "UNUSABLE_SPREAD",
    "AxisSpread",
    "all_pairs",
    "andreff",
    "axis_spread",
    "daniilidis",
    "daniilidis_from_gram",
    "horaud",
    "lstsq_stacked",
    "pair_products",
    "park",
    "quaternions",
    "translation_lsq",
    "tsai",
]

_EYE3 = np.eye(3)


# --------------------------------------------------------------------------- helpers


def _check(A: np.ndarray, B: np.ndarray, minimum: int = 2) -> tuple[np.ndarray, np.ndarray]:
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.ndim != 3 or A.shape[1:] != (4, 4) or A.shape != B.shape:
        raise ValueError(f"A and B must be paired stacks (n, 4, 4); got {A.shape} and {B.shape}")
    if A.shape[0] < minimum:
        raise ValueError(f"at least {minimum} paired motions are needed, got {A.shape[0]}")
    return A, B


def all_pairs(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's motion set from paired absolute poses: every pair i < j.

    Args:
        P: (n, 4, 4) hand poses in the base (``T_base_hand``, OpenCV's gripper->base).
        Q: (n, 4, 4) eye poses in the target / world frame (``T_target_eye``; OpenCV's
            target->camera input is ``Q^-1``).

    Returns:
        A, B: (n (n - 1) / 2, 4, 4) with ``A = P_j^-1 P_i``, ``B = Q_j^-1 Q_i`` for
        i < j in row-major order (i outer, j inner), exactly the motions
        ``cv2.calibrateHandEye`` forms internally; ``A X = X B`` holds for each.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    n = P.shape[0]
    if n > ALL_PAIRS_PRODUCT_MAX or P.shape != Q.shape or P.shape[1:] != (4, 4):
        i, j = np.triu_indices(n, k=1)
        return se3.inverse(P)[j] @ P[i], se3.inverse(Q)[j] @ Q[i]
    both = np.empty((2, n, 4, 4))
    both[0], both[1] = P, Q
    products = pair_products(both).reshape(2, 16 * n * n)
    pairs = products.take(_pair_entries(n), axis=1).reshape(2, -1, 4, 4)
    return pairs[0], pairs[1]


#: Up to this many poses :func:`all_pairs` forms every product P_j^-1 P_i at once
#: (:func:`pair_products`, 16 n^2 numbers per stream); above, pair by pair.
ALL_PAIRS_PRODUCT_MAX = 256


def pair_products(poses: np.ndarray) -> np.ndarray:
    """Every product ``poses_j^-1 poses_i`` of S stacks of transforms (S, n, 4, 4), as one
    (4n x 4) @ (4 x 4n) matrix product per stack: (S, 4n, 4n) with entry
    [s, 4j + a, 4i + b] = (poses_sj^-1 poses_si)[a, b] (the same four products per entry
    as the 4 x 4 products, summed in BLAS's order)."""
    S, n = poses.shape[:2]
    inverse_rows = se3.inverse(poses).reshape(S, 4 * n, 4)  # rows (j, a) of poses_j^-1
    columns = poses.transpose(0, 2, 1, 3).reshape(S, 4, 4 * n)  # columns (i, b) of poses_i
    return inverse_rows @ columns


@functools.lru_cache(maxsize=8)
def _pair_entries(n: int) -> np.ndarray:
    """Flat indices into :func:`pair_products`' (4n x 4n) matrix of the entries (a, b) of
    P_j^-1 P_i for the pairs i < j in :func:`all_pairs`' order: (n (n - 1) / 2 * 16,)."""
    i, j = np.triu_indices(n, k=1)
    a = np.arange(4)
    rows = (4 * j[:, None, None] + a[None, :, None]) * (4 * n)
    index = (rows + 4 * i[:, None, None] + a[None, None, :]).reshape(-1)
    index.flags.writeable = False
    return index


def quaternions(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` = (w, x, y, z) of rotations, with w >= 0.

    ``w = sqrt(1 + tr R) / 2`` and ``v = vee(R - R^T) / (4 w)`` where w is not small (angles
    below about 150 deg); otherwise from the closed-form logarithm (angle in [0, pi],
    exact near pi). w >= 0 everywhere, so conjugate rotations (A and B of one motion, which
    have the same angle) get the same sign.
    """
    R = np.asarray(R, dtype=np.float64)
    lead = R.shape[:-2]
    flat = R.reshape(-1, 3, 3)
    trace = flat[:, 0, 0] + flat[:, 1, 1] + flat[:, 2, 2]
    q = np.empty((flat.shape[0], 4))
    w = 0.5 * np.sqrt(np.maximum(1.0 + trace, 0.0))
    q[:, 0] = w
    fast = w > 0.25
    inv = 0.25 / np.where(fast, w, 1.0)
    q[:, 1] = (flat[:, 2, 1] - flat[:, 1, 2]) * inv
    q[:, 2] = (flat[:, 0, 2] - flat[:, 2, 0]) * inv
    q[:, 3] = (flat[:, 1, 0] - flat[:, 0, 1]) * inv
    if not np.all(fast):
        slow = ~fast
        omega = se3.so3_log(flat[slow])
        theta = np.sqrt(np.einsum("ni,ni->n", omega, omega))
        half = 0.5 * theta
        q[slow, 0] = np.cos(half)
        q[slow, 1:] = (np.sin(half) / theta)[:, None] * omega  # theta > 2.6 here
    return q.reshape(*lead, 4)


def _quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    q = q / np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _left_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4, 4) with ``_left_matrix(q) @ p == q * p`` (Hamilton product, w first)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, -z, y], -1),
            np.stack([y, z, w, -x], -1),
            np.stack([z, -y, x, w], -1),
        ],
        -2,
    )


def _right_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4, 4) with ``_right_matrix(q) @ p == p * q``."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([w, -x, -y, -z], -1),
            np.stack([x, w, z, -y], -1),
            np.stack([y, -z, w, x], -1),
            np.stack([z, y, -x, w], -1),
        ],
        -2,
    )


_QUATERNION_BASIS = np.eye(4)
#: L(e_i)^T R(e_j) for the unit quaternions e_i: (4, 4, 4, 4).
_LR_BASIS = np.einsum(
    "iab,jac->ijbc", _left_matrix(_QUATERNION_BASIS), _right_matrix(_QUATERNION_BASIS)
)


def lstsq_stacked(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares solution of the stacked system ``M_i x = b_i`` (M (n, r, k), b (n, r)).

    Normal equations with Jacobi (column) scaling, solved by an eigen-decomposition so
    that a rank-deficient system gives the minimum-norm solution (what a least-squares
    SVD solve gives) instead of noise. Much faster than ``numpy.linalg.lstsq`` on tall
    systems; the squared condition number is harmless at the scales met here (columns
    are equilibrated first).
    """
    k = M.shape[-1]
    flat = M.reshape(-1, k)
    return _solve_normal(flat.T @ flat, flat.T @ b.reshape(-1))


def translation_lsq(A: np.ndarray, B: np.ndarray, R_X: np.ndarray) -> np.ndarray:
    """t_X by least squares on ``(I - R_A) t_X = t_A - R_X t_B`` over the stack.

    Tsai & Lenz (1989) Eq. 15 (as ``(R_A - I) t_X = R_X t_B - t_A``), used alike after
    their rotation by Park & Martin (1994) and Horaud & Dornaika (1995).
    """
    return _translation(A, B, R_X)


def _translation(
    A: np.ndarray, B: np.ndarray, R_X: np.ndarray, weights: np.ndarray | None = None
) -> np.ndarray:
    """:func:`translation_lsq` with optional 0/1 (or any non-negative) motion weights."""
    R_a = A[:, :3, :3]
    b = A[:, :3, 3] - B[:, :3, 3] @ R_X.T
    if weights is None:
        count = float(A.shape[0])
        S = R_a.sum(axis=0)
        b_sum = b.sum(axis=0)
    else:
        count = float(weights.sum())
        S = np.tensordot(weights, R_a, axes=1)
        b = b * weights[:, None]
        b_sum = b.sum(axis=0)
    N = 2.0 * count * _EYE3 - S - S.T  # sum (I - R_A)^T (I - R_A)
    g = b_sum - np.einsum("nji,nj->i", R_a, b)  # sum (I - R_A)^T b
    return _solve_normal(N, g)


def _solve_normal(N: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x = N^+ g for a symmetric positive semi-definite normal matrix, Jacobi-scaled; the
    minimum-norm solution when N is (numerically) singular."""
    d = np.sqrt(np.diag(N))
    d = np.where(d > 0, d, 1.0)
    w, V = np.linalg.eigh(N / d[:, None] / d[None, :])
    keep = w > w[-1] * 1e-14
    y = V[:, keep] @ ((V[:, keep].T @ (g / d)) / w[keep])
    return y / d


def _normalise_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation to ``sign(det M) M`` (a linear solution's rotation block)."""
    sign = 1.0 if np.linalg.det(M) >= 0 else -1.0
    return se3.project_to_so3(sign * M)


# --------------------------------------------------------------------------- solvers


#: :func:`tsai` keeps the motions whose ``|p| = 2 sin(theta / 2)`` lies in this range in both
#: streams (rotation angles of about 17.3 to 116.4 deg), as current OpenCV (5.1) does.
TSAI_P_RANGE = (0.3, 1.7)


def tsai(A: np.ndarray, B: np.ndarray, select: bool = True) -> np.ndarray:
    """Tsai & Lenz (1989), "A new technique for fully autonomous and efficient 3D robotics
    hand/eye calibration", IEEE Trans. Robotics and Automation 5(3): 345-358.

    With the modified rotation vectors ``p = 2 sin(theta / 2) n`` of R_A and R_B (here from
    quaternions with w >= 0) and the Cayley-type vector
    ``p'_X = tan(theta_X / 2) n_X``, each motion gives the linear equations
    ``skew(p_A + p_B) p'_X = p_B - p_A`` (Eq. 12), solved by least squares over the stack;
    then ``p_X = 2 p'_X / sqrt(1 + |p'_X|^2)`` (Eq. 14), R_X from p_X and t_X from
    Eq. 15 (:func:`translation_lsq`). Needs at least two motions with non-parallel axes.

    With ``select`` (default), only motions with ``|p|`` in :data:`TSAI_P_RANGE` in both
    streams enter both systems, as in current OpenCV (small rotations have poorly determined
    axes, and near pi the quaternion sign of A and B can disagree); when fewer than two
    motions pass, all are used.
    """
    A, B = _check(A, B)
    p_a = 2.0 * quaternions(A[:, :3, :3])[:, 1:]
    p_b = 2.0 * quaternions(B[:, :3, :3])[:, 1:]
    if select:
        low, high = TSAI_P_RANGE
        norm_a = np.sqrt(np.einsum("ni,ni->n", p_a, p_a))
        norm_b = np.sqrt(np.einsum("ni,ni->n", p_b, p_b))
        keep = (norm_a >= low) & (norm_b >= low) & (norm_a <= high) & (norm_b <= high)
        if np.count_nonzero(keep) >= 2 and not np.all(keep):
            weights = keep.astype(np.float64)
            p_a = p_a * weights[:, None]  # dropped motions contribute nothing below
            p_b = p_b * weights[:, None]
        else:
            weights = None
    else:
        weights = None
    # normal equations of skew(s) p' = d, s = p_a + p_b, d = p_b - p_a:
    # sum skew(s)^T skew(s) = sum (|s|^2 I - s s^T), sum skew(s)^T d = sum d x s
    s_ab = p_a + p_b
    d_ab = p_b - p_a
    S = s_ab.T @ s_ab
    p_prime = _solve_normal(np.trace(S) * _EYE3 - S, np.cross(d_ab, s_ab).sum(axis=0))
    p_x = 2.0 * p_prime / np.sqrt(1.0 + p_prime @ p_prime)
    half = 0.5 * p_x  # q_x's vector part: sin(theta / 2) n
    w = np.sqrt(max(0.0, 1.0 - half @ half))
    R = _quaternion_to_rotation(np.concatenate([[w], half]))
    return se3.make_transform(R, _translation(A, B, R, weights))


def park(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Park & Martin (1994), "Robot sensor calibration: solving AX = XB on the Euclidean
    group", IEEE Trans. Robotics and Automation 10(5): 717-721.

    With alpha_i = log R_A, beta_i = log R_B (rotation vectors), ``alpha_i = R_X beta_i``;
    the least-squares rotation is ``R_X = (M^T M)^-1/2 M^T`` with ``M = sum beta_i alpha_i^T``,
    computed here as the orthogonal polar factor of M^T by SVD (equal
    when M has full rank, and defined for two motions, where M has rank 2); t_X by least
    squares on ``(I - R_A) t_X = t_A - R_X t_B``.
    """
    A, B = _check(A, B)
    alpha = se3.so3_log(A[:, :3, :3])
    beta = se3.so3_log(B[:, :3, :3])
    R = se3.project_to_so3(alpha.T @ beta)  # M^T = sum alpha_i beta_i^T
    return se3.make_transform(R, translation_lsq(A, B, R))


def horaud(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Horaud & Dornaika (1995), "Hand-eye calibration", Int. J. Robotics Research 14(3):
    195-210 (their linear quaternion solution of the rotation).

    ``R_A R_X = R_X R_B`` is ``q_A * q_X - q_X * q_B = (Q(q_A) - W(q_B)) q_X = 0`` with the
    left and right multiplication matrices Q and W (their Appendix A); q_X is the unit
    eigenvector of the smallest eigenvalue of ``sum (Q(q_A) - W(q_B))^T (Q(q_A) - W(q_B))``.
    t_X by least squares (:func:`translation_lsq`).
    """
    A, B = _check(A, B)
    q_a = quaternions(A[:, :3, :3])
    q_b = quaternions(B[:, :3, :3])
    # sum (L(a) - R(b))^T (L(a) - R(b)) = 2 n I - (M + M^T) for unit quaternions, with
    # M = sum L(a)^T R(b) bilinear in (a, b): M = sum_ij C_ij L(e_i)^T R(e_j), C = sum a b^T
    C = q_a.T @ q_b
    M = np.einsum("ij,ijkl->kl", C, _LR_BASIS)
    S = 2.0 * A.shape[0] * np.eye(4) - M - M.T
    _, vectors = np.linalg.eigh(S)
    R = _quaternion_to_rotation(vectors[:, 0])
    return se3.make_transform(R, translation_lsq(A, B, R))


def andreff(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Andreff, Horaud & Espiau (1999), "On-line hand-eye calibration", Proc. 2nd Int. Conf.
    on 3-D Digital Imaging and Modeling (3DIM'99): 430-436.

    One linear system in x = (vec R_X, t_X) (Eq. 10; vec row-major here):
    ``(I_9 - R_A (x) R_B) vec R_X = 0`` and ``(I_3 (x) t_B^T) vec R_X + (I_3 - R_A) t_X = t_A``,
    solved by least squares over the stack; R_X is the rotation nearest to the solution's
    3x3 block (Eq. 15: scaled to det +1, then orthogonalised), t_X is the solution's
    translation (as in the paper and OpenCV: not re-solved with the orthogonalised R_X).
    The two blocks are weighted as written, so the relative weight of rotation and
    translation depends on the length unit.
    """
    A, B = _check(A, B)
    n = A.shape[0]
    R_a, R_b = A[:, :3, :3], B[:, :3, :3]
    t_a, t_b = A[:, :3, 3], B[:, :3, 3]
    # Normal equations of the stacked system, block by block (M_i = [[I - K_i, 0],
    # [T_i, I - R_A]], K_i = R_A (x) R_B orthogonal, T_i = I_3 (x) t_B^T, b_i = (0, t_A)).
    C = (R_a.reshape(n, 9).T @ R_b.reshape(n, 9)).reshape(3, 3, 3, 3)
    K = C.transpose(0, 2, 1, 3).reshape(9, 9)  # sum_i R_A (x) R_B
    S_a = R_a.sum(axis=0)
    N = np.empty((12, 12))
    N[:9, :9] = 2.0 * n * np.eye(9) - K - K.T + np.kron(_EYE3, t_b.T @ t_b)
    # sum T^T (I - R_A): [(r, c), m] = sum t_B[c] (delta_rm - R_A[r, m])
    cross = np.einsum("c,rm->rcm", t_b.sum(axis=0), _EYE3) - (t_b.T @ R_a.reshape(n, 9)).reshape(
        3, 3, 3
    ).transpose(1, 0, 2)
    N[:9, 9:] = cross.reshape(9, 3)
    N[9:, :9] = N[:9, 9:].T
    N[9:, 9:] = 2.0 * n * _EYE3 - S_a - S_a.T
    g = np.empty(12)
    g[:9] = (t_a.T @ t_b).reshape(9)
    g[9:] = t_a.sum(axis=0) - np.einsum("nji,nj->i", R_a, t_a)
    x = _solve_normal(N, g)
    R = _normalise_rotation(x[:9].reshape(3, 3))
    return se3.make_transform(R, x[9:])


def _dual_quaternions(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q, q') of transforms: q with w >= 0, q' = 1/2 (0, t) * q."""
    q = quaternions(T[..., :3, :3])
    t = T[..., :3, 3]
    q_dual = np.empty(q.shape)
    q_dual[..., 0] = -0.5 * np.einsum("...i,...i->...", t, q[..., 1:])
    q_dual[..., 1:] = 0.5 * (q[..., :1] * t + np.cross(t, q[..., 1:]))
    return q, q_dual


def _skew_block(d: np.ndarray, s: np.ndarray) -> np.ndarray:
    """[d | skew(s)] (n, 3, 4) for vectors d, s (n, 3)."""
    out = np.zeros((d.shape[0], 3, 4))
    out[:, :, 0] = d
    out[:, 0, 2], out[:, 0, 3] = -s[:, 2], s[:, 1]
    out[:, 1, 1], out[:, 1, 3] = s[:, 2], -s[:, 0]
    out[:, 2, 1], out[:, 2, 2] = -s[:, 1], s[:, 0]
    return out


def daniilidis(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Daniilidis (1999), "Hand-eye calibration using dual quaternions", Int. J. Robotics
    Research 18(3): 286-298.

    With the dual quaternions ``a + eps a'`` of A and ``b + eps b'`` of B (scalar parts
    equal, w >= 0), each motion gives six linear equations in the dual quaternion
    ``(q, q')`` of X (Eq. 31): ``[[a - b, skew(a + b), 0, 0], [a' - b', skew(a' + b'),
    a - b, skew(a + b)]] (q, q') = 0`` (vector parts a, b, a', b'). The solution is in the
    span of the two right singular vectors of the stacked 6n x 8 matrix with the smallest
    singular values (here: eigenvectors of its 8x8 Gram matrix), ``lambda_1 v_7 + lambda_2
    v_8``; the constraints ``q^T q' = 0`` and ``q^T q = 1`` fix lambda (Eqs. 34-35: a
    quadratic in s = lambda_1 / lambda_2, the root with the larger ``|q|^2`` taken).
    The rotation and translation rows share one SVD, so on noisy data the answer depends
    on the length unit (as in the paper and OpenCV).
    """
    A, B = _check(A, B)
    a, a_dual = _dual_quaternions(A)
    b, b_dual = _dual_quaternions(B)
    # S_i = [[U, 0], [U', U]] with U = [a - b | skew(a + b)], U' = the same of a', b'
    U = _skew_block(a[:, 1:] - b[:, 1:], a[:, 1:] + b[:, 1:]).reshape(-1, 4)
    V = _skew_block(a_dual[:, 1:] - b_dual[:, 1:], a_dual[:, 1:] + b_dual[:, 1:]).reshape(-1, 4)
    UU = U.T @ U
    G = np.empty((8, 8))
    G[:4, :4] = UU + V.T @ V
    G[:4, 4:] = V.T @ U
    G[4:, :4] = G[:4, 4:].T
    G[4:, 4:] = UU
    return daniilidis_from_gram(G)


def daniilidis_from_gram(G: np.ndarray) -> np.ndarray:
    """X of :func:`daniilidis` from the 8x8 Gram matrix ``T^T T`` of its stacked system
    (Eqs. 34-35 on the two eigenvectors of the smallest eigenvalues)."""
    _, vectors = np.linalg.eigh(G)
    v1, v2 = vectors[:, 1], vectors[:, 0]  # second-smallest and smallest (OpenCV's v7, v8)
    u1, w1, u2, w2 = v1[:4], v1[4:], v2[:4], v2[4:]
    qa, qb, qc = u1 @ w1, u1 @ w2 + u2 @ w1, u2 @ w2
    if abs(qa) > 1e-300:
        root = np.sqrt(max(0.0, qb * qb - 4.0 * qa * qc))
        candidates = [(-qb + root) / (2.0 * qa), (-qb - root) / (2.0 * qa)]
    else:  # the quadratic is linear in s
        candidates = [-qc / qb if qb != 0 else 0.0]
    values = [s * s * (u1 @ u1) + 2.0 * s * (u1 @ u2) + u2 @ u2 for s in candidates]
    best = int(np.argmax(values))
    lambda2 = np.sqrt(1.0 / values[best])
    x = candidates[best] * lambda2 * v1 + lambda2 * v2
    q, q_dual = x[:4], x[4:]
    R = _quaternion_to_rotation(q)
    q_conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    t = 2.0 * (_left_matrix(q_dual) @ q_conj)[1:]
    return se3.make_transform(R, t)


#: The paired hand-eye solvers by name.
METHODS = {
    "tsai": tsai,
    "park": park,
    "horaud": horaud,
    "andreff": andreff,
    "daniilidis": daniilidis,
}


# --------------------------------------------------------------------------- degeneracy

#: Below this axis spread the rotation axes are one axis (rank one): X is unusable.
UNUSABLE_SPREAD = 1e-3
#: Below this axis spread (tan of half the angle between two equally weighted axes:
#: 0.05 is about 5.7 deg) the axes are nearly parallel: errors of the measured axes are
#: amplified roughly 1 / spread times in R_X (and t_X along the dominant axis).
DOUBTFUL_SPREAD = 0.05
#: RMS rotation angle below which the axes are dominated by measurement noise (1 deg).
MIN_RMS_ANGLE_RAD = np.deg2rad(1.0)
#: RMS rotation angle below which there is no rotation at all.
UNUSABLE_ANGLE_RAD = 1e-6


@dataclass
class AxisSpread:
    """How well the motions' rotation axes determine X.

    Attributes:
        spread: sqrt(lambda_2 / lambda_1) of the scatter ``1/n sum omega_i omega_i^T`` of the
            rotation vectors (the smaller of the A and B values when both are given):
            0 for a single axis, tan(phi / 2) for two equally weighted axes phi apart,
            1 for isotropic axes.
        second_axis_rad: sqrt(lambda_2), the RMS rotation about the second principal axis.
        rms_angle_rad: RMS rotation angle of the motions.
        n: number of motions.
        level: "ok", "doubtful" or "unusable".
        reasons: one sentence per failed check (empty when ``level == "ok"``).
    """

    spread: float
    second_axis_rad: float
    rms_angle_rad: float
    n: int
    level: str = "ok"
    reasons: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, object]:
        """Plain-Python summary for YAML / JSON output."""
        return {
            "spread": float(self.spread),
            "second_axis_rad": float(self.second_axis_rad),
            "rms_angle_rad": float(self.rms_angle_rad),
            "n": int(self.n),
            "level": self.level,
            "reasons": list(self.reasons),
        }


def _scatter_values(stacks: list[np.ndarray]) -> list[tuple[np.ndarray, float]]:
    """Descending eigenvalues and RMS angle of the rotation vectors' scatter of each
    stack of rotations (..., 3, 3); stacks of one size share the logarithm's call."""
    if len(stacks) == 2 and stacks[0].shape == stacks[1].shape:
        n = stacks[0].shape[0]
        omega = se3.so3_log(np.concatenate(stacks))
        omegas = [omega[:n], omega[n:]]
    else:
        omegas = [se3.so3_log(R) for R in stacks]
    S = np.stack([omega.T @ omega / omega.shape[0] for omega in omegas])
    values = np.linalg.eigvalsh(S)[:, ::-1]
    return [
        (np.maximum(values[k], 0.0), float(np.sqrt(np.trace(S[k])))) for k in range(len(stacks))
    ]


def axis_spread(A: np.ndarray, B: np.ndarray | None = None) -> AxisSpread:
    """Degeneracy of paired (or unpaired) motions by their rotation-axis spread.

    Every AX = XB method needs rotations about at least two non-parallel axes: with a
    single axis, R_X is free about it and t_X along it. The measure is the spread of the
    rotation vectors (see :class:`AxisSpread`); with ``B`` given the worse of the two
    streams counts (under AX = XB both have the same spectrum). Checks, in order:

    - fewer than 2 motions: unusable;
    - RMS angle < :data:`UNUSABLE_ANGLE_RAD`: unusable ("no rotation");
      < :data:`MIN_RMS_ANGLE_RAD` (1 deg): doubtful ("rotations too small");
    - spread < :data:`UNUSABLE_SPREAD`: unusable ("single rotation axis");
      < :data:`DOUBTFUL_SPREAD`: doubtful ("nearly parallel rotation axes").

    The value is unitless and does not depend on the frames (conjugation invariant).
    """
    A = np.asarray(A, dtype=np.float64)
    n = int(A.shape[0])
    if n < 2:
        return AxisSpread(0.0, 0.0, 0.0, n, "unusable", [f"{n} motion(s): at least 2 needed"])
    stacks = [A] if B is None else [A, np.asarray(B, dtype=np.float64)]
    spread, second, rms = np.inf, np.inf, np.inf
    for values, rms_one in _scatter_values([stack[:, :3, :3] for stack in stacks]):
        lead = values[0]
        spread = min(spread, float(np.sqrt(values[1] / lead)) if lead > 0 else 0.0)
        second = min(second, float(np.sqrt(values[1])))
        rms = min(rms, rms_one)
    result = AxisSpread(spread, second, rms, n)
    levels = []
    if rms < UNUSABLE_ANGLE_RAD:
        levels.append("unusable")
        result.reasons.append(f"no rotation (RMS angle {np.rad2deg(rms):.2g} deg)")
    elif rms < MIN_RMS_ANGLE_RAD:
        levels.append("doubtful")
        result.reasons.append(
            f"rotations too small (RMS angle {np.rad2deg(rms):.2g} deg < "
            f"{np.rad2deg(MIN_RMS_ANGLE_RAD):g} deg): the axes are dominated by noise"
        )
    if rms >= UNUSABLE_ANGLE_RAD:
        if spread < UNUSABLE_SPREAD:
            levels.append("unusable")
            result.reasons.append(
                f"single rotation axis (axis spread {spread:.2g} < {UNUSABLE_SPREAD:g}): "
                "X is undetermined about that axis"
            )
        elif spread < DOUBTFUL_SPREAD:
            levels.append("doubtful")
            result.reasons.append(
                f"nearly parallel rotation axes (axis spread {spread:.2g} < "
                f"{DOUBTFUL_SPREAD:g}): rotate about more different axes"
            )
    if "unusable" in levels:
        result.level = "unusable"
    elif levels:
        result.level = "doubtful"
    return result

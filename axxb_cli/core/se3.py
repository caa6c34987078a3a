"""Batched SE(3) and SO(3) primitives in closed form.

Every function works on arrays with any number of leading batch dimensions:
twists ``(..., 6)`` ordered (omega, v) as in the paper's Eq. (16), rigid transforms
``(..., 4, 4)``. The rotation logarithm is a closed form accurate over the whole range
[0, pi] (angle from atan2, axis from the symmetric part near pi), written with a few
whole-array numpy operations so that small batches are cheap too; the SE(3) parts (the
left Jacobian V and its inverse) are evaluated with series expansions near zero.
"""

from __future__ import annotations

import numpy as np

_SMALL_ANGLE = 1e-2


def so3_hat(omega: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices ``(..., 3, 3)`` with ``hat(w) @ x == cross(w, x)``."""
    omega = np.asarray(omega, dtype=np.float64)
    out = np.zeros((*omega.shape[:-1], 3, 3))
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    out[..., 0, 1] = -z
    out[..., 0, 2] = y
    out[..., 1, 0] = z
    out[..., 1, 2] = -x
    out[..., 2, 0] = -y
    out[..., 2, 1] = x
    return out


def so3_vee(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`so3_hat` (uses the skew-symmetric part of ``W``)."""
    W = np.asarray(W, dtype=np.float64)
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def hat(xi: np.ndarray) -> np.ndarray:
    """se(3) matrices ``(..., 4, 4)`` from twists ``(..., 6)`` = (omega, v)."""
    xi = np.asarray(xi, dtype=np.float64)
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = so3_hat(xi[..., :3])
    out[..., :3, 3] = xi[..., 3:]
    return out


def vee(Xi: np.ndarray) -> np.ndarray:
    """Twists ``(..., 6)`` = (omega, v) from se(3) matrices ``(..., 4, 4)``."""
    Xi = np.asarray(Xi, dtype=np.float64)
    return np.concatenate([so3_vee(Xi[..., :3, :3]), Xi[..., :3, 3]], axis=-1)


def _exp_coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3, stable at t -> 0."""
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    b = np.where(
        small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 2.0 * np.sin(0.5 * t) ** 2 / (t * t)
    )
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - np.sin(t)) / t**3)
    return a, b, c


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from rotation vectors (Rodrigues' formula)."""
    omega = np.asarray(omega, dtype=np.float64)
    theta = np.linalg.norm(omega, axis=-1)
    a, b, _ = _exp_coefficients(theta)
    W = so3_hat(omega)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


# Constant linear maps on row-major flattened 3x3 matrices, applied with one matmul:
# columns 0-2 give vee(R - R^T) = 2 sin(theta) n, column 3 the trace (exact sums of entries).
_VEE_TRACE_MAP = np.zeros((9, 4))
for _col, (_plus, _minus) in enumerate(((7, 5), (2, 6), (3, 1))):
    _VEE_TRACE_MAP[_plus, _col] = 1.0
    _VEE_TRACE_MAP[_minus, _col] = -1.0
_VEE_TRACE_MAP[[0, 4, 8], 3] = 1.0
#: cos(theta) below which the rotation axis is taken from the symmetric part of R.
_NEAR_PI_COS = -0.5


def _so3_log_and_angle(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors ``(..., 3)`` and angles ``(...)`` in [0, pi], in closed form.

    With s = vee(R - R^T) = 2 sin(theta) n and cos(theta) = (tr R - 1) / 2, the angle
    theta = atan2(|s| / 2, cos theta) is accurate to machine precision over all of
    [0, pi] (both arguments are), and omega = theta / (2 sin theta) s. The ratio
    theta / |s| needs no series: atan2 returns theta with full relative accuracy as s -> 0.
    Near pi, s loses its relative accuracy; there (cos theta < -1/2) the axis comes from
    the symmetric part, (R + R^T) / 2 - cos(theta) I = (1 - cos theta) n n^T: the column
    with the largest diagonal entry, normalised, with the sign that makes n . s >= 0.
    """
    R = np.asarray(R, dtype=np.float64)
    lead = R.shape[:-2]
    flat = R.reshape(*lead, 9)
    vee_trace = flat @ _VEE_TRACE_MAP
    s = vee_trace[..., :3]
    cos_theta = 0.5 * (vee_trace[..., 3] - 1.0)
    two_sin = np.sqrt(np.einsum("...i,...i->...", s, s))
    theta = np.arctan2(0.5 * two_sin, cos_theta)
    omega = s * (theta / np.maximum(two_sin, 1e-300))[..., None]
    near_pi = cos_theta < _NEAR_PI_COS
    if near_pi.any():
        R_pi = R[near_pi]
        sym = 0.5 * (R_pi + np.swapaxes(R_pi, -1, -2))
        sym -= cos_theta[near_pi][:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(sym, axis1=-2, axis2=-1), axis=-1)
        column = sym[np.arange(k.shape[0]), :, k]
        axis = column / np.linalg.norm(column, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ij,ij->i", axis, s[near_pi]) < 0.0, -1.0, 1.0)
        omega[near_pi] = axis * (sign * theta[near_pi])[:, None]
    return omega, theta


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` of rotation matrices, angle in [0, pi] (closed form).

    Exact near 0 and near pi; see :func:`_so3_log_and_angle`. At an angle of exactly pi
    either axis sign is a valid logarithm; the one returned satisfies exp(log R) == R.
    """
    return _so3_log_and_angle(R)[0]


def exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map se(3) -> SE(3) in closed form, twists ``(..., 6)`` = (omega, v)."""
    xi = np.asarray(xi, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(omega, axis=-1)
    a, b, c = _exp_coefficients(theta)
    W = so3_hat(omega)
    W2 = W @ W
    eye = np.eye(3)
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = eye + a[..., None, None] * W + b[..., None, None] * W2
    V = eye + b[..., None, None] * W + c[..., None, None] * W2
    out[..., :3, 3] = np.einsum("...ij,...j->...i", V, v)
    out[..., 3, 3] = 1.0
    return out


def _inverse_left_jacobian_coefficient(theta: np.ndarray) -> np.ndarray:
    """d of V^-1 = I - W/2 + d W^2: d = (1 - (t/2) cot(t/2)) / t^2, series near 0."""
    small = theta < _SMALL_ANGLE
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    half = 0.5 * t
    return np.where(
        small,
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
        (1.0 - half * np.cos(half) / np.sin(half)) / (t * t),
    )


def log(g: np.ndarray) -> np.ndarray:
    """Logarithm SE(3) -> se(3) as twists ``(..., 6)`` = (omega, v), angle in [0, pi].

    omega from :func:`so3_log` (closed form, exact near 0 and pi), v = V^-1 t with
    V^-1 = I - W/2 + d W^2 and W^2 t = omega (omega . t) - theta^2 t. At an angle of
    exactly pi the translation part stays consistent with the axis sign returned, so
    ``exp(log(g)) == g`` always holds.
    """
    g = np.asarray(g, dtype=np.float64)
    omega, theta = _so3_log_and_angle(g[..., :3, :3])
    t = g[..., :3, 3]
    d = _inverse_left_jacobian_coefficient(theta)
    W = so3_hat(omega)
    Wt = np.einsum("...ij,...j->...i", W, t)
    WWt = np.einsum("...ij,...j->...i", W, Wt)
    out = np.empty((*omega.shape[:-1], 6))
    out[..., :3] = omega
    out[..., 3:] = t - 0.5 * Wt + d[..., None] * WWt
    return out


def inverse(g: np.ndarray) -> np.ndarray:
    """Inverses of rigid transforms ``(..., 4, 4)`` (transpose and back-rotate)."""
    g = np.asarray(g, dtype=np.float64)
    R_t = np.swapaxes(g[..., :3, :3], -1, -2)
    out = np.zeros_like(g)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", R_t, g[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def adjoint(g: np.ndarray) -> np.ndarray:
    """Adjoint matrices ``(..., 6, 6)`` of Eq. (16): ``[[R, 0], [hat(t) R, R]]``.

    With this ordering ``exp(adjoint(g) @ xi) == g @ exp(xi) @ inverse(g)``.
    """
    g = np.asarray(g, dtype=np.float64)
    R = g[..., :3, :3]
    out = np.zeros((*g.shape[:-2], 6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., 3:, :3] = so3_hat(g[..., :3, 3]) @ R
    return out


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotations ``(..., 3, 3)`` in the Frobenius norm (Eqs. 32-33).

    ``M = U S V^T`` by SVD, then ``R = U diag(1, 1, det(U V^T)) V^T`` so that
    ``det R = +1`` even when ``det M < 0``.
    """
    M = np.asarray(M, dtype=np.float64)
    U, _, Vt = np.linalg.svd(M)
    det = np.linalg.det(U @ Vt)
    U = U.copy()
    U[..., :, 2] *= det[..., None]
    return U @ Vt


def rotation_angle(R: np.ndarray) -> np.ndarray | float:
    """Rotation angles ``(...)`` in [0, pi] of rotation matrices ``(..., 3, 3)``.

    theta = atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2): accurate over all of [0, pi].
    A single matrix gives a numpy float.
    """
    R = np.asarray(R, dtype=np.float64)
    vee_trace = R.reshape(*R.shape[:-2], 9) @ _VEE_TRACE_MAP
    s = vee_trace[..., :3]
    return np.arctan2(
        0.5 * np.sqrt(np.einsum("...i,...i->...", s, s)), 0.5 * (vee_trace[..., 3] - 1.0)
    )


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transforms ``(..., 4, 4)`` from rotations and translations."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros((*R.shape[:-2], 4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out

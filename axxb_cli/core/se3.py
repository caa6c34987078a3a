"""Batched SE(3) and SO(3) primitives in closed form.

Every function works on arrays with any number of leading batch dimensions:
twists ``(..., 6)`` ordered (omega, v) as in the paper's Eq. (16), rigid transforms
``(..., 4, 4)``. The rotation logarithm is a closed form accurate over the whole range
[0, pi] (angle from atan2, axis from the symmetric part near pi), written with a few
whole-array numpy operations so that small batches are cheap too; the SE(3) parts (the
left Jacobian V and its inverse) are evaluated with series expansions near zero.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

_SMALL_ANGLE = 1e-2

#: numpy's einsum, named here because the modules of the core call it as ``se3.einsum``.
einsum = np.einsum


def _quiet_call(function: Callable[..., Any], *args: Any) -> Any:
    """``function(*args)`` with invalid, divide and overflow warnings silenced."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return function(*args)


# Small-matrix linear algebra on stacks, through numpy.linalg. (numpy's private LAPACK
# gufuncs skip the wrappers' per-call checks, but bought at most 1.43x on a user-visible
# figure: benchmarks/bench_numpy_private.py.) Singular input gives NaN instead of
# LinAlgError: callers check the result.


def _one_by_one(function: Callable[..., Any], a: np.ndarray, *rest: np.ndarray) -> np.ndarray:
    """After a LinAlgError: ``function`` per matrix, NaN where singular, so that one
    singular matrix does not spoil the others of its stack."""
    shape = np.broadcast_shapes(a.shape[:-2], *(r.shape[:-2] for r in rest))
    a_all = np.broadcast_to(a, shape + a.shape[-2:]).reshape(-1, *a.shape[-2:])
    rest_all = [np.broadcast_to(r, shape + r.shape[-2:]).reshape(-1, *r.shape[-2:]) for r in rest]
    out = []
    for index in range(a_all.shape[0]):
        try:
            out.append(function(a_all[index], *(r[index] for r in rest_all)))
        except np.linalg.LinAlgError:
            out.append(np.full(rest_all[0].shape[1:] if rest_all else a.shape[-2:], np.nan))
    return np.array(out).reshape(shape + out[0].shape)


def stack_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solutions of a x = b for stacks a (..., m, m), b (..., m, k); NaN where singular."""
    try:
        return np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return _one_by_one(np.linalg.solve, a, b)


def stack_inv(a: np.ndarray) -> np.ndarray:
    """Inverses of a stack of square matrices; NaN where singular."""
    try:
        return np.linalg.inv(a)
    except np.linalg.LinAlgError:
        return _one_by_one(np.linalg.inv, a)


def stack_det(a: np.ndarray) -> np.ndarray:
    """Determinants of a stack of square matrices."""
    return np.linalg.det(a)


def stack_eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ascending eigenvalues and eigenvectors of symmetric matrices."""
    return np.linalg.eigh(a)


def stack_eigvalsh(a: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues of symmetric matrices."""
    return np.linalg.eigvalsh(a)


def _svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.linalg.svd(a)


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


#: The non-zero entries of so3_hat(w): (row, column, component k of w, sign).
HAT_ENTRIES = (
    (0, 1, 2, -1.0),
    (0, 2, 1, 1.0),
    (1, 0, 2, 1.0),
    (1, 2, 0, -1.0),
    (2, 0, 1, -1.0),
    (2, 1, 0, 1.0),
)
# hat as a linear map: so3_hat(w) == (w @ _HAT_MAP).reshape(3, 3) for finite w.
_HAT_MAP = np.zeros((3, 9))
for _row, _col, _k, _sign in HAT_ENTRIES:
    _HAT_MAP[_k, 3 * _row + _col] = _sign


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
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3, stable at t -> 0.

    Closed forms above t = 1e-2, Taylor series below (evaluated only where needed).
    """
    a, b, c = _exp_coefficients_of(theta, with_c=True)
    assert c is not None
    return a, b, c


def _exp_coefficients_of(
    theta: np.ndarray, with_c: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """:func:`_exp_coefficients`, c only ``with_c`` (the rotation needs a and b only)."""
    shape = np.shape(theta)
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    t = np.maximum(theta, _SMALL_ANGLE)
    sin_t = np.sin(t)
    a = sin_t / t
    b = 2.0 * np.sin(0.5 * t) ** 2 / (t * t)
    c = (t - sin_t) / t**3 if with_c else None
    small = theta < _SMALL_ANGLE
    if small.any():
        t2 = theta[small] ** 2
        a[small] = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b[small] = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        if c is not None:
            c[small] = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    return a.reshape(shape), b.reshape(shape), None if c is None else c.reshape(shape)


def so3_exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from rotation vectors (Rodrigues' formula)
    I + a W + b W^2, W = hat(omega), a and b of :func:`_exp_coefficients` (summed in that
    order, in place)."""
    omega = np.asarray(omega, dtype=np.float64)
    theta = np.linalg.norm(omega, axis=-1)
    a, b, _ = _exp_coefficients_of(theta, with_c=False)
    W = so3_hat(omega)
    out = a[..., None, None] * W
    out += _EYE3  # I + a W (addition commutes exactly)
    out += b[..., None, None] * (W @ W)
    return out


# ------------------------------------------------------------------------ logarithm
#
# The logarithm works in a "components" layout: the entries it needs are linear in the
# matrix entries, so one matrix product with a constant map turns N flattened matrices
# into rows of N values each, and every later step is an elementwise operation on those
# rows (fast for N = 50 and for N = 10^6 alike; no per-matrix loops). Rows of a parts
# array (16, ...): 0-2 s = vee(R - R^T) / 2 = sin(theta) n, 3 tr(R) / 2, 4-6 the
# translation t, 7-15 the columns of (R + R^T) / 2 (column k in rows 7 + 3k .. 9 + 3k).
# The maps have entries 0, 1 and +-1/2, so each part is an exactly rounded sum of entries.


def _parts_map(width: int) -> np.ndarray:
    def at(i: int, j: int) -> int:
        return width * i + j

    parts = np.zeros((16, width * width))
    for row, (i, j) in enumerate(((2, 1), (0, 2), (1, 0))):
        parts[row, at(i, j)] = 0.5
        parts[row, at(j, i)] = -0.5
    for k in range(3):
        parts[3, at(k, k)] = 0.5
        if width == 4:
            parts[4 + k, at(k, 3)] = 1.0
        for i in range(3):
            parts[7 + 3 * k + i, at(i, k)] += 0.5
            parts[7 + 3 * k + i, at(k, i)] += 0.5
    return parts


#: parts = _PARTS_4 @ vec(g) for a row-major flattened 4x4 g (_PARTS_3: 3x3, no t).
_PARTS_4 = _parts_map(4)
_PARTS_3 = _parts_map(3)
#: cos(theta) below which the rotation axis is taken from the symmetric part of R.
_NEAR_PI_COS = -0.9
#: Matrices per block in the logarithm of large batches: bounds the temporaries, and keeps
#: each block's matrix product below OpenBLAS's threading threshold (16 x 16 x 1024
#: multiply-adds), since a threaded product of this size only waits for a second core.
LOG_BLOCK = 1 << 10


def _rotation_log_parts(parts: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Rotation vectors into ``omega`` (3, N) and angles (N,) from ``parts`` (16, N).

    With s = vee(R - R^T) / 2 = sin(theta) n and cos(theta) = (tr R - 1) / 2,
    theta = atan2(|s|, cos theta) is accurate to machine precision over all of [0, pi]
    (both arguments are), and omega = theta / sin(theta) s; the ratio needs no series, as
    atan2 keeps full relative accuracy when s -> 0. Near pi the direction of s loses its
    relative accuracy, so there (cos theta < -0.9) the axis comes from the symmetric part
    B = (R + R^T) / 2 - cos(theta) I = (1 - cos theta) n n^T: B s = (1 - cos theta)
    (n . s) n points along n with the sign of s to machine precision, however small s
    is; only s = 0 exactly (theta = pi exactly) uses B's column with the largest diagonal.
    """
    s = parts[0:3]
    cos_theta = parts[3] - 0.5
    sin_theta = np.sqrt(einsum("ij,ij->j", s, s))
    theta = np.arctan2(sin_theta, cos_theta)
    np.multiply(s, theta / np.maximum(sin_theta, 1e-300), out=omega)
    if cos_theta.size and cos_theta.min() < _NEAR_PI_COS:
        near_pi = np.flatnonzero(cos_theta < _NEAR_PI_COS)
        rows = parts[:, near_pi]
        s_pi, cos_pi = rows[0:3], rows[3] - 0.5
        axis = einsum("kim,km->im", rows[7:16].reshape(3, 3, -1), s_pi) - cos_pi * s_pi
        norm = np.sqrt(einsum("im,im->m", axis, axis))
        exact_pi = norm < 1e-300
        if exact_pi.any():
            columns = rows[7:16, exact_pi].reshape(3, 3, -1)  # [k, i, m]
            k = np.argmax(einsum("kkm->km", columns), axis=0)
            index = np.arange(k.size)
            column = columns[k, :, index].T
            column[k, index] -= cos_pi[exact_pi]
            axis[:, exact_pi] = column
            norm[exact_pi] = np.sqrt(einsum("im,im->m", column, column))
        omega[:, near_pi] = axis * (theta[near_pi] / norm)
    return theta


#: Components 1, 2, 0, 1 of a vector: rows 0-2 are a[i+1], rows 1-3 are a[i+2] (mod 3).
_CROSS_CYCLE = np.array([1, 2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray, axis: int = 0) -> np.ndarray:
    """Cross products of vectors whose components run along ``axis`` (default: rows (3, ...)).

    Component i is a[i+1] b[i+2] - a[i+2] b[i+1] (indices mod 3), from one gather of each
    operand's cyclic components.
    """
    a_cyc = a.take(_CROSS_CYCLE, axis)
    b_cyc = b.take(_CROSS_CYCLE, axis)
    lo = (slice(None),) * (axis % a.ndim)
    next_, prev = (*lo, slice(0, 3)), (*lo, slice(1, 4))
    return np.subtract(a_cyc[next_] * b_cyc[prev], a_cyc[prev] * b_cyc[next_])


def _twists_from_parts(parts: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Twists into ``out`` (6, ...) and rotation angles (...) from ``parts`` (16, ...).

    omega from :func:`_rotation_log_parts`; v = V^-1 t with V^-1 = I - W/2 + d W^2,
    W = hat(omega): v = t + omega x (d (omega x t) - t / 2).
    """
    omega = out[0:3]
    theta = _rotation_log_parts(parts, omega)
    t = parts[4:7]
    u = _cross(omega, t)
    u *= _inverse_left_jacobian_coefficient(theta)
    u -= 0.5 * t
    np.add(t, _cross(omega, u), out=out[3:6])
    return theta


def _log_rows(flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twists (N, 6) and angles (N,) of row-major flattened transforms ``flat`` (N, 16)."""
    n = flat.shape[0]
    twists = np.empty((6, n))
    theta = np.empty(n)
    for lo in range(0, n, LOG_BLOCK):
        hi = min(n, lo + LOG_BLOCK)
        theta[lo:hi] = _twists_from_parts(_PARTS_4 @ flat[lo:hi].T, twists[:, lo:hi])
    return twists.T, theta


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` of rotation matrices, angle in [0, pi], closed form.

    Exact near 0 and near pi (see :func:`_rotation_log_parts`). At an angle of exactly pi
    either axis sign is a valid logarithm; the one returned satisfies exp(log R) == R.
    """
    R = np.asarray(R, dtype=np.float64)
    lead = R.shape[:-2]
    flat = R.reshape(-1, 9)
    omega = np.empty((3, flat.shape[0]))
    for lo in range(0, flat.shape[0], LOG_BLOCK):
        hi = min(flat.shape[0], lo + LOG_BLOCK)
        parts = np.zeros((16, hi - lo))
        parts[[0, 1, 2, 3, *range(7, 16)]] = _PARTS_3[[0, 1, 2, 3, *range(7, 16)]] @ flat[lo:hi].T
        _rotation_log_parts(parts, omega[:, lo:hi])
    return np.ascontiguousarray(omega.T).reshape(*lead, 3)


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
    out[..., :3, 3] = einsum("...ij,...j->...i", V, v)
    out[..., 3, 3] = 1.0
    return out


# hat (4x4) as a linear map on twists: hat(xi) == (xi @ _HAT4_MAP).reshape(4, 4), finite xi.
_HAT4_MAP = np.zeros((6, 16))
_HAT4_MAP[:3, [0, 1, 2, 4, 5, 6, 8, 9, 10]] = _HAT_MAP
_HAT4_MAP[[3, 4, 5], [3, 7, 11]] = 1.0
_EYE4 = np.eye(4)
_EYE3 = np.eye(3)
_INVERSE_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])


def exp_polynomial(xi: np.ndarray) -> np.ndarray:
    """The same map as :func:`exp` for twists (N, 6), as I + X + b X^2 + c X^3, X = hat(xi).

    (With W^3 = -theta^2 W this is Rodrigues' formula and V v.) b = (1 - cos t) / t^2 and
    c = (t - sin t) / t^3 are evaluated at t = max(theta, 1e-5) without a series: the
    cancellation in c costs a relative 6 eps / t^2, but c X^3 is O(t^2 |X|), so every term
    is accurate to eps |xi|; below 1e-5 the coefficients' variation is below 1e-11 of
    terms that are themselves below 1e-10. Fewer array operations than :func:`exp`, for
    small batches inside iterations; agrees with it to round-off.
    """
    X = (xi @ _HAT4_MAP).reshape(-1, 4, 4)
    X2 = X @ X
    omega = xi[:, :3]
    t = np.maximum(np.sqrt(einsum("ij,ij->i", omega, omega)), 1e-5)
    half_sin = np.sin(0.5 * t)
    t2 = t * t
    b = 2.0 * half_sin * half_sin / t2
    c = (t - np.sin(t)) / (t2 * t)
    out = X + b[:, None, None] * X2
    out += c[:, None, None] * (X2 @ X)
    out += _EYE4
    return out


def _inverse_left_jacobian_coefficient(theta: np.ndarray) -> np.ndarray:
    """d of V^-1 = I - W/2 + d W^2: d = (1 - (t/2) cot(t/2)) / t^2, series near 0."""
    t = np.maximum(theta, _SMALL_ANGLE)
    half = 0.5 * t
    d = (1.0 - half / np.tan(half)) / (t * t)
    if theta.size and theta.min() < _SMALL_ANGLE:
        small = theta < _SMALL_ANGLE
        t2 = theta[small] ** 2
        d[small] = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    return d


def log_with_angle(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`log` and the rotation angles ``(...)`` of ``g`` in one pass."""
    g = np.asarray(g, dtype=np.float64)
    lead = g.shape[:-2]
    twists, theta = _log_rows(g.reshape(-1, 16))
    return np.ascontiguousarray(twists).reshape(*lead, 6), theta.reshape(lead)


def log(g: np.ndarray) -> np.ndarray:
    """Logarithm SE(3) -> se(3) as twists ``(..., 6)`` = (omega, v), angle in [0, pi].

    omega from the closed form of :func:`so3_log` (exact near 0 and pi), v = V^-1 t with
    V^-1 = I - W/2 + d W^2, W = hat(omega). At an angle of exactly pi the translation
    part stays consistent with the axis sign returned, so ``exp(log(g)) == g`` holds.
    """
    return log_with_angle(g)[0]


def _relative_parts_map() -> np.ndarray:
    """(16, 256): _PARTS_4 kron(M^-1, I_4) = (vec(E) @ this).reshape(16, 16) (row-major).

    E is M^-1 = [[R^T, -R^T t], [0, 1]] with R^T t in place of -R^T t (the map carries the
    sign). Each entry of the product is a single product of an entry of E with 0, +-1/2
    or 1, so it equals the explicit kron product exactly.
    """
    out = np.zeros((16, 16, 16))
    for entry in range(16):
        unit = np.zeros(16)
        unit[entry] = -1.0 if entry in (3, 7, 11) else 1.0
        out[entry] = _PARTS_4 @ np.kron(unit.reshape(4, 4), _EYE4)
    return out.reshape(16, 256)


_RELATIVE_PARTS_MAP = _relative_parts_map()


#: Samples of each set per matrix product in the stacked logarithms: keeps each product
#: below OpenBLAS's threading threshold, and, being the same for any number of stacked
#: sets, makes every set's numbers independent of the sets stacked with it (a BLAS
#: product's last bits for a column depend on where the block it is in starts and ends).
PRODUCT_BLOCK = 1 << 9
#: Matrices (samples times sets) per pass of the elementwise steps of the stacked
#: logarithms, at least one product block per set: each numpy call covers this many
#: matrices while the temporaries still fit the cache.
ELEMENTWISE_BLOCK = 1 << 12


def _relative_parts(maps: np.ndarray, flat: np.ndarray):
    """(lo, hi, parts (16, S * (hi - lo))) for blocks of samples lo:hi: the parts of every
    M_s^-1 A_si as ``maps`` (S, 16, 16) times the flattened A_si, ``flat`` (S or 1, n, 16),
    in the components-first layout. The products go in blocks of :data:`PRODUCT_BLOCK`
    samples straight into one buffer per block of about :data:`ELEMENTWISE_BLOCK`
    matrices (a whole number of product blocks)."""
    S, n = maps.shape[0], flat.shape[1]
    product = PRODUCT_BLOCK
    step = product * max(1, ELEMENTWISE_BLOCK // (max(1, S) * product))
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        parts = np.empty((16, S, hi - lo))
        out = parts.transpose(1, 0, 2)
        for a in range(lo, hi, product):
            b = min(hi, a + product)
            np.matmul(maps, flat[:, a:b].swapaxes(1, 2), out=out[:, :, a - lo : b - lo])
        yield lo, hi, parts.reshape(16, -1)


def relative_twists_soa(poses: np.ndarray, means: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log^v(M_s^-1 A_si) as (S, 6, n) and the angles (S, n), for stacks (S, n, 4, 4).

    vec(M^-1 A) = kron(M^-1, I_4) vec(A) (row-major), so the parts of every M_s^-1 A_si
    are one matrix product of the A_si with the constant map _PARTS_4 kron(M_s^-1, I_4):
    no (S, n, 4, 4) product and no per-matrix loop. Works through the samples in blocks
    (:func:`_relative_parts`), so the temporaries stay small however large n is.
    """
    S, n = poses.shape[:2]
    R_t = means[:, :3, :3].transpose(0, 2, 1)
    entries = np.empty((S, 4, 4))  # M^-1 with R^T t in place of -R^T t
    entries[:, :3, :3] = R_t
    entries[:, :3, 3] = einsum("...ij,...j->...i", R_t, means[:, :3, 3])
    entries[:, 3] = _INVERSE_BOTTOM
    maps = (entries.reshape(S, 16) @ _RELATIVE_PARTS_MAP).reshape(S, 16, 16)
    flat = poses.reshape(S, n, 16)
    if n <= PRODUCT_BLOCK:  # one product, one block (the common small case, no generator)
        parts = np.empty((16, S, n))
        np.matmul(maps, flat.swapaxes(1, 2), out=parts.transpose(1, 0, 2))
        block = np.empty((6, S * n))
        theta = _twists_from_parts(parts.reshape(16, S * n), block)
        return np.ascontiguousarray(block.reshape(6, S, n).transpose(1, 0, 2)), theta.reshape(S, n)
    twists = np.empty((S, 6, n))
    theta = np.empty((S, n))
    for lo, hi, parts in _relative_parts(maps, flat):
        block = np.empty((6, S * (hi - lo)))
        angles = _twists_from_parts(parts, block)
        twists[:, :, lo:hi] = block.reshape(6, S, hi - lo).transpose(1, 0, 2)
        theta[:, lo:hi] = angles.reshape(S, hi - lo)
    return twists, theta


def _relative_rotation_parts_map() -> np.ndarray:
    """(9, 256): the rotation parts of R^T R_i from a flattened 4x4 A_i = (R_i, t_i).

    (vec(R^T) @ this).reshape(16, 16) @ vec(A_i) = _PARTS_3 kron(R^T, I_3) vec(R_i)
    (row-major vec: vec(R^T R_i) = kron(R^T, I_3) vec(R_i)); the columns of t_i and rows
    4-6 (translation parts) are zero. Entries are single products of an entry of R^T with
    0, +-1/2 or 1 (exact).
    """
    out = np.zeros((9, 16, 16))
    for entry in range(9):
        unit = np.zeros(9)
        unit[entry] = 1.0
        out[entry][:, ROTATION_ENTRIES] = _PARTS_3 @ np.kron(unit.reshape(3, 3), np.eye(3))
    return out.reshape(9, 256)


#: Row-major indices of R's and of t's entries in a flattened 4x4 transform.
ROTATION_ENTRIES = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10])
TRANSLATION_ENTRIES = np.array([3, 7, 11])
_RELATIVE_ROTATION_PARTS_MAP = _relative_rotation_parts_map()


def relative_rotation_logs(poses: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """log^v(R_s^T R_si) as (3, S, n) and the angles (S, n), for stacks (S, n, 4, 4).

    Only the rotations R_si of the poses and the R_s (S, 3, 3) enter; ``poses`` may be
    (1, n, 4, 4), shared by all S sets. As in
    :func:`relative_twists_soa`, the parts of every R_s^T R_si are one matrix product with
    a constant map (no per-matrix products), written straight into the components-first
    layout that :func:`_rotation_log_parts` works on, in blocks (:func:`_relative_parts`).
    """
    S, n = R.shape[0], poses.shape[1]
    flat = poses.reshape(poses.shape[0], n, 16)
    maps = (R.transpose(0, 2, 1).reshape(S, 9) @ _RELATIVE_ROTATION_PARTS_MAP).reshape(S, 16, 16)
    if n <= PRODUCT_BLOCK:  # one product, one block (the common small case, no generator)
        parts = np.empty((16, S, n))
        np.matmul(maps, flat.swapaxes(1, 2), out=parts.transpose(1, 0, 2))
        omega = np.empty((3, S * n))
        theta = _rotation_log_parts(parts.reshape(16, S * n), omega)
        return omega.reshape(3, S, n), theta.reshape(S, n)
    omega_all = np.empty((3, S, n))
    theta_all = np.empty((S, n))
    for lo, hi, parts in _relative_parts(maps, flat):
        block = np.empty((3, S * (hi - lo)))
        angles = _rotation_log_parts(parts, block)
        omega_all[:, :, lo:hi] = block.reshape(3, S, hi - lo)
        theta_all[:, lo:hi] = angles.reshape(S, hi - lo)
    return omega_all, theta_all


def so3_exp_polynomial(omega: np.ndarray) -> np.ndarray:
    """:func:`so3_exp` for rotation vectors (N, 3) with fewer array operations.

    Rodrigues' formula I + a W + b W^2 with a = sin t / t and b = 2 sin^2(t/2) / t^2 at
    t = max(theta, 1e-100): neither has a cancellation, so no series is needed.
    """
    W = (omega @ _HAT_MAP).reshape(-1, 3, 3)
    t = np.maximum(np.sqrt(einsum("ij,ij->i", omega, omega)), 1e-100)
    half_sin = np.sin(0.5 * t)
    out = (np.sin(t) / t)[:, None, None] * W
    out += (2.0 * half_sin * half_sin / (t * t))[:, None, None] * (W @ W)
    out += _EYE3
    return out


def inverse(g: np.ndarray) -> np.ndarray:
    """Inverses of rigid transforms ``(..., 4, 4)`` (transpose and back-rotate)."""
    g = np.asarray(g, dtype=np.float64)
    R_t = np.swapaxes(g[..., :3, :3], -1, -2)
    out = np.zeros_like(g)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -einsum("...ij,...j->...i", R_t, g[..., :3, 3])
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
    U, _, Vt = _svd(M)
    det = stack_det(U @ Vt)
    U[..., :, 2] *= det[..., None]
    return U @ Vt


#: vec(R) @ this = [vee(R - R^T) / 2, tr(R) / 2] (the first four parts of _PARTS_3).
_ANGLE_PARTS = np.ascontiguousarray(_PARTS_3[:4].T)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angles ``(...)`` in [0, pi] of rotation matrices ``(..., 3, 3)``.

    theta = atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2), accurate over all of [0, pi].
    """
    R = np.asarray(R, dtype=np.float64)
    parts = R.reshape(*R.shape[:-2], 9) @ _ANGLE_PARTS
    s = parts[..., :3]
    return np.arctan2(np.sqrt(einsum("...i,...i->...", s, s)), parts[..., 3] - 0.5)


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transforms ``(..., 4, 4)`` from rotations and translations."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros((*R.shape[:-2], 4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out

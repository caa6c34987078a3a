"""Pose interpolation at query times: slerp for rotation, linear for translation."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from axxb_cli.core import se3

#: Queries interpolated per block (the temporaries stay in the cache; the same numbers
#: for any block size).
_BLOCK = 1 << 13


def interpolate_poses(t: np.ndarray, poses: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Poses at ``t_query`` from samples ``(t, poses)``, by slerp and linear interpolation.

    Args:
        t: (n,) sorted, strictly increasing sample times, n >= 1.
        poses: (n, 4, 4) rigid transforms at ``t``.
        t_query: (m,) query times, each within [t[0], t[-1]] (values outside are clamped).

    Returns:
        (m, 4, 4) poses. Rotation follows the shortest geodesic between the two
        bracketing samples (true slerp, ``R_lo exp(alpha log(R_lo^T R_hi))`` with the
        closed-form SO(3) logarithm and exponential of :mod:`axxb_cli.core.se3`),
        translation is interpolated linearly. A query at a sample's own stamp returns
        that sample's pose exactly (no logarithm is taken), so composing TF edges
        sampled at the same stamps costs matrix products only.
    """
    t = np.asarray(t, dtype=np.float64)
    t_query = np.asarray(t_query, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    out = np.zeros((t_query.shape[0], 4, 4))
    out[:, 3, 3] = 1.0
    if t.shape[0] == 1:
        out[:] = poses[0]
        return out
    tq = np.clip(t_query, t[0], t[-1])
    hi = np.clip(np.searchsorted(t, tq, side="right"), 1, t.shape[0] - 1)
    lo = hi - 1
    alpha = (tq - t[lo]) / (t[hi] - t[lo])
    out[:, :3, 3] = (1.0 - alpha)[:, None] * poses[lo, :3, 3] + alpha[:, None] * poses[hi, :3, 3]
    at_lo, at_hi = alpha == 0.0, alpha == 1.0
    out[at_lo, :3, :3] = poses[lo[at_lo], :3, :3]
    out[at_hi, :3, :3] = poses[hi[at_hi], :3, :3]
    between = np.flatnonzero(~(at_lo | at_hi))
    for begin in range(0, between.size, _BLOCK):
        k = between[begin : begin + _BLOCK]
        r_lo = poses[lo[k], :3, :3]
        delta = se3.so3_log(np.swapaxes(r_lo, 1, 2) @ poses[hi[k], :3, :3])
        out[k, :3, :3] = r_lo @ se3.so3_exp(alpha[k, None] * delta)
    return out


def _matrix_quaternion_rows(e: np.ndarray) -> np.ndarray:
    """(4, n) quaternions ``x y z w`` (unit, not yet hemisphere-aligned) of rotations given
    row-major as ``e`` (9, n), by the case choice of scipy's ``Rotation.from_matrix``
    (Shepperd's method: the largest of the diagonal and the trace), elementwise."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = e
    trace = m00 + m11 + m22
    choice = np.argmax(np.stack([m00, m11, m22, trace]), axis=0)
    q = np.empty((4, e.shape[1]))
    q[0] = m21 - m12
    q[1] = m02 - m20
    q[2] = m10 - m01
    q[3] = 1.0 + trace
    cases = (
        (0, (1.0 - trace + 2.0 * m00, m10 + m01, m20 + m02, m21 - m12)),
        (1, (m10 + m01, 1.0 - trace + 2.0 * m11, m21 + m12, m02 - m20)),
        (2, (m20 + m02, m21 + m12, 1.0 - trace + 2.0 * m22, m10 - m01)),
    )
    for case, values in cases:
        where = np.flatnonzero(choice == case)
        if where.size:
            for row, value in enumerate(values):
                q[row, where] = value[where]
    q /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q


#: Largest |R R^T - I| entry taken as orthogonal without a projection (scipy's test).
_ORTHOGONAL_ATOL = 1e-12


def quaternion_rows(poses: np.ndarray) -> np.ndarray:
    """(4, n) unit quaternions ``x y z w`` (rows) of the poses' rotations, consecutive ones
    on the same hemisphere (q_k . q_k+1 >= 0), so that interpolating between neighbours
    takes the shortest path.

    The same quaternions as scipy's ``Rotation.from_matrix`` (Shepperd's method), computed
    on the components as rows; matrices that are not orthogonal to 1e-12 (scipy then
    projects them by SVD) or have det <= 0 go through scipy itself.
    """
    from scipy.spatial.transform import Rotation

    poses = np.asarray(poses, dtype=np.float64)
    cache = getattr(_SHARED, "quaternions", None)
    key = _memory_key(poses)
    if cache is not None and key in cache:
        return cache[key][1]
    n = poses.shape[0]
    e = entry_rows(poses, ROTATION_ROWS)
    q = _matrix_quaternion_rows(e)
    r0, r1, r2 = e[0:3], e[3:6], e[6:9]
    # scipy's test: |R R^T - I| <= 1e-12 + 1e-5 |I| entrywise
    diagonal = [np.abs(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] - 1.0) for r in (r0, r1, r2)]
    pairs = ((r0, r1), (r0, r2), (r1, r2))
    off = [np.abs(x[0] * y[0] + x[1] * y[1] + x[2] * y[2]) for x, y in pairs]
    det = (
        r0[0] * (r1[1] * r2[2] - r1[2] * r2[1])
        - r0[1] * (r1[0] * r2[2] - r1[2] * r2[0])
        + r0[2] * (r1[0] * r2[1] - r1[1] * r2[0])
    )
    bad = ~(det > 0)
    for d in diagonal:
        bad |= ~(d <= _ORTHOGONAL_ATOL + 1e-5)
    for o in off:
        bad |= ~(o <= _ORTHOGONAL_ATOL)
    if bad.any():
        q[:, bad] = Rotation.from_matrix(poses[bad, :3, :3]).as_quat().T
    if n > 1:
        dots = q[0, 1:] * q[0, :-1] + q[1, 1:] * q[1, :-1] + q[2, 1:] * q[2, :-1]
        dots += q[3, 1:] * q[3, :-1]
        flip = dots < 0
        if flip.any():
            # sign of sample k: parity of the flips before it
            sign = np.ones(n)
            sign[1:] = np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)
            q *= sign
    if cache is not None:
        q.flags.writeable = False  # shared: read-only
        cache[key] = (poses, q)  # the array held: its memory is not reused meanwhile
    return q


#: Matrices per block of :func:`entry_rows` (the block's transpose stays in the cache).
_TRANSPOSE_BLOCK = 1 << 13


def entry_rows(poses: np.ndarray, entries: np.ndarray) -> np.ndarray:
    """(len(entries), n) rows of the given row-major entries (0 .. 15) of the (n, 4, 4)
    ``poses``: entry_rows(P, [3, 7, 11]) are the translations as rows. Transposed in
    blocks of :data:`_TRANSPOSE_BLOCK` matrices (a whole-array transposed copy of a long
    stream misses the cache on every element)."""
    n = poses.shape[0]
    flat = poses.reshape(n, 16)
    out = np.empty((len(entries), n))
    for lo in range(0, n, _TRANSPOSE_BLOCK):
        hi = lo + _TRANSPOSE_BLOCK
        out[:, lo:hi] = flat[lo:hi, entries].T
    return out


def _memory_key(array: np.ndarray) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
    """Where an array's numbers are: views of the same memory (a stream's poses after
    ``PoseStream.replace``) have the same key."""
    return (array.__array_interface__["data"][0], array.shape, array.strides)


#: Rows of R's entries in the (16, n) transposed layout of row-major 4 x 4 matrices.
ROTATION_ROWS = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10])
_SHARED = threading.local()


@contextmanager
def shared_quaternions() -> Iterator[None]:
    """Within the block, :func:`quaternion_rows` of one poses array is computed once and
    shared (read-only): the outlier test and the clock sync of a pipeline run convert the
    same stream (:func:`axxb_cli.pipeline.prepare`). Keyed by the array's memory (the
    cache holds the array until the block ends, so the memory is not reused); the poses
    must not change inside the block. Per thread."""
    outer = getattr(_SHARED, "quaternions", None)
    if outer is None:
        _SHARED.quaternions = {}
    try:
        yield
    finally:
        if outer is None:
            _SHARED.quaternions = None


def rotation_quaternions(poses: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions ``x y z w`` of the poses' rotations, consecutive ones on the
    same hemisphere (:func:`quaternion_rows`, transposed)."""
    return np.ascontiguousarray(quaternion_rows(poses).T)


def _bracket(t: np.ndarray, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, alpha) of the samples bracketing each query (clamped to the range)."""
    tq = np.clip(np.asarray(t_query, dtype=np.float64), t[0], t[-1])
    hi = np.clip(np.searchsorted(t, tq, side="right"), 1, t.shape[0] - 1)
    lo = hi - 1
    t_lo = t[lo]
    alpha = (tq - t_lo) / (t[hi] - t_lo)
    return lo, hi, alpha


def slerp_rows_at(t: np.ndarray, q: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """(4, m) rotations at ``t_query`` by slerp between the bracketing samples of ``q``
    (4, n) from :func:`quaternion_rows`."""
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] == 1:
        return np.repeat(q[:, :1], np.shape(t_query)[0], axis=1)
    lo, hi, alpha = _bracket(t, t_query)
    return slerp_rows(q[:, lo], q[:, hi], alpha)


def slerp_quaternions(t: np.ndarray, q: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """(m, 4) rotations at ``t_query`` by slerp between the bracketing samples of ``q``
    (from :func:`rotation_quaternions`); the same rotations as :func:`interpolate_poses`
    (to round-off), without forming matrices."""
    return np.ascontiguousarray(slerp_rows_at(t, np.asarray(q).T, t_query).T)


#: Elements per pass of the elementwise row functions: their temporaries stay in the
#: cache (1.5-2x faster than whole-array passes on long streams, the same numbers).
ROW_CHUNK = 1 << 13


def slerp_rows(q_lo: np.ndarray, q_hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``q_lo exp(alpha log(q_lo^-1 q_hi))`` for unit quaternions given as rows (4, m)
    ``x y z w``, along the shortest path (q_hi's sign is chosen per pair); ``alpha``
    outside [0, 1] extrapolates along the same geodesic. Elementwise on the rows, in
    chunks of :data:`ROW_CHUNK`."""
    m = alpha.shape[0]
    if m <= ROW_CHUNK:
        return _slerp_rows(q_lo, q_hi, alpha)
    out = np.empty((4, m))
    for lo in range(0, m, ROW_CHUNK):
        hi = lo + ROW_CHUNK
        out[:, lo:hi] = _slerp_rows(q_lo[:, lo:hi], q_hi[:, lo:hi], alpha[lo:hi])
    return out


def _slerp_rows(q_lo: np.ndarray, q_hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    dot = q_lo[0] * q_hi[0] + q_lo[1] * q_hi[1] + q_lo[2] * q_hi[2] + q_lo[3] * q_hi[3]
    if dot.size and dot.min() < 0:
        sign = np.where(dot < 0, -1.0, 1.0)
        q_hi = q_hi * sign
        dot = dot * sign
    d = q_hi - dot * q_lo
    ortho = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] + d[3] * d[3])
    phi = np.arctan2(ortho, dot)  # half the rotation angle between the two
    small = phi < 1e-6
    beta = 1.0 - alpha
    if small.any():
        sin_phi = np.where(small, 1.0, np.sin(phi))
        w_lo = np.where(small, beta, np.sin(beta * phi) / sin_phi)
        w_hi = np.where(small, alpha, np.sin(alpha * phi) / sin_phi)
    else:
        sin_phi = np.sin(phi)
        w_lo = np.sin(beta * phi) / sin_phi
        w_hi = np.sin(alpha * phi) / sin_phi
    out = w_lo * q_lo
    out += w_hi * q_hi
    out /= np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    return out


def slerp_pairs(q_lo: np.ndarray, q_hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """:func:`slerp_rows` for (m, 4) quaternions ``x y z w``; returns (m, 4)."""
    return np.ascontiguousarray(slerp_rows(q_lo.T, q_hi.T, np.asarray(alpha)).T)


def quaternion_angle_rows(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angles in [0, pi] of q1^-1 q2 for unit quaternions as rows (4, m)
    ``x y z w``: 2 atan2(|v|, |w|) of the product, elementwise (in chunks)."""
    m = q1.shape[1]
    if m <= ROW_CHUNK:
        return _quaternion_angle_rows(q1, q2)
    out = np.empty(m)
    for lo in range(0, m, ROW_CHUNK):
        hi = lo + ROW_CHUNK
        out[lo:hi] = _quaternion_angle_rows(q1[:, lo:hi], q2[:, lo:hi])
    return out


def _quaternion_angle_rows(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    x1, y1, z1, w1 = q1
    x2, y2, z2, w2 = q2
    w = w1 * w2 + (x1 * x2 + y1 * y2 + z1 * z2)
    vx = w1 * x2 - w2 * x1 - (y1 * z2 - z1 * y2)
    vy = w1 * y2 - w2 * y1 - (z1 * x2 - x1 * z2)
    vz = w1 * z2 - w2 * z1 - (x1 * y2 - y1 * x2)
    return 2.0 * np.arctan2(np.sqrt(vx * vx + vy * vy + vz * vz), np.abs(w))


def quaternion_angles(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angles in [0, pi] of q1^-1 q2 for (m, 4) unit quaternions ``x y z w``."""
    return quaternion_angle_rows(np.asarray(q1).T, np.asarray(q2).T)

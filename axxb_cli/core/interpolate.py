"""Pose interpolation at query times: slerp for rotation, linear for translation."""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3

#: Queries interpolated per block (bounds the temporaries of the rotation logarithm).
_BLOCK = 1 << 18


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


def rotation_quaternions(poses: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions ``x y z w`` of the poses' rotations, consecutive ones on the
    same hemisphere (q_k . q_k+1 >= 0), so that interpolating between neighbours takes the
    shortest path."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(poses)[:, :3, :3]).as_quat()
    if q.shape[0] > 1:
        flip = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
        # sign of sample k: parity of the flips before it
        sign = np.ones(q.shape[0])
        sign[1:] = np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)
        q *= sign[:, None]
    return q


def slerp_quaternions(t: np.ndarray, q: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """(m, 4) rotations at ``t_query`` by slerp between the bracketing samples of ``q``
    (from :func:`rotation_quaternions`); the same rotations as :func:`interpolate_poses`
    (to round-off), without forming matrices."""
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] == 1:
        return np.broadcast_to(q[0], (np.shape(t_query)[0], 4)).copy()
    tq = np.clip(np.asarray(t_query, dtype=np.float64), t[0], t[-1])
    hi = np.clip(np.searchsorted(t, tq, side="right"), 1, t.shape[0] - 1)
    lo = hi - 1
    alpha = (tq - t[lo]) / (t[hi] - t[lo])
    return slerp_pairs(q[lo], q[hi], alpha)


def slerp_pairs(q_lo: np.ndarray, q_hi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """``q_lo exp(alpha log(q_lo^-1 q_hi))`` for (m, 4) unit quaternions ``x y z w`` along
    the shortest path (q_hi's sign is chosen per pair); ``alpha`` outside [0, 1]
    extrapolates along the same geodesic."""
    dot = np.einsum("ij,ij->i", q_lo, q_hi)
    if np.any(dot < 0):
        sign = np.where(dot < 0, -1.0, 1.0)
        q_hi = q_hi * sign[:, None]
        dot = dot * sign
    ortho = np.linalg.norm(q_hi - dot[:, None] * q_lo, axis=1)
    phi = np.arctan2(ortho, dot)  # half the rotation angle between the two
    small = phi < 1e-6
    sin_phi = np.where(small, 1.0, np.sin(phi))
    w_lo = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * phi) / sin_phi)
    w_hi = np.where(small, alpha, np.sin(alpha * phi) / sin_phi)
    out = w_lo[:, None] * q_lo + w_hi[:, None] * q_hi
    out /= np.linalg.norm(out, axis=1)[:, None]
    return out


def quaternion_angles(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angles in [0, pi] of q1^-1 q2 for (m, 4) unit quaternions ``x y z w``."""
    v1, w1 = q1[:, :3], q1[:, 3]
    v2, w2 = q2[:, :3], q2[:, 3]
    w = w1 * w2 + np.einsum("ij,ij->i", v1, v2)
    v = w1[:, None] * v2 - w2[:, None] * v1 - np.cross(v1, v2)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))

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

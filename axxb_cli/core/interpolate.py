"""Pose interpolation at query times: slerp for rotation, linear for translation."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def interpolate_poses(t: np.ndarray, poses: np.ndarray, t_query: np.ndarray) -> np.ndarray:
    """Poses at ``t_query`` from samples ``(t, poses)``, by slerp and linear interpolation.

    Args:
        t: (n,) sorted, strictly increasing sample times, n >= 1.
        poses: (n, 4, 4) rigid transforms at ``t``.
        t_query: (m,) query times, each within [t[0], t[-1]] (values outside are clamped).

    Returns:
        (m, 4, 4) poses. Rotation follows the shortest geodesic between the two
        bracketing samples (true slerp), translation is interpolated linearly.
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
    r_lo = Rotation.from_matrix(poses[lo, :3, :3])
    r_hi = Rotation.from_matrix(poses[hi, :3, :3])
    delta = (r_lo.inv() * r_hi).as_rotvec()
    rot = r_lo * Rotation.from_rotvec(alpha[:, None] * delta)
    out[:, :3, :3] = rot.as_matrix()
    out[:, :3, 3] = (1.0 - alpha)[:, None] * poses[lo, :3, 3] + alpha[:, None] * poses[hi, :3, 3]
    return out

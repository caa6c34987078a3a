"""A realistic small rig: an arm on /tf and a camera's target detections, as a log.

Eye-in-hand: the camera is on the tool (X = T_tool0_camera), the target fixed in the
base (Y = T_base_link_target); the detector reports T_camera_target = (P X)^-1 Y.
Eye-to-hand: the camera is fixed (X = T_base_link_camera), the marker on the tool
(T_tool0_marker); the detector reports T_camera_marker = X^-1 P M.

The arm moves smoothly (50 Hz /tf), the detections come at 30 Hz with drop-outs (two
gaps), on a clock ``CLOCK_OFFSET`` s behind the arm's (B's stamps + offset = A's clock).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.stream import PoseStream
from axxb_cli.io.logwriters import DynamicTransform, StaticTransform, write_log

CLOCK_OFFSET = 0.04
DURATION = 24.0


def make_transform(rotvec: Any, t: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(rotvec, dtype=float)).as_matrix()
    T[:3, 3] = t
    return T


def inv(T: np.ndarray) -> np.ndarray:
    return np.linalg.inv(T)


def arm_poses(t: np.ndarray) -> np.ndarray:
    """A smooth, well-excited tool trajectory in the base (rotation about varying axes)."""
    # incommensurate frequencies (rad/s): no period within the recording
    rotvec = np.column_stack(
        [
            0.6 * np.sin(0.83 * t) + 0.2 * np.sin(2.9 * t),
            0.5 * np.sin(0.57 * t + 1.0),
            0.7 * np.sin(1.31 * t + 0.3) * np.cos(0.21 * t),
        ]
    )
    pos = np.column_stack(
        [
            0.5 + 0.15 * np.sin(0.61 * t),
            0.1 * np.cos(0.97 * t),
            0.6 + 0.1 * np.sin(1.13 * t + 0.5),
        ]
    )
    out = np.tile(np.eye(4), (t.shape[0], 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:, :3, 3] = pos
    return out


X_EYE_IN_HAND = make_transform([0.1, -0.2, 1.4], [0.03, -0.05, 0.08])
Y_EYE_IN_HAND = make_transform([2.9, 0.2, -0.1], [0.6, 0.05, -0.1])
X_EYE_TO_HAND = make_transform([2.5, -0.6, 0.4], [1.2, 0.3, 0.9])
MARKER_ON_TOOL = make_transform([0.2, 0.3, -0.1], [0.0, 0.02, 0.1])


def detection_times() -> np.ndarray:
    """30 Hz detections (on B's clock) with two drop-outs."""
    t = np.arange(0.2, DURATION - 0.2, 1 / 30.0) + 1000.0
    rel = t - 1000.0
    keep = ~(((rel > 6.0) & (rel < 6.8)) | ((rel > 15.0) & (rel < 15.5)))
    return np.round(t[keep], 6)


def write_rig(path: Path, setup: str = "eye-in-hand", fmt: str = "bag") -> dict[str, Any]:
    """The log at ``path``: /tf (base_link -> tool0, 50 Hz; world -> base_link static)
    and /target_pose (PoseStamped, frame_id camera_optical). Returns the truth."""
    t_arm = np.round(np.arange(0.0, DURATION, 0.02) + 1000.0, 6)
    P = arm_poses(t_arm - 1000.0)
    t_cam_b = detection_times()
    t_cam_a = t_cam_b + CLOCK_OFFSET  # the same instants on the arm's clock
    P_at = interpolate_poses(t_arm, P, t_cam_a)
    rng = np.random.default_rng(3)
    if setup == "eye-in-hand":
        detections = inv(P_at @ X_EYE_IN_HAND) @ Y_EYE_IN_HAND
        X, Y = X_EYE_IN_HAND, Y_EYE_IN_HAND
        child = "target"
    else:
        detections = inv(X_EYE_TO_HAND) @ P_at @ MARKER_ON_TOOL
        X, Y = X_EYE_TO_HAND, MARKER_ON_TOOL
        child = "marker"
    detections[:, :3, 3] += rng.normal(scale=2e-4, size=(detections.shape[0], 3))
    write_log(
        path,
        {"/target_pose": PoseStream(t_cam_b, detections)},
        fmt,
        frame_id="camera_optical",
        tf=[DynamicTransform("base_link", "tool0", PoseStream(t_arm, P))],
        tf_static=[StaticTransform("world", "base_link", make_transform([0, 0, 0.3], [1, 2, 0]))],
    )
    return {"X": X, "Y": Y, "child": child, "n_detections": len(t_cam_b)}

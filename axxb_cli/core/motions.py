"""From two pose streams to the motion sets {A_i} and {B_j} that the solvers take.

Conventions: P_i are poses of the hand in the robot base (stream A), Q_j poses of the
eye in a fixed world / target frame (stream B). Motions A = P_ref^-1 P_i and
B = Q_ref^-1 Q_j then satisfy A X = X B with X the pose of the eye in the hand frame.

Constructions (``construction=``):

* ``"reference"`` (default): relative to one reference instant, the start of the common
  time window. The reference of each stream is its pose at that instant (interpolated by
  slerp / linear); the identity motion of the reference itself is not a sample. Right for
  unsynchronised streams at different rates: both sets sample the same distribution of
  motions whatever the rates.
* ``"consecutive"``: P_i^-1 P_{i+1}. Right for synchronised, station-based data; wrong for
  streams at different rates, whose consecutive motions have different distributions.

For kronecker (needs correspondence) :func:`paired_motions` pairs the streams by time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError

CONSTRUCTIONS = ("reference", "consecutive")

#: Motions closer to the identity than this (rotation rad + translation) are dropped as
#: the reference pose itself.
IDENTITY_TOLERANCE = 1e-12


@dataclass
class MotionSets:
    """Motion sets for the solvers, with a record of how they were made."""

    A: np.ndarray
    B: np.ndarray
    info: dict[str, object] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def common_window(a: PoseStream, b: PoseStream) -> tuple[float, float]:
    """The time interval covered by both streams; AxxbError when they do not overlap."""
    if len(a) == 0 or len(b) == 0:
        empty = a if len(a) == 0 else b
        raise AxxbError(f"{empty.name}: the stream has no poses")
    start = max(a.t[0], b.t[0])
    end = min(a.t[-1], b.t[-1])
    if end < start:
        raise AxxbError(
            f"the time ranges of {a.name} ({a.t[0]:.6f} .. {a.t[-1]:.6f} s) and {b.name} "
            f"({b.t[0]:.6f} .. {b.t[-1]:.6f} s) do not overlap; check the clocks or pass "
            "--time-offset"
        )
    return float(start), float(end)


def invert_stream(stream: PoseStream) -> PoseStream:
    """The stream with every pose inverted (e.g. target-in-camera -> camera-in-target)."""
    return stream.replace(poses=se3.inverse(stream.poses))


def _not_identity(motions: np.ndarray) -> np.ndarray:
    dev = np.abs(motions - np.eye(4)).max(axis=(1, 2))
    return dev > IDENTITY_TOLERANCE


def reference_motions(stream: PoseStream, t_ref: float, t_end: float) -> np.ndarray:
    """P_ref^-1 P_i for the samples with t_ref <= t_i <= t_end, P_ref interpolated at t_ref."""
    keep = (stream.t >= t_ref) & (stream.t <= t_end)
    ref = interpolate_poses(stream.t, stream.poses, np.array([t_ref]))[0]
    motions = se3.inverse(ref) @ stream.poses[keep]
    return motions[_not_identity(motions)]


def consecutive_motions(stream: PoseStream, t_start: float, t_end: float) -> np.ndarray:
    """P_i^-1 P_{i+1} for consecutive samples inside [t_start, t_end]."""
    keep = (stream.t >= t_start) & (stream.t <= t_end)
    poses = stream.poses[keep]
    motions = se3.inverse(poses[:-1]) @ poses[1:]
    return motions[_not_identity(motions)]


def build_motions(
    a: PoseStream, b: PoseStream, construction: str = "reference"
) -> MotionSets:
    """Motion sets from two pose streams over their common time window (no pairing)."""
    start, end = common_window(a, b)
    if construction == "reference":
        A = reference_motions(a, start, end)
        B = reference_motions(b, start, end)
    elif construction == "consecutive":
        A = consecutive_motions(a, start, end)
        B = consecutive_motions(b, start, end)
    else:
        raise AxxbError(
            f"unknown motion construction {construction!r}; "
            f"choose one of {', '.join(CONSTRUCTIONS)}"
        )
    info = {"construction": construction, "window": [start, end], "n_a": len(A), "n_b": len(B)}
    return MotionSets(A, B, info)


def pair_by_time(
    a: PoseStream, b: PoseStream, max_dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Pair the streams at the stamps of the sparser one, interpolating the denser one.

    A stamp is kept when the denser stream has samples on both sides of it, each within
    ``max_dt`` seconds. Returns (t, poses_a, poses_b, n_dropped).
    """
    start, end = common_window(a, b)
    sparse, dense = (a, b) if len(a) <= len(b) else (b, a)
    t = sparse.t[(sparse.t >= start) & (sparse.t <= end)]
    hi = np.clip(np.searchsorted(dense.t, t, side="left"), 0, len(dense) - 1)
    lo = np.clip(hi - 1, 0, len(dense) - 1)
    exact = dense.t[hi] == t
    gap_ok = ((t - dense.t[lo]) <= max_dt) & ((dense.t[hi] - t) <= max_dt)
    keep = exact | gap_ok
    t_kept = t[keep]
    dense_poses = interpolate_poses(dense.t, dense.poses, t_kept)
    sparse_poses = interpolate_poses(sparse.t, sparse.poses, t_kept)
    if sparse is a:
        poses_a, poses_b = sparse_poses, dense_poses
    else:
        poses_a, poses_b = dense_poses, sparse_poses
    return t_kept, poses_a, poses_b, int((~keep).sum())


def paired_motions(
    a: PoseStream, b: PoseStream, max_dt: float, construction: str = "reference"
) -> MotionSets:
    """Corresponding motion pairs (A_i, B_i) for kronecker, from streams paired by time."""
    t, poses_a, poses_b, dropped = pair_by_time(a, b, max_dt)
    if len(t) < 3:
        raise AxxbError(
            f"only {len(t)} time-aligned pairs between {a.name} and {b.name} within "
            f"--max-dt {max_dt:g} s; kronecker needs corresponding poses (raise --max-dt or "
            "use a batch method)"
        )
    if construction == "consecutive":
        A = se3.inverse(poses_a[:-1]) @ poses_a[1:]
        B = se3.inverse(poses_b[:-1]) @ poses_b[1:]
    else:
        A = se3.inverse(poses_a[0]) @ poses_a[1:]
        B = se3.inverse(poses_b[0]) @ poses_b[1:]
    info = {
        "construction": construction,
        "pairs": len(t),
        "pairs_dropped": dropped,
        "max_dt": max_dt,
        "window": [float(t[0]), float(t[-1])],
        "n_a": len(A),
        "n_b": len(B),
    }
    return MotionSets(A, B, info)

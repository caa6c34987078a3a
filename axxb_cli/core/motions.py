"""From two pose streams to the motion sets {A_i} and {B_j} that the solvers take.

Conventions: P_i are poses of the hand in the robot base (stream A), Q_j poses of the
eye in a fixed world / target frame (stream B). Motions A = P_ref^-1 P_i and
B = Q_ref^-1 Q_j then satisfy A X = X B with X the pose of the eye in the hand frame.

Constructions (``construction=``):

* ``"uniform"`` (default of :func:`build_motions`): reference-relative motions, with the
  reference at the start of the *common support* (the instants covered by both streams,
  gaps of either excluded), each stream resampled by slerp / linear interpolation on a
  uniform grid at its own median rate over that support. Use it for unsynchronised
  streams at different rates with gaps or dropped frames (trackers, target detection).
* ``"reference"``: relative to one reference instant, the start of the common time
  window, using every sample as recorded. The reference of each stream is its pose at
  that instant (interpolated by slerp / linear); the identity motion of the reference
  itself is not a sample. Right when both streams are sampled uniformly and without gaps.
* ``"consecutive"``: P_i^-1 P_{i+1}. Right for synchronised, station-based data; wrong for
  streams at different rates, whose consecutive motions have different distributions.

Why ``uniform`` is the default. The batch methods compare the *distributions* of {A_i}
and {B_j}: the key equations (17)-(18) hold when {B_j} is distributed as {X^-1 A_i X}.
For reference-relative motions that means both streams must sample the trajectory with
the same density in time. Real eye streams do not: a camera drops frames and loses the
target (often at the extreme poses), so its samples over-represent some stretches and
miss others, while the hand stream covers everything. Resampling both on uniform grids
over the support they share makes both sets time-uniform samples of the same stretch of
trajectory. Measured on the ETH PrimeSense recording (docs/real-data.md), the batch
rotation moves from 2.1 deg to 0.2 deg from the time-aligned correspondence answer.

A single reference pose does *not* bias the batch methods: replacing every A_i by
E A_i (a common noisy reference) gives the mean E M_A (Eq. 14a is left-equivariant) and
leaves the Eq. (14b) covariance unchanged, because (E M_A)^-1 E A_i = M_A^-1 A_i; X comes
from the covariances (Eqs. 19-21, 20b), and the means only choose among the Eq. (21)
candidates. Several reference instants, or a reference from a stationary stretch, give
the same X; the sampling density is what matters. Kronecker, by contrast, does suffer
from one shared reference; :func:`paired_motions` offers ``"uniform"`` pairs (each pose
paired with the poses n/2 and n/3 later) that do not share one pose's noise.

No sample of one stream is paired with a sample of the other: the streams share only
the time support, which needs their clocks to agree to well within a gap's length
(estimate the offset with :mod:`axxb_cli.core.sync` first).

For kronecker (needs correspondence) :func:`paired_motions` pairs the streams by time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import DegenerateMotionError, SyncError, UsageError, option

CONSTRUCTIONS = ("uniform", "reference", "consecutive")
DEFAULT_CONSTRUCTION = "uniform"

#: Motions closer to the identity than this (rotation rad + translation) are dropped as
#: the reference pose itself.
IDENTITY_TOLERANCE = 1e-12
#: A sample interval longer than this many median sample periods is a gap.
GAP_FACTOR = 3.0


@dataclass
class MotionSets:
    """Motion sets for the solvers, with a record of how they were made.

    ``t_a`` / ``t_b`` are the instants (on A's clock) the motions' second poses were
    taken at, when known (used by the time-block bootstrap and the stability halves).
    """

    A: np.ndarray
    B: np.ndarray
    info: dict[str, object] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    t_a: np.ndarray | None = None
    t_b: np.ndarray | None = None


def common_window(a: PoseStream, b: PoseStream) -> tuple[float, float]:
    """The time interval covered by both streams; AxxbError when they do not overlap."""
    if len(a) == 0 or len(b) == 0:
        empty = a if len(a) == 0 else b
        raise DegenerateMotionError(f"{empty.name}: the stream has no poses")
    start = max(a.t[0], b.t[0])
    end = min(a.t[-1], b.t[-1])
    if end < start:
        raise SyncError(
            f"the time ranges of {a.name} ({a.t[0]:.6f} .. {a.t[-1]:.6f} s) and {b.name} "
            f"({b.t[0]:.6f} .. {b.t[-1]:.6f} s) do not overlap",
            hint=f"check the clocks or pass {option('time_offset')}",
        )
    return float(start), float(end)


def invert_stream(stream: PoseStream) -> PoseStream:
    """The stream with every pose inverted (e.g. target-in-camera -> camera-in-target)."""
    return stream.replace(poses=se3.inverse(stream.poses))


def _not_identity(motions: np.ndarray) -> np.ndarray:
    """Motions farther than IDENTITY_TOLERANCE from the identity in some entry. A motion
    that translates by more than that is one; only the others are compared in full."""
    translation = np.abs(motions[:, :3, 3])
    keep = (translation[:, 0] > IDENTITY_TOLERANCE) | (translation[:, 1] > IDENTITY_TOLERANCE)
    keep |= translation[:, 2] > IDENTITY_TOLERANCE
    rest = np.flatnonzero(~keep)
    if rest.size:
        dev = np.abs(motions[rest] - np.eye(4)).max(axis=(1, 2))
        keep[rest] = dev > IDENTITY_TOLERANCE
    return keep


def median_period(stream: PoseStream) -> float:
    """Median sample interval (0 for a stream with fewer than two samples)."""
    return float(np.median(np.diff(stream.t))) if len(stream) > 1 else 0.0


# ------------------------------------------------------------------ time support


def covered_segments(t: np.ndarray, max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Maximal [start, end] intervals in which no sample interval exceeds ``max_gap``."""
    t = np.asarray(t, dtype=np.float64)
    if t.shape[0] < 2:
        return np.zeros(0), np.zeros(0)
    breaks = np.flatnonzero(np.diff(t) > max_gap)
    starts = np.concatenate([t[:1], t[breaks + 1]])
    ends = np.concatenate([t[breaks], t[-1:]])
    keep = ends > starts
    return starts[keep], ends[keep]


def intersect_segments(
    starts_1: np.ndarray, ends_1: np.ndarray, starts_2: np.ndarray, ends_2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Intersection of two unions of disjoint intervals (a sweep over sorted boundaries)."""
    times = np.concatenate([starts_1, ends_1, starts_2, ends_2])
    steps = np.concatenate(
        [
            np.ones_like(starts_1),
            -np.ones_like(ends_1),
            np.ones_like(starts_2),
            -np.ones_like(ends_2),
        ]
    )
    order = np.lexsort((steps, times))  # at equal times, ends (-1) before starts (+1)
    times, steps = times[order], steps[order]
    depth = np.cumsum(steps)
    opening = np.flatnonzero(depth == 2)
    starts = times[opening]
    ends = times[np.minimum(opening + 1, times.shape[0] - 1)]
    keep = ends > starts
    return starts[keep], ends[keep]


def common_support(
    a: PoseStream,
    b: PoseStream,
    max_gap_a: float | None = None,
    max_gap_b: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The intervals covered by both streams, each stream's gaps excluded.

    A gap is a sample interval longer than ``max_gap`` (default GAP_FACTOR times the
    stream's median period). Raises AxxbError when nothing is covered by both.
    """
    common_window(a, b)
    gap_a = max_gap_a if max_gap_a is not None else GAP_FACTOR * median_period(a)
    gap_b = max_gap_b if max_gap_b is not None else GAP_FACTOR * median_period(b)
    starts, ends = intersect_segments(*covered_segments(a.t, gap_a), *covered_segments(b.t, gap_b))
    if starts.shape[0] == 0:
        raise SyncError(
            f"{a.name} and {b.name} overlap in time but never both have samples without a "
            "gap at once",
            hint=f"check the clocks ({option('time_offset')}, {option('sync', 'auto')}) or the "
            "streams",
        )
    return starts, ends


def uniform_grid(starts: np.ndarray, ends: np.ndarray, step: float) -> np.ndarray:
    """Instants s + k step, k = 0, 1, ..., inside each interval [s, e].

    The grid starts on the interval's first instant, so a stream that is already sampled
    uniformly from there is used as recorded (interpolation returns its own samples).
    """
    counts = np.floor((ends - starts) / step * (1.0 + 1e-12)).astype(np.int64) + 1
    segment = np.repeat(np.arange(starts.shape[0]), counts)
    k = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    return starts[segment] + k * step


# ------------------------------------------------------------------ constructions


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


def uniform_motions(
    stream: PoseStream,
    starts: np.ndarray,
    ends: np.ndarray,
    period: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """P_ref^-1 P(t_k) on a uniform grid over the support, P_ref = P(starts[0]).

    ``period`` is the grid step (default: the stream's median period). Returns
    (motions, t_k).
    """
    step = period if period is not None else median_period(stream)
    if step <= 0:
        raise DegenerateMotionError(
            f"{stream.name}: at least two poses with distinct stamps are needed"
        )
    grid = uniform_grid(starts, ends, step)
    ref = interpolate_poses(stream.t, stream.poses, starts[:1])[0]
    motions = se3.inverse(ref) @ interpolate_poses(stream.t, stream.poses, grid)
    keep = _not_identity(motions)
    return motions[keep], grid[keep]


def build_motions(
    a: PoseStream,
    b: PoseStream,
    construction: str = DEFAULT_CONSTRUCTION,
    *,
    max_gap_a: float | None = None,
    max_gap_b: float | None = None,
    period_a: float | None = None,
    period_b: float | None = None,
) -> MotionSets:
    """Motion sets from two pose streams over their common time window (no pairing).

    ``max_gap_*`` and ``period_*`` apply to ``"uniform"`` only: the gap length (default
    GAP_FACTOR median periods) and the resampling step (default the median period).
    """
    if construction == "uniform":
        starts, ends = common_support(a, b, max_gap_a, max_gap_b)
        A, t_a = uniform_motions(a, starts, ends, period_a)
        B, t_b = uniform_motions(b, starts, ends, period_b)
        start, end = float(starts[0]), float(ends[-1])
        support = float((ends - starts).sum())
        info: dict[str, object] = {
            "construction": construction,
            "window": [start, end],
            "support_s": support,
            "support_segments": int(starts.shape[0]),
            "excluded_s": end - start - support,
            "period_a": float(period_a or median_period(a)),
            "period_b": float(period_b or median_period(b)),
            "n_a": len(A),
            "n_b": len(B),
        }
        return MotionSets(A, B, info, t_a=t_a, t_b=t_b)
    start, end = common_window(a, b)
    if construction == "reference":
        A = reference_motions(a, start, end)
        B = reference_motions(b, start, end)
    elif construction == "consecutive":
        A = consecutive_motions(a, start, end)
        B = consecutive_motions(b, start, end)
    else:
        raise UsageError(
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


def spread_pair_indices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i < j, pairing each pose with the poses n/2 and n/3 later.

    Indices wrap around, so every pose is used about four times; motions are large (well
    conditioned) and no single pose's noise is shared by all of them.
    """
    if n < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    idx = np.arange(n)
    strides = sorted({max(1, n // 2), max(1, n // 3)})
    first = np.concatenate([idx for _ in strides])
    second = np.concatenate([(idx + s) % n for s in strides])
    lo, hi = np.minimum(first, second), np.maximum(first, second)
    keep = lo != hi
    return lo[keep], hi[keep]


def paired_motions(
    a: PoseStream, b: PoseStream, max_dt: float, construction: str = "reference"
) -> MotionSets:
    """Corresponding motion pairs (A_i, B_i) for kronecker, from streams paired by time.

    ``"reference"``: relative to the first pair; ``"consecutive"``: between consecutive
    pairs; ``"uniform"``: between each pair and the pairs n/2 and n/3 later
    (:func:`spread_pair_indices`), which does not inherit one pose's noise.
    """
    if construction not in CONSTRUCTIONS:
        raise UsageError(
            f"unknown motion construction {construction!r}; "
            f"choose one of {', '.join(CONSTRUCTIONS)}"
        )
    t, poses_a, poses_b, dropped = pair_by_time(a, b, max_dt)
    if len(t) < 3:
        raise SyncError(
            f"only {len(t)} time-aligned pairs between {a.name} and {b.name} within "
            f"{option('max_dt', f'{max_dt:g}')} s; kronecker needs corresponding poses",
            hint=f"raise {option('max_dt')} or use a batch method",
        )
    if construction == "consecutive":
        i, j = np.arange(len(t) - 1), np.arange(1, len(t))
    elif construction == "uniform":
        i, j = spread_pair_indices(len(t))
    else:
        i, j = np.zeros(len(t) - 1, dtype=np.int64), np.arange(1, len(t))
    A = se3.inverse(poses_a[i]) @ poses_a[j]
    B = se3.inverse(poses_b[i]) @ poses_b[j]
    info = {
        "construction": construction,
        "pairs": len(t),
        "pairs_dropped": dropped,
        "max_dt": max_dt,
        "window": [float(t[0]), float(t[-1])],
        "n_a": len(A),
        "n_b": len(B),
    }
    return MotionSets(A, B, info, t_a=t[j], t_b=t[j])


def split_halves(
    a: PoseStream, b: PoseStream
) -> tuple[tuple[PoseStream, PoseStream], tuple[PoseStream, PoseStream], float]:
    """Both streams cut at the middle of their common window, for a stability check.

    Returns ((a_first, b_first), (a_second, b_second), t_middle). Run the same pipeline
    on each half and compare the two X's: their difference shows how well the recording
    determines X, without any ground truth.
    """
    start, end = common_window(a, b)
    middle = 0.5 * (start + end)
    first = (a.window(None, middle), b.window(None, middle))
    second = (a.window(middle, None), b.window(middle, None))
    return first, second, middle

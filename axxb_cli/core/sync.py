"""Clock offset between two pose streams, and time-aligned pairs for correspondence methods.

The hand and the eye are rigidly attached, so at every instant they rotate by the same
angle: with Q(t) = Y^-1 P(t) X, the relative rotation over any interval has the same
angle in both streams whatever X and Y are. The angular speed |omega(t)| is therefore
an X-free signal shared by both streams, and the clock offset is the shift that best
aligns the two angular-speed signals.

:func:`estimate_offset`:

1. both streams' angular speed on a uniform grid (step :data:`GRID_FRACTION` of the
   denser stream's median sample period), from the rotation between the slerp-interpolated
   poses at t - h and t + h (a central difference over ``2 h``; ``h`` defaults to
   :data:`HALF_WINDOW_FACTOR` times the sparser stream's median period, which smooths
   tracker noise). Grid points
   whose window touches a gap (a sample interval longer than ``max_gap``) are masked;
2. the masked normalised cross-correlation (Padfield 2012) of the two signals for every
   integer grid lag at once, by FFT, restricted to lags with enough overlap (and to
   ``|offset - guess| <= max_offset`` when given);
3. sub-sample refinement: a parabola through the peak and its two neighbours.

:func:`refine_offset` then polishes the offset by minimising the rotation residual of
kronecker on the time-aligned pairs (a bounded scalar search around the estimate).

Convention: the offset is **added to B's stamps** (as ``--time-offset``), i.e. a B pose
stamped t_b on B's clock was taken at t_b + offset on A's clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import fft
from scipy.optimize import minimize_scalar

from axxb_cli.core import se3
from axxb_cli.core.interpolate import quaternion_angle_rows, quaternion_rows, slerp_rows_at
from axxb_cli.core.motions import MotionSets, pair_by_time, paired_motions, spread_pair_indices
from axxb_cli.core.solvers import Result, solve
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError, SyncError, option

#: Grid step as a fraction of the denser stream's median sample period.
GRID_FRACTION = 0.5
#: A sample interval longer than this many median periods is a gap (default ``max_gap``).
GAP_FACTOR = 3.0
#: Minimum overlap of the two masked signals, as a fraction of the shorter valid signal.
MIN_OVERLAP_FRACTION = 0.5
#: Default central-difference half window, in multiples of the sparser stream's median
#: period: long enough to average out tracker noise, short against the motion.
HALF_WINDOW_FACTOR = 3.0
#: A lag window of this many seconds around the peak is excluded when looking for a
#: second peak (the ambiguity measure ``second_correlation``).
PEAK_EXCLUSION = 0.5
#: Correlation below which the offset estimate is reported as unreliable.
WEAK_CORRELATION = 0.5
#: A second peak above this fraction of the peak makes the correlation ambiguous.
AMBIGUOUS_FRACTION = 0.9
#: How the ambiguity warning starts (the pipeline checks it on the pairs).
AMBIGUOUS_MESSAGE = "the clock offset is ambiguous"
#: Upper bound on grid points, to keep the FFT small on very long recordings.
MAX_GRID_POINTS = 2_000_000


@dataclass
class OffsetEstimate:
    """A clock offset estimate.

    Attributes:
        offset: seconds to add to B's stamps to put them on A's clock.
        correlation: peak normalised cross-correlation of the angular speeds (-1 .. 1).
        second_correlation: highest correlation at least PEAK_EXCLUSION s from the peak
            (close to ``correlation`` means the peak is ambiguous, e.g. periodic motion).
        overlap: seconds of valid overlap of the two signals at the peak.
        grid_step: the grid step in seconds (the integer-lag resolution before refinement).
        half_window: the central-difference half window ``h`` in seconds.
        method: how the final value was obtained ("xcorr" or "xcorr+residual").
        residual_rad: RMS rotation residual of kronecker on the aligned pairs, when refined.
        warnings: reasons to distrust the estimate.
        second_offset: the offset of the second peak (``second_correlation``), NaN when
            there is none.
    """

    offset: float
    correlation: float
    second_correlation: float
    overlap: float
    grid_step: float
    half_window: float
    method: str = "xcorr"
    residual_rad: float | None = None
    warnings: list[str] = field(default_factory=list)
    second_offset: float = float("nan")

    def as_dict(self) -> dict[str, object]:
        """Plain-Python summary for YAML / JSON output."""
        return {
            "offset_s": float(self.offset),
            "correlation": float(self.correlation),
            "second_correlation": float(self.second_correlation),
            "second_offset_s": float(self.second_offset)
            if np.isfinite(self.second_offset)
            else None,
            "overlap_s": float(self.overlap),
            "grid_step_s": float(self.grid_step),
            "half_window_s": float(self.half_window),
            "method": self.method,
            "residual_rad": None if self.residual_rad is None else float(self.residual_rad),
            "warnings": list(self.warnings),
        }


def median_period(stream: PoseStream) -> float:
    """Median sample interval of a stream (AxxbError for fewer than two samples)."""
    if len(stream) < 2:
        raise SyncError(f"{stream.name}: at least two poses are needed to estimate a clock offset")
    return float(np.median(np.diff(stream.t)))


def shift_stream(stream: PoseStream, offset: float) -> PoseStream:
    """The stream with ``offset`` seconds added to every stamp."""
    return stream.replace(t=stream.t + offset)


def covered(
    stream: PoseStream, t_query: np.ndarray, half_window: float, max_gap: float
) -> np.ndarray:
    """True where [t - h, t + h] lies inside the stream's range and touches no gap.

    A gap is a sample interval longer than ``max_gap``.
    """
    t = stream.t
    t_query = np.asarray(t_query, dtype=np.float64)
    inside = (t_query - half_window >= t[0]) & (t_query + half_window <= t[-1])
    dt = np.diff(t)
    gap = dt > max_gap
    gap_start, gap_end = t[:-1][gap], t[1:][gap]
    # gaps with start < t + h minus gaps with end <= t - h = gaps overlapping the window
    n_started = np.searchsorted(gap_start, t_query + half_window, side="left")
    n_ended = np.searchsorted(gap_end, t_query - half_window, side="right")
    return inside & (n_started - n_ended == 0)


def angular_speed(
    stream: PoseStream, t_grid: np.ndarray, half_window: float, max_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """|omega| (rad/s) at ``t_grid`` by a central difference of slerp-interpolated poses.

    Returns (speed, valid); speed is 0 where not valid.
    """
    valid = covered(stream, t_grid, half_window, max_gap)
    speed = np.zeros(t_grid.shape[0])
    if valid.any():
        # Slerp on the samples' quaternions (converted once, as rows), in blocks: the
        # same angles as slerp-interpolated matrices to round-off, at a fraction of the
        # cost.
        q = quaternion_rows(stream.poses)
        where = np.flatnonzero(valid)
        for lo in range(0, where.size, _SPEED_BLOCK):
            k = where[lo : lo + _SPEED_BLOCK]
            before = slerp_rows_at(stream.t, q, t_grid[k] - half_window)
            after = slerp_rows_at(stream.t, q, t_grid[k] + half_window)
            speed[k] = quaternion_angle_rows(before, after) / (2.0 * half_window)
    return speed, valid


#: Grid points per block of :func:`angular_speed` (bounds its temporaries).
_SPEED_BLOCK = 1 << 15
#: Masks with at most this many runs of valid samples (together) are correlated by
#: running sums instead of FFTs (:func:`masked_ncc`).
MAX_MASK_RUNS = 8


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[start, end) index ranges of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _clipped_range(values: np.ndarray, start: int, count: int, step: int) -> np.ndarray:
    """values[clip(start + step * k, 0, len - 1)] for k = 0 .. count - 1, step +-1, by
    slicing (no gather): the clipped part repeats the end values."""
    if step < 0:  # the same indices in increasing order, read backwards
        return _clipped_range(values, start - (count - 1), count, 1)[::-1]
    last = values.shape[0] - 1
    out = np.empty(count)
    a = min(count, max(0, -start))  # indices below 0
    b = max(a, min(count, last - start + 1))  # indices up to len - 1
    out[:a] = values[0]
    out[a:b] = values[start + a : start + b]
    out[b:] = values[last]
    return out


def _run_sums(x: np.ndarray, starts: np.ndarray, ends: np.ndarray, shifts: range) -> np.ndarray:
    """sum of x[i] over i in [s + shift, e + shift) clipped to x's range, summed over the
    runs [s, e), for every shift of ``shifts`` (a prefix-sum difference per run)."""
    prefix = np.concatenate([[0.0], np.cumsum(x)])
    step = shifts.step
    out = np.zeros(len(shifts))
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        out += _clipped_range(prefix, e + shifts.start, len(shifts), step)
        out -= _clipped_range(prefix, s + shifts.start, len(shifts), step)
    return out


def _mask_sums(
    f: np.ndarray, mf: np.ndarray, g: np.ndarray, mg: np.ndarray, lags: np.ndarray
) -> tuple[np.ndarray, ...] | None:
    """(n, sf, sg, sff, sgg) of :func:`masked_ncc` by running sums when both masks are a
    few runs of ones (the common case: a recording without gaps), else None.

    With g's mask the runs [s, e): sum_n f[n + lag] mg[n] = sum over the runs of
    f[s + lag .. e + lag); with f's runs [s', e'): sum_n mf[n + lag] g[n] = sum of
    g[s' - lag .. e' - lag); the overlap count is the length of [s' - lag, e' - lag)
    intersected with [s, e). The same sums as the FFT correlations, to round-off.
    """
    starts_f, ends_f = _runs(mf)
    starts_g, ends_g = _runs(mg)
    if starts_f.size + starts_g.size > MAX_MASK_RUNS:
        return None
    n = np.zeros(lags.shape[0])
    for sf_, ef_ in zip(starts_f.tolist(), ends_f.tolist(), strict=True):
        for sg_, eg_ in zip(starts_g.tolist(), ends_g.tolist(), strict=True):
            n += np.maximum(0, np.minimum(eg_, ef_ - lags) - np.maximum(sg_, sf_ - lags))
    up = range(int(lags[0]), int(lags[-1]) + 1)
    down = range(-int(lags[0]), -int(lags[-1]) - 1, -1)
    sf = _run_sums(f, starts_g, ends_g, up)
    sff = _run_sums(f * f, starts_g, ends_g, up)
    sg = _run_sums(g, starts_f, ends_f, down)
    sgg = _run_sums(g * g, starts_f, ends_f, down)
    return n, sf, sg, sff, sgg


def masked_ncc(
    f: np.ndarray, mf: np.ndarray, g: np.ndarray, mg: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masked normalised cross-correlation for every integer lag, by FFT.

    ``ncc[k]`` compares f[n + lag[k]] with g[n] over the samples where both masks hold.
    The masks' correlations (overlap counts, masked sums and sums of squares) are
    running sums when the masks are a few runs of ones (:func:`_mask_sums`), FFTs
    otherwise; f against g is always one FFT correlation. Returns (lags, ncc, overlap
    counts).
    """
    mf = mf.astype(np.float64)
    mg = mg.astype(np.float64)
    f = np.where(mf > 0, f, 0.0)
    g = np.where(mg > 0, g, 0.0)

    size = f.shape[0] + g.shape[0] - 1
    n_fft = fft.next_fast_len(size, real=True)
    lags = np.arange(-(g.shape[0] - 1), f.shape[0])

    spectra: dict[tuple[int, bool], np.ndarray] = {}

    def spectrum(x: np.ndarray, reverse: bool) -> np.ndarray:
        key = (id(x), reverse)
        if key not in spectra:
            spectra[key] = fft.rfft(x[::-1] if reverse else x, n_fft)
        return spectra[key]

    def xc(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Full cross-correlation sum_n x[n + lag] y[n], lags -(len(y) - 1) .. len(x) - 1
        (each input's spectrum computed once)."""
        return fft.irfft(spectrum(x, False) * spectrum(y, True), n_fft)[:size]

    sums = _mask_sums(f, mf > 0, g, mg > 0, lags)
    if sums is None:
        ff, gg = f * f, g * g
        n = np.rint(xc(mf, mg))
        sf, sg = xc(f, mg), xc(mf, g)
        sff, sgg = xc(ff, mg), xc(mf, gg)
    else:
        n, sf, sg, sff, sgg = sums
    sfg = xc(f, g)
    spectra.clear()
    safe_n = np.maximum(n, 1.0)
    cov = sfg - sf * sg / safe_n
    var_f = np.maximum(sff - sf * sf / safe_n, 0.0)
    var_g = np.maximum(sgg - sg * sg / safe_n, 0.0)
    denom = np.sqrt(var_f * var_g)
    ncc = np.where((n > 1) & (denom > 0), cov / np.where(denom > 0, denom, 1.0), 0.0)
    return lags, np.clip(ncc, -1.0, 1.0), n


def estimate_offset(
    a: PoseStream,
    b: PoseStream,
    max_offset: float | None = None,
    guess: float = 0.0,
    half_window: float | None = None,
    max_gap: float | None = None,
    grid_step: float | None = None,
) -> OffsetEstimate:
    """Clock offset (added to B's stamps) from the cross-correlation of angular speed.

    Args:
        a, b: the hand and eye streams.
        max_offset: search only |offset - guess| <= max_offset seconds (None: every lag
            with at least MIN_OVERLAP_FRACTION overlap).
        guess: centre of the search window.
        half_window: central-difference half window h (default HALF_WINDOW_FACTOR times the
            larger median period).
        max_gap: sample intervals longer than this are gaps (default GAP_FACTOR times each
            stream's own median period).
        grid_step: correlation grid step (default GRID_FRACTION times the smaller median
            period).

    Raises AxxbError when the streams are too short or barely rotate.
    """
    period_a, period_b = median_period(a), median_period(b)
    h = (
        float(half_window)
        if half_window is not None
        else HALF_WINDOW_FACTOR * max(period_a, period_b)
    )
    step = float(grid_step) if grid_step is not None else GRID_FRACTION * min(period_a, period_b)
    span = max(a.t[-1] - a.t[0], b.t[-1] - b.t[0])
    if span / step > MAX_GRID_POINTS:
        step = span / MAX_GRID_POINTS
    gap_a = float(max_gap) if max_gap is not None else GAP_FACTOR * period_a
    gap_b = float(max_gap) if max_gap is not None else GAP_FACTOR * period_b
    grid_a = a.t[0] + step * np.arange(int(np.floor((a.t[-1] - a.t[0]) / step)) + 1)
    grid_b = b.t[0] + step * np.arange(int(np.floor((b.t[-1] - b.t[0]) / step)) + 1)
    f, mf = angular_speed(a, grid_a, h, gap_a)
    g, mg = angular_speed(b, grid_b, h, gap_b)
    for stream, valid, speed in ((a, mf, f), (b, mg, g)):
        if valid.sum() < 10:
            raise SyncError(
                f"{stream.name}: too few gap-free samples to estimate the clock offset",
                hint=f"pass {option('time_offset')} instead",
            )
        if np.ptp(speed[valid]) <= 1e-9:
            raise SyncError(
                f"{stream.name}: the stream does not rotate, so its clock offset cannot be "
                "estimated from angular speed",
                hint=f"pass {option('time_offset')} instead",
            )
    lags, ncc, overlap = masked_ncc(f, mf, g, mg)
    # f[n + lag] vs g[n]: A time grid_a[0] + (n + lag) step == B time grid_b[0] + n step + offset
    offsets = grid_a[0] - grid_b[0] + lags * step
    min_overlap = MIN_OVERLAP_FRACTION * min(mf.sum(), mg.sum())
    allowed = overlap >= min_overlap
    if max_offset is not None:
        allowed &= np.abs(offsets - guess) <= max_offset
    if not allowed.any():
        raise SyncError(
            f"{a.name} and {b.name}: no clock offset within the search range gives enough "
            "overlap of the two streams",
            hint=f"widen the search or pass {option('time_offset')}",
        )
    score = np.where(allowed, ncc, -np.inf)
    k = int(np.argmax(score))
    peak = float(ncc[k])
    delta = 0.0
    if 0 < k < len(score) - 1 and np.isfinite(score[k - 1]) and np.isfinite(score[k + 1]):
        y0, y1, y2 = score[k - 1], score[k], score[k + 1]
        curvature = y0 - 2.0 * y1 + y2
        if curvature < 0:
            delta = float(np.clip(0.5 * (y0 - y2) / curvature, -0.5, 0.5))
    offset = float(offsets[k] + delta * step)
    far = allowed & (np.abs(offsets - offsets[k]) > PEAK_EXCLUSION)
    second = float(ncc[far].max()) if far.any() else float("nan")
    second_offset = float(offsets[np.argmax(np.where(far, ncc, -np.inf))]) if far.any() else second
    warnings: list[str] = []
    if peak < WEAK_CORRELATION:
        warnings.append(
            f"the angular speeds of the two streams correlate weakly (peak {peak:.2f}); "
            "the clock offset may be wrong: check the result or pass --time-offset (time_offset)"
        )
    if np.isfinite(second) and second > AMBIGUOUS_FRACTION * peak:
        warnings.append(
            f"{AMBIGUOUS_MESSAGE}: another offset, {second_offset:+.3f} s, correlates almost "
            f"as well ({second:.2f} vs {peak:.2f} at {offset:+.3f} s); the motion may be periodic"
        )
    return OffsetEstimate(
        offset=offset,
        correlation=peak,
        second_correlation=second,
        overlap=float(overlap[k] * step),
        grid_step=step,
        half_window=h,
        warnings=warnings,
        second_offset=second_offset,
    )


def aligned_pairs(
    a: PoseStream, b: PoseStream, offset: float, max_dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Poses of both streams at common instants after shifting B by ``offset``.

    Returns (t on A's clock, poses_a, poses_b, n_dropped) as
    :func:`axxb_cli.core.motions.pair_by_time` does.
    """
    return pair_by_time(a, shift_stream(b, offset), max_dt)


def paired_spread_motions(
    poses_a: np.ndarray, poses_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding motions A = P_i^-1 P_j, B = Q_i^-1 Q_j over spread index pairs.

    See :func:`axxb_cli.core.motions.spread_pair_indices`.
    """
    i, j = spread_pair_indices(poses_a.shape[0])
    A = se3.inverse(poses_a[i]) @ poses_a[j]
    B = se3.inverse(poses_b[i]) @ poses_b[j]
    return A, B


def kronecker_residual(poses_a: np.ndarray, poses_b: np.ndarray) -> tuple[np.ndarray, float]:
    """kronecker's X on spread motions of aligned poses, and its RMS rotation residual (rad)."""
    A, B = paired_spread_motions(poses_a, poses_b)
    result = solve(A, B, "kronecker")
    return result.X, float(result.metrics["rotation_residual_rad"])


#: At most this many time-aligned pairs enter each cost evaluation of :func:`refine_offset`.
MAX_FIT_PAIRS = 4000


def _thin_sparser(a: PoseStream, b: PoseStream, limit: int) -> tuple[PoseStream, PoseStream]:
    """Keep every k-th sample of the sparser stream so that it has at most ``limit``."""
    sparse_is_a = len(a) <= len(b)
    sparse = a if sparse_is_a else b
    step = -(-len(sparse) // limit)
    if step <= 1:
        return a, b
    thinned = sparse.replace(t=sparse.t[::step], poses=sparse.poses[::step])
    return (thinned, b) if sparse_is_a else (a, thinned)


#: Pairs (fewer than this) that cannot fix a residual.
MIN_PAIRS = 10
#: The refinement's cost where too few pairs form: worse than any residual (<= pi).
NO_PAIRS_COST = 10.0


def pair_residual(
    a: PoseStream,
    b: PoseStream,
    offset: float,
    max_dt: float,
    max_pairs: int | None = MAX_FIT_PAIRS,
) -> float:
    """kronecker's RMS rotation residual (rad) on the pairs after shifting B by ``offset``.

    Pairs are made at the sparser stream's stamps, thinned to at most ``max_pairs``
    (every k-th sample, :func:`_thin_sparser`; None: all of them), the same pairs for
    every offset and for every caller (the refinement, the residual without a shift, the
    second peak's), so that their residuals compare like with like and the cost does not
    grow with the recording. Infinite when fewer than MIN_PAIRS pairs form or kronecker
    refuses them.
    """
    if max_pairs is not None:
        a, b = _thin_sparser(a, b, max_pairs)
    try:
        _, poses_a, poses_b, _ = aligned_pairs(a, b, offset, max_dt)
        if poses_a.shape[0] < MIN_PAIRS:
            return np.inf
        return kronecker_residual(poses_a, poses_b)[1]
    except AxxbError:
        return np.inf


def refine_offset(
    a: PoseStream,
    b: PoseStream,
    estimate: OffsetEstimate,
    max_dt: float | None = None,
    search: float | None = None,
) -> OffsetEstimate:
    """Polish an offset by minimising kronecker's rotation residual on the aligned pairs.

    A bounded scalar search over ``estimate.offset +- search`` (default two grid steps
    plus the half window). The residual is smallest when the pairs correspond, because
    a wrong offset pairs poses taken at different instants.
    """
    gap = max_dt if max_dt is not None else GAP_FACTOR * max(median_period(a), median_period(b))
    width = search if search is not None else 2.0 * estimate.grid_step + estimate.half_window
    # Pairs are made at the sparser stream's stamps; a few thousand of them fix the
    # residual's minimum as well as all of them, so long recordings are thinned.
    fit_a, fit_b = _thin_sparser(a, b, MAX_FIT_PAIRS)

    def cost(offset: float) -> float:
        return min(pair_residual(fit_a, fit_b, offset, gap), NO_PAIRS_COST)

    lo, hi = estimate.offset - width, estimate.offset + width
    best = minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-4})
    refined = float(best.x)
    start_cost = cost(estimate.offset)
    if best.fun > start_cost:
        refined, residual = estimate.offset, start_cost
    else:
        residual = float(best.fun)
    out = OffsetEstimate(**{**estimate.__dict__, "warnings": list(estimate.warnings)})
    out.offset = refined
    out.method = "xcorr+residual"
    out.residual_rad = residual if residual < NO_PAIRS_COST else None
    return out


@dataclass
class AutoOffset:
    """The outcome of :func:`auto_offset`: the estimate and whether it is worth applying."""

    estimate: OffsetEstimate
    residual_without_rad: float  # pair residual with no shift (inf without pairs)
    applied: bool

    @property
    def offset(self) -> float:
        """The offset to add to B's stamps: the estimate's when applied, else 0."""
        return float(self.estimate.offset) if self.applied else 0.0


def auto_offset(a: PoseStream, b: PoseStream, max_dt: float) -> AutoOffset:
    """Estimate the clock offset (:func:`estimate_offset`, :func:`refine_offset`) and decide.

    The offset is applied only when its time-aligned pairs fit better (kronecker's
    rotation residual) than the pairs made without a shift; a periodic or weakly
    correlated motion can put the correlation peak at a wrong lag, and the pairs tell.
    Raises AxxbError when no offset can be estimated at all.
    """
    estimate = refine_offset(a, b, estimate_offset(a, b), max_dt)
    at_zero = pair_residual(a, b, 0.0, max_dt)
    residual = estimate.residual_rad
    applied = residual is not None and (not np.isfinite(at_zero) or residual < at_zero)
    return AutoOffset(estimate, float(at_zero), bool(applied))


# --------------------------------------------------------------------------- trajectories

#: Lag (in samples) of the trajectory test.
TRAJECTORY_LAG = 4
#: Minimum growth of the median distance from lag 1 to TRAJECTORY_LAG for a trajectory.
TRAJECTORY_GROWTH = 1.5
#: Fewer samples than this are never judged a trajectory.
MIN_TRAJECTORY_SAMPLES = 10


def trajectory_growth(stream: PoseStream) -> float:
    """How much farther apart poses TRAJECTORY_LAG samples apart are than consecutive ones.

    The larger of the rotation and the translation ratio of medians: about
    TRAJECTORY_LAG for a dense smooth trajectory, 2-4 on the ETH recordings, 1.0 for
    independent draws (the paper's generators). NaN when the stream is too short or does
    not move at all.
    """
    if len(stream) < MIN_TRAJECTORY_SAMPLES:
        return float("nan")
    # rotation angles from the quaternions (shared with the outlier test and the sync
    # inside pipeline.prepare), equal to those of R_i^T R_i+k to round-off
    q = quaternion_rows(stream.poses)
    positions = stream.poses[:, :3, 3]
    ratios = []
    for distance in (
        lambda k: quaternion_angle_rows(q[:, :-k], q[:, k:]),
        lambda k: np.linalg.norm(positions[k:] - positions[:-k], axis=1),
    ):
        step = float(np.median(distance(1)))
        if step > 0:
            ratios.append(float(np.median(distance(TRAJECTORY_LAG))) / step)
    return max(ratios) if ratios else float("nan")


def not_a_trajectory(stream: PoseStream) -> str | None:
    """Why the stream is not a sampled trajectory, or None when it is one.

    Angular-speed correlation (this module) and neighbour predictions
    (:mod:`axxb_cli.core.robust`) mean something only on poses taken densely along a
    continuous motion.
    """
    if len(stream) < MIN_TRAJECTORY_SAMPLES:
        return f"{stream.name} has only {len(stream)} poses"
    growth = trajectory_growth(stream)
    if not np.isfinite(growth):
        return f"{stream.name} does not move"
    if growth < TRAJECTORY_GROWTH:
        return (
            f"{stream.name} is not a sampled trajectory (poses {TRAJECTORY_LAG} samples apart "
            f"are {growth:.2f} times as far apart as consecutive ones, < {TRAJECTORY_GROWTH:g}: "
            "independent draws)"
        )
    return None


@dataclass
class AlignedSolution:
    """The time-aligned correspondence answer: offset, pairs and the solver's result."""

    offset: OffsetEstimate
    result: Result
    motions: MotionSets

    def as_dict(self) -> dict[str, object]:
        """Plain-Python summary (offset, pairs made / dropped) for YAML / JSON output."""
        return {
            "offset": self.offset.as_dict(),
            "method": self.result.method,
            "construction": self.motions.info.get("construction"),
            "pairs": self.motions.info.get("pairs"),
            "pairs_dropped": self.motions.info.get("pairs_dropped"),
            "max_dt_s": self.motions.info.get("max_dt"),
        }


def default_max_dt(a: PoseStream, b: PoseStream) -> float:
    """Pairing tolerance: GAP_FACTOR times the denser stream's median period."""
    return GAP_FACTOR * min(median_period(a), median_period(b))


def time_aligned_solution(
    a: PoseStream,
    b: PoseStream,
    offset: float | None = None,
    max_dt: float | None = None,
    method: str = "kronecker",
    construction: str = "uniform",
    refine: bool = True,
) -> AlignedSolution:
    """Estimate the clock offset (unless given), pair the streams and solve with pairs.

    ``offset=None``: :func:`estimate_offset` and, with ``refine``, :func:`refine_offset`.
    A given offset is used as is (``method`` "given"). ``construction`` is passed to
    :func:`axxb_cli.core.motions.paired_motions` ("uniform": spread pairs).
    """
    if offset is None:
        estimate = estimate_offset(a, b)
        if refine:
            estimate = refine_offset(a, b, estimate, max_dt)
    else:
        estimate = OffsetEstimate(
            offset=float(offset),
            correlation=float("nan"),
            second_correlation=float("nan"),
            overlap=float("nan"),
            grid_step=float("nan"),
            half_window=float("nan"),
            method="given",
        )
    gap = max_dt if max_dt is not None else default_max_dt(a, b)
    sets = paired_motions(a, shift_stream(b, estimate.offset), gap, construction)
    result = solve(sets.A, sets.B, method)
    return AlignedSolution(estimate, result, sets)

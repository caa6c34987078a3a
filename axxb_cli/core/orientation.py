"""Which way round are the poses? The four inversion choices tested on the data.

A pose stream can hold the pose of the body in its frame or the inverse (a marker
detector reports the target in the camera, where the eye stream needs the camera in the
target). Forgetting an inversion gives a wrong X without any solver noticing: with
motions relative to one reference pose, a stream inverted by mistake is conjugate to the
*inverse* motions, whose covariance (Eq. 18) is the same, so only the means (Eq. 17)
differ, and little (docs/troubleshooting.md).

The decisive test uses the time-aligned pairs (P_i, Q_i) (after the clock sync): for each
choice (P or P^-1, Q or Q^-1), the median rotation residual of A X = X B over the spread
motions P_i^-1 P_j, Q_i^-1 Q_j with kronecker's X (:func:`median_pair_residual`). Corresponding
motions of the right choice fit A X = X B up to the noise; the wrong ones do not fit any X,
because a motion of an inverted stream is seen in the moving frame where the other is
seen in the fixed one.

The four choices form two classes that fit exactly alike: inverting *both* streams turns
Q = Y P X into Q^-1 = X^-1 P^-1 Y^-1, again of the form Q' = Y' P' X' (with X' = Y^-1): the
data cannot tell eye-in-hand from the dual problem. So the test tells whether the *parity*
of the inversions is right; which of the two fixes (flip A or flip B) is meant is a matter
of what X should be (:func:`preferred_fix`).

Streams that cannot be paired (independent draws, too few pairs) get the X-free fallback:
the batch method on each choice's motion sets, scored by the rotation residual of Eq. (17)
(the only part that differs between the classes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError

#: (flip A, flip B) relative to the streams as given, in report order.
FLIPS: tuple[tuple[bool, bool], ...] = ((False, False), (False, True), (True, False), (True, True))
#: The given choice is called a mistake when its residual is more than this many times the
#: best other choice's. Measured on the realistic recordings (tests/recordings.py: noise
#: 0.25 deg per detection, outliers kept; seeds 0-9, eye-in-hand and eye-to-hand;
#: ``python tests/measure_silent_mistakes.py orientation 0 10``): the right parity's median
#: pair residual is 0.53-0.58 deg, the wrong one's 7.1-23.7 deg, so the ratio given/other
#: is <= 0.08 with the right flags and >= 12.8 with a forgotten one. On the ETH PrimeSense
#: recording: 1.23 vs 11.2 deg (ratio 9). 4 sits between, with a margin on both sides.
MISTAKE_RATIO = 4.0
#: ... and more than this much worse in absolute terms (rad): below it both choices fit
#: within the noise of good trackers, and the motions cannot tell (small rotations).
MISTAKE_MIN_DIFFERENCE = math.radians(1.0)
#: Fewer time-aligned pairs than this: the unpaired fallback.
MIN_PAIRS = 20
#: At most this many pairs enter each choice's residual (the sparser stream is thinned).
MAX_PAIRS = 2000


@dataclass
class OrientationTest:
    """The outcome of :func:`check_orientation`.

    Attributes:
        basis: ``pairs`` (time-aligned pairs, kronecker residual) or ``motions`` (the
            unpaired fallback, Eq. 17 rotation residual of the batch method).
        residuals: (flip A, flip B) -> residual (rad) of that choice; inf when it could
            not be solved.
        n_pairs: time-aligned pairs used (``pairs`` basis), else 0.
        reason: why the fallback was used, or None.
    """

    basis: str
    residuals: dict[tuple[bool, bool], float]
    n_pairs: int = 0
    reason: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def given(self) -> float:
        """The residual of the streams as given."""
        return self.residuals[(False, False)]

    @property
    def best_flip(self) -> tuple[bool, bool]:
        """The flip of the other parity class with the smaller residual (one stream)."""
        return min(((False, True), (True, False)), key=lambda f: self.residuals[f])

    @property
    def best_other(self) -> float:
        """The better residual of the other parity class (one stream flipped)."""
        return self.residuals[self.best_flip]

    @property
    def mistaken(self) -> bool:
        """True when flipping one stream fits much better than the streams as given."""
        return _much_worse(self.given, self.best_other)

    @property
    def confirmed(self) -> bool:
        """True when the streams as given fit much better than flipping one (the mirror
        of :attr:`mistaken`): the parity is right and the data say so."""
        return _much_worse(self.best_other, self.given)


def _much_worse(residual: float, than: float) -> bool:
    """True when ``residual`` is much worse than ``than`` (by :data:`MISTAKE_RATIO` and
    :data:`MISTAKE_MIN_DIFFERENCE`); an infinite ``than`` is never beaten, an infinite
    ``residual`` always loses to a finite one."""
    if not math.isfinite(than):
        return False
    if not math.isfinite(residual):
        return True
    return residual > MISTAKE_RATIO * than and residual - than > MISTAKE_MIN_DIFFERENCE


def _flipped(stream: PoseStream, flip: bool) -> PoseStream:
    from axxb_cli.core.motions import invert_stream

    return invert_stream(stream) if flip else stream


def pair_residuals(
    a: PoseStream, b: PoseStream, max_dt: float
) -> tuple[dict[tuple[bool, bool], float], int]:
    """The median pair residual (:func:`median_pair_residual`, rad) per flip.

    The pairs are made once (B already on A's clock); inverting a pose commutes with
    interpolating it, so each choice inverts the paired poses. Raises AxxbError when
    fewer than :data:`MIN_PAIRS` pairs form.
    """
    from axxb_cli.core import se3
    from axxb_cli.core.motions import pair_by_time
    from axxb_cli.core.sync import _thin_sparser

    fit_a, fit_b = _thin_sparser(a, b, MAX_PAIRS)
    _, poses_a, poses_b, _ = pair_by_time(fit_a, fit_b, max_dt)
    n = int(poses_a.shape[0])
    if n < MIN_PAIRS:
        raise AxxbError(f"only {n} time-aligned pairs within {max_dt:g} s")
    inverse = {"a": se3.inverse(poses_a), "b": se3.inverse(poses_b)}
    out: dict[tuple[bool, bool], float] = {}
    for flip_a, flip_b in FLIPS:
        try:
            out[(flip_a, flip_b)] = median_pair_residual(
                inverse["a"] if flip_a else poses_a, inverse["b"] if flip_b else poses_b
            )
        except AxxbError:
            out[(flip_a, flip_b)] = math.inf
    return out, n


def median_pair_residual(poses_a: np.ndarray, poses_b: np.ndarray) -> float:
    """Median rotation residual (rad) of A_k X = X B_k over spread motions of aligned
    poses, X from kronecker: the median, unlike the RMS, ignores a few gross outliers
    (detections kept with ``robust=False``)."""
    from axxb_cli.core import se3
    from axxb_cli.core.solvers import solve
    from axxb_cli.core.sync import paired_spread_motions

    A, B = paired_spread_motions(poses_a, poses_b)
    R = solve(A, B, "kronecker").X[:3, :3]
    left = A[:, :3, :3] @ R
    right = R @ B[:, :3, :3]
    return float(np.median(se3.rotation_angle(np.swapaxes(left, 1, 2) @ right)))


def motion_residuals(
    a: PoseStream, b: PoseStream, construction: str, fit: str
) -> dict[tuple[bool, bool], float]:
    """The X-free fallback: the batch method's Eq. (17) rotation residual per flip."""
    from axxb_cli.core.motions import build_motions
    from axxb_cli.core.solvers import solve

    out: dict[tuple[bool, bool], float] = {}
    for flip_a, flip_b in FLIPS:
        try:
            sets = build_motions(_flipped(a, flip_a), _flipped(b, flip_b), construction)
            result = solve(sets.A, sets.B, "batch", fit)
            out[(flip_a, flip_b)] = float(result.metrics["rotation_residual_rad"])
        except AxxbError:
            out[(flip_a, flip_b)] = math.inf
    return out


def check_orientation(
    a: PoseStream,
    b: PoseStream,
    max_dt: float,
    paired: bool = True,
    construction: str = "uniform",
    fit: str = "likelihood",
) -> OrientationTest:
    """Residuals of the four inversion choices of two pose streams (module docstring).

    ``a``, ``b``: the streams as the pipeline has them (inversions as given applied,
    outliers removed, B on A's clock). ``paired``: whether the streams are sampled
    trajectories that time-aligned pairs can be made of; otherwise, or when too few pairs
    form, the unpaired fallback is used.
    """
    reason = None if paired else "the streams are not sampled trajectories"
    if paired:
        try:
            residuals, n = pair_residuals(a, b, max_dt)
            return OrientationTest("pairs", residuals, n_pairs=n)
        except AxxbError as err:
            reason = " ".join(str(err).split())
    return OrientationTest("motions", motion_residuals(a, b, construction, fit), reason=reason)


# --------------------------------------------------------------------------- which fix

#: Substrings of a frame name that mark a camera (a detector's ``header.frame_id``).
CAMERA_WORDS = ("camera", "optical", "cam_", "_cam")


def looks_like_camera(frame: str | None) -> bool:
    """Whether a frame name names a camera (``camera_color_optical_frame``, ``cam_0``)."""
    if not frame:
        return False
    name = frame.lower()
    return any(word in name for word in CAMERA_WORDS) or name in ("cam", "camera")


def preferred_fix(given: tuple[bool, bool], b_reference: str | None) -> tuple[bool, bool]:
    """The flip (of A, of B) that fixes a wrong parity, of the two that fit alike.

    Flip B, unless B is already inverted and was given in a camera frame (a detector's
    output, ``header.frame_id`` a camera): a detector's poses are always inverted
    (conventions.md: eye-in-hand and eye-to-hand both take ``--invert-b`` on them), so
    then the missing inversion is A's (eye-to-hand). ``given``: (invert_a, invert_b);
    ``b_reference``: B's frame as read (its ``frame_id``), before any inversion.
    """
    if given[1] and looks_like_camera(b_reference):
        return (True, False)
    return (False, True)


def residuals_as_choices(
    test: OrientationTest, given: tuple[bool, bool]
) -> dict[tuple[bool, bool], float]:
    """The residuals keyed by the absolute choice (invert_a, invert_b)."""
    return {
        (given[0] != flip_a, given[1] != flip_b): value
        for (flip_a, flip_b), value in test.residuals.items()
    }


def finite_or_none(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


# --------------------------------------------------------------------------- quaternion order

#: The component orders a CSV quaternion may be stored in, and the roll (``numpy.roll`` of
#: the x y z w components) that turns a quaternion read in the other order into one read in
#: this order: a file holding w x y z read as x y z w gives q_read = roll(q, +1), undone by
#: roll -1; a file holding x y z w read as w x y z the reverse.
QUAT_ORDER_ROLLS: dict[str, int] = {"wxyz": -1, "xyzw": 1}
#: The quaternions as read are called misread when the best inversion choice of another
#: component order fits the translations of A X = X B (median |residual| over the motions'
#: median translation) this many times better. A permuted quaternion is an odd permutation
#: of its components: its rotation is c1 R^T c2 for constant c1, c2, so on rotations alone it
#: looks exactly like a forgotten inversion; only the translations tell. Measured on the
#: realistic recordings (tests/recordings.py, seeds 0-5, both setups, one stream misread;
#: ``python tests/measure_silent_mistakes.py quat 0 6``): the right reading's relative
#: translation residual is 0.014-0.074, every wrong reading's 0.25 or more; the ratio as
#: read / best other is <= 0.17 when read right and >= 4.9 when misread. 3 sits between.
QUAT_MISTAKE_RATIO = 3.0
#: ... and worse by at least this much (relative translation residual).
QUAT_MIN_DIFFERENCE = 0.1


def _roll_rotations(poses: np.ndarray, shift: int) -> np.ndarray:
    """The poses with each rotation's x y z w quaternion rolled by ``shift``."""
    from scipy.spatial.transform import Rotation

    if shift == 0:
        return poses
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    out = poses.copy()
    out[:, :3, :3] = Rotation.from_quat(np.roll(q, shift, axis=1)).as_matrix()
    return out


def pair_fit(poses_a: np.ndarray, poses_b: np.ndarray) -> tuple[float, float]:
    """(median rotation residual (rad), median relative translation residual) of
    A_k X = X B_k over spread motions of aligned poses, X from kronecker. The translation
    residual |R_A t_X + t_A - R_X t_B - t_X| is divided by the median |t_A|."""
    from axxb_cli.core import se3
    from axxb_cli.core.solvers import solve
    from axxb_cli.core.sync import paired_spread_motions

    A, B = paired_spread_motions(poses_a, poses_b)
    X = solve(A, B, "kronecker").X
    R, t = X[:3, :3], X[:3, 3]
    left = A[:, :3, :3] @ R
    right = R @ B[:, :3, :3]
    rotation = float(np.median(se3.rotation_angle(np.swapaxes(left, 1, 2) @ right)))
    residual = A[:, :3, :3] @ t + A[:, :3, 3] - B[:, :3, 3] @ R.T - t
    scale = float(np.median(np.linalg.norm(A[:, :3, 3], axis=1)))
    if not (scale > 0.0 and math.isfinite(scale)):
        return rotation, math.inf
    return rotation, float(np.median(np.linalg.norm(residual, axis=1))) / scale


@dataclass
class QuatReading:
    """One reading of the quaternions: its best inversion flip and that flip's fit."""

    orders: tuple[str | None, str | None]
    flip: tuple[bool, bool]
    rotation: float
    translation: float


@dataclass
class QuatOrderTest:
    """The outcome of :func:`check_quat_order`: the readings tried, the one as read first."""

    readings: list[QuatReading]

    @property
    def given(self) -> QuatReading:
        return self.readings[0]

    @property
    def best(self) -> QuatReading:
        return min(self.readings[1:], key=lambda r: r.translation)

    @property
    def mistaken(self) -> bool:
        """True when another component order fits the translations far better (and the
        rotations no worse than noise)."""
        if len(self.readings) < 2:
            return False
        given, best = self.given, self.best
        if not math.isfinite(best.translation):
            return False
        rotation_ok = best.rotation <= MISTAKE_RATIO * given.rotation + MISTAKE_MIN_DIFFERENCE
        if not math.isfinite(given.translation):
            return rotation_ok
        return (
            rotation_ok
            and given.translation > QUAT_MISTAKE_RATIO * best.translation
            and given.translation - best.translation > QUAT_MIN_DIFFERENCE
        )


def check_quat_order(
    a: PoseStream,
    b: PoseStream,
    max_dt: float,
    inverted: tuple[bool, bool],
    csv: tuple[bool, bool],
) -> QuatOrderTest:
    """The time-aligned pairs' fit with each stream's quaternions read in another order.

    ``a``, ``b``: the streams as the pipeline has them (the inversions ``inverted`` applied,
    B on A's clock); ``csv``: which streams are CSV quaternion rows (only those are
    reinterpreted). Each reading undoes the given inversion, rolls the quaternions
    (:data:`QUAT_ORDER_ROLLS`), applies the inversion again and takes the best of the four
    flips by rotation, then scores it by translation (:func:`pair_fit`). Raises AxxbError
    when fewer than :data:`MIN_PAIRS` pairs form.
    """
    from axxb_cli.core import se3
    from axxb_cli.core.motions import pair_by_time
    from axxb_cli.core.sync import _thin_sparser

    fit_a, fit_b = _thin_sparser(a, b, MAX_PAIRS)
    _, poses_a, poses_b, _ = pair_by_time(fit_a, fit_b, max_dt)
    if int(poses_a.shape[0]) < MIN_PAIRS:
        raise AxxbError(f"only {poses_a.shape[0]} time-aligned pairs within {max_dt:g} s")
    raw = [
        se3.inverse(p) if inv else p for p, inv in zip((poses_a, poses_b), inverted, strict=True)
    ]
    options: list[list[str | None]] = [
        [None, *(QUAT_ORDER_ROLLS if is_csv else ())] for is_csv in csv
    ]
    readings = []
    for order_a in options[0]:
        for order_b in options[1]:
            streams = []
            for poses, order, inv in zip(raw, (order_a, order_b), inverted, strict=True):
                rolled = _roll_rotations(poses, QUAT_ORDER_ROLLS[order] if order else 0)
                streams.append(se3.inverse(rolled) if inv else rolled)
            best: QuatReading | None = None
            for flip in FLIPS:
                pa = se3.inverse(streams[0]) if flip[0] else streams[0]
                pb = se3.inverse(streams[1]) if flip[1] else streams[1]
                try:
                    rotation, translation = pair_fit(pa, pb)
                except AxxbError:
                    continue
                if best is None or rotation < best.rotation:
                    best = QuatReading((order_a, order_b), flip, rotation, translation)
            none = QuatReading((order_a, order_b), (False, False), math.inf, math.inf)
            readings.append(best or none)
    return QuatOrderTest(readings)

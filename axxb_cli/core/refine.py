"""Nonlinear least-squares refinement of paired hand-eye answers on SE(3).

Three problems, one engine (``scipy.optimize.least_squares``, trust-region reflective):

- :func:`refine_motions`: X from paired motions, residual of ``A_i X`` against ``X B_i``;
- :func:`refine_poses`: X and Y from paired absolute poses, residual of ``P_i X`` against
  ``Y Q_i`` (station data, or streams already paired in time);
- :func:`refine_streams`: X, Y and the clock offset from two sampled pose trajectories
  ``(t_a, P)`` and ``(t_b, Q)``: at one stream's stamps the other (by default the smoother
  one) is interpolated (slerp / linear, :func:`axxb_cli.core.interpolate.interpolate_poses`)
  at the shifted instants, and the offset is a free parameter, as in ETH's
  hand_eye_calibration batch optimiser (there with splines).

Residuals and weighting. Each sample i gives a rotation residual r_i (the rotation vector
of the residual transform ``(Y Q_i)^-1 P_i X`` or ``(X B_i)^-1 A_i X``, radians) and a
translation residual s_i (``t(P_i X) - t(Y Q_i)`` or ``t(A_i X) - t(X B_i)``, length units).
They are divided by robust noise scales ``sigma_r = 1.4826 median |r_ik|`` and
``sigma_t = 1.4826 median |s_ik|`` (the MAD about zero of the components), so that the
problem is unitless: scaling all lengths by k scales t_X, t_Y by k and changes nothing
else. The scales are floored at 1e-12 rad and 1e-12 times the translation spread of the
data (exact data). The robust loss (``"huber"`` by default, ``"cauchy"``, ``"soft_l1"``
or ``"linear"``) is applied per residual component with ``f_scale`` :data:`F_SCALE` in
units of sigma. The noise scales are re-estimated after each pass and the fit repeated
until they settle (at most :data:`MAX_PASSES` passes), so a poor start (wrong offset, a
closed-form X) does not leave inflated scales behind.

Parameters. ``X = X0 exp(dx)``, ``Y = Y0 exp(dy)`` (right perturbations, twists (omega, v)),
``offset = offset0 + u T`` with T the interpolated stream's median period; the offset is
bounded to ``offset0 +- max_shift``.

Offset convention (as axxb_cli.core.sync and ``--time-offset``): the offset is **added to
B's stamps**, i.e. a B pose stamped t_b was taken at t_b + offset on A's clock.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.robotworld import y_from_x

__all__ = [
    "F_SCALE",
    "LOSSES",
    "MAX_PASSES",
    "Refinement",
    "refine_motions",
    "refine_poses",
    "refine_streams",
    "robust_sigma",
    "roughness",
]

#: Robust-loss thresholds in units of the noise scale. Huber at 3 sigma leaves 99.7 % of
#: Gaussian components in its quadratic part (on simulated recordings the textbook 1.345
#: cost about 10 % in X's error against plain least squares) and still grows only
#: linearly for gross errors; Cauchy at 2.385 is its usual 95 %-efficiency constant.
F_SCALE = {"huber": 3.0, "cauchy": 2.385, "soft_l1": 3.0, "linear": 1.0}
LOSSES = tuple(F_SCALE)
#: At most this many fit passes (each re-estimating the noise scales first).
MAX_PASSES = 4
#: A pass changes the noise scales by less than this fraction: stop.
SIGMA_SETTLED = 0.05
#: Noise-scale floors: rotation (rad), translation (times the data's translation spread).
SIGMA_FLOOR_ROT = 1e-12
SIGMA_FLOOR_TRANS = 1e-12
#: Default bound on the offset change, in multiples of the sparser stream's median period.
MAX_SHIFT_PERIODS = 10.0
#: A sample interval longer than this many median periods of the interpolated stream is a gap.
GAP_FACTOR = 3.0
#: At most this many samples enter :func:`refine_streams` (evenly thinned).
MAX_SAMPLES = 1500


@dataclass
class Refinement:
    """A refined answer.

    Attributes:
        X: (4, 4) the eye in the hand frame.
        Y: (4, 4) B's reference frame in A's (None for :func:`refine_motions`).
        offset: seconds added to B's stamps (0.0 unless estimated by :func:`refine_streams`).
        rotation_residual_rad: (n,) per-sample rotation residual angle at the answer.
        translation_residual: (n,) per-sample translation residual norm (length units).
        sigma_rotation_rad: the robust rotation noise scale (per component) used last.
        sigma_translation: the robust translation noise scale (per component) used last.
        cost: final robust cost ``1/2 sum rho((r / sigma)^2)`` in the last pass's scales.
        initial_cost: the same cost at the start, with the same scales.
        success: True when the optimiser converged (scipy's status > 0) and all is finite.
        message: the optimiser's message of the last pass.
        nfev: residual evaluations over all passes.
        passes: fit passes run.
        stamps: (n,) the samples' stamps on A's clock (:func:`refine_streams`), else None.
        offset_at_bound: True when the offset ended on its bound (max_shift too small).
    """

    X: np.ndarray
    Y: np.ndarray | None
    offset: float
    rotation_residual_rad: np.ndarray
    translation_residual: np.ndarray
    sigma_rotation_rad: float
    sigma_translation: float
    cost: float
    initial_cost: float
    success: bool
    message: str
    nfev: int
    passes: int
    stamps: np.ndarray | None = None
    offset_at_bound: bool = False
    info: dict[str, object] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.rotation_residual_rad.shape[0])


@dataclass
class _FitInfo:
    sigma_r: float
    sigma_t: float
    cost: float
    initial_cost: float
    success: bool
    message: str
    nfev: int
    passes: int
    active_mask: np.ndarray

    def fields(self) -> dict[str, object]:
        """The Refinement fields these fill."""
        return {
            "sigma_rotation_rad": self.sigma_r,
            "sigma_translation": self.sigma_t,
            "cost": self.cost,
            "initial_cost": self.initial_cost,
            "success": self.success,
            "message": self.message,
            "nfev": self.nfev,
            "passes": self.passes,
        }


def robust_sigma(components: np.ndarray) -> float:
    """1.4826 median |c|: the MAD about zero, a Gaussian-consistent scale of residuals."""
    components = np.asarray(components, dtype=np.float64)
    if components.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(components)))


def _check_loss(loss: str) -> None:
    if loss not in F_SCALE:
        raise ValueError(f"unknown loss {loss!r}; choose one of {', '.join(LOSSES)}")


Residuals = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _fit(
    residuals: Residuals,
    n_params: int,
    loss: str,
    trans_spread: float,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    diff_step: np.ndarray | None = None,
) -> tuple[np.ndarray, _FitInfo]:
    """The pass loop: scales from the residuals at the current parameters, then a fit."""
    _check_loss(loss)
    p = np.zeros(n_params)
    floor_t = SIGMA_FLOOR_TRANS * max(trans_spread, np.finfo(np.float64).tiny)
    rot, trans = residuals(p)
    sigma_r = max(robust_sigma(rot), SIGMA_FLOOR_ROT)
    sigma_t = max(robust_sigma(trans), floor_t)
    if lower is None:
        lower = np.full(n_params, -np.inf)
    if upper is None:
        upper = np.full(n_params, np.inf)
    nfev = 0
    result = None
    passes = 0
    for passes in range(1, MAX_PASSES + 1):  # noqa: B007 - reported
        scale_r, scale_t = sigma_r, sigma_t

        def fun(q: np.ndarray, scale_r: float = scale_r, scale_t: float = scale_t) -> np.ndarray:
            r, s = residuals(q)
            return np.concatenate([(r / scale_r).ravel(), (s / scale_t).ravel()])

        result = least_squares(
            fun,
            p,
            jac="2-point",
            diff_step=diff_step,
            bounds=(lower, upper),
            method="trf",
            loss=loss,
            f_scale=F_SCALE[loss],
            x_scale="jac",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=200 * n_params,
        )
        nfev += int(result.nfev)
        p = result.x
        rot, trans = residuals(p)
        new_r = max(robust_sigma(rot), SIGMA_FLOOR_ROT)
        new_t = max(robust_sigma(trans), floor_t)
        settled = (
            abs(new_r - sigma_r) <= SIGMA_SETTLED * sigma_r
            and abs(new_t - sigma_t) <= SIGMA_SETTLED * sigma_t
        )
        sigma_r, sigma_t = new_r, new_t
        if settled:
            break
    assert result is not None
    initial_cost = _robust_cost(fun(np.zeros(n_params)), loss)
    info = _FitInfo(
        sigma_r=scale_r,
        sigma_t=scale_t,
        cost=float(result.cost),
        initial_cost=initial_cost,
        success=bool(result.status > 0 and np.all(np.isfinite(p))),
        message=str(result.message),
        nfev=nfev,
        passes=passes,
        active_mask=np.asarray(result.active_mask),
    )
    return p, info


def _robust_cost(f: np.ndarray, loss: str) -> float:
    c = F_SCALE[loss]
    z = (f / c) ** 2
    if loss == "linear":
        rho = z
    elif loss == "huber":
        rho = np.where(z <= 1, z, 2 * np.sqrt(z) - 1)
    elif loss == "soft_l1":
        rho = 2 * (np.sqrt(1 + z) - 1)
    else:  # cauchy
        rho = np.log1p(z)
    return float(0.5 * c * c * np.sum(rho))


def _spread(t: np.ndarray) -> float:
    """RMS distance of translations (n, 3) from their mean (0 when all equal)."""
    return float(np.sqrt(np.mean(np.sum((t - t.mean(axis=0)) ** 2, axis=1))))


def _rotation_residual(R_left: np.ndarray, R_right: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3) of R_left^T R_right."""
    return se3.so3_log(np.einsum("nji,njk->nik", R_left, R_right))


def _angles(rot: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ni,ni->n", rot, rot))


def _as_stack(name: str, M: np.ndarray) -> np.ndarray:
    M = np.asarray(M, dtype=np.float64)
    if M.ndim != 3 or M.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be a stack (n, 4, 4); got {M.shape}")
    return M


def refine_motions(A: np.ndarray, B: np.ndarray, X0: np.ndarray, loss: str = "huber") -> Refinement:
    """Refine X on paired motions (n, 4, 4): residual of ``A_i X`` against ``X B_i``.

    Rotation residual: rotation vector of ``(X B_i)^-1 A_i X`` restricted to rotation,
    i.e. ``log(R_B^T R_X^T R_A R_X)``; translation residual ``t(A_i X) - t(X B_i)`` in the
    hand frame. Scales and loss as in the module docstring.
    """
    A = _as_stack("A", A)
    B = _as_stack("B", B)
    if A.shape != B.shape or A.shape[0] < 2:
        raise ValueError("A and B must be paired stacks of at least 2 motions")
    X0 = np.asarray(X0, dtype=np.float64)

    def unpack(p: np.ndarray) -> np.ndarray:
        return X0 @ se3.exp(p[:6])

    def residuals(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = unpack(p)
        AX = A @ X
        XB = X @ B
        return _rotation_residual(XB[:, :3, :3], AX[:, :3, :3]), AX[:, :3, 3] - XB[:, :3, 3]

    spread = max(_spread(A[:, :3, 3]), _spread(B[:, :3, 3]))
    p, info = _fit(residuals, 6, loss, spread)
    rot, trans = residuals(p)
    return Refinement(
        X=unpack(p),
        Y=None,
        offset=0.0,
        rotation_residual_rad=_angles(rot),
        translation_residual=_angles(trans),
        **info.fields(),  # type: ignore[arg-type]
    )


def _pose_residuals(
    P: np.ndarray, Q: np.ndarray, X: np.ndarray, Y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    PX = P @ X
    YQ = Y @ Q
    return _rotation_residual(YQ[:, :3, :3], PX[:, :3, :3]), PX[:, :3, 3] - YQ[:, :3, 3]


def refine_poses(
    P: np.ndarray,
    Q: np.ndarray,
    X0: np.ndarray,
    Y0: np.ndarray | None = None,
    loss: str = "huber",
) -> Refinement:
    """Refine X and Y on paired absolute poses: residual of ``P_i X`` against ``Y Q_i``.

    ``Y0`` defaults to :func:`axxb_cli.core.robotworld.y_from_x` of ``X0``. Rotation
    residual ``log(R_{YQ}^T R_{PX})``, translation ``t(P_i X) - t(Y Q_i)`` in A's frame.
    """
    P = _as_stack("P", P)
    Q = _as_stack("Q", Q)
    if P.shape != Q.shape or P.shape[0] < 3:
        raise ValueError("P and Q must be paired stacks of at least 3 poses")
    X0 = np.asarray(X0, dtype=np.float64)
    Y0 = y_from_x(P, Q, X0) if Y0 is None else np.asarray(Y0, dtype=np.float64)

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X0 @ se3.exp(p[:6]), Y0 @ se3.exp(p[6:12])

    def residuals(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _pose_residuals(P, Q, *unpack(p))

    spread = max(_spread(P[:, :3, 3]), _spread(Q[:, :3, 3]))
    p, info = _fit(residuals, 12, loss, spread)
    X, Y = unpack(p)
    rot, trans = residuals(p)
    return Refinement(
        X=X,
        Y=Y,
        offset=0.0,
        rotation_residual_rad=_angles(rot),
        translation_residual=_angles(trans),
        **info.fields(),  # type: ignore[arg-type]
    )


def _median_period(t: np.ndarray) -> float:
    if t.shape[0] < 2:
        raise ValueError("a stream needs at least two samples")
    return float(np.median(np.diff(t)))


def _usable(query: np.ndarray, t: np.ndarray, margin: float, max_gap: float) -> np.ndarray:
    """Queries whose window [q - margin, q + margin] is inside ``t``'s range without gaps."""
    ok = (query - margin >= t[0]) & (query + margin <= t[-1])
    gaps = np.flatnonzero(np.diff(t) > max_gap)
    for k in gaps:  # a few gaps at most; not a loop over samples
        ok &= ~((query + margin > t[k]) & (query - margin < t[k + 1]))
    return ok


#: :func:`refine_streams` (``interpolate="auto"``): roughness within this factor is a tie.
ROUGHNESS_TIE = 2.0


def roughness(t: np.ndarray, poses: np.ndarray) -> float:
    """Median rotation angle (rad) between the odd samples and the slerp of their even
    neighbours: measurement noise plus the interpolation error at twice the sample
    spacing. Unit-free; small for a smooth (or finely sampled, low-noise) stream."""
    t = np.asarray(t, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if t.shape[0] < 3:
        return float("inf")
    even_t, even = t[::2], poses[::2]
    odd = np.arange(1, t.shape[0] - 1, 2)
    predicted = interpolate_poses(even_t, even, t[odd])
    R = np.einsum("nji,njk->nik", predicted[:, :3, :3], poses[odd, :3, :3])
    return float(np.median(se3.rotation_angle(R)))


def refine_streams(
    t_a: np.ndarray,
    P: np.ndarray,
    t_b: np.ndarray,
    Q: np.ndarray,
    X0: np.ndarray,
    Y0: np.ndarray | None = None,
    offset0: float = 0.0,
    *,
    estimate_offset: bool = True,
    max_shift: float | None = None,
    max_gap: float | None = None,
    loss: str = "huber",
    max_samples: int = MAX_SAMPLES,
    interpolate: str = "auto",
) -> Refinement:
    """Refine X, Y and the clock offset on two sampled pose trajectories.

    Args:
        t_a, P: stream A, stamps (n_a,) on A's clock, sorted, and poses (n_a, 4, 4) (hand in
            base).
        t_b, Q: stream B, stamps (n_b,) on B's clock, and poses (n_b, 4, 4) (eye in world).
        X0: starting X (e.g. a closed-form answer on time-aligned pairs).
        Y0: starting Y; default: :func:`y_from_x` on the pairs at ``offset0``.
        offset0: starting offset (seconds added to B's stamps), e.g. from
            :func:`axxb_cli.core.sync.estimate_offset`.
        estimate_offset: False keeps the offset fixed at ``offset0`` (X and Y only).
        max_shift: bound on |offset - offset0| (default :data:`MAX_SHIFT_PERIODS` periods of
            the sparser stream). Samples whose interpolation window could leave the
            interpolated stream, or cross one of its gaps, over that range are not used.
        max_gap: a sample interval of the interpolated stream longer than this is a gap
            (default :data:`GAP_FACTOR` times its median period).
        loss: robust loss, see the module docstring.
        max_samples: at most this many samples (evenly thinned).
        interpolate: which stream is interpolated, ``"A"``, ``"B"`` or ``"auto"``: the
            smoother one by :func:`roughness` (interpolating a noisy stream makes the cost
            rough in the offset at the scale of its sample period), the denser one when
            their roughness is within a factor :data:`ROUGHNESS_TIE`.

    The residuals are evaluated at the other stream's samples (its poses as recorded);
    the interpolated stream is evaluated at the corresponding instants on its own clock
    (``t_b + offset`` on A's clock for B's samples, ``t_a - offset`` on B's clock for A's).

    Returns:
        :class:`Refinement` with ``offset`` and ``stamps`` (the used samples on A's clock,
        at the final offset).
    """
    t_a = np.asarray(t_a, dtype=np.float64)
    t_b = np.asarray(t_b, dtype=np.float64)
    P = _as_stack("P", P)
    Q = _as_stack("Q", Q)
    if t_a.shape[0] != P.shape[0] or t_b.shape[0] != Q.shape[0]:
        raise ValueError("stamps and poses differ in length")
    X0 = np.asarray(X0, dtype=np.float64)
    # "sparse" below: the stream evaluated at its own stamps; "dense": the interpolated one
    if interpolate == "auto":
        rough_a, rough_b = roughness(t_a, P), roughness(t_b, Q)
        if max(rough_a, rough_b) <= ROUGHNESS_TIE * min(rough_a, rough_b):
            b_sparse = t_b.shape[0] <= t_a.shape[0]
        else:
            b_sparse = rough_a < rough_b
    elif interpolate in ("A", "B"):
        b_sparse = interpolate == "A"
    else:
        raise ValueError(f"interpolate must be 'auto', 'A' or 'B', not {interpolate!r}")
    t_sparse, t_dense = (t_b, t_a) if b_sparse else (t_a, t_b)
    dense_poses = P if b_sparse else Q
    sparse_poses = Q if b_sparse else P
    period_dense = _median_period(t_dense)
    period_sparse = max(_median_period(t_a), _median_period(t_b))
    if max_shift is None:
        max_shift = MAX_SHIFT_PERIODS * period_sparse
    if not estimate_offset:
        max_shift = 0.0
    if max_gap is None:
        max_gap = GAP_FACTOR * period_dense
    # query instants on the dense stream's clock, at offset0
    sign = 1.0 if b_sparse else -1.0
    query0 = t_sparse + sign * offset0
    keep = _usable(query0, t_dense, max_shift + 1e-9, max_gap)
    index = np.flatnonzero(keep)
    if index.shape[0] > max_samples:
        index = index[np.linspace(0, index.shape[0] - 1, max_samples).round().astype(np.int64)]
    if index.shape[0] < 3:
        raise ValueError(
            f"only {index.shape[0]} samples of one stream lie inside the interpolated one's "
            "coverage (reduce max_shift or check the offset)"
        )
    stamps_sparse = t_sparse[index]
    fixed = sparse_poses[index]
    cache: dict[float, np.ndarray] = {}

    def offset_of(u: float) -> float:
        return offset0 + u * period_dense

    def dense_at(offset: float) -> np.ndarray:
        hit = cache.get(offset)
        if hit is None:
            if len(cache) > 8:
                cache.clear()
            hit = interpolate_poses(t_dense, dense_poses, stamps_sparse + sign * offset)
            cache[offset] = hit
        return hit

    def pairs(offset: float) -> tuple[np.ndarray, np.ndarray]:
        moved = dense_at(offset)
        return (moved, fixed) if b_sparse else (fixed, moved)

    if Y0 is None:
        Y0 = y_from_x(*pairs(offset0), X0)
    Y0 = np.asarray(Y0, dtype=np.float64)
    n_params = 13 if estimate_offset else 12

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        offset = offset_of(float(p[12])) if estimate_offset else offset0
        return X0 @ se3.exp(p[:6]), Y0 @ se3.exp(p[6:12]), offset

    def residuals(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X, Y, offset = unpack(p)
        P_i, Q_i = pairs(offset)
        return _pose_residuals(P_i, Q_i, X, Y)

    lower = np.full(n_params, -np.inf)
    upper = np.full(n_params, np.inf)
    diff_step = np.full(n_params, 1e-8)
    if estimate_offset:
        bound = max_shift / period_dense
        lower[12], upper[12] = -bound, bound
        diff_step[12] = 1e-3  # a thousandth of the dense period: inside one segment
    P_pairs, Q_pairs = pairs(offset0)
    spread = max(_spread(P_pairs[:, :3, 3]), _spread(Q_pairs[:, :3, 3]))
    p, info = _fit(residuals, n_params, loss, spread, lower, upper, diff_step)
    X, Y, offset = unpack(p)
    rot, trans = residuals(p)
    at_bound = bool(estimate_offset and info.active_mask[12] != 0)
    stamps_a = stamps_sparse + offset if b_sparse else stamps_sparse
    return Refinement(
        X=X,
        Y=Y,
        offset=float(offset),
        rotation_residual_rad=_angles(rot),
        translation_residual=_angles(trans),
        **info.fields(),  # type: ignore[arg-type]
        stamps=stamps_a,
        offset_at_bound=at_bound,
        info={
            "samples": int(index.shape[0]),
            "interpolated": "A" if b_sparse else "B",
            "max_shift": float(max_shift),
        },
    )

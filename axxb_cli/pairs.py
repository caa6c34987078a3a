"""The paired step of the pipeline: time-aligned pose pairs, consensus, refinement, Y.

For pose streams the classical methods (tsai, park, horaud, andreff, daniilidis on paired
motions; shah, li on paired poses) run on *pose pairs* ``(P_i, Q_i)`` taken at the same
instant (:func:`pose_pairs`: the sparser stream's stamps, the denser stream interpolated,
as :func:`axxb_cli.core.motions.pair_by_time`). :func:`solve_pairs` then

1. rejects gross outliers by consensus (:func:`axxb_cli.core.consensus.consensus_poses`,
   LMedS over all-pairs motions) when the poses are stations (not a sampled trajectory)
   and ``robust`` is not off; the rejected samples' stamps are listed;
2. solves in closed form with the method (through the registry,
   :func:`axxb_cli.core.solvers.solve`, which checks the rotation-axis spread);
3. refines (``refine``, default on): sampled trajectories by
   :func:`axxb_cli.core.refine.refine_streams` (X, Y and the clock offset, which is added
   to the sync step's), stations (and recordings too short for the offset search) by
   :func:`axxb_cli.core.stations.refine_stations` (X and Y, residuals in the eye frame
   with per-axis scales: robust, then gross outliers left out and listed, then efficient);
4. reports Y and the per-sample residuals of ``P_i X`` against ``Y Q_i``
   (:func:`residual_section`).

:func:`pair_bootstrap` gives the uncertainty of a paired answer by resampling the pose
pairs (time blocks for trajectories, independent draws for stations) and solving each
replicate in closed form.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli.errors import AxxbError, DegenerateMotionError, SyncError, UsageError, option

#: Fewer time-aligned pose pairs than this cannot give a paired answer.
MIN_PAIRS = 4
#: Stamps of the two streams coincide for at least this fraction of the sparser one's:
#: the streams are synchronous (station data).
SYNCHRONOUS_FRACTION = 0.9
#: Consensus runs on at most this many poses (it scores all n (n - 1) / 2 motions).
CONSENSUS_MAX_POSES = 120
#: At most this many samples enter the refinement of a recording (evenly thinned).
REFINE_MAX_SAMPLES = 1000
#: Worst samples listed in the residual summary.
WORST_SAMPLES = 5
#: Time blocks of the pose-pair bootstrap of a trajectory (fewer for short ones).
PAIR_BLOCKS = 20
#: Fewer synchronous pose pairs than this are stations even when both streams pass the
#: sampled-trajectory test (:func:`axxb_cli.core.sync.not_a_trajectory`): the stream
#: refinement's offset search leaves out :data:`axxb_cli.core.refine.MAX_SHIFT_PERIODS`
#: samples at each end and the clock sync cannot run on so few. Measured: 2-3 of 30 random
#: sets of 10 stations pass that test by chance, and then lost the consensus and the
#: refinement (with 20 % outliers X was 4-12 deg off).
MIN_RECORDING_PAIRS = 30


@dataclass
class PosePairs:
    """Time-aligned pose pairs of the prepared streams.

    Attributes:
        t: (n,) stamps on A's clock.
        P, Q: (n, 4, 4) the A pose and the B pose at each stamp.
        synchronous: the streams' stamps coincide (station data).
        trajectories: both streams are sampled trajectories.
        dropped: stamps of the sparser stream without a partner within ``max_dt``.
        max_dt: the pairing tolerance used (seconds).
    """

    t: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    synchronous: bool
    trajectories: bool
    dropped: int
    max_dt: float

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def subset(self, keep: np.ndarray) -> PosePairs:
        return PosePairs(
            self.t[keep],
            self.P[keep],
            self.Q[keep],
            self.synchronous,
            self.trajectories,
            self.dropped,
            self.max_dt,
        )

    def info(self) -> dict[str, Any]:
        return {
            "construction": "pose pairs",
            "pairs": len(self),
            "pairs_dropped": self.dropped,
            "max_dt": self.max_dt,
            "synchronous": self.synchronous,
            "window": [float(self.t[0]), float(self.t[-1])] if len(self) else None,
        }


def pose_pairs(streams: Any) -> PosePairs:
    """The time-aligned pose pairs of prepared pose streams (:class:`pipeline.Prepared`).

    Raises SyncError when fewer than :data:`MIN_PAIRS` stamps find a partner within the
    pairing tolerance (``max_dt``, default 0.05 s). Synchronous pairs fewer than
    :data:`MIN_RECORDING_PAIRS` are stations (``trajectories`` False) whatever the
    streams' sampled-trajectory test said.
    """
    from axxb_cli.core.motions import pair_by_time

    a, b, options = streams.a, streams.b, streams.options
    max_dt = options.pairing_max_dt
    try:
        t, P, Q, dropped = pair_by_time(a, b, max_dt)
    except AxxbError as err:
        raise SyncError(f"the streams cannot be paired in time: {err.message}") from err
    if t.shape[0] < MIN_PAIRS:
        raise SyncError(
            f"only {t.shape[0]} time-aligned pairs between {a.name} and {b.name} within "
            f"{option('max_dt', f'{max_dt:g}')} s; the paired methods need at least {MIN_PAIRS}",
            hint=f"raise {option('max_dt')}, give {option('time_offset')}, or use a batch method",
        )
    sparse, dense = (a, b) if len(a) <= len(b) else (b, a)
    in_dense = np.isin(sparse.t, dense.t)
    synchronous = bool(np.mean(in_dense) >= SYNCHRONOUS_FRACTION)
    trajectories = bool(streams.trajectories) and not (
        synchronous and t.shape[0] < MIN_RECORDING_PAIRS
    )
    return PosePairs(t, P, Q, synchronous, trajectories, dropped, max_dt)


# --------------------------------------------------------------------------- solving


@dataclass
class PairedAnswer:
    """A paired method's answer on pose pairs, with what the steps did."""

    result: Any
    X: np.ndarray
    Y: np.ndarray
    pairs: PosePairs
    inliers: np.ndarray
    offset: float = 0.0
    sections: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    motions: Any = None


def closed_form(method: str, P: np.ndarray, Q: np.ndarray, fit: str = "likelihood") -> Any:
    """The registry's closed form of ``method`` on pose pairs: a Result with X and Y."""
    from axxb_cli.core.paired import poses_to_motions
    from axxb_cli.core.robotworld import y_from_x
    from axxb_cli.core.solvers import SOLVERS, solve

    spec = SOLVERS[method]
    if spec.needs_poses:
        return solve(P, Q, method, fit)
    A, B = poses_to_motions(P, Q)
    result = solve(A, B, method, fit)
    result.Y = y_from_x(P, Q, result.X)
    return result


def _consensus_solver(method: str) -> Any:
    from axxb_cli.core import handeye

    return handeye.METHODS.get(method, handeye.park)


def solve_pairs(
    streams: Any,
    pairs: PosePairs,
    method: str,
    *,
    refine: bool = True,
    robust: bool = True,
    seed: int = 0,
    keep: np.ndarray | None = None,
) -> PairedAnswer:
    """A paired method on the pose pairs: consensus, closed form, refinement (module doc).

    ``keep``: the consensus inliers when already computed (then it is not run again).
    """
    from axxb_cli.core import consensus as consensus_mod
    from axxb_cli.core import refine as refine_mod
    from axxb_cli.core.motions import MotionSets
    from axxb_cli.core.paired import poses_to_motions
    from axxb_cli.core.stations import REJECT_SIGMA, refine_stations
    from axxb_cli.core.sync import shift_stream

    warnings: list[str] = []
    notes: list[str] = []
    sections: dict[str, Any] = {}
    n = len(pairs)
    stations = not pairs.trajectories
    given = keep
    keep = np.ones(n, dtype=bool)
    if robust and stations and MIN_PAIRS <= n <= CONSENSUS_MAX_POSES:
        try:
            if given is None:
                given = consensus_mod.consensus_poses(
                    pairs.P, pairs.Q, _consensus_solver(method), seed=seed
                ).inliers
        except ValueError as err:
            sections["consensus"] = {"mode": "lmeds", "skipped": str(err)}
        else:
            keep = np.asarray(given, dtype=bool)
            rejected = pairs.t[~keep].tolist()
            sections["consensus"] = {
                "mode": "lmeds",
                "poses": n,
                "rejected": len(rejected),
                "rejected_stamps": rejected,
                "rejected_indices": np.flatnonzero(~keep).tolist(),
            }
            if rejected:
                stamps = ", ".join(f"{s:.6g}" for s in rejected[:8])
                more = " ..." if len(rejected) > 8 else ""
                message = (
                    f"consensus: {len(rejected)} of {n} pose pairs rejected as gross outliers "
                    f"(stamps {stamps}{more}); --no-robust (robust=False) keeps them"
                )
                if len(rejected) > 0.25 * n:
                    warnings.append(f"{message}; that many suggests a bad detector")
                else:
                    notes.append(message)
    used = pairs.subset(keep)
    if len(used) < MIN_PAIRS:
        raise DegenerateMotionError(
            f"{method}: only {len(used)} pose pairs left after the consensus",
            hint="record more poses",
        )
    result = closed_form(method, used.P, used.Q, streams.options.fit)
    X, Y = result.X, result.Y
    offset = 0.0
    if refine:
        try:
            refined = None
            if pairs.trajectories:
                try:
                    refined = refine_mod.refine_streams(
                        streams.a.t,
                        streams.a.poses,
                        streams.b.t,
                        streams.b.poses,
                        X,
                        Y,
                        0.0,
                        max_samples=REFINE_MAX_SAMPLES,
                    )
                except ValueError as err:  # too short for the offset search
                    notes.append(
                        f"{method}: the clock offset is not refined ({err}); X and Y are "
                        "refined on the pose pairs"
                    )
            if refined is None:
                X_s, Y_s, info = refine_stations(used.P, used.Q, X, Y, reject=robust)
        except ValueError as err:
            warnings.append(f"{method}: refinement skipped: {err}")
            sections["refinement"] = {"applied": False, "error": str(err)}
        else:
            if refined is None:
                if info["success"] and np.isfinite(X_s).all():
                    X, Y = X_s, Y_s
                    sigma = np.asarray(info["sigma"])
                    # samples the refinement left out as gross outliers (core.stations)
                    dropped = np.flatnonzero(keep)[np.asarray(info["rejected"], dtype=int)]
                    keep = keep.copy()
                    keep[dropped] = False
                    sections["refinement"] = {
                        "applied": True,
                        "problem": "poses",
                        "loss": "huber",
                        "scales": info["stage"],
                        "offset_s": None,
                        "samples": len(used) - len(dropped),
                        "sigma_rotation_deg": np.degrees(sigma[:3]).tolist(),
                        "sigma_translation": sigma[3:].tolist(),
                        "rejected_stamps": pairs.t[dropped].tolist(),
                        "rejected_indices": dropped.tolist(),
                    }
                    if len(dropped):
                        stamps = ", ".join(f"{t:.6g}" for t in pairs.t[dropped][:8])
                        more = " ..." if len(dropped) > 8 else ""
                        notes.append(
                            f"refinement: {len(dropped)} pose pairs left out as gross outliers "
                            f"(a residual beyond {REJECT_SIGMA:g} noise scales; stamps "
                            f"{stamps}{more})"
                        )
                else:
                    warnings.append(f"{method}: refinement did not converge ({info['message']})")
                    sections["refinement"] = {"applied": False, "error": info["message"]}
            elif refined.success and np.isfinite(refined.X).all():
                X, Y, offset = refined.X, refined.Y, float(refined.offset)
                sections["refinement"] = {
                    "applied": True,
                    "problem": "streams",
                    "loss": "huber",
                    "offset_s": offset,
                    "samples": int(refined.n),
                    "sigma_rotation_deg": math.degrees(refined.sigma_rotation_rad),
                    "sigma_translation": float(refined.sigma_translation),
                }
                if refined.offset_at_bound:
                    warnings.append(
                        f"{method}: the refined clock offset ended on its bound "
                        f"({offset * 1e3:+.1f} ms from the sync step's): the clocks may differ "
                        f"more; pass {option('time_offset')}"
                    )
            else:
                warnings.append(f"{method}: refinement did not converge ({refined.message})")
                sections["refinement"] = {"applied": False, "error": refined.message}
    if offset and pairs.trajectories:
        # re-pair at the refined offset for the residuals
        shifted = dataclasses.replace(streams, b=shift_stream(streams.b, offset))
        try:
            pairs = pose_pairs(shifted)
            keep = np.ones(len(pairs), dtype=bool)
        except AxxbError:
            pass
    result.X = X
    result.Y = Y
    A, B = poses_to_motions(pairs.P[keep], pairs.Q[keep])
    sets = MotionSets(A, B, pairs.info(), t_a=None, t_b=None)
    return PairedAnswer(
        result=result,
        X=X,
        Y=Y,
        pairs=pairs,
        inliers=keep,
        offset=offset,
        sections=sections,
        warnings=warnings,
        notes=notes,
        motions=sets,
    )


def refine_motion_pairs(result: Any, A: np.ndarray, B: np.ndarray) -> dict[str, Any]:
    """Refine a paired answer on given motion pairs (motion files); updates ``result.X``."""
    from axxb_cli.core.refine import refine_motions

    refined = refine_motions(A, B, result.X)
    if not (refined.success and np.isfinite(refined.X).all()):
        return {"applied": False, "error": refined.message}
    result.X = refined.X
    return {
        "applied": True,
        "problem": "motions",
        "loss": "huber",
        "samples": int(refined.n),
        "sigma_rotation_deg": math.degrees(refined.sigma_rotation_rad),
        "sigma_translation": float(refined.sigma_translation),
        "passes": int(refined.passes),
    }


# --------------------------------------------------------------------------- Y, residuals


def y_section(Y: np.ndarray, frames: dict[str, str | None]) -> dict[str, Any]:
    """The output's ``Y``: the pose of B's reference frame in A's reference frame."""
    from axxb_cli.io.report import transform_summary

    out: dict[str, Any] = {
        "parent": frames.get("a_reference"),
        "child": frames.get("b_reference"),
    }
    out = {k: v for k, v in out.items() if v}
    out.update(transform_summary(Y))
    return out


def residual_section(pairs: PosePairs, X: np.ndarray, Y: np.ndarray) -> dict[str, Any]:
    """Per-sample residuals of ``P_i X`` against ``Y Q_i``: median, p95, max, worst stamps."""
    from axxb_cli.core.robotworld import pose_residuals, summarize_residuals

    rot_deg, trans = pose_residuals(pairs.P, pairs.Q, X, Y)
    summary = summarize_residuals(rot_deg, trans, pairs.t, worst=WORST_SAMPLES)
    summary.pop("worst_indices", None)
    return summary


def best_y(pairs: PosePairs, X: np.ndarray) -> np.ndarray:
    """Y for a given X on the pairs (:func:`axxb_cli.core.robotworld.y_from_x`)."""
    from axxb_cli.core.robotworld import y_from_x

    return y_from_x(pairs.P, pairs.Q, X)


# --------------------------------------------------------------------------- uncertainty


def _unit_weights(
    pairs: PosePairs, n_resamples: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
    """(unit of each pair, (N, K) unit multiplicities, (N, K) weights, block length s).

    Trajectories: :data:`PAIR_BLOCKS` blocks of equal time, drawn with replacement
    (multinomial), weight = multiplicity. Stations: every pair is a unit, n draws with
    replacement, weight = drawn or not (a pose drawn twice adds only identity motions).
    """
    n = len(pairs)
    if pairs.trajectories:
        k = max(2, min(PAIR_BLOCKS, n // MIN_PAIRS))
        start, span = float(pairs.t[0]), float(pairs.t[-1] - pairs.t[0])
        length = max(span, 1e-12) / k
        unit = np.clip(((pairs.t - start) / length).astype(np.int64), 0, k - 1)
        counts = rng.multinomial(k, np.full(k, 1.0 / k), size=n_resamples).astype(np.float64)
        return unit, counts, counts, length
    counts = np.stack(
        [np.bincount(rng.integers(0, n, size=n), minlength=n) for _ in range(n_resamples)]
    ).astype(np.float64)
    return np.arange(n), counts, (counts > 0).astype(np.float64), None


def pair_bootstrap(
    pairs: PosePairs,
    X: np.ndarray,
    method: str,
    n_resamples: int,
    seed: int,
) -> Any:
    """Uncertainty of a paired answer: resample the pose pairs, closed form per replicate.

    Trajectories: :data:`PAIR_BLOCKS` time blocks drawn with replacement; stations:
    independent draws of the pairs. The motion set is the full data's
    (:func:`axxb_cli.core.paired.motion_indices`: all pairs up to 60 poses, else each pose
    with the poses n/2 and n/3 later); a replicate weighs each motion by the product of its
    two poses' weights (:func:`_unit_weights`) and solves the method's closed form on the
    weighted motions. That closed form depends on the motions only through sums of
    per-motion terms (:mod:`axxb_cli.core.pairstats`), summed once per pair of units, so
    the replicates cost one small matrix product and N small solves whatever n. A
    replicate with fewer than :data:`MIN_PAIRS` distinct poses, or that the closed form
    cannot solve, is counted as failed.
    """
    from axxb_cli.core import pairstats, robotworld, uncertainty
    from axxb_cli.core.paired import motion_indices

    n = len(pairs)
    rng = np.random.default_rng(seed)
    name = method if method in pairstats.SOLVERS else "park"
    unit, counts, weights, block = _unit_weights(pairs, n_resamples, rng)
    first = second = None
    if name not in robotworld.METHODS:
        first, second = motion_indices(n)
    cells = pairstats.cell_sums(name, pairs.P, pairs.Q, unit, first, second)
    sums = pairstats.replicate_sums(cells, weights)
    distinct = (counts > 0).astype(np.float64) @ np.bincount(unit, minlength=counts.shape[1])
    samples = []
    failed = 0
    for r in range(n_resamples):
        if distinct[r] < MIN_PAIRS:
            failed += 1
            continue
        try:
            X_r = pairstats.solve_sums(name, sums[r])
        except (ValueError, np.linalg.LinAlgError):
            failed += 1
            continue
        if np.isfinite(X_r).all():
            samples.append(X_r)
        else:
            failed += 1
    if len(samples) < 2:
        raise DegenerateMotionError(
            f"only {len(samples)} of {n_resamples} bootstrap resamples could be solved"
        )
    stack = np.stack(samples)
    rot, rot_axis, trans, trans_axis, rot_p, trans_p = uncertainty._summary(X, stack)
    return uncertainty.Uncertainty(
        method=method,
        scheme="pairs-blocks" if pairs.trajectories else "pairs-independent",
        n_resamples=n_resamples,
        seed=seed,
        rotation_std_deg=rot,
        rotation_axis_std_deg=rot_axis,
        translation_std=trans,
        translation_axis_std=trans_axis,
        rotation_percentiles_deg=rot_p,
        translation_percentiles=trans_p,
        failed=failed,
        samples=stack,
        block_s=block,
    )


def needs_poses_error(method: str) -> UsageError:
    """shah / li on motion files: they take absolute poses."""
    return UsageError(
        f"{method} estimates X and Y from paired absolute poses, but the inputs hold motions",
        hint=f"give pose streams ({option('kind', 'poses')}), or use a method on paired motions "
        "(tsai, park, horaud, andreff, daniilidis, kronecker)",
    )


__all__ = [
    "MIN_PAIRS",
    "PairedAnswer",
    "PosePairs",
    "best_y",
    "closed_form",
    "pair_bootstrap",
    "pose_pairs",
    "refine_motion_pairs",
    "residual_section",
    "solve_pairs",
    "y_section",
]

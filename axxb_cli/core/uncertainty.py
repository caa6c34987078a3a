"""Bootstrap uncertainty of X for the batch methods.

The batch methods need no correspondence, so the two motion sets can be resampled
*independently* (``scheme="independent"``, the textbook bootstrap of two independent
samples): each replicate draws n_a motions from {A_i} and n_b from {B_j} with
replacement and solves again. The spread of the replicates' X about the estimate is
reported as rotation (deg) and translation standard deviations and percentiles.

``scheme="blocks"`` (the default when the motions' times are known) resamples *time*:
the common support is cut into blocks of ``block`` seconds (default: 20 blocks), blocks
are drawn with replacement and every motion gets its block's multiplicity, in both sets
alike. Motions of a real recording are strongly correlated in time (100 Hz samples of
one smooth trajectory), and both sets sample the *same* trajectory; the independent
scheme treats every sample as an independent draw and lets the two sets sample
different trajectories, so on recordings its spread is about 30 times the actual error
(docs/real-data.md). The block scheme resamples whole stretches of the recording, as a
new recording would, and its p95 covers the actual error at about 4 times its size.

Both are seeded (``seed``) and vectorised: replicates are multiplicity weights on the
original motions, the means (Eq. 14a for ``batch``, M^1 of Eqs. 31-34 for ``batch1``)
and covariances (Eq. 14b) of all replicates are computed as batched array operations
(in chunks to bound memory), and only the small key-equation solve of Eqs. (19)-(21),
(20b) runs per replicate. For large sets the replicate statistics are linearized about
the full-data mean (:func:`linearized_weighted_statistics`), which needs no logarithm
per replicate and motion. Other methods (``batch2``, ``kronecker``) resample index sets
and call :func:`axxb_cli.core.solvers.solve` per replicate (or ``solve_many`` when the
solvers module provides it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.likelihood import DEFAULT_FIT
from axxb_cli.core.means import batch_mean, batch_mean_stack, weighted_first_order_mean
from axxb_cli.core.solvers import solve, solve_key_equations
from axxb_cli.errors import AxxbError, DegenerateMotionError, UsageError, option

SCHEMES = ("independent", "blocks")
DEFAULT_RESAMPLES = 200
#: Replicates x motions per chunk of the batched mean / covariance computation.
CHUNK_ELEMENTS = 400_000
#: Default number of blocks of the time-block scheme (block = support / this).
DEFAULT_BLOCKS = 20
PERCENTILES = (50.0, 90.0, 95.0, 99.0)
#: Above this many (replicates x motions), batch / batch1 replicate statistics are
#: computed to first order about the full-data mean (linearized_weighted_statistics):
#: on the ETH PrimeSense recording its spread agrees with the exact one to 0.5 %.
LINEARIZE_ABOVE = 2_000_000


@dataclass
class Uncertainty:
    """Spread of bootstrap replicates of X about the estimate.

    Attributes:
        method, scheme, n_resamples, seed: how it was computed.
        rotation_std_deg: RMS of the replicates' rotation deviation angle from X.
        rotation_axis_std_deg: (3,) standard deviation of the rotation deviation
            (log of R_X^T R_rep, in X's frame) per axis.
        translation_std: RMS of the replicates' translation deviation norm |t_rep - t_X|.
        translation_axis_std: (3,) standard deviation of t_rep - t_X per axis.
        rotation_percentiles_deg / translation_percentiles: percentiles (PERCENTILES) of
            the deviation angle / norm.
        failed: replicates the solver refused (degenerate resamples); excluded.
        samples: (n_ok, 4, 4) replicate X's.
    """

    method: str
    scheme: str
    n_resamples: int
    seed: int | None
    rotation_std_deg: float
    rotation_axis_std_deg: np.ndarray
    translation_std: float
    translation_axis_std: np.ndarray
    rotation_percentiles_deg: dict[float, float]
    translation_percentiles: dict[float, float]
    failed: int
    samples: np.ndarray
    block_s: float | None = None
    warnings: list[str] = field(default_factory=list)

    def covers(
        self, rotation_error_deg: float, translation_error: float, level: float = 95.0
    ) -> bool:
        """True when both errors are within the ``level`` percentiles of the spread."""
        return bool(
            rotation_error_deg <= self.rotation_percentiles_deg[level]
            and translation_error <= self.translation_percentiles[level]
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain-Python summary for YAML / JSON output (the ``uncertainty`` key)."""
        return {
            "method": self.method,
            "scheme": self.scheme,
            "resamples": self.n_resamples,
            "seed": self.seed,
            "block_s": self.block_s,
            "failed": self.failed,
            "rotation_std_deg": self.rotation_std_deg,
            "rotation_axis_std_deg": [float(v) for v in self.rotation_axis_std_deg],
            "translation_std": self.translation_std,
            "translation_axis_std": [float(v) for v in self.translation_axis_std],
            "rotation_percentiles_deg": {
                f"p{p:g}": float(v) for p, v in self.rotation_percentiles_deg.items()
            },
            "translation_percentiles": {
                f"p{p:g}": float(v) for p, v in self.translation_percentiles.items()
            },
            "warnings": list(self.warnings),
        }


# ----------------------------------------------------------------- replicate weights


def independent_weights(n: int, n_resamples: int, rng: np.random.Generator) -> np.ndarray:
    """(N, n) multiplicities of n draws with replacement, per replicate."""
    return rng.multinomial(n, np.full(n, 1.0 / n), size=n_resamples).astype(np.float64)


def block_weights(
    t_a: np.ndarray,
    t_b: np.ndarray,
    n_resamples: int,
    rng: np.random.Generator,
    block: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(N, n_a), (N, n_b) multiplicities from resampled time blocks shared by both sets."""
    wa, wb, length = _block_weights(t_a, t_b, n_resamples, rng, block)
    return wa.dense(), wb.dense(), length


@dataclass(frozen=True)
class BlockWeights:
    """Replicate weights constant on blocks of motions: ``w[r, i] = counts[r, index[i]]``.

    The (N, n) matrix is never formed where the statistics need only per-block sums (the
    linearised statistics: a weighted sum over the motions is ``counts @`` the blocks'
    sums), so the bootstrap of a long recording costs O(n + N x blocks), not O(N x n).
    """

    counts: np.ndarray  # (N, K) block multiplicities
    index: np.ndarray  # (n,) block of each motion

    @property
    def shape(self) -> tuple[int, int]:
        return (self.counts.shape[0], self.index.shape[0])

    def dense(self) -> np.ndarray:
        """The (N, n) float64 weights."""
        return self.counts[:, self.index].astype(np.float64)

    def rows(self, keep: np.ndarray) -> BlockWeights:
        return BlockWeights(self.counts[keep], self.index)

    def nonzero_per_row(self) -> np.ndarray:
        """Motions with a nonzero weight, per replicate."""
        sizes = np.bincount(self.index, minlength=self.counts.shape[1])
        return (self.counts > 0).astype(np.int64) @ sizes

    def totals(self) -> np.ndarray:
        sizes = np.bincount(self.index, minlength=self.counts.shape[1])
        return self.counts.astype(np.float64) @ sizes


def _block_weights(
    t_a: np.ndarray,
    t_b: np.ndarray,
    n_resamples: int,
    rng: np.random.Generator,
    block: float | None = None,
) -> tuple[BlockWeights, BlockWeights, float]:
    """:func:`block_weights` in block form (the same draws)."""
    start = min(float(t_a.min()), float(t_b.min()))
    end = max(float(t_a.max()), float(t_b.max()))
    span = max(end - start, 1e-12)
    length = float(block) if block is not None else span / DEFAULT_BLOCKS
    n_blocks = max(int(np.ceil(span / length)), 1)
    counts = rng.multinomial(n_blocks, np.full(n_blocks, 1.0 / n_blocks), size=n_resamples)
    index_a = np.clip(((t_a - start) / length).astype(np.int64), 0, n_blocks - 1)
    index_b = np.clip(((t_b - start) / length).astype(np.int64), 0, n_blocks - 1)
    return BlockWeights(counts, index_a), BlockWeights(counts, index_b), length


# ------------------------------------------------------------ batched weighted statistics


def weighted_statistics(
    motions: np.ndarray, weights: np.ndarray, method: str, start: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted means and Eq. (14b) covariances for each replicate (row of ``weights``).

    ``method`` "batch": the weighted Eq. (14a) mean (:func:`means.batch_mean_stack` with
    weights: Newton's method on the rotations, the translation in closed form), started
    from ``start`` or, by default, from the weighted M^1 as the estimator starts from
    M^1: where Eq. (14a) has several roots (widely spread rotations), a replicate started
    from the full-data mean can settle on another root than its own M^1 leads to.
    "batch1": the weighted M^1. Returns (N, 4, 4), (N, 6, 6).
    """
    n_rep, n = weights.shape
    chunk = max(1, CHUNK_ELEMENTS // max(n, 1))
    means = np.empty((n_rep, 4, 4))
    covs = np.empty((n_rep, 6, 6))
    for lo in range(0, n_rep, chunk):
        w = weights[lo : lo + chunk]
        w = w / w.sum(axis=1)[:, None]
        if method == "batch":
            initial = None if start is None else np.broadcast_to(start, (w.shape[0], 4, 4))
            result = batch_mean_stack(motions[None], initial, weights=w)
            M, twists = result.mean, result.twists
            assert twists is not None
        else:
            M = weighted_first_order_mean(motions[None], w)
            twists = se3.log(se3.inverse(M)[:, None] @ motions[None]).transpose(0, 2, 1)
        means[lo : lo + chunk] = M
        covs[lo : lo + chunk] = (twists * w[:, None, :]) @ twists.transpose(0, 2, 1)
    return means, covs


def _left_perturbation_jacobians(twists: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """J_i = d log^v(exp(-d) exp(xi_i)) / d(-d) at d = 0, (n, 6, 6), by central differences.

    First order: log(exp(-d) exp(xi)) = xi - J(xi) d + O(|d|^2) (J is the inverse left
    Jacobian of SE(3)); central differences are accurate to ~1e-10 here.
    """
    base = se3.exp(twists)  # (n, 4, 4)
    columns = []
    for c in range(6):
        d = np.zeros(6)
        d[c] = step
        plus = se3.log(se3.exp(d) @ base)
        minus = se3.log(se3.exp(-d) @ base)
        columns.append((plus - minus) / (2.0 * step))
    return np.stack(columns, axis=-1)


def linearized_weighted_statistics(
    motions: np.ndarray, weights: np.ndarray | BlockWeights, method: str, center: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`weighted_statistics` to first order about the full-data mean ``center``.

    With xi_i = log^v(M^-1 A_i) and a replicate mean M_r = M exp(d_r), each replicate's
    twists are xi_i - J_i d_r + O(|d_r|^2) (:func:`_left_perturbation_jacobians`), so
    the Eq. (14a) condition gives d_r = (sum w J_i)^-1 sum w xi_i and the Eq. (14b)
    covariance is a handful of weighted sums over the motions, computed once as matrix
    products with the (N, n) weights: O(N n) flops and no per-replicate logarithms. The
    O(|d|^2) term of the covariance uses the replicate's mean Jacobian. Used for large
    sets, where the exact iteration would take N x n logarithms per step. For ``batch1``
    d_r comes from the weighted M^1 instead. ``weights``: (N, n), or :class:`BlockWeights`
    (the time-block scheme), whose sums cost O(n + N x blocks) and no (N, n) array.
    Motions are processed in chunks, so memory does not grow with N x n.
    """
    sums = _weighted_motion_sums(motions, weights, center, with_poses=method == "batch1")
    total = sums[:, -1]  # (N,)
    s_xi = sums[:, :6] / total[:, None]  # (N, 6)
    s_xixi = sums[:, 6:42].reshape(-1, 6, 6)
    s_j = sums[:, 42:78].reshape(-1, 6, 6) / total[:, None, None]
    s_xij = sums[:, 78:294].reshape(-1, 6, 6, 6)
    s_xixi /= total[:, None, None]
    s_xij /= total[:, None, None, None]
    if method == "batch1":
        if isinstance(weights, BlockWeights):
            raw = (sums[:, 294:310] / total[:, None]).reshape(-1, 4, 4)
            M_r = se3.make_transform(se3.project_to_so3(raw[:, :3, :3]), raw[:, :3, 3])
        else:
            M_r = weighted_first_order_mean(motions[None], weights / weights.sum(axis=1)[:, None])
        d = se3.log(se3.inverse(center) @ M_r)
    else:
        d = np.linalg.solve(s_j, s_xi[..., None])[..., 0]
        M_r = center @ se3.exp(d)
    # cross[r, a, b] = mean_i w xi_a (J_i d_r)_b
    cross = np.einsum("rabc,rc->rab", s_xij, d)
    jd = np.einsum("rab,rb->ra", s_j, d)
    covs = s_xixi - cross - np.swapaxes(cross, 1, 2) + jd[:, :, None] * jd[:, None, :]
    return M_r, covs


#: Motions per chunk of the linearised statistics (bounds the (m, 310) temporaries).
_MOTION_CHUNK = 1 << 14


def _weighted_motion_sums(
    motions: np.ndarray,
    weights: np.ndarray | BlockWeights,
    center: np.ndarray,
    with_poses: bool,
) -> np.ndarray:
    """Per replicate: sum_i w_ri [xi_i, xi_i xi_i^T, J_i, xi_i (x) J_i, (A_i), 1] with
    xi_i = log^v(center^-1 A_i): (N, 294 [+ 16] + 1), over chunks of motions.

    Block weights: the chunk's rows are summed per block (a one-hot product), and the
    replicates' sums are ``counts @`` the block sums at the end.
    """
    n = motions.shape[0]
    width = 294 + (16 if with_poses else 0) + 1
    blocks = isinstance(weights, BlockWeights)
    if isinstance(weights, BlockWeights):
        n_blocks = weights.counts.shape[1]
        acc = np.zeros((n_blocks, width))
    else:
        acc = np.zeros((weights.shape[0], width))
    inverse_center = se3.inverse(center)
    for lo in range(0, n, _MOTION_CHUNK):
        chunk = motions[lo : lo + _MOTION_CHUNK]
        m = chunk.shape[0]
        xi = se3.log(inverse_center @ chunk)  # (m, 6)
        J = _left_perturbation_jacobians(xi)  # (m, 6, 6)
        values = np.empty((m, width))
        values[:, :6] = xi
        values[:, 6:42] = np.einsum("na,nb->nab", xi, xi).reshape(m, 36)
        values[:, 42:78] = J.reshape(m, 36)
        values[:, 78:294] = np.einsum("na,nbc->nabc", xi, J).reshape(m, 216)
        if with_poses:
            values[:, 294:310] = chunk.reshape(m, 16)
        values[:, -1] = 1.0
        if isinstance(weights, BlockWeights):
            index = weights.index[lo : lo + m]
            if np.any(index[1:] < index[:-1]):
                order = np.argsort(index, kind="stable")
                index, values = index[order], values[order]
            starts = np.flatnonzero(np.r_[True, index[1:] != index[:-1]])
            acc[index[starts]] += np.add.reduceat(values, starts, axis=0)
        else:
            acc += weights[:, lo : lo + m] @ values
    if blocks:
        assert isinstance(weights, BlockWeights)
        return weights.counts.astype(np.float64) @ acc
    return acc


# ------------------------------------------------------------------------- bootstrap


def _summary(
    X: np.ndarray, samples: np.ndarray
) -> tuple[float, np.ndarray, float, np.ndarray, dict[float, float], dict[float, float]]:
    rot_dev = se3.so3_log(X[:3, :3].T @ samples[:, :3, :3])  # (n, 3) in X's frame
    angle = np.degrees(np.linalg.norm(rot_dev, axis=1))
    trans_dev = samples[:, :3, 3] - X[:3, 3]
    dist = np.linalg.norm(trans_dev, axis=1)
    return (
        float(np.sqrt(np.mean(angle**2))),
        np.degrees(rot_dev.std(axis=0)),
        float(np.sqrt(np.mean(dist**2))),
        trans_dev.std(axis=0),
        {p: float(np.percentile(angle, p)) for p in PERCENTILES},
        {p: float(np.percentile(dist, p)) for p in PERCENTILES},
    )


def _replicates_by_solve(
    A: np.ndarray,
    B: np.ndarray,
    wa: np.ndarray,
    wb: np.ndarray,
    method: str,
    fit: str = DEFAULT_FIT,
) -> tuple[list[np.ndarray], int]:
    """Slow path: expand multiplicities to index sets and solve each replicate."""
    from axxb_cli.core import solvers

    index_a = [np.repeat(np.arange(A.shape[0]), w.astype(np.int64)) for w in wa]
    index_b = [np.repeat(np.arange(B.shape[0]), w.astype(np.int64)) for w in wb]
    solve_many = getattr(solvers, "solve_many", None)
    same_sizes = len({len(i) for i in index_a}) == 1 and len({len(i) for i in index_b}) == 1
    if solve_many is not None and same_sizes:
        try:
            results = solve_many(
                np.stack([A[i] for i in index_a]),
                np.stack([B[i] for i in index_b]),
                method,
                fit,
            )
            if isinstance(results, np.ndarray):
                return list(results), 0
            return [getattr(r, "X", r) for r in results], 0
        except (AxxbError, TypeError, ValueError):
            pass  # fall back to one solve per replicate
    out: list[np.ndarray] = []
    failed = 0
    for ia, ib in zip(index_a, index_b, strict=True):
        try:
            out.append(solve(A[ia], B[ib], method, fit).X)
        except AxxbError:
            failed += 1
    return out, failed


def _dense(weights: np.ndarray | BlockWeights) -> np.ndarray:
    return weights.dense() if isinstance(weights, BlockWeights) else weights


def _rows(weights: np.ndarray | BlockWeights, keep: np.ndarray) -> np.ndarray | BlockWeights:
    return weights.rows(keep) if isinstance(weights, BlockWeights) else weights[keep]


def _nonzero_per_row(weights: np.ndarray | BlockWeights) -> np.ndarray:
    if isinstance(weights, BlockWeights):
        return weights.nonzero_per_row()
    return np.count_nonzero(weights, axis=1)


def bootstrap(
    A: np.ndarray,
    B: np.ndarray,
    X: np.ndarray,
    *,
    method: str = "batch",
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int | None = 0,
    scheme: str | None = None,
    t_a: np.ndarray | None = None,
    t_b: np.ndarray | None = None,
    block: float | None = None,
    fit: str = DEFAULT_FIT,
    progress: Any = None,
) -> Uncertainty:
    """Bootstrap spread of X (the estimate from the full sets) for ``method``.

    ``fit``: how the batch methods fit Eq. (18), as for the estimate itself.
    ``scheme``: "blocks" (the default when the motions' times ``t_a``, ``t_b`` are given,
    as MotionSets built from pose streams carry them) or "independent" (the default
    without times, e.g. for motion files). Kronecker pairs are resampled as pairs (its A
    and B share the weights).
    ``progress``: called with the number of replicates just done (a progress bar).
    Raises AxxbError for an unknown scheme, missing times or fewer than 2 resamples.
    """
    if scheme is None:
        scheme = "blocks" if t_a is not None and t_b is not None else "independent"
    if scheme not in SCHEMES:
        raise UsageError(f"unknown bootstrap scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    if n_resamples < 2:
        raise UsageError(f"{option('bootstrap', n_resamples)}: at least 2 resamples are needed")
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    rng = np.random.default_rng(seed)
    length = None
    wa: np.ndarray | BlockWeights
    wb: np.ndarray | BlockWeights
    if scheme == "blocks":
        if t_a is None or t_b is None:
            raise UsageError(
                "the time-block bootstrap needs the motions' times",
                hint="build the motions from pose streams or use "
                f"{option('bootstrap_scheme', 'independent')}",
            )
        wa, wb, length = _block_weights(np.asarray(t_a), np.asarray(t_b), n_resamples, rng, block)
    elif method == "kronecker":
        wa = independent_weights(A.shape[0], n_resamples, rng)
        wb = wa
    else:
        wa = independent_weights(A.shape[0], n_resamples, rng)
        wb = independent_weights(B.shape[0], n_resamples, rng)
    samples: list[np.ndarray] = []
    failed = 0
    # replicates that lost (almost) all motions cannot be solved
    usable = (_nonzero_per_row(wa) >= 3) & (_nonzero_per_row(wb) >= 3)
    failed += int((~usable).sum())
    wa, wb = _rows(wa, usable), _rows(wb, usable)
    if method in ("batch", "batch1"):
        if max(A.shape[0], B.shape[0]) * wa.shape[0] > LINEARIZE_ABOVE:
            center_a, center_b = batch_mean(A).mean, batch_mean(B).mean
            means_a, covs_a = linearized_weighted_statistics(A, wa, method, center_a)
            means_b, covs_b = linearized_weighted_statistics(B, wb, method, center_b)
        else:  # each replicate's mean as the estimator computes it, from its own M^1
            means_a, covs_a = weighted_statistics(A, _dense(wa), method)
            means_b, covs_b = weighted_statistics(B, _dense(wb), method)
        for r in range(wa.shape[0]):
            try:
                samples.append(
                    solve_key_equations(means_a[r], covs_a[r], means_b[r], covs_b[r], fit)[0]
                )
            except AxxbError:
                failed += 1
            if progress is not None:
                progress(1)
    else:
        got, bad = _replicates_by_solve(A, B, _dense(wa), _dense(wb), method, fit)
        samples.extend(got)
        failed += bad
        if progress is not None:
            progress(wa.shape[0])
    if len(samples) < 2:
        raise DegenerateMotionError(
            f"the bootstrap failed: only {len(samples)} of {n_resamples} resamples could be "
            "solved; the motions barely determine X"
        )
    stack = np.stack(samples)
    rot_std, rot_axis, tr_std, tr_axis, rot_pct, tr_pct = _summary(np.asarray(X), stack)
    warnings = []
    if failed:
        warnings.append(f"{failed} of {n_resamples} bootstrap resamples could not be solved")
    if rot_pct[99.0] > 90.0:
        warnings.append(
            "some bootstrap resamples flip X by more than 90 deg: the Eq. (21) sign choice "
            "or the eigenvectors are unstable; X is poorly determined"
        )
    return Uncertainty(
        method=method,
        scheme=scheme,
        n_resamples=n_resamples,
        seed=seed,
        rotation_std_deg=rot_std,
        rotation_axis_std_deg=rot_axis,
        translation_std=tr_std,
        translation_axis_std=tr_axis,
        rotation_percentiles_deg=rot_pct,
        translation_percentiles=tr_pct,
        failed=failed,
        samples=stack,
        block_s=length,
        warnings=warnings,
    )

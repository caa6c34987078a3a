"""The real-data pipeline on simulated realistic recordings, and its building blocks.

A recording: a smooth trajectory of the hand (sums of sinusoids in the Lie algebra),
sampled by the hand stream at one rate and by the eye stream at another, on a clock
shifted by a known offset, with jitter, dropped frames, gaps, Gaussian pose noise and a
few gross outliers; X known. The default pipeline is

    reject_temporal_outliers -> estimate_offset + refine -> shift B ->
    build_motions("uniform") -> solve("batch") -> bootstrap(scheme="blocks")
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axxb_cli import calibrate
from axxb_cli.core import motions, robust, se3, simulate, sync, uncertainty
from axxb_cli.core.means import batch_mean, covariance
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.solvers import solve
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError


def _random_transform(rng: np.random.Generator, spread: float) -> np.ndarray:
    rotation = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    return se3.make_transform(rotation, rng.normal(0.0, spread, 3))


def realistic_recording(
    seed: int,
    duration: float = 24.0,
    rate_a: float = 50.0,
    rate_b: float = 20.0,
    offset: float = 0.37,
    n_gaps: int = 4,
    drop: float = 0.05,
    rot_noise_deg: float = 0.3,
    trans_noise: float = 0.003,
    n_outliers: int = 3,
) -> tuple[PoseStream, PoseStream, np.ndarray, float, np.ndarray]:
    """(hand stream, eye stream, X, offset, indices of the eye outliers).

    The eye stream's stamps are true time minus ``offset``: adding ``offset`` to them puts
    them on the hand's clock (the :mod:`axxb_cli.core.sync` convention).
    """
    rng = np.random.default_rng(seed)
    X = _random_transform(rng, 0.08)
    Y = _random_transform(rng, 1.0)  # target in the hand's base frame
    P0 = _random_transform(rng, 0.5)
    axes = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    amp = np.zeros((3, 6))
    amp[:, :3] = np.array([0.6, 0.35, 0.2]) / np.sqrt(3) * rng.uniform(0.6, 1.4, (3, 3))
    amp[:, 3:] = 0.25 / np.sqrt(3) * rng.uniform(0.5, 1.5, (3, 3))
    freq = rng.uniform(0.05, 0.4, (3, 6))
    phase = rng.uniform(0.0, 2.0 * np.pi, (3, 6))

    def hand(t: np.ndarray) -> np.ndarray:
        xi = np.einsum("kc,nkc->nc", amp, np.sin(2 * np.pi * freq * t[:, None, None] + phase))
        xi[:, :3] = xi[:, :3] @ axes.T
        return P0 @ se3.exp(xi)

    t_a = np.arange(0.0, duration, 1.0 / rate_a)
    noise_a = np.concatenate(
        [rng.normal(0, np.radians(0.02), (t_a.size, 3)), rng.normal(0, 2e-4, (t_a.size, 3))], 1
    )
    poses_a = hand(t_a) @ se3.exp(noise_a)
    t_b = np.arange(0.2, duration - 0.2, 1.0 / rate_b)
    t_b = t_b + rng.normal(0.0, 5e-4, t_b.size)
    keep = rng.random(t_b.size) > drop
    for _ in range(n_gaps):
        g0 = rng.uniform(0.0, duration)
        keep &= ~((t_b > g0) & (t_b < g0 + rng.uniform(0.4, 1.5)))
    t_b = t_b[keep]
    noise_b = np.concatenate(
        [
            rng.normal(0, np.radians(rot_noise_deg), (t_b.size, 3)),
            rng.normal(0, trans_noise, (t_b.size, 3)),
        ],
        1,
    )
    poses_b = se3.inverse(Y) @ hand(t_b) @ X @ se3.exp(noise_b)
    bad = rng.choice(np.arange(2, t_b.size - 2), n_outliers, replace=False)
    big = rng.normal(0.0, 1.0, (n_outliers, 6))
    big[:, :3] *= np.radians(30.0) / np.linalg.norm(big[:, :3], axis=1, keepdims=True)
    big[:, 3:] *= 0.3 / np.linalg.norm(big[:, 3:], axis=1, keepdims=True)
    poses_b[bad] = poses_b[bad] @ se3.exp(big)
    a = PoseStream(t_a, poses_a, source="sim-hand")
    b = PoseStream(t_b - offset, poses_b, source="sim-eye")
    return a, b, X, offset, bad


# ------------------------------------------------------------------ the pipeline


def test_default_pipeline_error_within_reported_uncertainty() -> None:
    """>= 90 % of 16 seeds: rotation and translation errors within the reported p95."""
    covered = []
    for seed in range(16):
        a, b, X, _, _ = realistic_recording(seed)
        calibration = calibrate(a, b, method="batch", bootstrap=60, seed=seed)
        spread = calibration.uncertainty
        assert spread is not None
        rot_err, trans_err = transform_difference(calibration.X, X)
        covered.append(spread.covers(np.degrees(rot_err), trans_err, 95.0))
        # the uncertainty is informative, not just huge
        assert spread.rotation_percentiles_deg[95.0] < 10.0
    assert np.mean(covered) >= 0.9, covered


def test_offset_estimate_within_one_sample_period() -> None:
    for seed in range(5):
        a, b, _, offset, _ = realistic_recording(seed, offset=0.37 + 0.9 * seed)
        a, _ = robust.reject_temporal_outliers(a)
        b, _ = robust.reject_temporal_outliers(b)
        estimate = sync.estimate_offset(a, b)
        assert abs(estimate.offset - offset) < 1.0 / 50.0, (seed, estimate)
        refined = sync.refine_offset(a, b, estimate)
        assert abs(refined.offset - offset) < 1.0 / 50.0, (seed, refined)
        assert estimate.correlation > 0.8


def test_negative_offset_and_sign_convention() -> None:
    a, b, _, offset, _ = realistic_recording(3, offset=-1.25)
    estimate = sync.estimate_offset(a, b)
    assert estimate.offset == pytest.approx(offset, abs=0.02)
    # shifting B by the estimate puts its stamps on A's clock: the aligned pairs agree
    aligned = sync.time_aligned_solution(a, b, offset=estimate.offset)
    wrong = sync.time_aligned_solution(a, b, offset=-estimate.offset)
    assert (
        aligned.result.metrics["rotation_residual_rad"]
        < 0.2 * wrong.result.metrics["rotation_residual_rad"]
    )


def test_outliers_rejected_and_few_good_poses_lost() -> None:
    for seed in range(6):
        a, b, _, _, bad = realistic_recording(seed, n_outliers=4)
        rejection = robust.temporal_outliers(b)
        assert not rejection.keep[bad].any(), seed
        assert rejection.n_rejected <= len(bad) + 2
        assert robust.temporal_outliers(a).n_rejected <= 0.01 * len(a)


def test_outliers_would_hurt_without_rejection() -> None:
    """The injected outliers matter: without rejection the batch answer is worse."""
    errors_clean, errors_raw = [], []
    for seed in range(4):
        a, b, X, offset, _ = realistic_recording(seed, n_outliers=6)
        clean_b, _ = robust.reject_temporal_outliers(b)
        for stream, errors in ((clean_b, errors_clean), (b, errors_raw)):
            sets = motions.build_motions(a, sync.shift_stream(stream, offset))
            errors.append(transform_difference(solve(sets.A, sets.B, "batch").X, X)[0])
    assert np.mean(errors_clean) < np.mean(errors_raw)


def test_time_aligned_solution_recovers_x() -> None:
    a, b, X, offset, _ = realistic_recording(1)
    a, _ = robust.reject_temporal_outliers(a)
    b, _ = robust.reject_temporal_outliers(b)
    aligned = sync.time_aligned_solution(a, b)
    assert aligned.offset.offset == pytest.approx(offset, abs=0.01)
    rot, trans = transform_difference(aligned.result.X, X)
    assert np.degrees(rot) < 0.3 and trans < 0.005
    summary = aligned.as_dict()
    assert summary["pairs"] > 300 and summary["offset"]["method"] == "xcorr+residual"


def test_uniform_construction_beats_raw_reference_on_gappy_streams() -> None:
    """The reason for the default: time-uniform sampling of the common support."""
    err_uniform, err_reference = [], []
    for seed in range(6):
        a, b, X, offset, _ = realistic_recording(seed, n_gaps=8, drop=0.2, n_outliers=0)
        b = sync.shift_stream(b, offset)
        for construction, errors in (("uniform", err_uniform), ("reference", err_reference)):
            sets = motions.build_motions(a, b, construction)
            errors.append(transform_difference(solve(sets.A, sets.B, "batch").X, X)[0])
    assert np.mean(err_uniform) < 0.5 * np.mean(err_reference), (err_uniform, err_reference)


# --------------------------------------------------------- motion constructions


def test_batch_x_does_not_depend_on_the_reference_instant() -> None:
    """Eq. (14b) is invariant to a common left factor: any reference gives the same X."""
    a, b, X, offset, _ = realistic_recording(2, n_outliers=0)
    b = sync.shift_stream(b, offset)
    sets = motions.build_motions(a, b)
    # another reference instant multiplies every A by E_a and every B by X^-1 E_a X
    E_a = _random_transform(np.random.default_rng(7), 0.3)
    E_b = se3.inverse(X) @ E_a @ X
    r1 = solve(sets.A, sets.B, "batch")
    r2 = solve(E_a @ sets.A, E_b @ sets.B, "batch")
    np.testing.assert_allclose(r1.cov_a, r2.cov_a, atol=1e-10)
    np.testing.assert_allclose(r1.cov_b, r2.cov_b, atol=1e-10)
    X1 = solve(sets.A, sets.B, "batch").X
    X2 = solve(E_a @ sets.A, E_b @ sets.B, "batch").X
    np.testing.assert_allclose(X1, X2, atol=1e-8)


def test_common_support_excludes_gaps_of_either_stream() -> None:
    t_a = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0])
    t_b = np.array([0.5, 1.5, 2.5, 6.0, 7.0, 11.5, 12.5])
    eye = np.tile(np.eye(4), (7, 1, 1))
    a, b = PoseStream(t_a, eye), PoseStream(t_b, eye)
    starts, ends = motions.common_support(a, b, max_gap_a=1.5, max_gap_b=1.5)
    np.testing.assert_allclose(starts, [0.5, 11.5])
    np.testing.assert_allclose(ends, [2.5, 12.0])
    grid = motions.uniform_grid(starts, ends, 0.5)
    np.testing.assert_allclose(grid, [0.5, 1.0, 1.5, 2.0, 2.5, 11.5, 12.0])


def test_common_support_error_names_both_streams() -> None:
    eye = np.tile(np.eye(4), (4, 1, 1))
    a = PoseStream([0.0, 1.0, 5.0, 6.0], eye, source="hand.csv")
    b = PoseStream([2.0, 3.0, 7.0, 8.0], eye, source="eye.csv")
    with pytest.raises(AxxbError, match=r"hand\.csv.*eye\.csv"):
        motions.common_support(a, b, max_gap_a=1.5, max_gap_b=1.5)


def test_uniform_motions_carry_times_and_exclude_the_reference() -> None:
    a, b, _, offset, _ = realistic_recording(0, n_outliers=0)
    sets = motions.build_motions(a, sync.shift_stream(b, offset))
    assert sets.info["construction"] == "uniform"
    assert sets.t_a is not None and sets.t_b is not None
    assert sets.t_a.shape == (len(sets.A),) and sets.t_b.shape == (len(sets.B),)
    assert np.all(np.diff(sets.t_a) > 0)
    assert sets.info["excluded_s"] > 0.5  # the eye's gaps are left out
    rates = len(sets.A) / len(sets.B)
    assert rates == pytest.approx(50.0 / 20.0, rel=0.1)


def test_spread_pairs_use_every_pose_without_one_reference() -> None:
    i, j = motions.spread_pair_indices(12)
    assert np.all(i < j)
    counts = np.bincount(np.concatenate([i, j]), minlength=12)
    assert counts.min() >= 2 and counts.max() <= 4


def test_split_halves() -> None:
    a, b, _, _, _ = realistic_recording(0, offset=0.0)
    (a1, b1), (a2, b2), middle = motions.split_halves(a, b)
    assert a1.t[-1] <= middle <= a2.t[0] and b1.t[-1] <= middle <= b2.t[0]
    assert len(a1) + len(a2) == len(a)


# ---------------------------------------------------------------- robustness


def test_mahalanobis_trim_removes_gross_outliers_only() -> None:
    rng = np.random.default_rng(3)
    clean = se3.exp(rng.normal(0.0, 0.2, (400, 6)))
    stats = robust.mahalanobis_trim(clean)
    assert stats.rejection.n_rejected == 0
    dirty = clean.copy()
    gross = np.array([[2.5, 0, 0, 10, 0, 0], [0, 2.8, 0, 0, -12, 0], [0, 0, 3, 8, 8, 0]])
    dirty[[5, 50, 200]] = se3.exp(gross)
    stats = robust.mahalanobis_trim(dirty)
    assert set(np.flatnonzero(~stats.rejection.keep)) == {5, 50, 200}
    np.testing.assert_allclose(
        stats.mean, batch_mean(clean[stats.rejection.keep[:400]]).mean, atol=1e-9
    )


def test_trim_motion_sets_reports_counts() -> None:
    rng = np.random.default_rng(4)
    A = se3.exp(rng.normal(0.0, 0.2, (200, 6)))
    B = se3.exp(rng.normal(0.0, 0.2, (150, 6)))
    A[10] = se3.exp(np.array([3.0, 0, 0, 10, 0, 0]))
    sets = motions.MotionSets(A, B, {"n_a": 200, "n_b": 150}, t_a=np.arange(200.0))
    trimmed = robust.trim_motion_sets(sets)
    assert trimmed.info["rejected"] == {"a": 1, "b": 0}
    assert len(trimmed.A) == 199 and trimmed.t_a is not None and 10.0 not in trimmed.t_a
    assert trimmed.warnings


# ---------------------------------------------------------------- bootstrap


def test_weighted_statistics_match_means_module_for_unit_weights() -> None:
    rng = np.random.default_rng(5)
    A = se3.exp(rng.normal(0.0, 0.4, (120, 6)))
    means, covs = uncertainty.weighted_statistics(A, np.ones((2, 120)), "batch", batch_mean(A).mean)
    np.testing.assert_allclose(means[1], batch_mean(A).mean, atol=1e-13)
    np.testing.assert_allclose(covs[0], covariance(A, batch_mean(A).mean), atol=1e-13)
    # integer weights equal repeating the motions
    w = rng.integers(0, 3, 120).astype(float)
    repeated = np.repeat(A, w.astype(int), axis=0)
    means, covs = uncertainty.weighted_statistics(A, w[None], "batch", batch_mean(A).mean)
    np.testing.assert_allclose(means[0], batch_mean(repeated).mean, atol=1e-13)
    np.testing.assert_allclose(covs[0], covariance(repeated, batch_mean(repeated).mean), atol=1e-13)


def test_bootstrap_replicate_means_are_the_estimators_means() -> None:
    """Each replicate's batch mean is what batch_mean gives on the resampled motions, also
    where Eq. (14a) has several roots (widely spread rotations, see test_core_means)."""
    rng = np.random.default_rng(8)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, _ = simulate.generate("eq45", 60, 0.9, X, B0, rng)
    w = rng.multinomial(60, np.full(60, 1 / 60), size=4).astype(float)
    means, covs = uncertainty.weighted_statistics(A, w, "batch")
    for r in range(4):
        repeated = np.repeat(A, w[r].astype(int), axis=0)
        expected = batch_mean(repeated).mean
        np.testing.assert_allclose(means[r], expected, atol=1e-13)
        np.testing.assert_allclose(covs[r], covariance(repeated, expected), atol=1e-13)
    # and the bootstrap itself hands the key equations these means
    seen: list[np.ndarray] = []
    original = uncertainty.solve_key_equations

    def spy(mean_a, cov_a, mean_b, cov_b, fit):  # type: ignore[no-untyped-def]
        seen.append(mean_a)
        return original(mean_a, cov_a, mean_b, cov_b, fit)

    B = np.linalg.inv(X) @ A @ X
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(uncertainty, "solve_key_equations", spy)
        uncertainty.bootstrap(A, B, X, method="batch", n_resamples=6, seed=3, scheme="independent")
    weights = uncertainty.independent_weights(60, 6, np.random.default_rng(3))
    assert len(seen) == 6
    for r in range(6):
        repeated = np.repeat(A, weights[r].astype(int), axis=0)
        np.testing.assert_allclose(seen[r], batch_mean(repeated).mean, atol=1e-13)


def test_bootstrap_is_seeded_and_reports_spread() -> None:
    a, b, _, offset, _ = realistic_recording(0, n_outliers=0)
    sets = motions.build_motions(a, sync.shift_stream(b, offset))
    X = solve(sets.A, sets.B, "batch").X
    first = uncertainty.bootstrap(sets.A, sets.B, X, n_resamples=20, seed=11)
    again = uncertainty.bootstrap(sets.A, sets.B, X, n_resamples=20, seed=11)
    other = uncertainty.bootstrap(sets.A, sets.B, X, n_resamples=20, seed=12)
    np.testing.assert_array_equal(first.samples, again.samples)
    assert not np.array_equal(first.samples, other.samples)
    out = first.as_dict()
    assert out["resamples"] == 20 and out["scheme"] == "independent"
    p = out["rotation_percentiles_deg"]
    assert 0 < p["p50"] <= p["p90"] <= p["p95"] <= p["p99"]
    assert first.rotation_std_deg > 0 and first.translation_std > 0


def test_bootstrap_needs_times_for_blocks_and_a_known_scheme() -> None:
    A = se3.exp(np.random.default_rng(0).normal(0.0, 0.3, (30, 6)))
    with pytest.raises(AxxbError, match="times"):
        uncertainty.bootstrap(A, A, np.eye(4), scheme="blocks")
    with pytest.raises(AxxbError, match="scheme"):
        uncertainty.bootstrap(A, A, np.eye(4), scheme="jackknife")


def test_block_weights_are_shared_by_both_sets() -> None:
    rng = np.random.default_rng(0)
    t_a, t_b = np.linspace(0, 10, 101), np.linspace(0.05, 9.95, 34)
    wa, wb, length = uncertainty.block_weights(t_a, t_b, 5, rng, block=1.0)
    assert length == 1.0
    # a motion's weight is its block's count, the same in both sets
    j = np.flatnonzero((t_b >= 1.0) & (t_b < 2.0))[0]
    np.testing.assert_array_equal(wa[:, 12], wb[:, j])
    assert np.all(wa.sum(axis=1) > 0)

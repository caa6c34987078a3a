"""t_X from the covariances: the Gaussian likelihood of Eq. (18) against Eq. (20b).

Independent expectations: exactness on conjugate data, the minimiser of the divergence
found numerically, the swap identity solve(B, A) = solve(A, B)^-1, unit equivariance, the
fallback on a singular covariance, lower error than Eq. (20b) on simulated recordings and
agreement with the time-aligned answer on the shared real recording.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize
from test_realdata_pipeline import realistic_recording

from axxb_cli.core import motions, robust, se3, simulate, sync
from axxb_cli.core.likelihood import translation_eq20b, translation_likelihood
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.solvers import solve
from axxb_cli.errors import AxxbError

#: The shared recordings: ../shared/data/eth-hand-eye from the repository (or from a
#: directory above it, for worktrees nested deeper).
ETH_DIR = next(
    (
        parent / "shared" / "data" / "eth-hand-eye"
        for parent in Path(__file__).resolve().parents[1:]
        if (parent / "shared" / "data" / "eth-hand-eye").is_dir()
    ),
    Path(__file__).resolve().parents[2] / "shared" / "data" / "eth-hand-eye",
)


def _spd(rng: np.random.Generator, scale: np.ndarray) -> np.ndarray:
    M = rng.normal(size=(6, 6)) * scale[:, None]
    return M @ M.T + 0.1 * np.diag(scale**2)


def _divergence(t: np.ndarray, R: np.ndarray, cov_a: np.ndarray, cov_b: np.ndarray) -> float:
    """Jeffreys divergence of N(0, T Sigma_A T^T) and N(0, Ad(R) Sigma_B Ad(R)^T), by hand."""
    T = np.eye(6)
    T[3:, :3] = -se3.so3_hat(t)
    Ad_R = np.zeros((6, 6))
    Ad_R[:3, :3] = Ad_R[3:, 3:] = R
    model = T @ cov_a @ T.T
    target = Ad_R @ cov_b @ Ad_R.T
    return float(
        np.trace(np.linalg.solve(target, model)) + np.trace(np.linalg.solve(model, target)) - 12
    )


def test_likelihood_is_the_numerical_minimiser_of_the_divergence() -> None:
    rng = np.random.default_rng(4)
    scale = np.array([0.5, 0.4, 0.3, 0.08, 0.05, 0.1])
    R = se3.so3_exp(rng.normal(size=(1, 3)))[0]
    cov_a, cov_b = _spd(rng, scale), _spd(rng, scale)
    t = translation_likelihood(R[None], cov_a[None], cov_b[None])[0]
    numeric = minimize(_divergence, np.zeros(3), args=(R, cov_a, cov_b), tol=1e-14).x
    np.testing.assert_allclose(t, numeric, atol=1e-6)
    # and it is not Eq. (20b)'s answer on such (inconsistent) covariances
    assert np.linalg.norm(t - translation_eq20b(R[None], cov_a[None], cov_b[None])[0]) > 1e-3


@pytest.mark.parametrize("estimator", [translation_likelihood, translation_eq20b])
def test_exact_on_conjugate_covariances(estimator) -> None:
    """Sigma_B = Ad(X^-1) Sigma_A Ad(X^-1)^T exactly: both estimators give t_X to 1e-12."""
    rng = np.random.default_rng(7)
    X = simulate.random_transform(rng)
    cov_a = _spd(rng, np.array([0.5, 0.4, 0.3, 0.2, 0.1, 0.3]))
    Ad = se3.adjoint(se3.inverse(X[None]))[0]
    cov_b = Ad @ cov_a @ Ad.T
    t = estimator(X[None, :3, :3], cov_a[None], cov_b[None])[0]
    np.testing.assert_allclose(t, X[:3, 3], atol=1e-12)


def test_singular_covariance_falls_back_to_eq20b() -> None:
    rng = np.random.default_rng(2)
    R = se3.so3_exp(rng.normal(size=(2, 3)))
    cov = np.stack([_spd(rng, np.ones(6)) for _ in range(4)])
    cov[1, 5, :] = cov[1, :, 5] = 0.0  # no spread along v_z in the second A set
    cov_a, cov_b = cov[:2], cov[2:]
    t = translation_likelihood(R, cov_a, cov_b)
    t_20b = translation_eq20b(R, cov_a, cov_b)
    np.testing.assert_array_equal(t[1], t_20b[1])
    assert np.linalg.norm(t[0] - t_20b[0]) > 1e-3  # the regular problem is not affected


def _noisy_problem(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 200, 0.9, X, B0, rng)
    B = simulate.add_noise(B, 0.02, 0.01, rng)
    return X, A, simulate.scramble(B, 1.0, rng)


@pytest.mark.parametrize("method", ["batch", "batch1", "batch2"])
def test_swapping_the_streams_inverts_x(method: str) -> None:
    """Solving B X' = X' A gives X' = X^-1: the likelihood treats A and B alike."""
    _, A, B = _noisy_problem(3)
    forward = solve(A, B, method)
    backward = solve(B, A, method)
    assert forward.fit == backward.fit == "gated"  # the default fit without times
    np.testing.assert_allclose(backward.X @ forward.X, np.eye(4), atol=1e-10)


def test_eq20b_is_not_swap_symmetric_on_noisy_data() -> None:
    """The identity above is a property of the estimator, not of every estimator."""
    _, A, B = _noisy_problem(3)
    product = solve(B, A, "batch", "paper").X @ solve(A, B, "batch", "paper").X
    assert np.linalg.norm(product[:3, 3]) > 1e-4


def test_translation_scales_with_the_length_unit() -> None:
    _, A, B = _noisy_problem(5)
    A_mm, B_mm = A.copy(), B.copy()
    A_mm[:, :3, 3] *= 1000.0
    B_mm[:, :3, 3] *= 1000.0
    metres = solve(A, B, "batch").X
    millimetres = solve(A_mm, B_mm, "batch").X
    np.testing.assert_allclose(millimetres[:3, :3], metres[:3, :3], atol=1e-9)
    np.testing.assert_allclose(millimetres[:3, 3], 1000.0 * metres[:3, 3], rtol=1e-8)


def test_unknown_estimator_is_refused() -> None:
    _, A, B = _noisy_problem(1)
    with pytest.raises(AxxbError, match="unknown fit 'eq20c'"):
        solve(A, B, "batch", "eq20c")


def test_kronecker_reports_no_batch_estimator() -> None:
    _, A, B = _noisy_problem(0)
    assert solve(A, B, "kronecker").fit is None


def test_likelihood_beats_eq20b_on_simulated_recordings() -> None:
    """Camera-like noise (0.6 deg, 8 mm per pose): 30 recordings, same R_X for both."""
    errors = {"likelihood": [], "paper": []}
    for seed in range(30):
        a, b, X, _, _ = realistic_recording(seed, rot_noise_deg=0.6, trans_noise=0.008)
        a, _ = robust.reject_temporal_outliers(a)
        b, _ = robust.reject_temporal_outliers(b)
        offset = sync.refine_offset(a, b, sync.estimate_offset(a, b)).offset
        sets = motions.build_motions(a, sync.shift_stream(b, offset))
        for estimator, found in errors.items():
            found.append(transform_difference(solve(sets.A, sets.B, "batch", estimator).X, X)[1])
    # measured: mean 3.7 mm against 4.3 mm (20 seeds: 4.0 against 4.3)
    assert np.mean(errors["likelihood"]) < 0.92 * np.mean(errors["paper"])


def _against_time_aligned(hand_file: str, eye_file: str) -> dict[str, tuple[float, float]]:
    """The default pipeline on a shared recording: (rotation deg, distance) of batch from
    the time-aligned kronecker answer, for each fit."""
    from axxb_cli.io.reader import read_stream

    hand, _ = robust.reject_temporal_outliers(read_stream(ETH_DIR / hand_file))
    eye, _ = robust.reject_temporal_outliers(read_stream(ETH_DIR / eye_file))
    aligned = sync.time_aligned_solution(hand, eye)
    sets = motions.build_motions(hand, sync.shift_stream(eye, aligned.offset.offset))
    out = {}
    for fit in ("likelihood", "paper"):
        rotation, distance = transform_difference(
            solve(sets.A, sets.B, "batch", fit).X, aligned.result.X
        )
        out[fit] = (float(np.degrees(rotation)), float(distance))
    return out


@pytest.mark.skipif(not ETH_DIR.is_dir(), reason=f"ETH recordings not present at {ETH_DIR}")
def test_primesense_recording_within_half_a_degree_and_10_mm_of_time_aligned() -> None:
    """Issue 7's goal on the shared hand-held camera recording (measured 0.04 deg, 3 mm)."""
    found = _against_time_aligned(
        "2017-04-09-18-14-38_vicon_prime_sense.csv",
        "2017-04-09-18-14-38_W_camera_rgb_image_raw.csv",
    )
    assert found["likelihood"][0] < 0.5 and found["likelihood"][1] < 0.010
    assert found["paper"][1] > 0.012  # the paper's Eq. (20b) alone: 15.7 mm


# ------------------------------------------------------------------ the free angle


def _yaw_dominated(seed: int, n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motions rotating mostly about one axis (std 0.8 rad; 0.05 rad about the others),
    with anisotropic translations, A and B drawn independently, B noisy: the two small
    eigenvalues of the rotation covariance coincide up to sampling noise."""
    rng = np.random.default_rng(100 + seed)
    X = simulate.random_transform(rng, 1.0)
    spread = np.array([0.05, 0.05, 0.8, 0.15, 0.05, 0.1])
    twists = rng.normal(size=(n, 6)) * spread
    frame = simulate.random_transform(rng, 2.0)
    frame[:3, 3] = 0.0
    mean = simulate.random_transform(rng, 1.0)
    A = mean @ frame @ se3.exp(twists) @ se3.inverse(frame[None])
    A_other = mean @ frame @ se3.exp(rng.normal(size=(n, 6)) * spread) @ se3.inverse(frame[None])
    B = simulate.add_noise(se3.inverse(X[None]) @ A_other @ X, 0.005, 0.003, rng)
    return X, A, B


def test_free_angle_fitted_where_eq21_cannot_fix_it() -> None:
    """12 yaw-dominated problems: Eq. (21) alone is off by 8-180 deg (its eigenvectors in
    the degenerate plane are noise); with the free angle fitted, batch is within 2 deg."""
    paper, fitted = [], []
    for seed in range(12):
        X, A, B = _yaw_dominated(seed)
        result = solve(A, B, "batch")
        assert result.metrics["eigengap_a"] < 1e-2
        assert result.metrics["free_angle_rad"] > 0.0
        assert any("fitted by the likelihood" in w for w in result.warnings)
        fitted.append(np.degrees(transform_difference(result.X, X)[0]))
        paper.append(np.degrees(transform_difference(solve(A, B, "batch", "paper").X, X)[0]))
    # measured: max 1.7 deg (mean 1.1) against a mean of 73 deg
    assert max(fitted) < 2.5, fitted
    assert np.mean(paper) > 30.0 and min(paper) > 1.0, paper


def test_free_angle_left_alone_on_exact_data() -> None:
    """Exactly conjugate sets with a degenerate spectrum: Eq. (21) is exact, J is zero,
    nothing is refined and X stays exact."""
    X, A, _ = _yaw_dominated(0)
    B = se3.inverse(X[None]) @ A @ X
    result = solve(A, B, "batch")
    assert result.metrics["eigengap_a"] < 1e-2
    assert result.metrics["free_angle_rad"] == 0.0
    rotation, distance = transform_difference(result.X, X)
    assert rotation < 1e-9 and distance < 1e-9


def test_free_angle_error_is_the_first_order_eigenvector_error() -> None:
    from axxb_cli.core.likelihood import free_angle_error

    lam = np.array([[1.0, 1.1, 5.0]])
    assert free_angle_error(lam, lam)[0] == 0.0
    noisy = lam + np.array([[0.01, -0.01, 0.0]])
    # mismatch 0.01 over the pair's gap of (0.1 + 0.08) / 2
    assert free_angle_error(lam, noisy)[0] == pytest.approx(0.01 / 0.09)
    # the closest pair may be the upper one
    upper = np.array([[0.2, 3.0, 3.05]])
    shifted = upper + np.array([[0.0, 0.0, 0.005]])
    assert free_angle_error(upper, shifted)[0] == pytest.approx(0.005 / 0.0525)


@pytest.mark.skipif(not ETH_DIR.is_dir(), reason=f"ETH recordings not present at {ETH_DIR}")
def test_falcon_recording_free_angle() -> None:
    """falcon, camera d: a multicopter yawing (relative eigen-gap 1e-3). Eq. (21) alone
    lands 9.6 deg from the time-aligned answer; with the free angle fitted 1.4 deg / 8 mm."""
    found = _against_time_aligned(
        "5_falcon_merged_vicon_falcon-2017-04-07-12-36-38.csv",
        "5_falcon_merged-2017-04-07-12-36-38_W_d.csv",
    )
    assert found["likelihood"][0] < 2.0 and found["likelihood"][1] < 0.010
    assert found["paper"][0] > 5.0


def test_fallback_decision_does_not_depend_on_the_length_unit() -> None:
    """Translations in metres, millimetres or micrometres: the same fit and the same X."""
    for seed in (2, 3):
        _, A, B = _yaw_dominated(seed)
        reference = solve(A, B, "batch")
        for scale in (1e3, 1e6):
            A_s, B_s = A.copy(), B.copy()
            A_s[:, :3, 3] *= scale
            B_s[:, :3, 3] *= scale
            scaled = solve(A_s, B_s, "batch")
            assert scaled.fit == reference.fit == "gated"
            np.testing.assert_allclose(scaled.X[:3, :3], reference.X[:3, :3], atol=1e-8)
            np.testing.assert_allclose(scaled.X[:3, 3], scale * reference.X[:3, 3], rtol=1e-7)


def test_singular_covariance_falls_back_with_a_warning() -> None:
    """Pure rotations as A (no translational spread): the likelihood is undefined, X comes
    from Eqs. (20b)-(21), exactly as with fit="paper", and a warning says so."""
    rng = np.random.default_rng(5)
    X = simulate.random_transform(rng)
    A = se3.exp(np.concatenate([rng.normal(0.0, [0.3, 0.5, 0.8], (60, 3)), np.zeros((60, 3))], 1))
    B = simulate.scramble(se3.inverse(X[None]) @ A @ X, 1.0, rng)
    result = solve(A, B, "batch")
    assert result.fit == "paper"
    assert any("likelihood fit of Eq. (18) is undefined" in w for w in result.warnings)
    np.testing.assert_array_equal(result.X, solve(A, B, "batch", "paper").X)
    assert transform_difference(result.X, X)[0] < 1e-9


def test_free_angle_fit_never_increases_the_divergence() -> None:
    """Near-degenerate covariances with unrelated means (Eq. 17 then prefers arbitrary
    candidates): the refined R_X never fits Eq. (18) worse than Eq. (21)'s."""
    from axxb_cli.core.likelihood import refine_free_angle

    rng = np.random.default_rng(11)
    refined = 0
    for _ in range(60):
        Q = se3.so3_exp(rng.normal(size=(1, 3)))[0]
        # positive definite with the rotation block Q diag Q^T: L L^T, L lower triangular
        L = np.zeros((6, 6))
        L[:3, :3] = np.linalg.cholesky(Q @ np.diag([0.05, 0.0501, 0.8]) @ Q.T)
        L[3:, :3] = 0.1 * rng.normal(size=(3, 3))
        L[3:, 3:] = np.linalg.cholesky(_spd(rng, np.full(6, 0.1))[:3, :3])
        cov_a = L @ L.T
        cov_b = cov_a + 1e-3 * _spd(rng, np.ones(6)) / 6.0
        _, Q_a = np.linalg.eigh(cov_a[:3, :3])
        _, Q_b = np.linalg.eigh(cov_b[:3, :3])
        R0 = Q_a @ Q_b.T
        if np.linalg.det(R0) < 0:
            R0 = Q_a @ np.diag([1.0, 1.0, -1.0]) @ Q_b.T
        mean_a, mean_b = simulate.random_transform(rng), simulate.random_transform(rng)
        fit = refine_free_angle(R0, mean_a, cov_a, mean_b, cov_b)
        if fit is not None:
            refined += 1
            assert fit.divergence <= fit.divergence_before
            np.testing.assert_allclose(fit.R @ fit.R.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(fit.R) == pytest.approx(1.0)
    assert refined > 10

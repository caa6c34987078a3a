"""Issue 15: the gated free angle and the window fits of R_X (core/likelihood.py, windows.py).

Independent expectations: the known X of simulated recordings with the failure (near-equal
rotation eigenvalues, anisotropic camera noise, a pose-dependent systematic rotation
error), exactness on exact data (the paper's claim), the time-aligned answer of the shared
real recordings, the bootstrap's coverage of the actual error, and the divergence the
window fit minimises checked against its definition.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_realdata_pipeline import realistic_recording

from axxb_cli import calibrate
from axxb_cli.core import likelihood, motions, robust, se3, simulate, sync, windows
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.solvers import solve, solve_many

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


def _degrees(X_hat: np.ndarray, X: np.ndarray) -> float:
    return float(np.degrees(transform_difference(X_hat, X)[0]))


# ------------------------------------------------------------------ the failure


def test_simulator_reproduces_the_failure_and_the_default_fixes_it() -> None:
    """20 simulated recordings with the failure of issue 15. Eq. (21) alone is off by more
    than 1.5 deg on average (measured 1.56), the default batch answer (fit windows, with
    the motions' times) by at most 0.6 deg (measured 0.54); gated alone 0.68."""
    eq21, default, gated = [], [], []
    for seed in range(20):
        a, b, X, _info = simulate.systematic_error_recording(seed)
        sets = motions.build_motions(a, b)
        result = solve(sets.A, sets.B, "batch", t_a=sets.t_a, t_b=sets.t_b)
        assert 0.05 <= result.metrics["eigengap_a"] <= 0.3  # the near-equal pair
        assert result.fit == "windows"
        default.append(_degrees(result.X, X))
        eq21.append(_degrees(solve(sets.A, sets.B, "batch", "paper").X, X))
        gated.append(_degrees(solve(sets.A, sets.B, "batch", "gated").X, X))
    assert np.mean(eq21) > 1.5, eq21
    assert np.mean(default) <= 0.6, default
    assert np.mean(gated) < 0.5 * np.mean(eq21), gated


def test_simulated_error_is_about_the_distinct_eigenvector() -> None:
    """The diagnosis of the issue on the simulator: Eq. (21)'s error lies mostly about the
    eigenvector whose eigenvalue is distinct, and vanishes without the systematic error."""
    a, b, X, _ = simulate.systematic_error_recording(0)
    sets = motions.build_motions(a, b)
    result = solve(sets.A, sets.B, "batch", "paper")
    error = X[:3, :3] @ se3.so3_log((X[:3, :3].T @ result.X[:3, :3])[None])[0]
    lam, Q = np.linalg.eigh(result.cov_a[:3, :3])
    distinct = Q[:, 2] if lam[1] - lam[0] < lam[2] - lam[1] else Q[:, 0]
    assert abs(error @ distinct) > 0.8 * np.linalg.norm(error)
    a, b, X, _ = simulate.systematic_error_recording(0, systematic_deg=0.0)
    sets = motions.build_motions(a, b)
    assert _degrees(solve(sets.A, sets.B, "batch", "paper").X, X) < 0.3 * np.degrees(
        np.linalg.norm(error)
    )


# ------------------------------------------------------------------ exact data


@pytest.mark.parametrize("method", ["batch", "batch1", "batch2"])
@pytest.mark.parametrize("fit", ["windows", "gated", "halves"])
def test_exact_data_unchanged(method: str, fit: str) -> None:
    """Exact scrambled data (Eq. 44): every gated / window fit gives the likelihood fit's
    X to 1e-12 (the gate never fires: the rotation spectra agree exactly), and batch's
    X is exact."""
    rng = np.random.default_rng(3)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 60, 0.9, X, B0, rng)
    B = simulate.scramble(B, 0.5, rng)
    reference = solve(A, B, method, "likelihood").X
    times = np.arange(60.0)
    for t_a, t_b in ((None, None), (times, times)):
        found = solve(A, B, method, fit, t_a=t_a, t_b=t_b)
        if fit == "halves" and t_a is not None:
            continue  # the halves fit everywhere: checked below against the truth
        np.testing.assert_allclose(found.X, reference, atol=1e-12)
    if method == "batch":
        assert transform_difference(reference, X)[0] < 1e-12


def test_halves_fit_exact_on_exact_recordings() -> None:
    """Unscrambled exact data with times (each window's A and B motions conjugate): the
    halves fit everywhere keeps X exact."""
    rng = np.random.default_rng(4)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 80, 0.9, X, B0, rng)
    times = np.arange(80.0)
    halves = solve(A, B, "batch", "halves", t_a=times, t_b=times)
    assert halves.fit == "halves"
    assert transform_difference(halves.X, X)[0] < 1e-9
    assert transform_difference(halves.X, X)[1] < 1e-9


def test_gate_never_fires_on_zero_divergence() -> None:
    assert not likelihood.gate_fires(0.0, 0.0)
    ratio = likelihood.FREE_ANGLE_GATE_RATIO
    assert likelihood.gate_fires(1.01 * ratio, 1.0)
    assert not likelihood.gate_fires(0.99 * ratio, 1.0)


# ------------------------------------------------------------------ window fit pieces


def test_rotation_divergence_is_zero_only_at_the_conjugating_rotation() -> None:
    rng = np.random.default_rng(1)
    R = se3.so3_exp(rng.normal(size=(1, 3)))[0]
    M = rng.normal(size=(3, 3, 3))
    rot_a = M @ M.transpose(0, 2, 1) + 0.1 * np.eye(3)
    rot_b = R.T @ rot_a @ R
    assert windows.rotation_divergence(R, rot_a, rot_b) == pytest.approx(0.0, abs=1e-10)
    # by hand, for a perturbed R: sum of the two traces minus 6 per window
    R1 = R @ se3.so3_exp(np.array([[0.05, -0.02, 0.03]]))[0]
    by_hand = sum(
        np.trace(np.linalg.solve(R1 @ b @ R1.T, a)) + np.trace(np.linalg.solve(a, R1 @ b @ R1.T))
        for a, b in zip(rot_a, rot_b, strict=True)
    )
    assert windows.rotation_divergence(R1, rot_a, rot_b) == pytest.approx(by_hand - 18.0)
    assert by_hand - 18.0 > 1e-4
    # the local minimisation from the perturbed start finds R back
    found, J, J0 = windows.fit_rotation_to_windows(R1, rot_a, rot_b)
    assert J < 1e-10 < J0
    assert se3.rotation_angle((found.T @ R)[None])[0] < 1e-5


def test_windows_cut_the_common_span() -> None:
    edges = windows.window_edges(np.array([0.0, 5.0, 10.0]), np.array([1.0, 9.0]), 4)
    np.testing.assert_allclose(edges, [1.0, 3.0, 5.0, 7.0, 9.0])
    index = windows.window_index(np.array([0.0, 1.0, 2.9, 3.0, 8.9, 9.0, 12.0]), edges)
    np.testing.assert_array_equal(index, [0, 0, 0, 1, 3, 3, 3])


def test_without_times_the_window_fit_is_the_gated_one_with_a_reason() -> None:
    a, b, _X, _ = simulate.systematic_error_recording(2, duration=30.0)
    sets = motions.build_motions(a, b)
    gated = solve(sets.A, sets.B, "batch", "gated")
    assert gated.metrics["free_angle_rad"] > 0.0  # the gate fires on this one
    plain = windows.solve_windows(sets.A, sets.B, None, None, "batch", "windows")
    np.testing.assert_array_equal(plain.X, gated.X)
    assert plain.fit == "gated"
    assert any("needs the motions' times" in w for w in plain.warnings)
    timed = solve(sets.A, sets.B, "batch", t_a=sets.t_a, t_b=sets.t_b)
    assert timed.fit == "windows" and timed.metrics["window_turn_rad"] > 0.0
    # solve_many (no times) gives the gated fit, bit for bit as solve
    many = solve_many(sets.A[None], sets.B[None], "batch", "windows")[0]
    np.testing.assert_array_equal(many.X, gated.X)


# ------------------------------------------------------------------ uncertainty


def test_bootstrap_covers_the_default_estimators_error() -> None:
    """calibrate() with the window fit: the block bootstrap's p95 (replicates by
    the gated fit, as uncertainty.bootstrap computes them with fit="windows") covers the
    error of the window-fit estimate in >= 90 % of 8 realistic recordings and of 8
    recordings with the systematic error (measured: all 16; 23 of 24 with 12 of each)."""
    covered, ratios = [], []
    cases = [realistic_recording(seed) for seed in range(8)]
    cases += [simulate.systematic_error_recording(seed, duration=30.0) for seed in range(8)]
    for index, (a, b, X, *_rest) in enumerate(cases):
        seed = index % 8
        calibration = calibrate(a, b, method="batch", bootstrap=40, seed=seed)
        result, spread = calibration.result, calibration.uncertainty
        assert spread is not None
        rot, trans = transform_difference(result.X, X)
        covered.append(spread.covers(np.degrees(rot), trans, 95.0))
        ratios.append(np.degrees(rot) / spread.rotation_percentiles_deg[95.0])
        assert spread.rotation_percentiles_deg[95.0] < 10.0
    assert np.mean(covered) >= 0.9, (covered, ratios)


# ------------------------------------------------------------------ shared recordings


def _against_time_aligned(hand_file: str, eye_file: str, fits: tuple[str, ...]):
    from axxb_cli.io.reader import read_stream

    hand, _ = robust.reject_temporal_outliers(read_stream(ETH_DIR / hand_file))
    eye, _ = robust.reject_temporal_outliers(read_stream(ETH_DIR / eye_file))
    aligned = sync.time_aligned_solution(hand, eye)
    sets = motions.build_motions(hand, sync.shift_stream(eye, aligned.offset.offset))
    out = {}
    for fit in fits:
        found = solve(sets.A, sets.B, "batch", fit, t_a=sets.t_a, t_b=sets.t_b)
        rotation, distance = transform_difference(found.X, aligned.result.X)
        out[fit] = (float(np.degrees(rotation)), float(distance))
    return out


@pytest.mark.skipif(not ETH_DIR.is_dir(), reason=f"ETH recordings not present at {ETH_DIR}")
def test_shared_recordings_with_the_window_fit() -> None:
    """PrimeSense: the gate keeps Eq. (21), 0.04 deg / 3.3 mm from the time-aligned answer
    (the halves everywhere: 0.49 deg). falcon d: 1.44 deg with the likelihood's angle,
    0.47 deg / 8.0 mm with the window fit."""
    prime = _against_time_aligned(
        "2017-04-09-18-14-38_vicon_prime_sense.csv",
        "2017-04-09-18-14-38_W_camera_rgb_image_raw.csv",
        ("windows", "likelihood"),
    )
    assert prime["windows"][0] < 0.1 and prime["windows"][1] < 0.004
    assert prime["windows"] == prime["likelihood"]
    falcon = _against_time_aligned(
        "5_falcon_merged_vicon_falcon-2017-04-07-12-36-38.csv",
        "5_falcon_merged-2017-04-07-12-36-38_W_d.csv",
        ("windows", "likelihood"),
    )
    assert falcon["likelihood"][0] > 1.3
    assert falcon["windows"][0] < 0.8 and falcon["windows"][1] < 0.010


def test_times_must_match_the_motions() -> None:
    from axxb_cli.errors import UsageError

    a, b, _X, _ = simulate.systematic_error_recording(1, duration=10.0)
    sets = motions.build_motions(a, b)
    with pytest.raises(UsageError, match="one time per motion"):
        solve(sets.A, sets.B, "batch", t_a=sets.t_a[:-1], t_b=sets.t_b)


def test_closed_form_angle_profile_equals_direct_evaluation() -> None:
    """The free angle's profile J*(phi) from five samples per family (trigonometric
    polynomials of degree 2) equals J at the likelihood translation, computed directly."""
    rng = np.random.default_rng(8)
    scale = np.array([0.5, 0.4, 0.3, 0.1, 0.05, 0.1])
    M = rng.normal(size=(2, 6, 6)) * scale[:, None]
    cov_a, cov_b = M @ M.transpose(0, 2, 1) + 0.1 * np.diag(scale**2)
    Q_a, Q_b = np.linalg.eigh(cov_a[:3, :3])[1], np.linalg.eigh(cov_b[:3, :3])[1]
    families = np.stack([np.eye(3), np.diag([-1.0, 1.0, -1.0])])

    def rotations(phi: np.ndarray) -> np.ndarray:
        turn = se3.so3_exp(phi.reshape(-1, 1) * np.array([0.0, 0.0, 1.0]))
        return Q_a @ turn.reshape(*phi.shape, 3, 3) @ families[:, None] @ Q_b.T

    phi = rng.uniform(-np.pi, np.pi, (2, 40))
    closed = likelihood._AngleProfile(rotations, cov_a, cov_b)(phi)
    R = rotations(phi).reshape(-1, 3, 3)
    ca, cb = np.broadcast_to(cov_a, (80, 6, 6)), np.broadcast_to(cov_b, (80, 6, 6))
    t = likelihood.translation_likelihood(R, ca, cb)
    direct = likelihood.jeffreys_divergence(R, t, ca, cb).reshape(2, 40)
    np.testing.assert_allclose(closed, direct, rtol=1e-9, atol=1e-10)
    assert direct.max() - direct.min() > 0.1  # the angle matters

"""Accuracy of the four solvers on the paper's Sec. IV data, and their refusals."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import se3, simulate
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.solvers import SOLVERS, solve
from axxb_cli.errors import AxxbError

RATES = [round(0.1 * k, 1) for k in range(11)]
GENERATORS = ["eq44", "eq45"]


def _trial(generator: str, rate: float, seed: int, n: int = 50, sigma: float = 0.9):
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    B0 = simulate.random_transform(rng)
    A, B = simulate.generate(generator, n, sigma, X, B0, rng)
    return X, A, simulate.scramble(B, rate, rng)


def _errors(method: str, generator: str, rate: float, trials: int, seed0: int = 0):
    out = []
    for k in range(trials):
        X, A, B = _trial(generator, rate, seed0 + 1000 * k + int(rate * 100))
        result = solve(A, B, method)
        out.append((rotation_error(result.X, X), translation_error(result.X, X)))
    return np.array(out)


@pytest.mark.parametrize("generator", GENERATORS)
@pytest.mark.parametrize("method", ["batch1", "batch2"])
def test_batch1_batch2_rotation_exact_at_every_rate(method: str, generator: str) -> None:
    for rate in RATES:
        errors = _errors(method, generator, rate, trials=3)
        assert errors[:, 0].max() <= 1e-12, (rate, errors[:, 0].max())


@pytest.mark.parametrize("generator", GENERATORS)
def test_converged_batch_exact_in_rotation_and_translation(generator: str) -> None:
    for rate in RATES:
        errors = _errors("batch", generator, rate, trials=3)
        assert errors.max() <= 1e-12, (rate, errors.max(axis=0))


@pytest.mark.parametrize("generator", GENERATORS)
def test_kronecker_needs_correspondence(generator: str) -> None:
    exact = _errors("kronecker", generator, 0.0, trials=5)
    assert exact.max() <= 1e-12
    for rate in (0.5, 0.7, 1.0):
        scrambled = _errors("kronecker", generator, rate, trials=10)
        assert scrambled[:, 0].mean() >= 1e-2, rate


def test_batch2_translation_better_than_batch1_on_eq44() -> None:
    t1 = _errors("batch1", "eq44", 0.3, trials=20)[:, 1]
    t2 = _errors("batch2", "eq44", 0.3, trials=20)[:, 1]
    assert t2.mean() < t1.mean()
    assert t1.mean() > 1e-6  # batch1's translation is genuinely approximate (Fig. 3)


@pytest.mark.parametrize("method", ["batch", "batch1", "batch2"])
def test_batch_methods_permutation_invariant(method: str) -> None:
    _X, A, B = _trial("eq44", 0.0, seed=11)
    rng = np.random.default_rng(0)
    reference = solve(A, B, method).X
    for _ in range(3):
        permuted = solve(A[rng.permutation(len(A))], B[rng.permutation(len(B))], method).X
        assert np.abs(permuted - reference).max() <= 1e-10


def test_unequal_counts_and_independent_samples() -> None:
    """Without any shared sample, X is still found when the distribution is anisotropic."""
    rng = np.random.default_rng(3)
    X = simulate.random_transform(rng)
    B0 = simulate.random_transform(rng, 0.5)
    std = np.array([0.2, 0.4, 0.7, 0.3, 0.5, 0.8])
    errors = []
    for n_a, n_b in ((300, 200), (3000, 2000)):
        A = X @ B0 @ se3.exp(rng.standard_normal((n_a, 6)) * std) @ se3.inverse(X)
        B = B0 @ se3.exp(rng.standard_normal((n_b, 6)) * std)
        result = solve(A, B, "batch")
        assert (result.n_a, result.n_b) == (n_a, n_b)
        errors.append(rotation_error(result.X, X))
    assert errors[1] < 0.05
    assert errors[1] < errors[0]


def test_isotropic_independent_samples_flagged_ambiguous() -> None:
    """Eq. (45) data has equal population eigenvalues: only shared samples pin R_X down."""
    flagged = 0
    for seed in range(5):
        X, A, B = _trial("eq45", 0.0, seed=12 + seed, n=60)
        result = solve(A[:40], B[10:], "batch")
        if rotation_error(result.X, X) > 0.5:
            flagged += bool(result.warnings)
        else:
            flagged += 1
    assert flagged == 5


def test_key_equations_hold_on_exact_data() -> None:
    _X, A, B = _trial("eq45", 0.4, seed=13)
    result = solve(A, B, "batch")
    # Eq. (17) and Eq. (18) on the returned means and covariances.
    assert np.allclose(result.mean_a @ result.X, result.X @ result.mean_b, atol=1e-12)
    Ad = se3.adjoint(se3.inverse(result.X))
    assert np.allclose(Ad @ result.cov_a @ Ad.T, result.cov_b, atol=1e-11)
    m = result.metrics
    assert m["rotation_residual_rad"] < 1e-12 and m["covariance_residual"] < 1e-12
    assert m["spectrum_mismatch"] < 1e-12
    assert 0 < m["eigengap_a"] <= 1 and abs(m["eigengap_a"] - m["eigengap_b"]) < 1e-9
    assert m["candidate_ratio"] < 0.5
    assert result.warnings == []


def test_batch2_falls_back_consistently_when_eq39_has_no_root() -> None:
    fallbacks = 0
    for seed in range(40):
        X, A, B = _trial("eq45", 0.5, seed=200 + seed)
        result = solve(A, B, "batch2")
        if result.convergence.get("fallback"):
            fallbacks += 1
            assert any("fell back" in w for w in result.warnings)
            batch1 = solve(A, B, "batch1")
            assert np.allclose(result.X, batch1.X, atol=1e-14)
            assert rotation_error(result.X, X) <= 1e-12
        else:
            assert result.warnings == []
    assert fallbacks > 0


def test_registry_entries() -> None:
    assert set(SOLVERS) == {
        "batch", "batch1", "batch2", "kronecker",
        "tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li",
    }  # fmt: skip
    assert SOLVERS["kronecker"].needs_correspondence
    assert not any(SOLVERS[m].needs_correspondence for m in ("batch", "batch1", "batch2"))


# ------------------------------------------------------------------------ bad input


def _good():
    return _trial("eq44", 0.0, seed=21)


def test_unknown_method() -> None:
    _, A, B = _good()
    with pytest.raises(AxxbError, match="unknown method 'tsia'"):
        solve(A, B, "tsia")


def test_too_few_motions() -> None:
    _, A, B = _good()
    with pytest.raises(AxxbError, match="needs at least 3"):
        solve(A[:2], B, "batch")


def test_non_finite() -> None:
    _, A, B = _good()
    A[7, 0, 3] = np.nan
    with pytest.raises(AxxbError, match=r"A\[7\] contains NaN"):
        solve(A, B, "batch1")


def test_not_rigid_names_index_and_deviation() -> None:
    _, A, B = _good()
    B[4, :3, :3] *= 1.01
    with pytest.raises(AxxbError, match=r"B\[4\] is not a rigid transform: \|R\^T R - I\| = 0\.0"):
        solve(A, B, "batch")


def test_reflection_refused() -> None:
    _, A, B = _good()
    A[3, :3, :3] = A[3, :3, :3] @ np.diag([1.0, 1.0, -1.0])
    with pytest.raises(AxxbError, match=r"A\[3\].*det R = -1"):
        solve(A, B, "batch")


def test_wrong_shape() -> None:
    with pytest.raises(AxxbError, match="shape"):
        solve(np.zeros((5, 3, 3)), np.zeros((5, 4, 4)), "batch")


@pytest.mark.parametrize("method", ["batch", "batch1", "batch2", "kronecker"])
def test_single_axis_rotations_refused(method: str) -> None:
    rng = np.random.default_rng(5)
    X = simulate.random_transform(rng)
    angles = rng.uniform(-1, 1, 30)
    xi = np.zeros((30, 6))
    xi[:, 2] = angles
    xi[:, 3:] = rng.standard_normal((30, 3))
    B = se3.exp(xi)
    A = X @ B @ se3.inverse(X)
    with pytest.raises(AxxbError, match=r"axis|axes"):
        solve(A, B, method)


def test_near_degenerate_spectrum_warns() -> None:
    rng = np.random.default_rng(6)
    X = simulate.random_transform(rng)
    # Symmetric set with rotation variances 0.25, 0.2525, 0.09: relative gap 2.5e-3 / 0.2525.
    scales = np.array([0.5, 0.5 * np.sqrt(1.01), 0.3])
    omegas = np.concatenate([np.diag(scales), -np.diag(scales)])
    B = se3.exp(np.concatenate([omegas, 0.1 * rng.standard_normal((6, 3))], axis=1))
    A = X @ B @ se3.inverse(X)
    result = solve(A, B, "batch1")
    assert 1e-3 < result.metrics["eigengap_a"] < 1e-2
    assert any("poorly determined" in w and "eigen-gap" in w for w in result.warnings)
    # An exact coincidence: rotations about x and y by the same amounts, symmetric set.
    omegas = np.concatenate([np.diag([0.5, 0.5, 0.3]), -np.diag([0.5, 0.5, 0.3])])
    B2 = se3.exp(np.concatenate([omegas, np.zeros((6, 3))], axis=1))
    A2 = X @ B2 @ se3.inverse(X)
    with pytest.raises(AxxbError, match="eigen-gap"):
        solve(A2, B2, "batch1")


def test_kronecker_unequal_counts() -> None:
    _, A, B = _good()
    with pytest.raises(AxxbError, match="kronecker needs corresponding pairs"):
        solve(A, B[:-1], "kronecker")


def test_mismatched_streams_warn() -> None:
    _X, A, _ = _trial("eq45", 0.0, seed=31)
    _, _, B_other = _trial("eq44", 0.0, seed=32)
    result = solve(A, B_other, "batch")
    assert result.metrics["spectrum_mismatch"] > 0.2
    assert any("do not fit AX = XB" in w for w in result.warnings)


@pytest.mark.parametrize("level", [1e-3, 1e-2, 1e-1])
@pytest.mark.parametrize("method", ["batch", "batch1", "batch2", "kronecker"])
def test_noisy_data_gives_rigid_finite_x(level: float, method: str) -> None:
    rng = np.random.default_rng(int(level * 1e4))
    X, A, B = _trial("eq45", 0.0, seed=41)
    A = simulate.add_noise(A, level, level, rng)
    B = simulate.add_noise(B, level, level, rng)
    result = solve(A, B, method)
    R = result.X[:3, :3]
    assert np.all(np.isfinite(result.X))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    assert rotation_error(result.X, X) < 50 * level + 1e-9


def test_kronecker_warns_on_pairs_that_do_not_correspond() -> None:
    X, A, B = _trial("eq44", 1.0, seed=51)
    result = solve(A, B, "kronecker")
    assert rotation_error(result.X, X) > 0.1
    assert result.metrics["rotation_residual_rad"] > 0.5
    assert any("pairs do not fit" in w for w in result.warnings)
    X, A, B = _trial("eq44", 0.0, seed=51)
    assert solve(A, B, "kronecker").warnings == []


def test_inverted_stream_fails_eq18_and_says_so() -> None:
    """A forgotten inversion keeps the spectra equal (log R^-1 = -log R) but not Eq. (18)."""
    flagged = 0
    for seed in range(5):
        X, A, B = _trial("eq45", 0.0, seed=60 + seed)
        result = solve(A, se3.inverse(B), "batch")
        assert result.metrics["spectrum_mismatch"] < 1e-9
        if rotation_error(result.X, X) > 0.1:
            flagged += any(
                "Eq. 18" in w or "Eq. 17" in w or "ambiguous" in w for w in result.warnings
            )
        else:
            flagged += 1
    assert flagged == 5

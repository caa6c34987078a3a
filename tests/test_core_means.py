"""The three means of the paper and the Eq. (14b) covariance."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import means, se3, secondorder, simulate


def _data(generator: str = "eq45", seed: int = 0, n: int = 50, sigma: float = 0.9):
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    B0 = simulate.random_transform(rng)
    A, B = simulate.generate(generator, n, sigma, X, B0, rng)
    return X, A, B


@pytest.mark.parametrize("generator", ["eq44", "eq45"])
def test_batch_mean_solves_eq14a(generator: str) -> None:
    _, A, _ = _data(generator)
    result = means.batch_mean(A)
    assert result.converged
    residual = se3.log(se3.inverse(result.mean) @ A).sum(axis=0)
    assert np.linalg.norm(residual) < 1e-12


@pytest.mark.parametrize("generator", ["eq44", "eq45"])
def test_batch_mean_is_equivariant(generator: str) -> None:
    X, A, B = _data(generator, seed=5)
    rng = np.random.default_rng(9)
    M_a = means.batch_mean(A[rng.permutation(len(A))]).mean
    M_b = means.batch_mean(B).mean
    assert np.allclose(M_a, X @ M_b @ se3.inverse(X), atol=1e-12)


def test_first_order_mean_closed_form() -> None:
    _, A, _ = _data("eq44")
    M1 = means.first_order_mean(A)
    R_hat = A[:, :3, :3].mean(axis=0)
    U, _, Vt = np.linalg.svd(R_hat)
    assert np.allclose(M1[:3, :3], U @ Vt, atol=1e-14)  # Eq. (33), det(U V^T) = +1 here
    assert np.allclose(M1[:3, 3], A[:, :3, 3].mean(axis=0))  # Eq. (34)
    assert np.allclose(M1[3], [0, 0, 0, 1])


def test_second_order_jacobian_matches_finite_differences() -> None:
    _, A, _ = _data("eq45", seed=1)
    M = means.first_order_mean(A) @ se3.exp(np.array([0.05, -0.02, 0.03, 0.1, 0.0, -0.1]))
    J = secondorder.second_order_jacobian(M, A)
    h = 1e-6
    J_fd = np.zeros((16, 16))
    for k in range(16):
        step = np.zeros(16)
        step[k] = h
        plus = M @ (np.eye(4) + step.reshape(4, 4, order="F"))
        minus = M @ (np.eye(4) - step.reshape(4, 4, order="F"))
        diff = secondorder.second_order_residual(plus, A) - secondorder.second_order_residual(
            minus, A
        )
        J_fd[:, k] = diff.reshape(16, order="F") / (2 * h)
    assert np.abs(J - J_fd).max() < 1e-7
    # The formula as printed in Eq. (43a), with M instead of M^-1, is measurably wrong.
    printed = np.einsum("nca,nbd->abcd", M @ A, A).reshape(16, 16) / (2 * len(A))
    printed -= 1.5 * np.kron(np.eye(4), M)
    assert np.abs(printed - J_fd).max() > 1e-2


def test_second_order_mean_solves_eq39_when_converged() -> None:
    _, A, _ = _data("eq44", seed=2)
    result = secondorder.second_order_mean(A)
    assert result.converged
    assert result.iterations <= 10
    # The projected mean is rigid; the unprojected root satisfied Eq. (39) to tolerance.
    assert np.allclose(result.mean[:3, :3].T @ result.mean[:3, :3], np.eye(3), atol=1e-12)
    assert result.residual < 1e-12


def test_second_order_mean_reports_failure() -> None:
    failures = 0
    for seed in range(30):
        _, A, _ = _data("eq45", seed=100 + seed)
        result = secondorder.second_order_mean(A)
        if not result.converged:
            failures += 1
            assert result.residual > 1e-12
            assert np.allclose(result.mean[:3, :3].T @ result.mean[:3, :3], np.eye(3))
    assert failures > 0  # Eq. (39) has no root near M^1 for some Eq. (45) data sets


def test_covariance_eq14b_and_conjugation_eq18() -> None:
    X, A, B = _data("eq45", seed=3)
    M_a, M_b = means.batch_mean(A).mean, means.batch_mean(B).mean
    S_a, S_b = means.covariance(A, M_a), means.covariance(B, M_b)
    xi = se3.log(se3.inverse(M_a) @ A)
    assert np.allclose(S_a, xi.T @ xi / len(A))
    Ad = se3.adjoint(se3.inverse(X))
    assert np.allclose(Ad @ S_a @ Ad.T, S_b, atol=1e-11)


def test_weighted_batch_mean_equals_the_mean_of_the_repeated_motions() -> None:
    """Integer weights (a bootstrap replicate's multiplicities, zeros included) give the
    Eq. (14a) mean of the motions repeated that often, for weight rows over one shared
    set (poses (1, n, 4, 4)) and for separate sets, both started from the weighted M^1.
    These rotations are spread widely enough for Eq. (14a) to have several roots: started
    from the full set's mean instead, some replicates settle on another root (with a
    larger sum of squared distances), which is why the bootstrap starts each replicate
    from its own M^1, as the estimator does."""
    rng = np.random.default_rng(8)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, _ = simulate.generate("eq45", 60, 0.9, X, B0, rng)
    W = rng.multinomial(60, np.full(60, 1 / 60), size=4).astype(float)
    assert (W == 0).any()
    shared = means.batch_mean_stack(A[None], weights=W)
    separate = means.batch_mean_stack(np.stack([A] * 4), weights=W / 7.0)
    started = means.batch_mean_stack(
        A[None], initial=np.broadcast_to(means.batch_mean(A).mean, (4, 4, 4)), weights=W
    )
    moved = 0
    for r in range(4):
        repeated = np.repeat(A, W[r].astype(int), axis=0)
        expected = means.batch_mean(repeated).mean
        for result in (shared, separate):
            assert result.converged[r] and result.residual[r] < 1e-14
            assert np.abs(result.mean[r] - expected).max() < 1e-13
        exact = se3.log(se3.inverse(shared.mean[r]) @ A)
        assert np.abs(shared.twists[r].T - exact).max() < 1e-13
        assert started.converged[r]
        moved += np.abs(started.mean[r] - expected).max() > 1e-3
    assert moved >= 1


def test_batch_mean_convergence_does_not_depend_on_the_length_unit() -> None:
    """The rotation part never sees the translations, and the closed-form translation is
    judged relative to the spread of the v_i: lengths in micrometres (x 1e6) converge like
    lengths in metres, with the same rotation bit for bit and the translation scaled."""
    rng = np.random.default_rng(12)
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, _ = simulate.generate("eq45", 200, 0.9, X, B0, rng)
    metres = means.batch_mean_stack(A[None])
    for scale in (1e-6, 1e6, 1e9):
        scaled = A.copy()
        scaled[:, :3, 3] *= scale
        result = means.batch_mean_stack(scaled[None])
        assert result.converged[0]
        assert np.array_equal(result.mean[0, :3, :3], metres.mean[0, :3, :3])
        assert np.array_equal(result.iterations, metres.iterations)
        np.testing.assert_allclose(result.mean[0, :3, 3], scale * metres.mean[0, :3, 3], rtol=1e-13)


def test_weighted_batch_mean_refuses_rows_without_weight() -> None:
    A = se3.exp(np.random.default_rng(3).normal(0.0, 0.5, (10, 6)))
    for bad in (np.zeros((1, 10)), -np.ones((1, 10))):
        with pytest.raises(ValueError, match="positive sum"):
            means.batch_mean_stack(A[None], weights=bad)

"""The linearized bootstrap statistics agree with the exact ones."""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3, simulate, uncertainty
from axxb_cli.core.means import batch_mean
from axxb_cli.core.solvers import solve, solve_key_equations


def _trajectory_sets(seed: int):
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    t = np.linspace(0.0, 60.0, 3000)
    xi = np.stack(
        [
            0.6 * np.sin(0.31 * t),
            0.4 * np.cos(0.23 * t + 0.5),
            0.2 * np.sin(0.17 * t + 1.0),
            0.3 * np.sin(0.11 * t),
            0.2 * np.cos(0.13 * t),
            0.1 * np.sin(0.07 * t),
        ],
        axis=1,
    )
    P = se3.exp(xi)
    noise_a = se3.exp(0.002 * rng.standard_normal((len(t), 6)))
    noise_b = se3.exp(0.002 * rng.standard_normal((len(t), 6)))
    A = se3.inverse(P[0]) @ P @ noise_a
    B = se3.inverse(X) @ A @ X @ noise_b
    return X, A[1:], B[1:], t[1:]


def test_jacobians_match_first_order_bch() -> None:
    rng = np.random.default_rng(0)
    xi = rng.normal(scale=0.7, size=(20, 6))
    J = uncertainty._left_perturbation_jacobians(xi)
    d = 1e-4 * rng.standard_normal(6)
    exact = se3.log(se3.exp(-d) @ se3.exp(xi))
    first_order = xi - J @ d
    assert np.abs(exact - first_order).max() < 1e-7  # O(|d|^2) = 1e-8 scale


def test_linearized_statistics_and_spread_match_exact() -> None:
    _X, A, B, t = _trajectory_sets(1)
    rng = np.random.default_rng(2)
    wa, wb, _ = uncertainty.block_weights(t, t, 100, rng)
    center_a, center_b = batch_mean(A).mean, batch_mean(B).mean
    exact_a = uncertainty.weighted_statistics(A, wa, "batch", center_a)
    lin_a = uncertainty.linearized_weighted_statistics(A, wa, "batch", center_a)
    assert np.abs(exact_a[1] - lin_a[1]).max() < 0.02 * np.abs(exact_a[1]).max()
    exact_b = uncertainty.weighted_statistics(B, wb, "batch", center_b)
    lin_b = uncertainty.linearized_weighted_statistics(B, wb, "batch", center_b)
    X_hat = solve(A, B, "batch").X

    def spread(a, b) -> tuple[float, float]:
        samples = np.stack(
            [solve_key_equations(a[0][k], a[1][k], b[0][k], b[1][k])[0] for k in range(100)]
        )
        summary = uncertainty._summary(X_hat, samples)
        return summary[0], summary[2]

    rot_exact, tr_exact = spread(exact_a, exact_b)
    rot_lin, tr_lin = spread(lin_a, lin_b)
    assert rot_exact > 0 and tr_exact > 0
    assert abs(rot_lin - rot_exact) < 0.05 * rot_exact
    assert abs(tr_lin - tr_exact) < 0.05 * tr_exact


def test_bootstrap_switches_to_linearized_for_large_sets(monkeypatch) -> None:
    _X, A, B, t = _trajectory_sets(3)
    X_hat = solve(A, B, "batch").X
    exact = uncertainty.bootstrap(A, B, X_hat, method="batch", n_resamples=60, seed=0, t_a=t, t_b=t)
    monkeypatch.setattr(uncertainty, "LINEARIZE_ABOVE", 0)
    called = []
    original = uncertainty.linearized_weighted_statistics

    def spy(*args, **kwargs):
        called.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(uncertainty, "linearized_weighted_statistics", spy)
    linear = uncertainty.bootstrap(
        A, B, X_hat, method="batch", n_resamples=60, seed=0, t_a=t, t_b=t
    )
    assert called
    assert abs(linear.rotation_std_deg - exact.rotation_std_deg) < 0.05 * exact.rotation_std_deg
    assert abs(linear.translation_std - exact.translation_std) < 0.05 * exact.translation_std

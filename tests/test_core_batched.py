"""The vectorised paths: solve_many, the stacked means, blockwise kernels, the sweep."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import means, se3, simulate, solvers, validation
from axxb_cli.core.experiment import run_paper_experiment
from axxb_cli.core.solvers import solve, solve_many
from axxb_cli.errors import AxxbError

METHODS = ["batch", "batch1", "batch2", "kronecker"]


def _problems(k: int, n: int = 40, rate: float = 0.3, seed: int = 0):
    rng = np.random.default_rng(seed)
    Xs, As, Bs = [], [], []
    for p in range(k):
        X = simulate.random_transform(rng)
        B0 = simulate.random_transform(rng)
        A, B = simulate.generate("eq45" if p % 2 else "eq44", n, 0.9, X, B0, rng)
        Xs.append(X)
        As.append(A)
        Bs.append(simulate.scramble(B, rate, rng))
    return np.stack(Xs), np.stack(As), np.stack(Bs)


def _same(a: solvers.Result, b: solvers.Result) -> None:
    for name in ("X", "mean_a", "mean_b", "cov_a", "cov_b"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert (a.method, a.n_a, a.n_b) == (b.method, b.n_a, b.n_b)
    assert a.metrics == b.metrics
    assert a.convergence == b.convergence
    assert a.warnings == b.warnings


@pytest.mark.parametrize("method", METHODS)
def test_solve_many_equals_solve_per_problem(method: str) -> None:
    _, A, B = _problems(8)
    many = solve_many(A, B, method)
    assert len(many) == 8
    for p in range(8):
        _same(many[p], solve(A[p], B[p], method))


@pytest.mark.parametrize("method", ["batch", "batch1", "batch2"])
def test_solve_many_unequal_sizes_and_sequences(method: str) -> None:
    _, A, B = _problems(4)
    B = B[:, :31]
    for p, result in enumerate(solve_many(A, B, method)):
        _same(result, solve(A[p], B[p], method))
    # A ragged list falls back to solve() per problem.
    ragged = solve_many([A[0], A[1][:35]], [B[0], B[1]], method)
    _same(ragged[1], solve(A[1][:35], B[1], method))


def test_solve_many_results_do_not_depend_on_the_stack() -> None:
    """A problem gives the same numbers alone, first or last in a stack."""
    _, A, B = _problems(6)
    alone = solve_many(A[3:4], B[3:4], "batch")[0]
    _same(solve_many(A, B, "batch")[3], alone)
    _same(solve_many(A[::-1], B[::-1], "batch")[2], alone)


@pytest.mark.parametrize("method", METHODS)
def test_solve_many_equals_solve_through_the_blocked_paths(method: str) -> None:
    """Bit for bit also where the logarithm works in several product blocks (n = 700) and
    where solve() has a single set per side but solve_many several (n_a != n_b, n > 8192,
    where einsum's buffered reductions would differ)."""
    _, A, B = _problems(6, n=700, seed=4200)
    for p, result in enumerate(solve_many(A, B, method)):
        _same(result, solve(A[p], B[p], method))
    if method != "kronecker":
        _, A, B = _problems(2, n=9000)
        B = B[:, :8500]
        for p, result in enumerate(solve_many(A, B, method)):
            _same(result, solve(A[p], B[p], method))


def test_solve_many_errors_name_the_problem() -> None:
    _, A, B = _problems(3)
    A[2, 5, 0, 3] = np.nan
    with pytest.raises(AxxbError, match=r"problem 2: A\[5\] contains NaN"):
        solve_many(A, B, "batch1")
    _, A, B = _problems(3)
    B[1, 4, :3, :3] *= 1.01
    with pytest.raises(AxxbError, match=r"problem 1: B\[4\] is not a rigid transform"):
        solve_many(A, B, "batch")
    # A degenerate spectrum in one problem: refused with its index.
    _, A, B = _problems(3)
    xi = np.zeros((40, 6))
    xi[:, 2] = np.linspace(-1, 1, 40)
    xi[:, 3:] = 0.1
    A[1] = B[1] = se3.exp(xi)
    with pytest.raises(AxxbError, match=r"problem 1: .*(axis|axes)"):
        solve_many(A, B, "batch1")
    with pytest.raises(AxxbError, match="shape"):
        solve_many(A[0], B[0], "batch")
    with pytest.raises(AxxbError, match="unknown method"):
        solve_many(A, B, "tsia")
    assert solve_many(A[:0], B[:0], "batch") == []


def test_single_problem_errors_unchanged() -> None:
    """solve() keeps the messages of validate_motions (stacked validation falls back)."""
    _, A, B = _problems(1)
    A, B = A[0], B[0]
    B[4, :3, :3] *= 1.01
    A[7, 0, 3] = np.inf
    with pytest.raises(AxxbError, match=r"^A\[7\] contains NaN or infinite values$"):
        solve(A, B, "batch")
    A[7, 0, 3] = 0.0
    with pytest.raises(AxxbError, match=r"^B\[4\] is not a rigid transform: \|R\^T R - I\| = 0\.0"):
        solve(A, B, "batch")


def test_fast_rigidity_check_agrees_with_the_exact_one() -> None:
    rng = np.random.default_rng(5)
    g = se3.exp(rng.standard_normal((500, 6)))
    assert validation.all_rigid(g)
    for scale, expected in ((1 + 2e-7, True), (1 + 2e-6, False)):
        bad = g.copy()
        bad[123, :3, :3] *= scale  # |R^T R - I|_F = sqrt(3) (scale^2 - 1)
        assert validation.all_rigid(bad) is expected
        assert (not validation.rigid_defects(bad)[3].any()) is expected
    reflected = g.copy()
    reflected[7, :3, 0] *= -1
    assert not validation.all_rigid(reflected)
    lifted = g.copy()
    lifted[9, 3, 1] = 1e-5
    assert not validation.all_rigid(lifted)


def test_blockwise_kernels_match_single_block(monkeypatch: pytest.MonkeyPatch) -> None:
    """The block loops used for large n give the numbers of one block, to round-off (a BLAS
    product's last bits depend on how its columns are blocked); the elementwise passes
    and the validation give the same bits however they are blocked."""
    _, A, B = _problems(2, n=300)
    P = np.concatenate([A, B])
    M = means.first_order_mean(P)
    twists, angles = means.relative_twists(P, M)
    stacked = means.batch_mean_stack(P)
    omega, theta = se3.relative_rotation_logs(P, M[:, :3, :3])
    full_log = se3.log(P)
    monkeypatch.setattr(se3, "LOG_BLOCK", 64)
    monkeypatch.setattr(se3, "PRODUCT_BLOCK", 16)  # products of 16 samples per set
    monkeypatch.setattr(se3, "ELEMENTWISE_BLOCK", 256)  # 64 samples of 4 sets per pass
    monkeypatch.setattr(validation, "_VALIDATE_BLOCK", 50)
    monkeypatch.setattr(means, "APPLY_BLOCK", 40)  # V^-1 products of 10 samples of 4 sets
    small_twists, small_angles = means.relative_twists(P, M)
    assert np.abs(small_twists - twists).max() < 1e-14
    assert np.abs(small_angles - angles).max() < 1e-14
    small_omega, small_theta = se3.relative_rotation_logs(P, M[:, :3, :3])
    assert np.abs(small_omega - omega).max() < 1e-14
    assert np.abs(small_theta - theta).max() < 1e-14
    assert np.array_equal(small_omega, small_twists[:, :3].transpose(1, 0, 2))
    assert np.abs(se3.log(P) - full_log).max() < 1e-14
    blocked = means.batch_mean_stack(P)
    assert np.abs(blocked.mean - stacked.mean).max() < 1e-14
    assert np.array_equal(blocked.iterations, stacked.iterations)
    # each set's bits do not depend on the sets stacked with it (other elementwise blocks)
    for s in range(4):
        alone_twists, alone_angles = means.relative_twists(P[s : s + 1], M[s : s + 1])
        assert np.array_equal(alone_twists[0], small_twists[s])
        assert np.array_equal(alone_angles[0], small_angles[s])
        alone_omega = se3.relative_rotation_logs(P[s : s + 1], M[s : s + 1, :3, :3])[0]
        assert np.array_equal(alone_omega[:, 0], small_omega[:, s])
    assert validation.all_rigid(P)
    P[3, 250, 0, 0] += 1e-3
    assert not validation.all_rigid(P)


def test_newton_batch_mean_is_the_fixed_point_root() -> None:
    """Newton reaches the root of Eq. (14a) the paper's fixed-point iteration converges to."""
    _, A, _ = _problems(1, rate=0.0)
    A = A[0]
    newton = means.batch_mean(A)
    M = means.first_order_mean(A)
    for _ in range(60):  # the paper's iteration M <- M exp(mean log(M^-1 A_i))
        M = M @ se3.exp(se3.log(se3.inverse(M) @ A).mean(axis=0))
    assert newton.converged and newton.iterations <= 6
    assert np.abs(newton.mean - M).max() < 1e-13
    # The twists used for Eq. (14b) are the logarithms at the returned mean.
    twists = means.batch_mean_stack(A[None]).twists[0]
    exact = se3.log(se3.inverse(newton.mean) @ A).T
    assert np.abs(twists - exact).max() < 1e-14


def test_a_rejected_newton_step_costs_one_fixed_point_step() -> None:
    """Where a sample's angle crosses pi, the first Newton step raises |F|; the set takes
    one fixed-point step and then Newton again (staying with fixed-point steps took 20
    evaluations here), and still reaches the paper's fixed-point root."""
    rng = np.random.default_rng([17, 5, 7])
    X, B0 = simulate.random_transform(rng), simulate.random_transform(rng)
    A, _ = simulate.generate("eq45", 50, 0.9, X, B0, rng)

    def residual(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        omega, theta = se3.relative_rotation_logs(A[None], R[None])
        return omega, theta, omega.mean(axis=2).T, se3._inverse_left_jacobian_coefficient(theta)

    R0 = means.first_order_mean(A)[:3, :3]
    omega, theta, F0, d = residual(R0)
    step = np.linalg.solve(means.mean_inverse_jacobian(omega, theta, d, F0)[0], F0[0])
    assert np.linalg.norm(residual(R0 @ se3.so3_exp(step))[2]) > np.linalg.norm(F0)
    result = means.batch_mean(A)
    assert result.converged and result.iterations <= 6
    M = means.first_order_mean(A)
    for _ in range(100):  # the paper's iteration
        M = M @ se3.exp(se3.log(se3.inverse(M) @ A).mean(axis=0))
    assert np.abs(result.mean - M).max() < 1e-13


def test_rotation_newton_jacobian_matches_finite_differences() -> None:
    _, A, _ = _problems(1, rate=0.0, seed=3)
    A = A[0]
    R = means.first_order_mean(A)[:3, :3]
    omega, theta = se3.relative_rotation_logs(A[None], R[None])
    d = se3._inverse_left_jacobian_coefficient(theta)
    H = means.mean_inverse_jacobian(omega, theta, d, omega.mean(axis=2).T)[0]
    h = 1e-6
    H_fd = np.zeros((3, 3))
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        plus = se3.so3_log((R @ se3.so3_exp(step)).T @ A[:, :3, :3]).mean(axis=0)
        minus = se3.so3_log((R @ se3.so3_exp(-step)).T @ A[:, :3, :3]).mean(axis=0)
        H_fd[:, k] = -(plus - minus) / (2 * h)
    assert np.abs(H - H_fd).max() < 1e-8


def test_inverse_jacobian_is_the_translation_part_of_the_logarithm() -> None:
    """V^-1(omega) t (both forms) is the v of log(exp(omega), t), the closed form se3.log uses."""
    rng = np.random.default_rng(4)
    omega = rng.standard_normal((2, 40, 3)) * np.array([0.3, 1.5])[:, None, None]
    norms = np.linalg.norm(omega, axis=2, keepdims=True)
    omega *= np.minimum(1.0, 3.0 / norms)  # angles in [0, pi): log(exp(omega)) = omega
    omega[1, :5] *= 3.1 / np.linalg.norm(omega[1, :5], axis=1, keepdims=True)  # near pi
    t = rng.standard_normal((2, 40, 3))
    g = se3.make_transform(se3.so3_exp(omega), t)
    expected = se3.log(g)[..., 3:]  # (2, 40, 3)
    w = omega.transpose(2, 0, 1)  # (3, S, n)
    theta = np.linalg.norm(omega, axis=2)
    d = se3._inverse_left_jacobian_coefficient(theta)
    per_sample = means.apply_inverse_jacobian(w, theta, d, t.transpose(2, 0, 1))
    assert np.abs(per_sample.transpose(1, 2, 0) - expected).max() < 1e-13
    y = t[:, 0]  # one vector per set
    per_set = means.apply_inverse_jacobian(w, theta, d, y)
    full = np.broadcast_to(y[:, None], t.shape)
    assert (
        np.abs(per_set - means.apply_inverse_jacobian(w, theta, d, full.transpose(2, 0, 1))).max()
        < 1e-14
    )
    # H = 1/n sum_i V^-1(omega_i), applied to y, is the mean of the per-sample products
    H = means.mean_inverse_jacobian(w, theta, d, omega.mean(axis=1))
    assert np.abs((H @ y[:, :, None])[:, :, 0] - per_set.mean(axis=2).T).max() < 1e-14


def test_compare_sweep_deterministic_and_independent_of_workers() -> None:
    kwargs = dict(methods=METHODS, rates=(0.0, 0.6), trials=4, n=30, seed=7)
    first = run_paper_experiment(**kwargs)
    assert first == run_paper_experiment(**kwargs)
    assert first == run_paper_experiment(**kwargs, workers=2)
    assert len(first) == 2 * 2 * 4 * len(METHODS)
    assert [r["method"] for r in first[:4]] == METHODS
    assert first != run_paper_experiment(**{**kwargs, "seed": 8})


def test_compare_sweep_matches_trial_by_trial_solves() -> None:
    """The vectorised sweep gives the records a plain per-trial loop with solve() gives."""
    records = run_paper_experiment(["batch", "kronecker"], rates=(0.3,), trials=3, n=30, seed=2)
    root = np.random.SeedSequence(2)
    expected = []
    for g, generator in enumerate(simulate.GENERATORS):
        for trial, child in enumerate(
            np.random.SeedSequence(root.entropy, spawn_key=(g, 0)).spawn(3)
        ):
            rng = np.random.default_rng(child)
            X = simulate.random_transform(rng)
            B0 = simulate.random_transform(rng)
            A, B = simulate.generate(generator, 30, 0.9, X, B0, rng)
            B = simulate.scramble(B, 0.3, rng)
            for method in ("batch", "kronecker"):
                result = solve(A, B, method)
                expected.append((generator, trial, method, result.X, X))
    assert len(records) == len(expected)
    for record, (generator, trial, method, X_hat, X) in zip(records, expected, strict=True):
        assert (record["generator"], record["trial"], record["method"]) == (
            generator,
            trial,
            method,
        )
        rot = se3.rotation_angle(X_hat[:3, :3].T @ X[:3, :3])
        assert record["rotation_error"] == rot

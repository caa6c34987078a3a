"""The fast paths of the per-call latency work against straightforward references.

* ``second_order_mean_stack`` (Eq. 39 by Newton, Eqs. 40-43) against the previous
  implementation, bit for bit (means, iteration counts, converged / fallback decisions,
  residuals), and against Newton written out with :func:`secondorder.second_order_residual` and
  :func:`secondorder.second_order_jacobian` where it converges.
* ``handeye.all_pairs`` (one matrix product per stream) against ``inverse(P)[j] @ P[i]``.
* ``paired.pose_pair_fit`` (the robot-world motion fit from the poses) against
  ``motion_fit`` on the all-pairs motions.
"""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import handeye, means, paired, se3, secondorder, simulate
from axxb_cli.core.solvers import solve


def _reference_stack(
    poses: np.ndarray,
    tolerance: float = secondorder.SECOND_ORDER_TOLERANCE,
    max_iterations: int = 30,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The previous ``second_order_mean_stack`` (numpy masks for the bookkeeping), kept
    as the reference: (mean, iterations, converged, residual)."""
    S, n = poses.shape[:2]
    mean_matrix = means._average(poses)
    M = se3.make_transform(se3.project_to_so3(mean_matrix[:, :3, :3]), mean_matrix[:, :3, 3])
    scale = np.maximum(1.0, np.sqrt(se3.einsum("sij,sij->s", mean_matrix, mean_matrix)))
    threshold = tolerance * scale
    K5 = (secondorder.second_order_sums(poses) / (2.0 * n)).reshape(S, 4, 4, 4, 4)
    Q = K5.transpose(0, 1, 4, 2, 3).reshape(S, 16, 16)
    K_top = np.ascontiguousarray(K5[:, :3, :3].transpose(0, 1, 4, 2, 3)).reshape(S, 36, 4)
    twice_mean = 2.0 * mean_matrix

    def residual_of(M_s: np.ndarray, sel: slice | np.ndarray):  # type: ignore[no-untyped-def]
        M_inv = se3.stack_inv(M_s)
        F = twice_mean[sel] - (Q[sel] @ M_inv.reshape(-1, 16, 1)).reshape(-1, 4, 4)
        F -= 1.5 * M_s
        return F, M_inv, np.sqrt(se3.einsum("sij,sij->s", F, F))

    everything = slice(None)
    F, M_inv, res_norm = residual_of(M, everything)
    best_norm, best_M = res_norm.copy(), M.copy()
    iterations = np.zeros(S, dtype=np.int64)
    active = np.ones(S, dtype=bool)
    for iteration in range(1, max_iterations + 1):
        active &= ~(res_norm <= threshold)
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        iterations[idx] = iteration
        M_act = M[idx]
        J = (K_top[idx] @ M_inv[idx].swapaxes(1, 2)).reshape(-1, 144)
        J -= (1.5 * M_act[:, :3, :3]).reshape(-1, 9) @ secondorder._KRON_I4_MAP
        minus_omega = se3.stack_solve(J.reshape(-1, 12, 12), F[idx][:, :3, :].reshape(-1, 12, 1))
        M_new = M_act - M_act[:, :, :3] @ minus_omega.reshape(-1, 3, 4)
        usable = np.isfinite(M_new).all(axis=(1, 2))
        usable[usable] = np.abs(se3.stack_det(M_new[usable])) >= 1e-12
        active[idx[~usable]] = False
        idx, M_new = idx[usable], M_new[usable]
        if idx.size == 0:
            continue
        M[idx] = M_new
        F_new, M_inv_new, norm_new = residual_of(M_new, idx)
        F[idx], M_inv[idx], res_norm[idx] = F_new, M_inv_new, norm_new
        active[idx[~np.isfinite(norm_new)]] = False
        better = norm_new < best_norm[idx]
        best_norm[idx[better]] = norm_new[better]
        best_M[idx[better]] = M_new[better]
    projected = se3.make_transform(se3.project_to_so3(best_M[:, :3, :3]), best_M[:, :3, 3])
    return projected, iterations, best_norm <= threshold, best_norm / scale


def _sets(count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        X = simulate.random_transform(rng)
        A, B = simulate.generate("eq45" if k % 2 else "eq44", 50, 0.9, X, X, rng)
        out += [A, B]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_second_order_mean_stack_equals_the_reference_bit_for_bit(seed: int) -> None:
    """Means, iteration counts, decisions and residuals as the previous implementation,
    bit for bit, on 2 x 60 random sets per seed: where Eq. (39) has no root the
    iterates wander for 30 iterations and round-off decides the best residual (and, for
    a few sets, whether they end on a root), so the arithmetic of every iterate is kept."""
    sets = np.stack(_sets(60, seed=100 + seed))
    mean, iterations, converged, residual = _reference_stack(sets)
    assert 0 < int((~converged).sum()) < len(sets)
    # all 120 sets at once (numpy bookkeeping), and in stacks of 2 and 16 (Python lists)
    for size in (len(sets), 2, secondorder.LIST_BOOKKEEPING_MAX):
        for lo in range(0, len(sets), size):
            part = slice(lo, lo + size)
            fast = secondorder.second_order_mean_stack(sets[part])
            np.testing.assert_array_equal(fast.mean, mean[part])
            np.testing.assert_array_equal(fast.iterations, iterations[part])
            np.testing.assert_array_equal(fast.converged, converged[part])
            np.testing.assert_array_equal(fast.residual, residual[part])


def test_second_order_mean_stack_solves_eq39() -> None:
    """Where converged, the unprojected iterate solves Eq. (39) (the straightforward
    residual, :func:`secondorder.second_order_residual`) and J is its Jacobian's restriction."""
    sets = _sets(10, seed=9)
    stacked = secondorder.second_order_mean_stack(np.stack(sets))
    assert stacked.converged.sum() >= 5
    for s, A in enumerate(sets):
        if not stacked.converged[s]:
            continue
        one = secondorder.second_order_mean(A)
        assert one.iterations == stacked.iterations[s]
        np.testing.assert_array_equal(one.mean, stacked.mean[s])
        # Newton from M^1 written out with the 16 x 16 column-major Jacobian
        M = means.first_order_mean(A)
        unknowns = [d + 4 * c for c in range(4) for d in range(3)]
        for _ in range(int(stacked.iterations[s])):
            F = secondorder.second_order_residual(M, A)
            J = secondorder.second_order_jacobian(M, A)[np.ix_(unknowns, unknowns)]
            Omega = np.zeros(16)
            Omega[unknowns] = np.linalg.solve(J, -F.reshape(16, order="F")[unknowns])
            M = M @ (np.eye(4) + Omega.reshape(4, 4, order="F"))
        assert np.linalg.norm(secondorder.second_order_residual(M, A)) < 1e-11
        projected = se3.make_transform(se3.project_to_so3(M[:3, :3]), M[:3, 3])
        np.testing.assert_allclose(stacked.mean[s], projected, atol=1e-10)


def test_second_order_mean_stack_sets_do_not_depend_on_each_other() -> None:
    """A set gives the same bits alone and in a stack where the others stop earlier."""
    sets = np.stack(_sets(6, seed=7))
    together = secondorder.second_order_mean_stack(sets)
    assert len(set(together.iterations.tolist())) > 1  # sets stop at different iterations
    for s in range(sets.shape[0]):
        alone = secondorder.second_order_mean_stack(sets[s : s + 1])
        assert np.array_equal(alone.mean[0], together.mean[s])
        assert alone.iterations[0] == together.iterations[s]
        assert alone.residual[0] == together.residual[s]
        assert np.array_equal(alone.start[0], together.start[s])


def test_second_order_mean_stack_start_and_initial() -> None:
    sets = np.stack(_sets(1, seed=5))
    result = secondorder.second_order_mean_stack(sets)
    np.testing.assert_array_equal(result.start, means.first_order_mean(sets))
    again = secondorder.second_order_mean_stack(sets, initial=result.start)
    np.testing.assert_array_equal(again.mean, result.mean)
    bad = result.start.copy()
    bad[:, 3, 0] = 1e-9
    with pytest.raises(ValueError, match="bottom row"):
        secondorder.second_order_mean_stack(sets, initial=bad)


def test_batch2_fallback_uses_the_first_order_mean() -> None:
    """Where Eq. (39) has no root, batch2 is batch1 (the fallback reuses M^1)."""
    for seed in range(100, 140):
        rng = np.random.default_rng(seed)
        X = simulate.random_transform(rng)
        A, B = simulate.generate("eq45", 50, 0.9, X, simulate.random_transform(rng), rng)
        B = simulate.scramble(B, 0.5, rng)
        result = solve(A, B, "batch2")
        if result.convergence.get("fallback"):
            first = solve(A, B, "batch1")
            assert np.array_equal(result.X, first.X)
            assert np.array_equal(result.mean_a, first.mean_a)
            assert result.metrics == first.metrics
            return
    pytest.fail("no fallback set found")


def _poses(n: int, rng: np.random.Generator, rigid: bool = True) -> np.ndarray:
    P = se3.exp(rng.standard_normal((n, 6)) * [1.5, 1.5, 1.5, 2.0, 2.0, 2.0])
    if not rigid:  # any matrices with the bottom row (0, 0, 0, 1)
        P[:, :3, :3] += 1e-3 * rng.standard_normal((n, 3, 3))
    return P


@pytest.mark.parametrize("n", [2, 3, 17, 50, 60, handeye.ALL_PAIRS_PRODUCT_MAX + 3])
def test_all_pairs_equals_the_pairwise_products(n: int) -> None:
    rng = np.random.default_rng(n)
    P, Q = _poses(n, rng), _poses(n, rng)
    A, B = handeye.all_pairs(P, Q)
    i, j = np.triu_indices(n, k=1)
    np.testing.assert_allclose(A, se3.inverse(P)[j] @ P[i], rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, se3.inverse(Q)[j] @ Q[i], rtol=0, atol=1e-12)
    assert A.shape == B.shape == (n * (n - 1) // 2, 4, 4)
    assert A.flags.c_contiguous and B.flags.c_contiguous


@pytest.mark.parametrize("rigid", [True, False])
@pytest.mark.parametrize("n", [3, 10, 50, 60])
def test_pose_pair_fit_equals_motion_fit_on_all_pairs(n: int, rigid: bool) -> None:
    """The same residuals as forming the motions, also for matrices that are not quite
    rigid (the expressions are those of A X and X B multiplied out)."""
    rng = np.random.default_rng(100 + n)
    for _ in range(5):
        P, Q = _poses(n, rng, rigid), _poses(n, rng, rigid)
        X = _poses(1, rng, rigid)[0]
        fast = paired.pose_pair_fit(P, Q, X)
        i, j = np.triu_indices(n, k=1)
        A, B = se3.inverse(P)[j] @ P[i], se3.inverse(Q)[j] @ Q[i]
        slow = paired.motion_fit(A, B, X)
        assert fast.keys() == slow.keys()
        for key in fast:
            assert fast[key] == pytest.approx(slow[key], rel=1e-12, abs=1e-15), key


def test_pose_pair_fit_exact_data_and_many_poses() -> None:
    rng = np.random.default_rng(4)
    X, W = simulate.random_transform(rng), simulate.random_transform(rng)
    P = _poses(50, rng)
    fit = paired.pose_pair_fit(P, se3.inverse(W) @ P @ X, X)
    assert fit["rotation_residual_rad"] < 1e-14
    assert fit["translation_residual"] < 1e-13
    # above ALL_PAIRS_MAX: the spread pairs, through motion_fit
    P = _poses(paired.ALL_PAIRS_MAX + 5, rng)
    Q = _poses(paired.ALL_PAIRS_MAX + 5, rng)
    assert paired.pose_pair_fit(P, Q, X) == paired.motion_fit(*paired.poses_to_motions(P, Q), X)

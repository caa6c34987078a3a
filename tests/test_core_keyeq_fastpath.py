"""The key-equation stage's shortcuts give the numbers of the straightforward code.

* The relative eigen-gaps of few problems are computed on Python floats
  (``keyequations._relative_eigengap_list``); they must equal the numpy version bit for bit,
  also for vanishing, negative, equal, subnormal, infinite and NaN eigenvalues.
* Eq. (20b)'s candidate translations and the Eq. (17) translation costs are computed only
  when needed; the likelihood's fallback is then filled in afterwards
  (``likelihood.likelihood_joint``), which must match ``likelihood_with_fallback_joint``.
"""

from __future__ import annotations

import numpy as np

from axxb_cli.core import keyequations, likelihood, se3, simulate
from axxb_cli.core.solvers import solve, solve_many


def _as_bits(values: list[float]) -> list[bytes]:
    return [np.float64(v).tobytes() for v in values]


def test_scalar_eigengaps_equal_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    lam = np.sort(rng.standard_normal((4000, 3)) * np.exp(rng.uniform(-30, 30, (4000, 1))), 1)
    special = np.array(
        [
            [0.0, 0.0, 0.0],
            [-1.0, -0.5, -0.25],
            [1.0, 1.0, 1.0],
            [0.1, 0.2, 0.2],
            [5e-324, 1e-323, 2e-323],
            [1e-310, 1.0, 1e300],
            [0.0, 1.0, np.inf],
            [-np.inf, 0.0, 1.0],
            [np.nan, 1.0, 2.0],
            [0.0, np.nan, 2.0],
            [0.0, 1.0, np.nan],
            [-0.0, 0.0, 1.0],
        ]
    )
    rows = np.concatenate([special, lam])
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for lo in range(0, rows.shape[0], keyequations._SCALAR_GAP_ROWS):
            block = rows[lo : lo + keyequations._SCALAR_GAP_ROWS]
            fast = keyequations._relative_eigengap_list(block)
            reference = keyequations.relative_eigengaps(block).tolist()
            assert _as_bits(fast) == _as_bits(reference)
    # the example values: gaps relative to the largest, 0 where it does not exist
    gaps = keyequations._relative_eigengap_list(np.array([[1.0, 1.5, 4.0], [0.0, 0.0, 0.0]]))
    assert gaps == [0.125, 0.0]


def test_large_stacks_take_the_numpy_path(monkeypatch) -> None:
    lam = np.sort(np.random.default_rng(2).random((10, 3)), 1)
    monkeypatch.setattr(keyequations, "_SCALAR_GAP_ROWS", 4)
    fast = keyequations._relative_eigengap_list(lam)
    assert fast == keyequations.relative_eigengaps(lam).tolist()


def _covariances(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = se3.so3_exp(rng.normal(size=(3, 3)))
    covs = np.stack(
        [np.cov(rng.normal(size=(6, 40)) * rng.uniform(0.1, 2.0, (6, 1))) for _ in range(6)]
    )
    return R, covs


def test_likelihood_joint_matches_the_fallback_version() -> None:
    R, covs = _covariances(3)
    covs[4, 5, :] = covs[4, :, 5] = 0.0  # the second B set singular: that problem falls back
    fallback = np.arange(9.0).reshape(3, 3)
    t, ok = likelihood.likelihood_joint(R, covs)
    t_full, ok_full = likelihood.likelihood_with_fallback_joint(R, covs, fallback)
    assert ok == ok_full.tolist() == [True, False, True]
    assert np.array_equal(t_full[1], fallback[1])
    assert np.array_equal(t_full[[0, 2]], t[[0, 2]])
    covs[:3, 5, :] = covs[:3, :, 5] = 0.0  # every problem singular
    t, ok = likelihood.likelihood_joint(R, covs)
    assert t is None and ok == [False, False, False]
    assert likelihood.likelihood_with_fallback_joint(R, covs, fallback)[0] is fallback


def test_lazy_eq20b_gives_the_paper_translation_where_the_likelihood_is_undefined() -> None:
    """Pure rotations as A: the likelihood is undefined, so the lazily computed Eq. (20b)
    translation is used, exactly as with fit="paper"; a regular problem stacked with it
    keeps its likelihood fit."""
    rng = np.random.default_rng(5)
    X = simulate.random_transform(rng)
    A = se3.exp(np.concatenate([rng.normal(0.0, [0.3, 0.5, 0.8], (60, 3)), np.zeros((60, 3))], 1))
    B = simulate.scramble(se3.inverse(X[None]) @ A @ X, 1.0, rng)
    A2, B2 = simulate.generate("eq45", 60, 0.9, X, simulate.random_transform(rng), rng)
    both = solve_many(np.stack([A, A2]), np.stack([B, B2]), "batch1")
    assert [r.fit for r in both] == ["paper", "likelihood"]
    paper = solve(A, B, "batch1", "paper")
    assert np.array_equal(both[0].X, paper.X)
    assert np.array_equal(both[1].X, solve(A2, B2, "batch1").X)
    assert not np.array_equal(both[1].X, solve(A2, B2, "batch1", "paper").X)


def _brute_force_choice(result) -> tuple[np.ndarray, int]:
    """X of Eqs. (19)-(21) and (20b) with the candidate chosen as documented in
    solve_key_equations, every candidate built explicitly; and the number of tied ones."""
    _, Q_a = np.linalg.eigh(result.cov_a[:3, :3])
    _, Q_b = np.linalg.eigh(result.cov_b[:3, :3])
    candidates = []
    for signs in keyequations._SIGNS:
        R = Q_a @ np.diag(signs) @ Q_b.T
        if np.linalg.det(R) < 0:
            continue
        t = likelihood.translation_eq20b(R[None], result.cov_a[None], result.cov_b[None])[0]
        X = se3.make_transform(R, t)
        gap = result.mean_a @ X - X @ result.mean_b
        candidates.append((np.linalg.norm(gap[:3, :3]), np.linalg.norm(gap[:3, 3]), X))
    best = min(c[0] for c in candidates)
    tied = [c for c in candidates if c[0] <= best / keyequations.CANDIDATE_TIE_RATIO]
    return min(tied, key=lambda c: c[1])[2], len(tied)


def test_tied_candidates_are_decided_by_the_translation_residual() -> None:
    """Mean motions near the identity and noise: Eq. (17)'s rotation part cannot tell the
    candidates apart, so the (lazily computed) translation costs decide."""
    ties = 0
    for seed in range(8):
        rng = np.random.default_rng(400 + seed)
        X = simulate.random_transform(rng)
        twists = rng.normal(0, [0.3, 0.5, 0.8, 0.01, 0.01, 0.01], (50, 6))
        twists -= twists.mean(0)
        A = se3.exp(twists)
        B = simulate.add_noise(se3.inverse(X[None]) @ A @ X, 0.05, 0.01, rng)
        result = solve(A, B, "batch1", "paper")
        expected, tied = _brute_force_choice(result)
        np.testing.assert_allclose(result.X, expected, atol=1e-9)
        ties += tied > 1
    assert ties >= 3  # measured: 4 of the 8

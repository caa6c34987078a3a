"""Stacks of problems through numpy.linalg: one singular problem does not spoil the rest."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import se3, simulate
from axxb_cli.core.solvers import solve


def test_one_singular_problem_does_not_spoil_its_stack(monkeypatch: pytest.MonkeyPatch) -> None:
    """A singular covariance in one problem of a solve_many stack leaves the others'
    likelihood fit alone (solve_many == solve)."""
    from axxb_cli.core.solvers import solve_many

    rng = np.random.default_rng(3)
    X = simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 50, 0.9, X, simulate.random_transform(rng), rng)
    B = simulate.add_noise(B, 0.01, 0.01, rng)
    pure = se3.exp(
        np.concatenate([rng.normal(0.0, [0.3, 0.5, 0.8], (50, 3)), np.zeros((50, 3))], 1)
    )
    A_sets = np.stack([A, pure])
    B_sets = np.stack([B, se3.inverse(X[None]) @ pure @ X])
    stacked = solve_many(A_sets, B_sets, "batch")
    assert [r.fit for r in stacked] == ["likelihood", "paper"]
    np.testing.assert_allclose(stacked[0].X, solve(A, B, "batch").X, atol=1e-12)

"""The solvers give the same X through numpy's public API as through its private entries.

se3 calls numpy.linalg's private LAPACK gufuncs and numpy's C einsum for speed and falls
back to the public API on a numpy where they are missing or behave differently; both
paths must agree.
"""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import se3, simulate
from axxb_cli.core.solvers import SOLVERS, solve


@pytest.mark.parametrize("method", sorted(SOLVERS))
def test_public_api_fallback_matches(method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(8)
    X = simulate.random_transform(rng)
    A, B = simulate.generate("eq45", 50, 0.9, X, simulate.random_transform(rng), rng)
    fast = solve(A, B, method)
    monkeypatch.setattr(se3, "_lapack", None)
    monkeypatch.setattr(se3, "_EXTOBJ_VAR", None)
    monkeypatch.setattr(se3, "einsum", np.einsum)
    public = solve(A, B, method)
    assert np.abs(fast.X - public.X).max() < 1e-12
    assert fast.warnings == public.warnings


def test_one_singular_problem_does_not_spoil_its_stack(monkeypatch: pytest.MonkeyPatch) -> None:
    """Public API: a singular covariance in one problem of a solve_many stack leaves the
    others' likelihood fit alone, as with the gufuncs (solve_many == solve)."""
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
    monkeypatch.setattr(se3, "_lapack", None)
    stacked = solve_many(A_sets, B_sets, "batch")
    assert [r.fit for r in stacked] == ["likelihood", "paper"]
    np.testing.assert_allclose(stacked[0].X, solve(A, B, "batch").X, atol=1e-12)

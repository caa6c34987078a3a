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

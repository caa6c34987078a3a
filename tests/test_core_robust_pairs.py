"""Trimming corresponding motion pairs keeps them corresponding."""

from __future__ import annotations

import numpy as np

from axxb_cli.core import robust, se3, simulate
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.motions import MotionSets
from axxb_cli.core.solvers import solve


def test_trim_motion_pairs_drops_a_pair_when_either_side_is_an_outlier() -> None:
    rng = np.random.default_rng(4)
    X = simulate.random_transform(rng)
    B = se3.exp(rng.normal(scale=0.3, size=(60, 6)))
    A = X @ B @ se3.inverse(X)
    A[5] = A[5] @ se3.exp(np.array([0.5, 0.0, 0.0, 30.0, 0.0, 0.0]))  # gross outliers
    B[17] = B[17] @ se3.exp(np.array([0.0, -0.5, 0.0, 0.0, 30.0, 0.0]))
    trimmed = robust.trim_motion_pairs(MotionSets(A, B))
    assert trimmed.info["rejected"]["pairs"] >= 2
    assert trimmed.A.shape == trimmed.B.shape
    assert not any(np.allclose(m, A[5]) for m in trimmed.A)
    assert not any(np.allclose(m, B[17]) for m in trimmed.B)
    result = solve(trimmed.A, trimmed.B, "kronecker")
    assert rotation_error(result.X, X) < 1e-10 and translation_error(result.X, X) < 1e-10
    assert any("pair(s) rejected" in w for w in trimmed.warnings)
    # unequal counts are left to the solver's own refusal
    unequal = MotionSets(A, B[:-1])
    assert robust.trim_motion_pairs(unequal) is unequal

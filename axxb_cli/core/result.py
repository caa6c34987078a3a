"""The result of one solve: X and everything needed to judge it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Result:
    """The solution of AX = XB and everything needed to judge it.

    Attributes:
        X: (4, 4) pose of the eye (B's body) in the hand (A's body) frame.
        method: registry name of the solver used.
        n_a, n_b: number of motions used.
        mean_a, mean_b, cov_a, cov_b: the means (4, 4) and covariances (6, 6) the key
            equations were solved with (first-order ones for kronecker's spectral metrics).
        metrics: residual of Eq. (17) (``rotation_residual_rad``, ``translation_residual``),
            of Eq. (18) (``covariance_residual``, relative Frobenius), the smallest relative
            eigen-gaps of the rotation covariance blocks (``eigengap_a``, ``eigengap_b``),
            the relative mismatch of their spectra (``spectrum_mismatch``) and the ratio of
            the best to the second-best Eq. (21) candidate's cost (``candidate_ratio``,
            0 = unambiguous, 1 = indistinguishable).
        convergence: per set, iterations / converged / residual of the mean iteration.
        warnings: human-readable reasons to distrust X; empty when all is well.
        fit: how X was fitted to Eq. (18) (batch methods, :mod:`axxb_cli.core.likelihood`):
            ``likelihood``, or ``paper`` when asked for or when the likelihood is undefined
            (a singular covariance); None for kronecker.
        Y: (4, 4) the robot-world transform (B's reference frame in A's) of the methods
            that estimate it (shah, li), else None.
    """

    X: np.ndarray
    method: str
    n_a: int
    n_b: int
    mean_a: np.ndarray | None = None
    mean_b: np.ndarray | None = None
    cov_a: np.ndarray | None = None
    cov_b: np.ndarray | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    convergence: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    fit: str | None = None
    Y: np.ndarray | None = None

"""The halves fit (``fit="halves"``): R_X fitted to the rotation covariances of K time windows.

Eq. (18) holds for *any* sub-population of motions whose A and B parts sample the same
stretch of trajectory: cutting the common time support into K windows (K = 2, the two
halves, by default) and computing each window's means and covariances (Eqs. 14a/b) for
A and B separately gives K independent instances of Eq. (20a),

    Sigma^1_{B,w} = R_X^T Sigma^1_{A,w} R_X,   w = 1 .. K.

On a smooth recording the windows' rotation covariances have different eigenvectors, so
the angle that Eq. (21) leaves weakly determined for the full set (two near-equal
eigenvalues: a small, systematic perturbation of the off-diagonal entry turns the
eigenvectors by dSigma_12 / (lambda_2 - lambda_1)) is fixed by the other windows. R_X
minimises the summed Jeffreys divergence of the rotation blocks,

    J_rot(R) = sum_w tr(S'_w^-1 S_{A,w}) + tr(S_{A,w}^-1 S'_w) - 6,  S'_w = R S^1_{B,w} R^T,

a 3-parameter local minimisation (R = R0 exp(hat(d))) from the full set's Eq. (21)
candidate chosen by Eq. (17) (which fixes the discrete sign choice); t_X then comes from
the full set's closed-form likelihood (:func:`likelihood.translation_likelihood`). The
windows need the two clocks only to a fraction of a window, and no sample of one stream
is paired with the other: the fit stays correspondence-free.

Without the motions' times (motion files) the windows are undefined; :func:`solve_windows`
then returns the ``gated`` fit with a warning saying why.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from axxb_cli.core import se3
from axxb_cli.core.keyequations import RESIDUAL_WARN_RAD
from axxb_cli.core.likelihood import WINDOW_FITS, translation_likelihood
from axxb_cli.core.means import batch_mean, covariance, first_order_mean
from axxb_cli.core.result import Result
from axxb_cli.core.secondorder import second_order_mean
from axxb_cli.errors import UsageError

#: Number of time windows: of ``fit="halves"`` (the two halves), and of ``fit="windows"``
#: (where the gate adopts phi*; measured in docs/math.md: 4 beat 2 and 3 on the simulator
#: of issue 15 and on the falcon recording).
HALVES_WINDOWS = 2
GATED_WINDOWS = 4
DEFAULT_WINDOWS = HALVES_WINDOWS
#: A window needs at least this many motions of each set for its covariance.
MIN_WINDOW_MOTIONS = 12


def window_edges(t_a: np.ndarray, t_b: np.ndarray, windows: int = DEFAULT_WINDOWS) -> np.ndarray:
    """(windows + 1,) boundaries cutting the span covered by both time arrays equally."""
    start = max(float(np.min(t_a)), float(np.min(t_b)))
    end = min(float(np.max(t_a)), float(np.max(t_b)))
    return np.linspace(start, end, windows + 1)


def window_index(t: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The window of each instant (the first and last windows extend to infinity)."""
    return np.clip(np.searchsorted(edges, t, side="right") - 1, 0, edges.shape[0] - 2)


def _mean(motions: np.ndarray, method: str) -> np.ndarray:
    if method == "batch1":
        return first_order_mean(motions[None])[0]
    if method == "batch2":
        result = second_order_mean(motions)
        return result.mean if result.converged else first_order_mean(motions[None])[0]
    return batch_mean(motions).mean


def window_covariances(
    motions: np.ndarray, index: np.ndarray, windows: int, method: str = "batch"
) -> np.ndarray:
    """Eq. (14b) of each window's motions about the window's own mean, (windows, 6, 6).

    The mean is ``method``'s (Eq. 14a for batch, M^1 for batch1, M^2 for batch2).
    """
    out = np.empty((windows, 6, 6))
    for w in range(windows):
        part = motions[index == w]
        out[w] = covariance(part, _mean(part, method))
    return out


def rotation_divergence(R: np.ndarray, rot_a: np.ndarray, rot_b: np.ndarray) -> float:
    """J_rot(R) of the module docstring: rot_a, rot_b (K, 3, 3) rotation blocks."""
    rotated = R @ rot_b @ R.T
    forward = np.linalg.solve(rotated, rot_a)
    reverse = np.linalg.solve(rot_a, rotated)
    traces = np.trace(forward, axis1=1, axis2=2) + np.trace(reverse, axis1=1, axis2=2)
    return float(traces.sum() - 6.0 * rot_a.shape[0])


def fit_rotation_to_windows(
    R0: np.ndarray, rot_a: np.ndarray, rot_b: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """(R, J_rot(R), J_rot(R0)): the local minimiser of J_rot from R0 (R = R0 exp(hat(d)))."""
    J0 = rotation_divergence(R0, rot_a, rot_b)

    def cost(d: np.ndarray) -> float:
        return rotation_divergence(R0 @ se3.so3_exp(d[None])[0], rot_a, rot_b)

    found = minimize(cost, np.zeros(3), method="BFGS", options={"gtol": 1e-12 * (1.0 + J0)})
    if not (np.isfinite(found.fun) and found.fun < J0):
        return R0, J0, J0
    return R0 @ se3.so3_exp(found.x[None])[0], float(found.fun), J0


def _residuals(result: Result, X: np.ndarray) -> dict[str, float]:
    """The Eq. (17) and Eq. (18) residual metrics of ``X`` (as the key-equation solve)."""
    assert result.mean_a is not None and result.mean_b is not None
    assert result.cov_a is not None and result.cov_b is not None
    cov_b = result.cov_b
    lhs, rhs = result.mean_a @ X, X @ result.mean_b
    rot = float(se3.rotation_angle((lhs[:3, :3] @ rhs[:3, :3].T)[None])[0])
    Ad = se3.adjoint(se3.inverse(X[None]))[0]
    gap = Ad @ result.cov_a @ Ad.T - result.cov_b
    return {
        "rotation_residual_rad": rot,
        "translation_residual": float(np.linalg.norm(lhs[:3, 3] - rhs[:3, 3])),
        "covariance_residual": float(
            float(np.linalg.norm(gap)) / max(float(np.linalg.norm(cov_b)), 1e-300)
        ),
    }


def apply_windows(
    result: Result,
    A: np.ndarray,
    B: np.ndarray,
    t_a: np.ndarray,
    t_b: np.ndarray,
    fit: str,
    windows: int | None = None,
) -> Result:
    """The window fit on a ``gated`` batch ``result`` for the sets A, B (times t_a, t_b).

    ``fit="halves"``: R_X from ``windows`` (default :data:`HALVES_WINDOWS`) windows for
    every problem; ``fit="windows"``: only where the gate adopted phi*
    (``metrics.free_angle_rad`` > 0), with :data:`GATED_WINDOWS` windows by default.
    The local minimisation of J_rot starts from the result's R_X (Eq. 21's candidate chosen
    by Eq. 17, or phi* where adopted); t_X is the full set's likelihood translation at the
    new R_X. Windows with fewer than :data:`MIN_WINDOW_MOTIONS` motions of either set make
    the fit fall back to ``result`` (``fit`` then says ``gated``, a warning says why).
    """
    if fit not in WINDOW_FITS:
        raise ValueError(f"not a window fit: {fit!r}")
    if fit == "windows" and not result.metrics.get("free_angle_rad", 0.0) > 0.0:
        result.fit = fit  # the gate kept Eq. (21): the windows are not needed
        return result
    count = windows or (HALVES_WINDOWS if fit == "halves" else GATED_WINDOWS)
    edges = window_edges(t_a, t_b, count)
    index_a, index_b = window_index(t_a, edges), window_index(t_b, edges)
    sizes = [min(int((index_a == w).sum()), int((index_b == w).sum())) for w in range(count)]
    if min(sizes) < MIN_WINDOW_MOTIONS:
        result.warnings.append(
            f"fit {fit}: {count} time windows leave only {min(sizes)} motions in one of them "
            f"(< {MIN_WINDOW_MOTIONS}); R_X kept from the gated fit"
        )
        return result
    rot_a = window_covariances(A, index_a, count, result.method)[:, :3, :3]
    rot_b = window_covariances(B, index_b, count, result.method)[:, :3, :3]
    R0 = result.X[:3, :3]
    assert result.cov_a is not None and result.cov_b is not None
    R, _, _ = fit_rotation_to_windows(R0, rot_a, rot_b)
    t = translation_likelihood(R[None], result.cov_a[None], result.cov_b[None])[0]
    X = se3.make_transform(R, t)
    turn = float(se3.rotation_angle((R0.T @ R)[None])[0])
    result.X = X
    result.fit = fit
    result.metrics.update(_residuals(result, X))
    result.metrics["window_turn_rad"] = turn
    result.warnings = [w for w in result.warnings if "(Eq. 17) is not satisfied" not in w]
    if result.metrics["rotation_residual_rad"] > RESIDUAL_WARN_RAD:
        result.warnings.append(
            "the key equation M_A X = X M_B (Eq. 17) is not satisfied after the window fit: "
            f"its rotation residual is {np.degrees(result.metrics['rotation_residual_rad']):.1f}"
            " deg"
        )
    return result


def solve_windows(
    A: np.ndarray,
    B: np.ndarray,
    t_a: np.ndarray | None,
    t_b: np.ndarray | None,
    method: str = "batch",
    fit: str = "windows",
    windows: int | None = None,
) -> Result:
    """Solve AX = XB with a window fit (``windows`` or ``halves``) for batch methods.

    ``t_a``, ``t_b``: the motions' times (:class:`~axxb_cli.core.motions.MotionSets`
    carries them for sets built from pose streams). Without them the windows are
    undefined: the ``gated`` fit is returned, with a warning where the window fit would
    have changed R_X. Non-batch methods are solved by :func:`solvers.solve` as usual.
    """
    from axxb_cli.core.solvers import SOLVERS, solve

    if method not in SOLVERS or SOLVERS[method].needs_correspondence:
        return solve(A, B, method, fit)
    result = solve(A, B, method, "gated")
    if t_a is not None and t_b is not None:
        for label, times, motions in (("t_a", t_a, A), ("t_b", t_b, B)):
            if np.shape(times) != (len(motions),):
                raise UsageError(
                    f"{label}: {np.shape(times)} times for {len(motions)} motions; pass one "
                    "time per motion (MotionSets.t_a, .t_b)"
                )
    if t_a is None or t_b is None:
        if fit == "halves" or result.metrics.get("free_angle_rad", 0.0) > 0.0:
            result.warnings.append(
                f"fit {fit} needs the motions' times to cut them into time windows (motion "
                "sets built from pose streams carry them); the gated fit was used instead"
            )
        return result
    return apply_windows(
        result,
        np.asarray(A, float),
        np.asarray(B, float),
        np.asarray(t_a),
        np.asarray(t_b),
        fit,
        windows,
    )

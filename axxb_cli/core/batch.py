"""The paper's three batch methods: Batch (Eq. 14a), Batch1 (Eqs. 31-34), Batch2 (Eqs. 39-43).

They need no correspondence between {A_i} and {B_j}: each set is summarised by a mean
M and covariance Sigma (Eq. 14b), and X solves the key equations
(:mod:`axxb_cli.core.keyequations`). They differ only in the mean. Every function runs on
stacks of k problems (arrays (k, n, 4, 4)); ``solve_batch*`` are the k = 1 cases.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from axxb_cli.core.keyequations import solve_key_equations_joint
from axxb_cli.core.likelihood import DEFAULT_FIT
from axxb_cli.core.means import (
    MeanResult,
    StackMeans,
    batch_mean_stack,
    covariance_from_twists,
    first_order_mean,
    relative_twists,
)
from axxb_cli.core.result import Result
from axxb_cli.core.secondorder import second_order_mean_stack
from axxb_cli.errors import DegenerateMotionError

_EYE4 = np.eye(4)


def _convergence_entry(result: MeanResult) -> dict[str, Any]:
    return {
        "iterations": result.iterations,
        "converged": result.converged,
        "residual": result.residual,
    }


def _stack_entry(means: StackMeans, index: int) -> dict[str, Any]:
    return {
        "iterations": int(means.iterations[index]),
        "converged": bool(means.converged[index]),
        "residual": float(means.residual[index]),
    }


def raise_first(errors: Sequence[str | None], k: int) -> None:
    for p, error in enumerate(errors):
        if error is not None:
            raise DegenerateMotionError(error if k == 1 else f"problem {p}: {error}")


#: Largest set size for which A and B are processed as one stack.
JOINT_MAX = 1 << 14


def _adjacent(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """The (2k, n, 4, 4) array of which A and B are the two halves, if they are (no copy)."""
    base = A.base
    if base is None or base is not B.base or not isinstance(base, np.ndarray):
        return None
    if base.shape != (2 * A.shape[0], *A.shape[1:]) or not base.flags.c_contiguous:
        return None
    if not (A.flags.c_contiguous and B.flags.c_contiguous):
        return None
    # Both lie inside base, which is exactly their size: B right after A means A starts
    # where base does.
    if B.__array_interface__["data"][0] != A.__array_interface__["data"][0] + A.nbytes:
        return None
    return base


class StackedSets:
    """The A and B stacks of k problems, and (when n_a == n_b) both as one (2k, n) stack."""

    def __init__(self, A: np.ndarray, B: np.ndarray) -> None:
        self.A, self.B = A, B
        self.k = A.shape[0]
        # One joint stack for A and B halves the number of array operations; for large
        # sets the operations are long anyway and the copy is not worth it.
        self.joint = None
        if A.shape == B.shape and A.shape[1] <= JOINT_MAX:
            self.joint = _adjacent(A, B)
            if self.joint is None:
                self.joint = np.concatenate([A, B])

    def first_order_means(self) -> np.ndarray:
        """M^1 (Eqs. 31-34) of every A set, then every B set: (2k, 4, 4)."""
        if self.joint is not None:
            return first_order_mean(self.joint)
        return np.concatenate([first_order_mean(self.A), first_order_mean(self.B)])

    def iterate(self, engine: Callable[[np.ndarray], StackMeans]) -> tuple[StackMeans, ...]:
        """Run a stacked mean ``engine`` on A and B; returns (means_a, means_b)."""
        if self.joint is not None:
            both = engine(self.joint)
            return _split(both, self.k)
        return engine(self.A), engine(self.B)

    def covariances(self, means: np.ndarray) -> np.ndarray:
        """Eq. (14b) of every A set, then every B set, about ``means`` (2k, 4, 4) in that
        order: log^v(M^-1 A_i) and their second moments, (2k, 6, 6)."""
        if self.joint is not None:
            return covariance_from_twists(relative_twists(self.joint, means)[0])
        k = self.k
        return np.concatenate(
            [
                covariance_from_twists(relative_twists(self.A, means[:k])[0]),
                covariance_from_twists(relative_twists(self.B, means[k:])[0]),
            ]
        )


def _split(means: StackMeans, k: int) -> tuple[StackMeans, StackMeans]:
    def part(sl: slice) -> StackMeans:
        twists = None if means.twists is None else means.twists[sl]
        start = None if means.start is None else means.start[sl]
        return StackMeans(
            means.mean[sl],
            means.iterations[sl],
            means.converged[sl],
            means.residual[sl],
            twists,
            start,
        )

    return part(slice(0, k)), part(slice(k, 2 * k))


def _results(
    method: str,
    sets: StackedSets,
    means: np.ndarray,
    covs: np.ndarray,
    convergence: Callable[[int], dict[str, Any]],
    fit: str,
) -> list[Result]:
    """Solve the key equations for the means (2k, 4, 4) and covariances (2k, 6, 6) of the
    k A sets then the k B sets, and assemble the k Results."""
    key = solve_key_equations_joint(means, covs, fit)
    k = sets.k
    raise_first(key.errors, k)
    n_a, n_b = sets.A.shape[1], sets.B.shape[1]
    return [
        Result(
            X=key.X[p],
            method=method,
            n_a=n_a,
            n_b=n_b,
            mean_a=means[p],
            mean_b=means[k + p],
            cov_a=covs[p],
            cov_b=covs[k + p],
            metrics=key.metrics[p],
            convergence=convergence(p),
            warnings=key.warnings[p],
            fit=key.fit[p],
        )
        for p in range(k)
    ]


def _stack_covariances(means_a: StackMeans, means_b: StackMeans) -> np.ndarray:
    """Eq. (14b) of the A sets then the B sets (2k, 6, 6) from the twists at their means."""
    assert means_a.twists is not None and means_b.twists is not None
    return np.concatenate(
        [covariance_from_twists(means_a.twists), covariance_from_twists(means_b.twists)]
    )


def many_batch(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = StackedSets(A, B)
    means_a, means_b = sets.iterate(batch_mean_stack)
    results = _results(
        "batch",
        sets,
        np.concatenate([means_a.mean, means_b.mean]),
        _stack_covariances(means_a, means_b),
        lambda p: {"a": _stack_entry(means_a, p), "b": _stack_entry(means_b, p)},
        fit,
    )
    converged = (means_a.converged.tolist(), means_b.converged.tolist())
    if False in converged[0] or False in converged[1]:
        for p, result in enumerate(results):
            for label, means, flags in zip("AB", (means_a, means_b), converged, strict=True):
                if not flags[p]:
                    result.warnings.append(
                        f"batch: the Eq. (14a) mean of the {label} motions did not converge "
                        f"(residual {means.residual[p]:.2e} after {means.iterations[p]} "
                        "iterations); the motions may be too spread (rotations near 180 deg)"
                    )
    return results


def many_batch1(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = StackedSets(A, B)
    means = sets.first_order_means()
    done = _convergence_entry(MeanResult(_EYE4))
    return _results(
        "batch1",
        sets,
        means,
        sets.covariances(means),
        lambda p: {"a": dict(done), "b": dict(done)},
        fit,
    )


def many_batch2(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> list[Result]:
    sets = StackedSets(A, B)
    means_a, means_b = sets.iterate(second_order_mean_stack)
    both = means_a.converged & means_b.converged
    means = np.concatenate([means_a.mean, means_b.mean])
    # Where either set's Eq. (39) iteration failed, both sets use M^1 (the batch1 result),
    # the iteration's starting point.
    if False in both.tolist():
        fallback = np.concatenate([~both, ~both])
        if means_a.start is not None and means_b.start is not None:
            first_order = np.concatenate([means_a.start, means_b.start])
        else:
            first_order = sets.first_order_means()
        means[fallback] = first_order[fallback]

    def convergence(p: int) -> dict[str, Any]:
        entry: dict[str, Any] = {"a": _stack_entry(means_a, p), "b": _stack_entry(means_b, p)}
        if not both[p]:
            entry["fallback"] = "first_order_mean"
        return entry

    results = _results("batch2", sets, means, sets.covariances(means), convergence, fit)
    for p in np.flatnonzero(~both).tolist():
        failed = [
            f"{label} (relative residual {m.residual[p]:.1e} after {m.iterations[p]} iterations)"
            for label, m in (("A", means_a), ("B", means_b))
            if not m.converged[p]
        ]
        results[p].warnings.append(
            "batch2: Eq. (39) has no root near the first-order mean for "
            + " and ".join(failed)
            + "; both sets fell back to the first-order mean M^1 (the batch1 result)"
        )
    return results


def solve_batch(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch: the mean of Eq. (14a), iterated to convergence from M^1, and Eqs. (17)-(21)."""
    return many_batch(A[None], B[None], fit)[0]


def solve_batch1(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch1: the first-order mean M^1 of Eqs. (31)-(34) and Eqs. (17)-(21)."""
    return many_batch1(A[None], B[None], fit)[0]


def solve_batch2(A: np.ndarray, B: np.ndarray, fit: str = DEFAULT_FIT) -> Result:
    """Batch2: the second-order mean M^2 of Eqs. (39)-(43) and Eqs. (17)-(21).

    Eq. (39) has no real root near M^1 for some data sets. When either set's iteration
    fails to converge, both sets fall back to M^1 (so A and B keep the same mean
    definition, as Eq. (17) requires) and a warning says so.
    """
    return many_batch2(A[None], B[None], fit)[0]

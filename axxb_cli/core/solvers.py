"""AX = XB solvers: the three batch methods, the Kronecker baseline and their registry.

The batch methods (Batch, Batch1, Batch2) need no correspondence between {A_i} and
{B_j}: each set is summarised by a mean M and covariance Sigma (Eq. 14b), and X solves
the key equations M_A X = X M_B (Eq. 17) and Ad(X^-1) Sigma_A Ad^T(X^-1) = Sigma_B (Eq. 18)
through the eigen-decompositions of Eqs. (19)-(21), and t_X from Eq. (18)'s Gaussian
likelihood (:mod:`axxb_cli.core.likelihood`; the paper's Eq. (20b) with ``fit="paper"``).
They differ only in the mean: Eq. (14a), M^1 (Eqs. 31-34) or M^2 (Eqs. 39-43).

Kronecker (Andreff et al., the paper's ref. [10]) uses the pairs (A_i, B_i) as given.

Every solver runs on *stacks* of problems, arrays (k, n, 4, 4), with no Python loop over
motions and, except for assembling the k Results, none over problems either: A and B
(and the k problems of :func:`solve_many`) share each numpy call. :func:`solve` is the
k = 1 case of :func:`solve_many`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from axxb_cli.core.batch import (
    JOINT_MAX,
    many_batch,
    many_batch1,
    many_batch2,
    solve_batch,
    solve_batch1,
    solve_batch2,
)
from axxb_cli.core.keyequations import check_fit, solve_key_equations
from axxb_cli.core.kronecker import many_kronecker, solve_kronecker
from axxb_cli.core.likelihood import DEFAULT_FIT, WINDOW_FITS
from axxb_cli.core.paired import check_spread, solve_handeye, solve_robotworld
from axxb_cli.core.result import Result
from axxb_cli.core.validation import check_count, validate_motions, validate_stack
from axxb_cli.errors import AxxbError, UsageError

__all__ = [
    "DEFAULT_METHOD",
    "SOLVERS",
    "Result",
    "SolverSpec",
    "solve",
    "solve_key_equations",
    "solve_many",
]


@dataclass(frozen=True)
class SolverSpec:
    """One entry of the solver registry.

    ``function(A, B, fit=...)`` solves one problem; ``many(A_sets, B_sets, fit)``, when
    given, solves a stack of k problems (arrays (k, n_a, 4, 4), (k, n_b, 4, 4)) and returns
    k Results equal to ``function``'s (see :func:`solve_many`). A new method needs only
    ``function``; ``fit`` (how the batch methods fit Eq. 18, :data:`FITS`) may be ignored
    by methods that do not use the covariances.
    """

    name: str
    function: Callable[..., Result]
    min_motions: int
    needs_correspondence: bool
    summary: str
    many: Callable[[np.ndarray, np.ndarray, str], list[Result]] | None = None
    #: Takes paired absolute poses (P_i, Q_i) instead of motions and returns Y too
    #: (robot-world methods: shah, li).
    needs_poses: bool = False


SOLVERS: dict[str, SolverSpec] = {
    spec.name: spec
    for spec in (
        SolverSpec("batch", solve_batch, 3, False, "mean of Eq. (14a), converged", many_batch),
        SolverSpec(
            "batch1", solve_batch1, 3, False, "first-order mean, Eqs. (31)-(34)", many_batch1
        ),
        SolverSpec(
            "batch2", solve_batch2, 3, False, "second-order mean, Eqs. (39)-(43)", many_batch2
        ),
        SolverSpec(
            "kronecker", solve_kronecker, 2, True, "Kronecker product, needs pairs", many_kronecker
        ),
        *(
            SolverSpec(name, solve_handeye(name), 2, True, summary)
            for name, summary in (
                ("tsai", "Tsai & Lenz 1989, paired motions"),
                ("park", "Park & Martin 1994, paired motions"),
                ("horaud", "Horaud & Dornaika 1995, paired motions"),
                ("andreff", "Andreff et al. 1999, paired motions"),
                ("daniilidis", "Daniilidis 1999 (dual quaternions), paired motions"),
            )
        ),
        *(
            SolverSpec(name, solve_robotworld(name), 3, True, summary, needs_poses=True)
            for name, summary in (
                ("shah", "Shah 2013, paired poses, gives X and Y"),
                ("li", "Li et al. 2010, paired poses, gives X and Y"),
            )
        ),
    )
}

#: The default method: the automatic choice, which on motion stacks (no time, no pairs)
#: is ``batch`` (:mod:`axxb_cli.choice`); ``options.DEFAULT_METHOD`` is the same.
DEFAULT_METHOD = "auto"
#: What ``auto`` is on motion stacks.
AUTO_ON_MOTIONS = "batch"


def _spec(method: str) -> SolverSpec:
    if method == "auto":
        method = AUTO_ON_MOTIONS
    spec = SOLVERS.get(method)
    if spec is None:
        raise UsageError(f"unknown method {method!r}; choose one of {', '.join(SOLVERS)}")
    return spec


def solve(
    A: np.ndarray,
    B: np.ndarray,
    method: str = DEFAULT_METHOD,
    fit: str = DEFAULT_FIT,
    t_a: np.ndarray | None = None,
    t_b: np.ndarray | None = None,
) -> Result:
    """Solve AX = XB for X from motion sets A (n_a, 4, 4) and B (n_b, 4, 4).

    ``method`` is a key of :data:`SOLVERS`, or ``auto`` (``batch``: motion stacks carry no
    time to pair them by). The batch methods accept n_a != n_b and any
    order of the motions; kronecker, tsai, park, horaud, andreff and daniilidis need A[i]
    and B[i] to correspond (their rotation-axis spread is checked: a single axis is
    refused, nearly parallel axes are a warning); shah and li take paired absolute
    poses A[i] = P_i (hand in A's frame), B[i] = Q_i (eye in B's frame) instead of
    motions and return Y as well (``Result.Y``). ``fit`` is how the
    batch methods fit Eq. (18) (:data:`FITS`). ``t_a``, ``t_b``: the motions' times
    (``MotionSets.t_a``, ``.t_b``), used by the window fits (``windows``, ``halves``:
    :mod:`axxb_cli.core.windows`); without them those fits are the ``gated`` one.
    Raises AxxbError for unknown methods and unusable input; a PoseStream (absolute poses)
    is refused with a pointer to :func:`axxb_cli.calibrate`, which builds the motions.
    """
    spec = _spec(method)
    check_fit(fit)
    for label, value in (("A", A), ("B", B)):
        if hasattr(value, "poses") and hasattr(value, "t"):
            raise UsageError(
                f"{label} is a pose stream, but solve() takes motion stacks (n, 4, 4)",
                hint="pass the streams to axxb_cli.calibrate(), which builds the motions "
                "from the poses, or build them with axxb_cli.core.motions.build_motions",
            )
    if fit in WINDOW_FITS and t_a is not None and t_b is not None:
        from axxb_cli.core.windows import solve_windows

        return solve_windows(A, B, t_a, t_b, method, fit)
    A_arr = np.asarray(A, dtype=np.float64)
    B_arr = np.asarray(B, dtype=np.float64)
    if (
        A_arr.shape == B_arr.shape
        and A_arr.ndim == 3
        and A_arr.shape[1:] == (4, 4)
        and A_arr.shape[0] <= JOINT_MAX
    ):
        joint = np.empty((2, *A_arr.shape))
        joint[0] = A_arr
        joint[1] = B_arr
        validate_stack(joint, ("A", "B"))
        A_arr, B_arr = joint[0], joint[1]  # halves of one array: the solvers reuse it
    else:
        validate_motions(A_arr, "A")
        validate_motions(B_arr, "B")
    check_count(A_arr, "A", spec.name, spec.min_motions)
    check_count(B_arr, "B", spec.name, spec.min_motions)
    if spec.needs_poses:  # absolute poses: their angles need not agree
        return spec.function(A_arr, B_arr, fit=fit)
    checked = None
    if spec.needs_correspondence and A_arr.shape == B_arr.shape:
        checked = check_spread(A_arr, B_arr, spec.name)
    result = spec.function(A_arr, B_arr, fit=fit)
    if checked is not None:
        result.metrics.update(checked[0])
        result.warnings[:0] = checked[1]
    mismatch = angle_mismatch(A_arr, B_arr)
    if mismatch is not None:
        result.warnings.append(mismatch)
    return result


#: Median rotation angles of A and B that differ by more than this fraction of the
#: larger (plus :data:`ANGLE_MISMATCH_FLOOR_RAD`) cannot come from AX = XB.
ANGLE_MISMATCH_FRACTION = 0.3
ANGLE_MISMATCH_FLOOR_RAD = np.radians(2.0)


def angle_mismatch(A: np.ndarray, B: np.ndarray) -> str | None:
    """A warning when the motions' rotation angles cannot satisfy AX = XB, else None.

    A X = X B makes R_A and R_B conjugate, so each pair has the same rotation angle, and
    any two sets related by AX = XB (paired, scrambled or subsampled) have the same
    distribution of angles whatever X is. Medians that differ by more than
    :data:`ANGLE_MISMATCH_FRACTION` of the larger (plus a noise floor) mean the sets are
    not motions of one rigid body: typically absolute poses passed as motions, or two
    streams that do not belong together.
    """
    median_a = _median(_angles(A))
    median_b = _median(_angles(B))
    gap = abs(median_a - median_b)
    if gap <= ANGLE_MISMATCH_FRACTION * max(median_a, median_b) + ANGLE_MISMATCH_FLOOR_RAD:
        return None
    return (
        f"the rotation angles of the A and B motions differ (median {np.degrees(median_a):.1f} "
        f"vs {np.degrees(median_b):.1f} deg), but AX = XB makes them equal whatever X is: "
        "the sets are not motions of one rigid body (absolute poses passed as motions, or "
        "streams that do not belong together)"
    )


def _median(values: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array of finite values, the same number (the middle
    value, or the mean of the two middle ones), by one partition: numpy's wrapper costs
    more than the work at n = 50."""
    n = values.shape[0]
    k = (n - 1) // 2
    if n % 2:
        return float(np.partition(values, k)[k])
    middle = np.partition(values, [k, k + 1])
    return float((middle[k] + middle[k + 1]) / 2.0)


def _angles(motions: np.ndarray) -> np.ndarray:
    trace = np.trace(motions[:, :3, :3], axis1=1, axis2=2)
    return np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0))


def solve_many(
    A_sets: np.ndarray | Sequence[np.ndarray],
    B_sets: np.ndarray | Sequence[np.ndarray],
    method: str = DEFAULT_METHOD,
    fit: str = DEFAULT_FIT,
) -> list[Result]:
    """Solve k problems AX = XB at once: ``A_sets`` (k, n_a, 4, 4), ``B_sets`` (k, n_b, 4, 4).

    Contract:

    * Returns a list of k :class:`Result`, the p-th equal to ``solve(A_sets[p],
      B_sets[p], method)`` bit for bit: every problem is computed independently of the
      others stacked with it, by the same code, with matrix products blocked the same way
      whatever the stack (``se3.PRODUCT_BLOCK``) and sums over the samples that do not
      depend on it either (tests up to n = 9000 and n_a != n_b).
    * Inputs are validated like :func:`solve`; problem sizes must be equal within each
      side (n_a for every A set, n_b for every B set; the two may differ). Sequences of
      arrays with differing sizes are accepted and solved one by one with :func:`solve`.
    * If any problem is invalid or must be refused (e.g. a degenerate rotation spectrum),
      AxxbError is raised for the first such problem, its message prefixed with
      ``problem p:`` when k > 1; no partial results are returned. Callers that want to
      skip bad problems can catch it and fall back to :func:`solve` per problem.
    * Cost: one vectorised pass per side for all k problems (A and B share it when
      n_a == n_b); use it for bootstrap replicates and parameter sweeps.
    """
    spec = _spec(method)
    check_fit(fit)
    try:
        A_arr = np.asarray(A_sets, dtype=np.float64)
        B_arr = np.asarray(B_sets, dtype=np.float64)
    except ValueError:  # ragged sequences
        return [solve(a, b, method, fit) for a, b in zip(A_sets, B_sets, strict=True)]
    for label, arr in (("A_sets", A_arr), ("B_sets", B_arr)):
        if arr.ndim != 4 or arr.shape[2:] != (4, 4):
            raise AxxbError(f"{label}: expected an array of shape (k, n, 4, 4), got {arr.shape}")
    k = A_arr.shape[0]
    if B_arr.shape[0] != k:
        raise AxxbError(f"solve_many: {k} A sets but {B_arr.shape[0]} B sets; pass one B per A")
    if k == 0:
        return []
    labels_a = ["A" if k == 1 else f"problem {p}: A" for p in range(k)]
    labels_b = ["B" if k == 1 else f"problem {p}: B" for p in range(k)]
    if A_arr.shape == B_arr.shape:
        validate_stack(np.concatenate([A_arr, B_arr]), labels_a + labels_b)
    else:
        validate_stack(A_arr, labels_a)
        validate_stack(B_arr, labels_b)
    check_count(A_arr, labels_a[0] if k == 1 else "A_sets", spec.name, spec.min_motions)
    check_count(B_arr, labels_b[0] if k == 1 else "B_sets", spec.name, spec.min_motions)
    paired_motions = spec.needs_correspondence and not spec.needs_poses
    checks = []
    if paired_motions and A_arr.shape == B_arr.shape:  # as solve(): the axis spread
        for p in range(k):
            try:
                checks.append(check_spread(A_arr[p], B_arr[p], spec.name))
            except AxxbError as err:
                if k > 1:
                    err.message = f"problem {p}: {err.message}"
                    err.args = (err.message,)
                raise
    if spec.many is None:
        results = [spec.function(A_arr[p], B_arr[p], fit=fit) for p in range(k)]
    else:
        results = spec.many(A_arr, B_arr, fit)
    for result, (spread, warnings) in zip(results, checks, strict=False):
        result.metrics.update(spread)
        result.warnings[:0] = warnings
    return results

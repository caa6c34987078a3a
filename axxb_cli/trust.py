"""The trust checks of every answer: degeneracy, residuals, uncertainty, disagreement.

Each check returns :class:`~axxb_cli.verdict.Finding` s (empty when all is well); the
thresholds were measured on simulated data (docs/math.md, "Trust checks", and
``tests/test_trust.py``):

- **degeneracy**: the rotation-axis spread of the motions X was solved from
  (:func:`axxb_cli.core.handeye.axis_spread`): nearly parallel axes or rotations below
  1 deg are doubtful (a single axis is refused before: DegenerateMotionError);
- **residuals**: on pose pairs, the answer's median per-sample residuals against those of
  the refined paired answer, which is as close to the noise as the pairs allow: more than
  :data:`RESIDUAL_FACTOR` times it (rotation or translation) is doubtful: X explains the
  data worse than the data permit;
- **uncertainty**: the bootstrap spread: rotation std above :data:`UNCERTAINTY_DOUBTFUL_DEG`
  or translation std above :data:`UNCERTAINTY_DOUBTFUL_REL` of |t_X| is doubtful, rotation
  std above :data:`UNCERTAINTY_UNUSABLE_DEG` unusable;
- **disagreement**: the correspondence-free (batch) and the refined paired answers differ
  by more than :data:`DISAGREEMENT_DEG` in rotation or :data:`DISAGREEMENT_REL` of |t_X|
  in translation (and by more than 3 bootstrap stds where there is a bootstrap): one of
  them is wrong (unpaired or wrongly paired streams, a drifting tracker, outliers).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from axxb_cli.errors import both_spellings
from axxb_cli.verdict import Finding

#: Residual check: median residual above this many times the refined paired answer's.
RESIDUAL_FACTOR = 2.0
#: Residual check, significance: the answer's summed squared eye-frame residuals (each
#: component in units of the refined answer's robust per-axis noise scale, capped at
#: RESIDUAL_CAP^2) exceed the refined answer's by more than this: the 99.9 % quantile of
#: chi^2 with 12 degrees of freedom (X and Y), what an equally good answer would reach.
RESIDUAL_EXCESS = 32.9
RESIDUAL_CAP = 3.0
#: Uncertainty check thresholds (bootstrap standard deviations).
UNCERTAINTY_DOUBTFUL_DEG = 1.0
UNCERTAINTY_UNUSABLE_DEG = 10.0
UNCERTAINTY_DOUBTFUL_REL = 0.1
#: Disagreement check: rotation (deg) and translation (fraction of |t_X|) differences.
DISAGREEMENT_DEG = 1.0
DISAGREEMENT_REL = 0.1
#: ... and more than this many bootstrap standard deviations.
DISAGREEMENT_SIGMAS = 3.0


def degeneracy(A: np.ndarray | None, B: np.ndarray | None, paired: bool) -> list[Finding]:
    """Axis-spread finding of the motions (paired: A and B together; else the worse)."""
    from axxb_cli.core.handeye import axis_spread

    if A is None or B is None or len(A) < 2 or len(B) < 2:
        return []
    if paired and A.shape == B.shape:
        spread = axis_spread(A, B)
    else:
        first, second = axis_spread(A), axis_spread(B)
        spread = first if first.spread <= second.spread else second
    if spread.level == "ok":
        return []
    return [Finding("degeneracy", spread.level, f"{'; '.join(spread.reasons)}")]


def residuals(answer: dict[str, Any] | None, floor: dict[str, Any] | None) -> list[Finding]:
    """The answer's residual summary against the refined paired answer's (the floor)."""
    if not answer or not floor:
        return []
    out = []
    for key, unit in (("rotation_deg", "deg"), ("translation", "input units")):
        value = float(answer[key]["median"])
        base = float(floor[key]["median"])
        if base > 0 and math.isfinite(value) and value > RESIDUAL_FACTOR * base:
            out.append(
                Finding(
                    "residuals",
                    "doubtful",
                    f"median {key.split('_')[0]} residual {value:.3g} {unit} is "
                    f"{value / base:.1f} x that of the refined paired answer ({base:.3g}; "
                    f"threshold {RESIDUAL_FACTOR:g} x): X does not explain the pose pairs as "
                    f"well as they allow; try {both_spellings('method', 'auto')}",
                )
            )
            break
    return out


def residual_excess(
    pairs: Any, X: np.ndarray, Y: np.ndarray, X_ref: np.ndarray, Y_ref: np.ndarray
) -> tuple[list[Finding], float]:
    """Is (X, Y) significantly worse than the refined paired answer on the pose pairs?

    Per-axis robust scales from the reference's eye-frame residuals; the excess of the
    capped, normalised sum of squares over the reference's (see :data:`RESIDUAL_EXCESS`).
    """
    from axxb_cli.core.paired import eye_frame_residuals

    ref = eye_frame_residuals(pairs.P, pairs.Q, X_ref, Y_ref)
    ans = eye_frame_residuals(pairs.P, pairs.Q, X, Y)
    tiny = np.finfo(np.float64).tiny
    sigma = np.maximum(1.4826 * np.median(np.abs(ref), axis=0), tiny)
    cap = RESIDUAL_CAP**2

    def cost(r: np.ndarray) -> float:
        return float(np.minimum((r / sigma) ** 2, cap).sum())

    excess = cost(ans) - cost(ref)
    if not math.isfinite(excess) or excess <= RESIDUAL_EXCESS:
        return [], excess
    return [
        Finding(
            "residuals",
            "doubtful",
            f"X explains the pose pairs significantly worse than the refined paired answer "
            f"(excess of the normalised squared residuals {excess:.3g} > {RESIDUAL_EXCESS:g}, "
            f"the 99.9 % level for an equally good answer); use {both_spellings('method', 'auto')}",
        )
    ], excess


def uncertainty(spread: Any, X: np.ndarray) -> list[Finding]:
    """Findings of the bootstrap spread (None: no bootstrap, nothing to say)."""
    if spread is None:
        return []
    rot = float(spread.rotation_std_deg)
    trans = float(spread.translation_std)
    norm = float(np.linalg.norm(np.asarray(X)[:3, 3]))
    if rot > UNCERTAINTY_UNUSABLE_DEG:
        return [
            Finding(
                "uncertainty",
                "unusable",
                f"bootstrap rotation std {rot:.3g} deg > {UNCERTAINTY_UNUSABLE_DEG:g} deg: the "
                "data do not determine X; record more, and more varied, motions",
            )
        ]
    if rot > UNCERTAINTY_DOUBTFUL_DEG or (norm > 0 and trans > UNCERTAINTY_DOUBTFUL_REL * norm):
        return [
            Finding(
                "uncertainty",
                "doubtful",
                f"bootstrap std {rot:.3g} deg, {trans:.3g} in translation (thresholds "
                f"{UNCERTAINTY_DOUBTFUL_DEG:g} deg, {UNCERTAINTY_DOUBTFUL_REL:.0%} of |t_X| = "
                f"{norm:.3g}): X is poorly determined; record more, and more varied, motions",
            )
        ]
    return []


def disagreement(
    free_X: np.ndarray | None, paired_X: np.ndarray | None, spread: Any = None
) -> tuple[list[Finding], dict[str, float] | None]:
    """Finding when the correspondence-free and the paired answers differ (and the
    difference, for the output)."""
    from axxb_cli.core.metrics import transform_difference

    if free_X is None or paired_X is None:
        return [], None
    rot, trans = transform_difference(free_X, paired_X)
    rot_deg = math.degrees(rot)
    norm = float(np.linalg.norm(np.asarray(paired_X)[:3, 3]))
    difference = {"rotation_deg": rot_deg, "translation": trans}
    big_rot = rot_deg > DISAGREEMENT_DEG
    big_trans = norm > 0 and trans > DISAGREEMENT_REL * norm
    if spread is not None:
        big_rot = big_rot and rot_deg > DISAGREEMENT_SIGMAS * float(spread.rotation_std_deg)
        big_trans = big_trans and trans > DISAGREEMENT_SIGMAS * float(spread.translation_std)
    if not (big_rot or big_trans):
        return [], difference
    return [
        Finding(
            "disagreement",
            "doubtful",
            f"the correspondence-free (batch) and the paired answers differ by {rot_deg:.3g} "
            f"deg and {trans:.3g} in translation (thresholds {DISAGREEMENT_DEG:g} deg, "
            f"{DISAGREEMENT_REL:.0%} of |t_X|): check the clock offset, the stream choice "
            "and outliers; axxb compare shows every method",
        )
    ], difference


__all__ = [
    "DISAGREEMENT_DEG",
    "DISAGREEMENT_REL",
    "RESIDUAL_FACTOR",
    "UNCERTAINTY_DOUBTFUL_DEG",
    "UNCERTAINTY_DOUBTFUL_REL",
    "UNCERTAINTY_UNUSABLE_DEG",
    "degeneracy",
    "disagreement",
    "residuals",
    "uncertainty",
]

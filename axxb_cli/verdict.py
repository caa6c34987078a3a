"""How far to trust a calibration: findings of the checks, and the verdict they give.

Every check of the pipeline that can doubt X (degeneracy of the motions, residuals
against the noise, the size of the uncertainty, disagreement between methods, an
orientation mistake such as a forgotten inversion) reports a :class:`Finding`. The
verdict is the worst level among them: ``ok`` without findings, else ``doubtful`` or
``unusable``. A finding's reason names the fix (the exact option) where there is one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

#: The verdicts, from best to worst.
LEVELS = ("ok", "doubtful", "unusable")


@dataclass(frozen=True)
class Finding:
    """One reason to distrust X.

    Attributes:
        check: which check found it (``degeneracy``, ``residuals``, ``uncertainty``,
            ``disagreement``, ``orientation``, ...).
        level: ``doubtful`` (X may be off) or ``unusable`` (X must not be used).
        reason: one sentence: what was measured against what, and what to do.
    """

    check: str
    level: str
    reason: str

    def __post_init__(self) -> None:
        if self.level not in LEVELS[1:]:
            raise ValueError(f"finding level {self.level!r}: choose doubtful or unusable")


def verdict(findings: Iterable[Finding]) -> str:
    """The worst level of ``findings``: ``ok``, ``doubtful`` or ``unusable``."""
    worst = 0
    for finding in findings:
        worst = max(worst, LEVELS.index(finding.level))
    return LEVELS[worst]


def verdict_entries(findings: Iterable[Finding]) -> dict[str, object]:
    """The output's ``verdict`` and ``verdict_reasons`` keys."""
    found = list(findings)
    return {
        "verdict": verdict(found),
        "verdict_reasons": [
            {"check": f.check, "level": f.level, "reason": f.reason} for f in found
        ],
    }

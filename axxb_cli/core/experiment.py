"""The paper's Sec. IV experiment: error vs. scrambling rate for each method."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from axxb_cli.core import simulate
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.solvers import SOLVERS, solve

DEFAULT_RATES = tuple(round(0.1 * k, 1) for k in range(11))


def run_paper_experiment(
    methods: Sequence[str],
    generators: Sequence[str] = simulate.GENERATORS,
    rates: Sequence[float] = DEFAULT_RATES,
    trials: int = 70,
    n: int = 50,
    sigma: float = 0.9,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, object]]:
    """One record per (generator, rate, trial, method) with the errors of Eqs. (47)-(48).

    Each trial draws a random X and B0 and the pairs of Eq. (44) or (45), scrambles B at
    the given rate and solves with every method on the same data. Deterministic for a
    given ``seed``. ``progress`` is called with the number of trials just finished.
    """
    for method in methods:
        if method not in SOLVERS:
            raise ValueError(f"unknown method {method!r}")
    records: list[dict[str, object]] = []
    root = np.random.SeedSequence(seed)
    for gen_index, generator in enumerate(generators):
        for rate_index, rate in enumerate(rates):
            children = np.random.SeedSequence(
                root.entropy, spawn_key=(gen_index, rate_index)
            ).spawn(trials)
            for trial, child in enumerate(children):
                rng = np.random.default_rng(child)
                X = simulate.random_transform(rng)
                B0 = simulate.random_transform(rng)
                A, B = simulate.generate(generator, n, sigma, X, B0, rng)
                B = simulate.scramble(B, rate, rng)
                for method in methods:
                    result = solve(A, B, method)
                    records.append(
                        {
                            "generator": generator,
                            "rate": float(rate),
                            "trial": trial,
                            "method": method,
                            "rotation_error": rotation_error(result.X, X),
                            "translation_error": translation_error(result.X, X),
                            "warnings": len(result.warnings),
                        }
                    )
                if progress is not None:
                    progress(1)
    return records

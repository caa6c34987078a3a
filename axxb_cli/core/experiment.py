"""The paper's Sec. IV experiment: error vs. scrambling rate for each method.

The sweep is organised in *cells* (generator, rate). A cell's trials are generated one by
one from their own seeds (exactly as a trial-by-trial loop would) and then solved
together with :func:`~axxb_cli.core.solvers.solve_many`, one vectorised pass per method;
cells can also be spread over worker processes. Every trial's numbers depend only on
its seed, so the records are identical for any number of workers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from axxb_cli.core import simulate
from axxb_cli.core.likelihood import DEFAULT_FIT
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.solvers import SOLVERS, solve_many

DEFAULT_RATES = tuple(round(0.1 * k, 1) for k in range(11))

Record = dict[str, object]


def _cell_data(
    generator: str,
    rate: float,
    seeds: Sequence[np.random.SeedSequence],
    n: int,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X (t, 4, 4), A (t, n, 4, 4), B (t, n, 4, 4) of one cell's trials, trial by trial."""
    Xs, As, Bs = [], [], []
    for child in seeds:
        rng = np.random.default_rng(child)
        X = simulate.random_transform(rng)
        B0 = simulate.random_transform(rng)
        A, B = simulate.generate(generator, n, sigma, X, B0, rng)
        Xs.append(X)
        As.append(A)
        Bs.append(simulate.scramble(B, rate, rng))
    return np.stack(Xs), np.stack(As), np.stack(Bs)


def run_cell(
    methods: Sequence[str],
    generator: str,
    rate: float,
    seeds: Sequence[np.random.SeedSequence],
    n: int,
    sigma: float,
    fit: str = DEFAULT_FIT,
) -> list[Record]:
    """The records of one (generator, rate) cell: trial-major, then method order."""
    X, A, B = _cell_data(generator, rate, seeds, n, sigma)
    per_method = [solve_many(A, B, method, fit) for method in methods]
    records: list[Record] = []
    for trial in range(len(seeds)):
        for method, results in zip(methods, per_method, strict=True):
            result = results[trial]
            records.append(
                {
                    "generator": generator,
                    "rate": float(rate),
                    "trial": trial,
                    "method": method,
                    "rotation_error": rotation_error(result.X, X[trial]),
                    "translation_error": translation_error(result.X, X[trial]),
                    "warnings": len(result.warnings),
                }
            )
    return records


def _run_cell_args(args: tuple) -> list[Record]:
    return run_cell(*args)


def run_paper_experiment(
    methods: Sequence[str],
    generators: Sequence[str] = simulate.GENERATORS,
    rates: Sequence[float] = DEFAULT_RATES,
    trials: int = 70,
    n: int = 50,
    sigma: float = 0.9,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
    fit: str = DEFAULT_FIT,
) -> list[dict[str, object]]:
    """One record per (generator, rate, trial, method) with the errors of Eqs. (47)-(48).

    Each trial draws a random X and B0 and the pairs of Eq. (44) or (45), scrambles B at
    the given rate and solves with every method on the same data. Deterministic for a
    given ``seed``: trial t of cell (generator g, rate r) uses the t-th child of
    SeedSequence(seed, spawn_key=(g, r)), whatever ``workers`` is (1 = this process;
    more spreads the cells over that many processes). Records come in (generator, rate,
    trial, method) order. ``progress`` is called with the number of trials just finished
    (once per cell). ``fit``: how the batch methods fit Eq. (18).
    """
    for method in methods:
        if method not in SOLVERS:
            raise ValueError(f"unknown method {method!r}")
    root = np.random.SeedSequence(seed)
    cells = [
        (
            list(methods),
            generator,
            rate,
            np.random.SeedSequence(root.entropy, spawn_key=(gen_index, rate_index)).spawn(trials),
            n,
            sigma,
            fit,
        )
        for gen_index, generator in enumerate(generators)
        for rate_index, rate in enumerate(rates)
    ]
    records: list[Record] = []
    if workers <= 1 or len(cells) <= 1:
        for cell in cells:
            records.extend(run_cell(*cell))
            if progress is not None:
                progress(trials)
        return records
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # fork: workers inherit the imported modules (no re-import of __main__); the cells are
    # pure numpy. Elsewhere spawn.
    methods_available = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods_available else "spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        for cell_records in pool.map(_run_cell_args, cells):
            records.extend(cell_records)
            if progress is not None:
                progress(trials)
    return records

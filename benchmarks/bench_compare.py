"""Compare benchmark: the full default sweep of ``axxb compare`` (the paper's Sec. IV).

2 generators x 11 rates x 70 trials x 4 methods = 6160 solves, through
``axxb_cli.core.experiment.run_paper_experiment`` (what ``axxb compare`` runs), with one
process and with two worker processes; checks that both give identical records.
Target: <= 10 s wall.

Run: ``python -m benchmarks compare`` or ``python benchmarks/bench_compare.py``
(options: ``--trials``, ``--workers``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from axxb_cli.core.experiment import DEFAULT_RATES, run_paper_experiment  # noqa: E402
from axxb_cli.core.simulate import GENERATORS  # noqa: E402
from axxb_cli.core.solvers import SOLVERS  # noqa: E402

TARGET_S = 10.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=70)
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    args = parser.parse_args()
    methods = list(SOLVERS)
    solves = len(GENERATORS) * len(DEFAULT_RATES) * args.trials * len(methods)
    print(
        f"Sweep: {len(GENERATORS)} generators x {len(DEFAULT_RATES)} rates x {args.trials} "
        f"trials x {len(methods)} methods = {solves} solves (n = 50, sigma = 0.9, seed 0)\n"
    )
    print("| workers | wall (s) | per solve (ms) | target (s) | records identical to 1 worker |")
    print("| ---: | ---: | ---: | ---: | --- |")
    reference = None
    for workers in args.workers:
        start = time.perf_counter()
        records = run_paper_experiment(methods, trials=args.trials, workers=workers)
        wall = time.perf_counter() - start
        if reference is None:
            reference = records
        same = "yes" if records == reference else "NO"
        print(f"| {workers} | {wall:.2f} | {wall / solves * 1e3:.3f} | {TARGET_S:.0f} | {same} |")


if __name__ == "__main__":
    main()

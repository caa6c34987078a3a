"""Station data: the default answer against the best classical method (docs/math.md).

python benchmarks/station_choice.py OUTLIER_FRACTION N_LIST SEEDS
python benchmarks/station_choice.py 0 10,20,50 30

Per cell: the share of seeds where the default answer is within 1.2x (and 2x) of the
per-seed best of the five classical methods fed the true (inlier) pairs, rotation and
translation each; the same share for the oracle (the maximum-likelihood X with the noise
covariance known, ``tests.paired_common.oracle_x``); median ratios; the RMS error over the
seeds relative to the oracle's ("eff", rotation / translation) and the best classical
method's RMS relative to the oracle's; the share of seeds whose outliers were all listed.
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_paired_pipeline import _rms, _station_run


def main() -> None:
    outliers = float(sys.argv[1])
    sizes = [int(x) for x in sys.argv[2].split(",")]
    seeds = int(sys.argv[3])
    for setup in ("eye_in_hand", "eye_to_hand"):
        for n in sizes:
            runs = [_station_run(n, s, setup, outliers) for s in range(seeds)]
            ratios = np.array([r.ratios() for r in runs])
            both = ratios.max(axis=1)
            oracle_both = np.array([max(r.oracle_ratios()) for r in runs])
            oracle = _rms([r.oracle for r in runs])
            eff = _rms([r.ours for r in runs]) / oracle
            best = min(
                (_rms([r.classical[m] for r in runs]) / oracle for m in runs[0].classical),
                key=lambda e: float(e.max()),
            )
            listed = np.mean([r.bad <= r.listed for r in runs])
            print(
                f"{setup} n={n} outliers={outliers:g}: both<=1.2 {np.mean(both <= 1.2):.0%} "
                f"(oracle {np.mean(oracle_both <= 1.2):.0%}), both<=2 {np.mean(both <= 2):.0%} "
                f"(oracle {np.mean(oracle_both <= 2):.0%}), median ratio rot "
                f"{np.median(ratios[:, 0]):.2f} trans {np.median(ratios[:, 1]):.2f}, eff "
                f"{eff[0]:.2f}/{eff[1]:.2f} (best classical {best[0]:.2f}/{best[1]:.2f}), "
                f"outliers listed {listed:.0%}, methods {sorted({r.method for r in runs})}",
                flush=True,
            )


if __name__ == "__main__":
    main()

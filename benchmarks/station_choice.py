"""Station data: the default answer against the best classical method (docs/math.md).

python benchmarks/station_choice.py OUTLIER_FRACTION N_LIST SEEDS
python benchmarks/station_choice.py 0 10,20,50 30
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_paired_pipeline import _station_run


def main() -> None:
    outliers = float(sys.argv[1])
    sizes = [int(x) for x in sys.argv[2].split(",")]
    seeds = int(sys.argv[3])
    for setup in ("eye_in_hand", "eye_to_hand"):
        for n in sizes:
            runs = [_station_run(n, s, setup, outliers) for s in range(seeds)]
            rot = np.array([r[0] for r in runs])
            trans = np.array([r[1] for r in runs])
            both = np.maximum(rot, trans)
            listed = np.mean([r[2] <= r[3] for r in runs])
            print(
                f"{setup} n={n} outliers={outliers:g}: both<=1.2 {np.mean(both <= 1.2):.0%}, "
                f"both<=2 {np.mean(both <= 2):.0%}, median ratio rot {np.median(rot):.2f} "
                f"trans {np.median(trans):.2f}, outliers listed {listed:.0%}, "
                f"methods {sorted({r[4] for r in runs})}",
                flush=True,
            )


if __name__ == "__main__":
    main()

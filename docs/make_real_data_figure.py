"""Draw docs/img/real-data-primesense.png: clock offset and bootstrap spread of X.

Run from the repository root, with the shared recordings beside it and matplotlib
installed (``pip install -e '.[bench]'``):

    python docs/make_real_data_figure.py [DATA_DIR] [OUT.png]

(defaults: ../shared/data/eth-hand-eye and docs/img/real-data-primesense.png).

It runs the pipeline of ``axxb solve`` (``axxb_cli.calibrate``, docs/real-data.md) and
plots the angular speed of both streams after the shift, and the 200 bootstrap replicates
of X about the estimate in its two most uncertain directions.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import axxb_cli
from axxb_cli.core import se3, sync

HAND = "2017-04-09-18-14-38_vicon_prime_sense.csv"
EYE = "2017-04-09-18-14-38_W_camera_rgb_image_raw.csv"


def main() -> None:
    data = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/eth-hand-eye")
    out = Path(sys.argv[2] if len(sys.argv) > 2 else "docs/img/real-data-primesense.png")
    cal = axxb_cli.calibrate(
        axxb_cli.read_stream(str(data / HAND)), axxb_cli.read_stream(str(data / EYE))
    )
    assert cal.a is not None and cal.b is not None and cal.uncertainty is not None
    hand, eye, result, spread = cal.a, cal.b, cal.result, cal.uncertainty
    offset, correlation = cal.sections["sync"]["offset_s"], cal.sections["sync"]["correlation"]
    aligned = cal.aligned()

    figure, (speed_ax, rot_ax, trans_ax) = plt.subplots(1, 3, figsize=(13, 3.6))
    t0 = hand.t[0]
    half = 3.0 * sync.median_period(eye)
    for stream, label, size in (
        (hand, "hand (Vicon, 100 Hz)", 1),
        (eye, "eye (camera, ~30 Hz), shifted", 3),
    ):
        grid = stream.t[(stream.t > t0 + 9) & (stream.t < t0 + 19)]
        speed, valid = sync.angular_speed(stream, grid, half, 0.2)
        speed_ax.scatter(grid[valid] - t0, speed[valid], s=size, label=label)
    speed_ax.set(
        title=f"clock offset {1e3 * offset:.1f} ms (correlation {correlation:.2f})",
        xlabel="time (s)",
        ylabel="angular speed (rad/s)",
    )
    speed_ax.legend(loc="lower right", fontsize=7, markerscale=4)

    R_inv = result.X[:3, :3].T
    rotations = np.degrees(se3.so3_log(R_inv @ spread.samples[:, :3, :3]))
    translations = 1e3 * (spread.samples[:, :3, 3] - result.X[:3, 3])
    aligned_rotation = np.degrees(se3.so3_log((R_inv @ aligned.result.X[:3, :3])[None])[0])
    aligned_translation = 1e3 * (aligned.result.X[:3, 3] - result.X[:3, 3])
    for ax, values, point, unit, name in (
        (rot_ax, rotations, aligned_rotation, "deg", "rotation"),
        (trans_ax, translations, aligned_translation, "mm", "translation"),
    ):
        # the two directions of largest spread, from the replicates' covariance
        _, vectors = np.linalg.eigh(np.cov(values.T))
        plane = vectors[:, [2, 1]]
        ax.scatter(
            *(values @ plane).T, s=6, alpha=0.6, label="bootstrap replicates (200, time blocks)"
        )
        ax.scatter([0], [0], marker="+", s=200, c="k", label="batch, correspondence-free")
        ax.scatter(*(point @ plane), marker="*", s=150, c="r", label="time-aligned kronecker")
        limit = 1.1 * np.abs(values @ plane).max()
        ax.set(xlim=(-limit, limit), ylim=(-limit, limit), aspect="equal")
        ax.set(
            title=f"bootstrap spread: {name} of X",
            xlabel=f"most uncertain direction ({unit})",
            ylabel=f"second direction ({unit})",
        )
        ax.legend(loc="lower left", fontsize=7)
    figure.tight_layout()
    figure.savefig(out, dpi=90)
    print(
        f"wrote {out}: offset {1e3 * offset:.1f} ms, rotation std "
        f"{spread.rotation_std_deg:.2f} deg, translation std {1e3 * spread.translation_std:.1f} mm"
    )


if __name__ == "__main__":
    main()

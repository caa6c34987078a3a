"""``calibrate()`` on long synthetic streams, stage by stage (in-process, CPU time, one call).

Streams: a hand trajectory (sums of incommensurate sines, as ``benchmarks/recordings.py``)
sampled at ``--rate-a`` Hz for ``--seconds`` s (A, with small noise) and the eye at
``--rate-b`` Hz (B, camera-like noise, its clock ``--offset`` s behind). The defaults are
the 10^6 + 3 x 10^5-row pair of docs/performance.md. Stages (CPU seconds of this process,
``time.process_time``): prepare (outliers, sync), solve (batch, the automatic choice, the
paired answer with its refinement, Y, residuals; without ``_second_look``), the pose-pair
bootstrap of Park's closed form on all the time-aligned pairs, and the whole
``calibrate()`` call with defaults; then the truth's error and the reported p95.

``--write-csv DIR`` also writes the pair as ``DIR/hand.csv``, ``DIR/eye.csv`` (TUM rows) for
timing ``axxb solve`` end to end.

Run: ``python -m benchmarks calibrate`` (options after ``--``: ``--seconds 100`` for a
quick run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from axxb_cli.core import se3  # noqa: E402
from axxb_cli.core.metrics import transform_difference  # noqa: E402
from axxb_cli.core.stream import PoseStream  # noqa: E402

X_TRUE = se3.exp(np.array([0.3, 0.1, -0.2, 0.02, -0.03, 0.08]))
Y_TRUE = se3.exp(np.array([0.0, 0.2, 1.0, 1.0, 0.5, 0.0]))


def hand(t: np.ndarray) -> np.ndarray:
    """The hand's pose at ``t`` (s): incommensurate sines on all six axes."""
    freq = np.array([0.23, 0.31, 0.17, 0.05, 0.07, 0.11])
    amp = np.array([0.8, 0.6, 0.7, 0.1, 0.1, 0.1])
    xi = amp * np.sin(2 * np.pi * freq * t[:, None] + np.arange(6))
    xi[:, :3] += 0.3 * np.sin(2 * np.pi * freq[::-1][:3] * np.e * t[:, None])
    return se3.exp(xi)


def streams(
    seconds: float, rate_a: float, rate_b: float, offset: float, seed: int = 0
) -> tuple[PoseStream, PoseStream]:
    rng = np.random.default_rng(seed)
    t_a = np.arange(int(seconds * rate_a)) / rate_a
    t_b = np.arange(int((seconds - 1.0) * rate_b)) / rate_b + 0.5
    noise_a = np.c_[rng.normal(0, 1e-4, (t_a.size, 3)), rng.normal(0, 1e-4, (t_a.size, 3))]
    A = hand(t_a) @ se3.exp(noise_a)
    noise_b = np.c_[rng.normal(0, 1e-3, (t_b.size, 3)), rng.normal(0, 5e-4, (t_b.size, 3))]
    B = se3.inverse(Y_TRUE) @ hand(t_b) @ X_TRUE @ se3.exp(noise_b)
    return PoseStream(t_a, A, source="bench-hand"), PoseStream(t_b - offset, B, source="bench-eye")


def _cpu(function, *args, **kwargs):  # type: ignore[no-untyped-def]
    started = time.process_time()
    out = function(*args, **kwargs)
    return out, time.process_time() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1000.0)
    parser.add_argument("--rate-a", type=float, default=1000.0)
    parser.add_argument("--rate-b", type=float, default=300.0)
    parser.add_argument("--offset", type=float, default=0.012)
    parser.add_argument("--write-csv", type=Path, default=None)
    args = parser.parse_args()

    from axxb_cli import calibrate, pairs
    from axxb_cli.answer import solve_streams
    from axxb_cli.calibration import prepare_streams, resolve_options

    a, b = streams(args.seconds, args.rate_a, args.rate_b, args.offset)
    print(f"A {len(a)} poses at {args.rate_a:g} Hz, B {len(b)} poses at {args.rate_b:g} Hz")
    if args.write_csv is not None:
        from axxb_cli.io.writers import write_stream_csv

        args.write_csv.mkdir(parents=True, exist_ok=True)
        write_stream_csv(args.write_csv / "hand.csv", a)
        write_stream_csv(args.write_csv / "eye.csv", b)
        print(f"wrote {args.write_csv}/hand.csv, eye.csv")
    options = resolve_options(None, {})
    prepared, t_prepare = _cpu(prepare_streams, a, b, options)
    _, t_solve = _cpu(solve_streams, prepared, options.method)
    pose_pairs = pairs.pose_pairs(prepared)
    X_park = pairs.closed_form("park", pose_pairs.P, pose_pairs.Q).X
    _, t_boot = _cpu(pairs.pair_bootstrap, pose_pairs, X_park, "park", 200, 0)
    cal, t_total = _cpu(calibrate, a, b)
    rot, trans = transform_difference(cal.X, X_TRUE)
    print("| stage | CPU s |\n| --- | --- |")
    for name, value in (
        ("prepare (outliers, sync)", t_prepare),
        ("solve (batch, choice, paired answer, Y, residuals)", t_solve),
        (f"pose-pair bootstrap (park, 200 resamples of {len(pose_pairs)} pairs)", t_boot),
        ("calibrate() with defaults, total", t_total),
    ):
        print(f"| {name} | {value:.2f} |")
    spread = cal.uncertainty
    p95 = "none"
    if spread is not None:
        p95 = (
            f"{spread.rotation_percentiles_deg[95.0]:.3g} deg, "
            f"{spread.translation_percentiles[95.0]:.3g}"
        )
    print(
        f"\nmethod {cal.method}, verdict {cal.verdict}; error vs truth "
        f"{np.degrees(rot):.3g} deg, {trans:.3g}; reported p95 {p95}"
    )


if __name__ == "__main__":
    main()

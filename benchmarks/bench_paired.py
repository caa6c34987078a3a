"""Paired-method benchmark: our classical solvers against OpenCV on the same poses.

Tables printed (medians of ``--repeat`` warm calls, all measured in this run):

1. Hand-eye AX = XB: for each of Tsai, Park, Horaud, Andreff, Daniilidis, OpenCV's
   ``cv2.calibrateHandEye`` on n absolute poses (it builds the n (n - 1) / 2 motions i < j
   internally) against ours on the same poses, *including* building those motions
   (``handeye.all_pairs``), the time ratio (OpenCV / ours: above 1 means we are faster)
   and the agreement of X (rotation deg, translation).
2. Robot-world P X = Y Q: Shah and Li against ``cv2.calibrateRobotWorldHandEye``.
3. For reference (no OpenCV peer): the degeneracy check, consensus and refinement.

Data: simulated station poses (eye-in-hand), camera-like noise. OpenCV is optional (the
``bench`` and ``test`` extras); without it only our times are printed.

Run: ``python -m benchmarks paired`` or ``python benchmarks/bench_paired.py``
(options: ``--n``, ``--repeat``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from axxb_cli.core import consensus, handeye, refine, robotworld, se3  # noqa: E402
from axxb_cli.core.metrics import transform_difference  # noqa: E402

TARGET_MS = 1.0
CV_HANDEYE = {
    "tsai": "CALIB_HAND_EYE_TSAI",
    "park": "CALIB_HAND_EYE_PARK",
    "horaud": "CALIB_HAND_EYE_HORAUD",
    "andreff": "CALIB_HAND_EYE_ANDREFF",
    "daniilidis": "CALIB_HAND_EYE_DANIILIDIS",
}
CV_ROBOTWORLD = {"shah": "CALIB_ROBOT_WORLD_HAND_EYE_SHAH", "li": "CALIB_ROBOT_WORLD_HAND_EYE_LI"}


def station_poses(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n noisy eye-in-hand station poses (P hand in base, Q camera in target)."""
    rng = np.random.default_rng(seed)
    P = se3.exp(np.r_[0.3, -0.2, 0.4, 0.5, 0.2, 0.6]) @ se3.exp(
        np.c_[rng.uniform(-0.5, 0.5, (n, 3)), rng.normal(size=(n, 3)) * 0.2]
    )
    X = se3.exp(np.r_[0.5, -0.4, 0.3, 0.05, 0.02, 0.1])
    Y = se3.exp(np.r_[0.1, 0.7, -0.2, 1.0, 0.3, 0.2])
    Q = se3.inverse(Y) @ P @ X
    noise = np.c_[
        rng.normal(size=(n, 3)) * np.array([1e-3, 1e-3, 3e-3]),
        rng.normal(size=(n, 3)) * np.array([5e-4, 5e-4, 3e-3]),
    ]
    return P, Q @ se3.exp(noise)


def timed(function, repeat: int) -> tuple[float, object]:
    """Median wall time (ms) of ``repeat`` calls after one warm-up, and the last result."""
    result = function()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times), result


def _cv():
    try:
        import cv2
    except ImportError:  # pragma: no cover - optional peer
        return None
    return cv2


def main() -> str | None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50, help="number of poses (default 50)")
    parser.add_argument("--repeat", type=int, default=50, help="timed calls per entry")
    args = parser.parse_args(sys.argv[1:])
    P, Q = station_poses(args.n)
    cv2 = _cv()
    T = se3.inverse(Q)
    hand_inputs = (
        [r.copy() for r in P[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in P[:, :3, 3]],
        [r.copy() for r in T[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in T[:, :3, 3]],
    )
    Pi = se3.inverse(P)
    world_inputs = (
        [r.copy() for r in T[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in T[:, :3, 3]],
        [r.copy() for r in Pi[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in Pi[:, :3, 3]],
    )
    pairs = args.n * (args.n - 1) // 2
    print(f"n = {args.n} poses ({pairs} all-pairs motions), median of {args.repeat} calls")
    print(f"OpenCV: {cv2.__version__ if cv2 else 'not installed'}\n")
    print("1. hand-eye AX = XB (ours: all_pairs + solve)")
    header = f"{'method':<11} {'ours ms':>8} {'OpenCV ms':>10} {'ratio':>7} {'dR deg':>9} {'dt':>9}"
    print(header)
    slowest = 0.0
    for name, solver in handeye.METHODS.items():
        ours_ms, X = timed(lambda solver=solver: solver(*handeye.all_pairs(P, Q)), args.repeat)
        slowest = max(slowest, ours_ms)
        if cv2 is None:
            print(f"{name:<11} {ours_ms:8.3f} {'-':>10} {'-':>7} {'-':>9} {'-':>9}")
            continue
        code = getattr(cv2, CV_HANDEYE[name])
        cv_ms, (R, t) = timed(
            lambda code=code: cv2.calibrateHandEye(*hand_inputs, method=code), args.repeat
        )
        rot, trans = transform_difference(X, se3.make_transform(R, t.ravel()))
        print(
            f"{name:<11} {ours_ms:8.3f} {cv_ms:10.3f} {cv_ms / ours_ms:7.1f} "
            f"{np.rad2deg(rot):9.1e} {trans:9.1e}"
        )
    print("\n2. robot-world P X = Y Q")
    print(header)
    for name, solver in robotworld.METHODS.items():
        ours_ms, (X, _Y) = timed(lambda solver=solver: solver(P, Q), args.repeat)
        if cv2 is None:
            print(f"{name:<11} {ours_ms:8.3f}")
            continue
        code = getattr(cv2, CV_ROBOTWORLD[name])
        cv_ms, out = timed(
            lambda code=code: cv2.calibrateRobotWorldHandEye(*world_inputs, method=code),
            args.repeat,
        )
        X_cv = se3.inverse(se3.make_transform(out[2], out[3].ravel()))
        rot, trans = transform_difference(X, X_cv)
        print(
            f"{name:<11} {ours_ms:8.3f} {cv_ms:10.3f} {cv_ms / ours_ms:7.1f} "
            f"{np.rad2deg(rot):9.1e} {trans:9.1e}"
        )
    print("\n3. reference (no OpenCV peer)")
    A, B = handeye.all_pairs(P, Q)
    X0 = handeye.park(A, B)
    for label, function, repeat in (
        ("axis_spread(A, B)", lambda: handeye.axis_spread(A, B), args.repeat),
        ("consensus_poses", lambda: consensus.consensus_poses(P, Q), max(3, args.repeat // 10)),
        ("refine_poses", lambda: refine.refine_poses(P, Q, X0), max(3, args.repeat // 10)),
    ):
        ms, _ = timed(function, repeat)
        print(f"{label:<18} {ms:9.3f} ms")
    verdict = "met" if slowest <= TARGET_MS else "NOT met"
    return (
        f"\nslowest hand-eye method {slowest:.3f} ms per call: target <= {TARGET_MS} ms {verdict}"
    )


if __name__ == "__main__":
    message = main()
    if message:
        print(message)

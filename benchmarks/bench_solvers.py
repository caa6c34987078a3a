"""Solver benchmark: our four methods, OpenCV's calibrateHandEye, scaling in n, ``axxb --help``.

Tables printed (medians; all figures measured in this run, on this machine):

1. Every method on n = 50 motions of the paper's data (Eqs. 44-46, sigma = 0.9, 50 %
   scrambled), Python API, warm: ``axxb_cli.solve``; then (1b) the spread of the
   per-solve time over ``--seeds`` such data sets per generator.
2. OpenCV's five ``cv2.calibrateHandEye`` methods on 50 absolute poses (hand poses
   gripper->base, camera poses target->camera), against our kronecker given the same
   1225 all-pairs motions A = P_i^-1 P_j, B = Q_i^-1 Q_j, with the ratio and the
   agreement of X on exact data. OpenCV is optional (the ``bench`` extra); without it
   the table says so.
3. Scaling: every method at n = 10^2 .. 10^6, each size in a fresh subprocess, time and
   peak memory of the solve (tracemalloc: numpy's allocations), and time per motion.
4. ``axxb --help`` wall time.

Run: ``python -m benchmarks solvers`` or ``python benchmarks/bench_solvers.py``
(options: ``--repeat``, ``--max-n``, ``--skip-scaling``, ``--seeds``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from axxb_cli.core import se3, simulate  # noqa: E402
from axxb_cli.core.solvers import SOLVERS, solve  # noqa: E402

METHODS = list(SOLVERS)
OPENCV_METHODS = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")
TARGET_MS = 1.0


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )


def median_time(fn, repeat: int, inner: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` runs (each ``inner`` calls)."""
    fn()  # warm
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - start) / inner)
    return statistics.median(times)


def paper_data(generator: str, seed: int, n: int = 50, rate: float = 0.5):
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    B0 = simulate.random_transform(rng)
    A, B = simulate.generate(generator, n, 0.9, X, B0, rng)
    return A, simulate.scramble(B, rate, rng)


def table_n50(repeat: int) -> list[str]:
    """Table 1: each method at n = 50, for typical data of both generators."""
    datasets = {"eq44": paper_data("eq44", 1), "eq45": paper_data("eq45", 1)}
    # An Eq. (45) set where Eq. (39) has no root near M^1, so batch2 iterates 30 times
    # and falls back (about half of such sets): batch2's worst case.
    for seed in range(100, 200):
        A, B = paper_data("eq45", seed)
        if solve(A, B, "batch2").convergence.get("fallback"):
            datasets["eq45, batch2 fallback"] = (A, B)
            break
    lines = [
        "| method | data (n = 50) | ours, median (ms) | target (ms) | mean iterations |",
        "| --- | --- | ---: | ---: | --- |",
    ]
    for method in METHODS:
        for name, (A, B) in datasets.items():
            if name.endswith("fallback") and method != "batch2":
                continue
            seconds = median_time(
                lambda A=A, B=B, method=method: solve(A, B, method), repeat, inner=20
            )
            conv = solve(A, B, method).convergence
            its = "/".join(str(conv[s]["iterations"]) for s in "ab") if conv else "-"
            lines.append(f"| {method} | {name} | {seconds * 1e3:.3f} | {TARGET_MS} | {its} |")
    return lines


def table_seeds(seeds: int) -> list[str]:
    """Table 1b: each method at n = 50 over ``seeds`` data sets per generator (the spread
    of table 1's single data set): median and 90th percentile of the per-set times (each
    the best of 3 x 20 calls), and the share of sets within the target."""
    lines = [
        "| method | data | sets | median (ms) | p90 (ms) | max (ms) | within target | "
        "batch2 fallbacks |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    problems = {g: [paper_data(g, seed) for seed in range(seeds)] for g in ("eq44", "eq45")}
    for method in METHODS:
        for generator, sets in problems.items():
            times, fallbacks = [], 0
            for A, B in sets:
                fallbacks += "fallback" in solve(A, B, method).convergence
                best = min(
                    timeit.repeat(lambda A=A, B=B, m=method: solve(A, B, m), number=20, repeat=3)
                )
                times.append(best / 20 * 1e3)
            ms = np.array(times)
            lines.append(
                f"| {method} | {generator} | {len(sets)} | {np.median(ms):.3f} | "
                f"{np.percentile(ms, 90):.3f} | {ms.max():.3f} | "
                f"{np.mean(ms <= TARGET_MS):.0%} | "
                f"{fallbacks if method == 'batch2' else '-'} |"
            )
    return lines


def opencv_problem(n_poses: int = 50, seed: int = 3):
    """50 exact absolute poses: hand P_i (gripper->base), eye Q_i = W^-1 P_i X."""
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    W = simulate.random_transform(rng)  # the target (world) frame in the base frame
    P = se3.exp(rng.standard_normal((n_poses, 6)))
    Q = se3.inverse(W) @ P @ X  # camera pose in the target frame
    i, j = np.triu_indices(n_poses, 1)
    A = se3.inverse(P[i]) @ P[j]
    B = se3.inverse(Q[i]) @ Q[j]
    return X, P, Q, A, B


def table_opencv(repeat: int) -> list[str]:
    """Table 2: OpenCV's calibrateHandEye vs our kronecker on the same 50 poses."""
    X, P, Q, A, B = opencv_problem()
    ours = median_time(lambda: solve(A, B, "kronecker"), repeat, inner=5)
    X_ours = solve(A, B, "kronecker").X
    header = [
        f"Exact data: 50 absolute poses; ours = kronecker on the {A.shape[0]} all-pairs "
        f"motions, median {ours * 1e3:.3f} ms, |X - X_true|max = "
        f"{np.abs(X_ours - X).max():.1e}.",
        "",
        "| OpenCV method | OpenCV, median (ms) | ours kronecker (ms) | OpenCV / ours "
        "| max abs(X_cv - X_ours) |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    try:
        import cv2
    except ImportError:
        return [
            *header,
            "| (opencv-python-headless not installed: `pip install '.[bench]'`) | - | - | - | - |",
        ]
    target2cam = se3.inverse(Q)
    args = (
        [p[:3, :3] for p in P],
        [p[:3, 3] for p in P],
        [q[:3, :3] for q in target2cam],
        [q[:3, 3] for q in target2cam],
    )
    lines = list(header)
    for name in OPENCV_METHODS:
        flag = getattr(cv2, f"CALIB_HAND_EYE_{name}")
        seconds = median_time(lambda flag=flag: cv2.calibrateHandEye(*args, method=flag), repeat)
        R, t = cv2.calibrateHandEye(*args, method=flag)
        X_cv = se3.make_transform(np.asarray(R), np.asarray(t).ravel())
        lines.append(
            f"| {name} | {seconds * 1e3:.2f} | {ours * 1e3:.3f} | {seconds / ours:.1f}x "
            f"| {np.abs(X_cv - X_ours).max():.1e} |"
        )
    return lines


_SCALING_CHILD = r"""
import json, sys, time, tracemalloc
import numpy as np
sys.path.insert(0, {root!r})
from axxb_cli.core import se3, simulate
from axxb_cli.core.solvers import solve
method, n, repeat = {method!r}, {n}, {repeat}
rng = np.random.default_rng(n)
X = simulate.random_transform(rng)
B0 = simulate.random_transform(rng, 0.5)
std = np.array([0.3, 0.5, 0.7, 0.3, 0.5, 0.8])
B = B0 @ se3.exp(rng.standard_normal((n, 6)) * std)
A = X @ B @ se3.inverse(X)
del std
solve(A[:100], B[:100], method)  # imports and caches warm
times = []
for _ in range(repeat):
    t = time.perf_counter(); result = solve(A, B, method); times.append(time.perf_counter() - t)
tracemalloc.start()
solve(A, B, method)
peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
err = float(se3.rotation_angle(result.X[:3, :3].T @ X[:3, :3]))
row = {{"seconds": sorted(times)[len(times) // 2], "peak": peak, "rot_err": err}}
print(json.dumps(row))
"""


def scaling_row(method: str, n: int, repeat: int) -> dict:
    code = _SCALING_CHILD.format(root=str(REPO_ROOT), method=method, n=n, repeat=repeat)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def table_scaling(max_n: int) -> list[str]:
    """Table 3: time and peak memory from 10^2 to max_n motions per set."""
    sizes = [n for n in (10**2, 10**3, 10**4, 10**5, 10**6) if n <= max_n]
    lines = [
        "| method | n | time (s) | time per motion (us) | peak memory of the solve (MB) "
        "| rotation error (rad) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for method in METHODS:
        for n in sizes:
            row = scaling_row(method, n, repeat=5 if n <= 10**4 else (3 if n <= 10**5 else 1))
            lines.append(
                f"| {method} | {n:.0e} | {row['seconds']:.4f} | {row['seconds'] / n * 1e6:.2f} "
                f"| {row['peak'] / 2**20:.0f} | {row['rot_err']:.1e} |"
            )
    return lines


def help_wall_time(repeat: int = 5) -> str:
    exe = shutil.which("axxb") or str(Path(sys.executable).with_name("axxb"))
    command = (
        [exe, "--help"]
        if Path(exe).exists()
        else [sys.executable, "-c", "from axxb_cli.cli.main import main; main()", "--help"]
    )
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(command, capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return f"`axxb --help`: median {median:.3f} s wall over {repeat} runs (target 0.3 s)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=21, help="timing repetitions")
    parser.add_argument("--max-n", type=int, default=10**6, help="largest n of the scaling table")
    parser.add_argument("--skip-scaling", action="store_true")
    parser.add_argument(
        "--seeds", type=int, default=30, help="data sets per generator of table 1b (0: skip)"
    )
    args = parser.parse_args()
    print(f"Machine: {machine()}\n")
    print("### Every method at n = 50 (Python API, warm)\n")
    print("\n".join(table_n50(args.repeat)))
    if args.seeds > 0:
        print(f"\n### Every method at n = 50 over {args.seeds} data sets per generator\n")
        print("\n".join(table_seeds(args.seeds)))
    print("\n### OpenCV calibrateHandEye on the same 50 absolute poses\n")
    print("\n".join(table_opencv(args.repeat)))
    if not args.skip_scaling:
        print("\n### Scaling in n (each size in a fresh process)\n")
        print("\n".join(table_scaling(args.max_n)))
    print("\n" + help_wall_time())


if __name__ == "__main__":
    main()

"""Generated robot recordings for the real-log benchmarks (cached, never in git).

A recording of ``minutes`` minutes: ``/tf`` with one TFMessage per 5 ms holding a 3-link
chain ``base -> link1 -> link2 -> link3`` (200 Hz), ``/tf_static`` with ``link3 -> tool``,
and ``/cam`` (``geometry_msgs/PoseStamped``, 30 Hz): the camera's pose in a fixed target
frame, ``W^-1 P(t) X`` with P the base -> tool chain, stamped 15 ms late (a clock offset)
with small noise. The joint motions are sums of incommensurate sines (not periodic).

``python -m benchmarks.recordings --minutes 10 60`` writes every format into the cache
directory (``$AXXB_BENCH_CACHE`` or ``/tmp/axxb-bench-recordings``); existing files are
reused.

:func:`make_csv_pair` writes the CSV pair of the 10^6 + 3 x 10^5-row target: the same
rig, the hand ``P(t)`` (base -> tool) at 1000 Hz as ``hand_1000k.csv`` and the camera
at 300 Hz as ``camera_300k.csv`` (same clock offset and noise), in the CSV layout of
``axxb export``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import PoseStream

#: format key -> (logwriters format, compression, file name suffix)
FORMATS: dict[str, tuple[str, str | None, str]] = {
    "bag": ("bag", None, ".bag"),
    "db3": ("ros2", None, "_db3"),
    "mcap": ("mcap", "zstd", ".mcap"),
}
TF_HZ = 200.0
CAM_HZ = 30.0
CLOCK_OFFSET = 0.015
START = 1_700_000_000.0


def cache_dir() -> Path:
    path = Path(os.environ.get("AXXB_BENCH_CACHE", "/tmp/axxb-bench-recordings"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def _pose(rotvec: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    out = np.zeros((rotvec.shape[0], 4, 4))
    out[:, :3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:, :3, 3] = xyz
    out[:, 3, 3] = 1.0
    return out


def link_poses(t: np.ndarray) -> list[np.ndarray]:
    """The three dynamic links' poses at ``t`` (seconds from the start)."""
    freqs = [(0.23, 0.071), (0.31, 0.113), (0.17, 0.053)]
    axes = [np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.3])]
    out = []
    for k, ((f1, f2), axis) in enumerate(zip(freqs, axes, strict=True)):
        angle = 0.8 * np.sin(2 * np.pi * f1 * t + k) + 0.4 * np.sin(2 * np.pi * f2 * t * np.e)
        tilt = 0.15 * np.sin(2 * np.pi * 0.037 * (k + 1) * t)
        rotvec = angle[:, None] * axis / np.linalg.norm(axis)
        rotvec[:, (k + 1) % 3] += tilt
        xyz = np.zeros((t.shape[0], 3))
        xyz[:, 0] = 0.3 + 0.02 * np.sin(2 * np.pi * 0.05 * t + k)
        xyz[:, 2] = 0.1 * (k + 1)
        out.append(_pose(rotvec, xyz))
    return out


TOOL = _pose(np.array([[0.1, -0.2, 0.3]]), np.array([[0.0, 0.05, 0.12]]))[0]
X_TRUE = _pose(np.array([[0.3, 0.1, -0.2]]), np.array([[0.02, -0.03, 0.08]]))[0]
W_TARGET = _pose(np.array([[0.0, 0.2, 1.0]]), np.array([[1.0, 0.5, 0.0]]))[0]


def recording_path(minutes: float, fmt: str) -> Path:
    _, _, suffix = FORMATS[fmt]
    return cache_dir() / f"robot_{minutes:g}min{suffix}"


def make_recording(minutes: float, fmt: str) -> Path:
    """The recording (written once, then reused)."""
    from axxb_cli.io.logwriters import DynamicTransform, StaticTransform, write_log

    path = recording_path(minutes, fmt)
    if path.exists():
        return path
    duration = 60.0 * minutes
    t_tf = np.arange(int(duration * TF_HZ)) / TF_HZ
    links = link_poses(t_tf)
    t_cam = np.arange(int(duration * CAM_HZ)) / CAM_HZ + 0.01
    chain = link_poses(t_cam)
    hand = chain[0] @ chain[1] @ chain[2] @ TOOL
    cam = np.linalg.inv(W_TARGET) @ hand @ X_TRUE
    rng = np.random.default_rng(5)
    noise = _pose(
        rng.normal(scale=2e-4, size=(t_cam.size, 3)), rng.normal(scale=2e-4, size=(t_cam.size, 3))
    )
    cam = cam @ noise
    names = ["base", "link1", "link2", "link3"]
    tf = [
        DynamicTransform(names[k], names[k + 1], PoseStream(START + t_tf, links[k]))
        for k in range(3)
    ]
    write_format, compression, _ = FORMATS[fmt]
    write_log(
        path,
        {"/cam": PoseStream(START + t_cam - CLOCK_OFFSET, cam)},
        write_format,
        frame_id="target",
        tf=tf,
        tf_static=[StaticTransform("link3", "tool", TOOL)],
        compression=compression,
    )
    return path


def make_csv_pair(hand_rows: int = 1_000_000, camera_rows: int = 300_000) -> tuple[Path, Path]:
    """``hand_<k>k.csv`` (1000 Hz) and ``camera_<k>k.csv`` (300 Hz), written once."""
    from axxb_cli.io.writers import write_stream_csv

    hand_path = cache_dir() / f"hand_{hand_rows // 1000}k.csv"
    camera_path = cache_dir() / f"camera_{camera_rows // 1000}k.csv"
    if hand_path.exists() and camera_path.exists():
        return hand_path, camera_path
    t_hand = np.arange(hand_rows) / 1000.0
    chain = link_poses(t_hand)
    write_stream_csv(hand_path, PoseStream(START + t_hand, chain[0] @ chain[1] @ chain[2] @ TOOL))
    del chain
    t_cam = np.arange(camera_rows) / 300.0 + 0.0005
    chain = link_poses(t_cam)
    cam = np.linalg.inv(W_TARGET) @ chain[0] @ chain[1] @ chain[2] @ TOOL @ X_TRUE
    rng = np.random.default_rng(6)
    noise = _pose(
        rng.normal(scale=2e-4, size=(t_cam.size, 3)), rng.normal(scale=2e-4, size=(t_cam.size, 3))
    )
    write_stream_csv(camera_path, PoseStream(START + t_cam - CLOCK_OFFSET, cam @ noise))
    return hand_path, camera_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="*", default=[10.0, 60.0])
    parser.add_argument("--formats", nargs="+", default=list(FORMATS))
    parser.add_argument("--csv", action="store_true", help="also the 10^6-row CSV pair")
    args = parser.parse_args()
    if args.csv:
        for path in make_csv_pair():
            print(path, flush=True)
    for minutes in args.minutes:
        for fmt in args.formats:
            started = time.perf_counter()
            path = make_recording(minutes, fmt)
            print(f"{path}: {time.perf_counter() - started:.1f} s", flush=True)


if __name__ == "__main__":
    main()

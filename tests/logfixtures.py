"""Shared builders for log tests: pose streams, TF trees and logs of every format.

Everything is generated here (seeded), written with the real libraries through
:mod:`axxb_cli.io.logwriters`, and read back by the code under test.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import PoseStream
from axxb_cli.io.logwriters import (
    DynamicTransform,
    RawTopic,
    StaticTransform,
    log_typestore,
    serialize,
    write_log,
    write_raw_log,
)

# (format, compression, file name): every container and compression the writers offer.
LOG_VARIANTS: list[tuple[str, str | None, str]] = [
    ("bag", None, "log.bag"),
    ("bag", "lz4", "lz4.bag"),
    ("bag", "bz2", "bz2.bag"),
    ("ros2", None, "ros2_sqlite"),
    ("ros2", "zstd", "ros2_sqlite_zstd"),
    ("ros2-mcap", None, "ros2_mcap"),
    ("ros2-mcap", "zstd", "ros2_mcap_zstd"),
    ("mcap", None, "plain.mcap"),
    ("mcap", "zstd", "zstd.mcap"),
    ("mcap", "lz4", "lz4.mcap"),
]

FORMATS = ["bag", "ros2", "ros2-mcap", "mcap"]
MSGTYPES = ["PoseStamped", "PoseWithCovarianceStamped", "TransformStamped", "Odometry"]
FORMAT_KEYS = {"bag": "ros1", "ros2": "ros2-sqlite3", "ros2-mcap": "ros2-mcap", "mcap": "mcap"}


def log_name(fmt: str, stem: str = "log") -> str:
    """A natural file / directory name for a log of ``fmt``."""
    return {"bag": f"{stem}.bag", "mcap": f"{stem}.mcap"}.get(fmt, stem)


def nanosecond_times(n: int, start_s: float = 1000.0, step_ns: int = 10_000_000) -> np.ndarray:
    """n stamps that are whole nanoseconds (so a write/read round trip is exact)."""
    ns = int(start_s * 1e9) + step_ns * np.arange(n, dtype=np.int64)
    return (ns // 1_000_000_000).astype(np.float64) + (ns % 1_000_000_000) * 1e-9


def random_poses(n: int, seed: int) -> np.ndarray:
    """n random rigid transforms (uniform rotations, Gaussian translations)."""
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.normal(scale=2.0, size=(n, 3))
    return poses


def random_stream(n: int = 200, seed: int = 0, start_s: float = 1000.0) -> PoseStream:
    """A stream of n random poses at 100 Hz with nanosecond-exact stamps."""
    return PoseStream(nanosecond_times(n, start_s), random_poses(n, seed))


def constant_twist_poses(t: np.ndarray, seed: int) -> np.ndarray:
    """Poses R0 exp(t [w]) , p0 + v t: slerp + linear interpolation of samples is exact."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r0 = Rotation.random(random_state=seed)
    out = np.tile(np.eye(4), (t.shape[0], 1, 1))
    out[:, :3, :3] = (r0 * Rotation.from_rotvec(np.outer(t - t[0], 0.7 * axis))).as_matrix()
    out[:, :3, 3] = rng.normal(size=3) + np.outer(t - t[0], rng.normal(size=3))
    return out


def fixed_pose(seed: int) -> np.ndarray:
    """One random rigid transform."""
    return random_poses(1, seed)[0]


def tf_tree_log(path: Path, fmt: str, compression: str | None = None) -> dict[str, Any]:
    """A log with a pose topic and a TF tree; returns the ground truth.

    Tree: world -> base (dynamic, 100 Hz, random poses), base -> link (dynamic, ~33 Hz on
    offset stamps, constant twist so interpolation is exact), link -> tool (static),
    world -> camera (static), and a separate tree odom -> robot (dynamic).
    """
    t_base = nanosecond_times(200, 1000.0, 10_000_000)
    t_link = nanosecond_times(62, 1000.005, 30_000_000)
    t_odom = nanosecond_times(20, 1000.0, 100_000_000)
    base = PoseStream(t_base, random_poses(200, 1))
    link = PoseStream(t_link, constant_twist_poses(t_link, 2))
    odom = PoseStream(t_odom, random_poses(20, 3))
    tool = fixed_pose(4)
    camera = fixed_pose(5)
    write_log(
        path,
        {"/pose": random_stream(50, 9)},
        fmt,
        tf=[
            DynamicTransform("world", "base", base),
            DynamicTransform("base", "link", link),
            DynamicTransform("odom", "robot", odom),
        ],
        tf_static=[
            StaticTransform("link", "tool", tool),
            StaticTransform("world", "camera", camera),
        ],
        compression=compression,
    )
    return {
        "base": base,
        "link": link,
        "odom": odom,
        "tool": tool,
        "camera": camera,
        "link_fn": lambda tq: constant_twist_poses(np.concatenate([t_link[:1], tq]), 2)[1:],
    }


def raw_pose_messages(
    fmt: str,
    msgtype: str,
    t: np.ndarray,
    fields: np.ndarray,
    frame_id: str = "world",
) -> tuple[Any, list[bytes]]:
    """Payloads serialized one by one by rosbags, with arbitrary (even invalid) fields."""
    from axxb_cli.io.logwriters import make_pose_message, seconds_to_sec_nsec

    ros1 = fmt == "bag"
    store = log_typestore(ros1)
    sec, nsec = seconds_to_sec_nsec("test", t)
    payloads = [
        serialize(
            store,
            make_pose_message(
                store, msgtype, ros1, int(s), int(ns), k, frame_id, "child", tuple(map(float, f))
            ),
            msgtype,
            ros1,
        )
        for k, (s, ns, f) in enumerate(zip(sec, nsec, fields, strict=True))
    ]
    return store, payloads


def write_string_topic_log(path: Path, fmt: str) -> None:
    """A log with a std_msgs/String topic (unsupported) and one PoseStamped topic."""
    ros1 = fmt == "bag"
    store = log_typestore(ros1)
    string_type = "std_msgs/msg/String"
    text = [
        serialize(store, store.types[string_type](data=f"hello {k}"), string_type, ros1)
        for k in range(5)
    ]
    t = nanosecond_times(5)
    fields = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (5, 1))
    _, poses = raw_pose_messages(fmt, "geometry_msgs/msg/PoseStamped", t, fields)
    ns = (t * 1e9).round().astype(np.int64)
    write_raw_log(
        path,
        [
            RawTopic("/chatter", string_type, ns, text),
            RawTopic("/pose", "geometry_msgs/msg/PoseStamped", ns, poses),
        ],
        fmt,
        typestore=store,
    )


def storage_file(path: Path) -> Path:
    """The file holding the messages: the log itself, or the storage file of a bag dir."""
    if path.is_file():
        return path
    return next(p for p in sorted(path.iterdir()) if p.suffix in (".db3", ".mcap"))

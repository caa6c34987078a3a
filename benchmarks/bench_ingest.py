"""Ingest benchmark: 10^6 PoseStamped per format, our bulk path against the obvious one.

For each format (ROS 1 bag, ROS 2 sqlite3, ROS 2 MCAP storage, standalone .mcap with
zstd and with uncompressed chunks) this measures, each in a fresh subprocess (so that
peak RSS is honest):

* ours: ``axxb_cli.io.bulk.read_topic_fast`` -> (t, poses);
* obvious: rosbags ``AnyReader`` + ``deserialize`` per message, then numpy arrays
  (the same quaternion-to-matrix conversion as ours, scipy ``Rotation.from_quat``).

and checks that both give the same t and poses. The logs are written once with the
real writers (rosbags, mcap) and cached under ``/tmp/axxb-bench-data/n<N>/``.

Run: ``python -m benchmarks.bench_ingest [--n 1000000] [--repeat 3]`` or
``python -m benchmarks`` (all benchmarks).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

TOPIC = "/pose"
MSGTYPE = "geometry_msgs/msg/PoseStamped"
FRAME_ID = "world"
DATA_ROOT = Path("/tmp/axxb-bench-data")
REPO_ROOT = Path(__file__).resolve().parents[1]

#: format name -> path of the log inside the cached data directory
FORMATS: dict[str, str] = {
    "ROS 1 bag": "poses.bag",
    "ROS 2 sqlite3": "ros2_sqlite3",
    "ROS 2 MCAP storage": "ros2_mcap",
    ".mcap zstd": "poses_zstd.mcap",
    ".mcap uncompressed": "poses_none.mcap",
}


# --------------------------------------------------------------------------- the data


def _pose_values(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Header stamps (sec, nsec), log times (ns), and (n, 7) x y z qx qy qz qw."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(20240611)
    stamp_ns = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 10_000_000
    log_ns = stamp_ns + 2_000_000 + rng.integers(0, 1000, size=n)
    values = np.empty((n, 7))
    values[:, :3] = rng.normal(size=(n, 3))
    values[:, 3:] = Rotation.random(n, random_state=rng).as_quat()
    return np.stack(np.divmod(stamp_ns, 10**9), axis=1), log_ns, values


def _payloads(n: int, ros1: bool) -> list[bytes]:
    """Serialised messages, each made and serialised by rosbags itself."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = store.types
    stamp, _, values = _pose_values(n)
    header_type, time_type = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    pose_type, point_type = types["geometry_msgs/msg/Pose"], types["geometry_msgs/msg/Point"]
    quat_type, message_type = types["geometry_msgs/msg/Quaternion"], types[MSGTYPE]
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    out = []
    for i, (sec_nsec, row) in enumerate(zip(stamp.tolist(), values.tolist(), strict=True)):
        stamp_msg = time_type(*sec_nsec)
        header = header_type(i, stamp_msg, FRAME_ID) if ros1 else header_type(stamp_msg, FRAME_ID)
        pose = pose_type(point_type(*row[:3]), quat_type(*row[3:]))
        out.append(bytes(serialize(message_type(header, pose), MSGTYPE)))
    return out


def _write_all(directory: Path, n: int) -> None:
    """Write every format's log of n PoseStamped into ``directory``."""
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter
    from rosbags.rosbag1 import Writer as Ros1Writer
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Ros2Writer
    from rosbags.typesys import Stores, get_typestore

    _, log_ns, _ = _pose_values(n)
    times = log_ns.tolist()

    ros1 = _payloads(n, ros1=True)
    with Ros1Writer(directory / FORMATS["ROS 1 bag"]) as writer:
        connection = writer.add_connection(
            TOPIC, MSGTYPE, typestore=get_typestore(Stores.ROS1_NOETIC)
        )
        for t, data in zip(times, ros1, strict=True):
            writer.write(connection, t, data)
    del ros1

    cdr = _payloads(n, ros1=False)
    store = get_typestore(Stores.ROS2_HUMBLE)
    for name, plugin in (
        ("ROS 2 sqlite3", StoragePlugin.SQLITE3),
        ("ROS 2 MCAP storage", StoragePlugin.MCAP),
    ):
        with Ros2Writer(directory / FORMATS[name], version=9, storage_plugin=plugin) as writer:
            connection = writer.add_connection(TOPIC, MSGTYPE, typestore=store)
            for t, data in zip(times, cdr, strict=True):
                writer.write(connection, t, data)

    schema = store.generate_msgdef(MSGTYPE, ros_version=2)[0].encode()
    for name, compression in (
        (".mcap zstd", CompressionType.ZSTD),
        (".mcap uncompressed", CompressionType.NONE),
    ):
        with (directory / FORMATS[name]).open("wb") as handle:
            writer = McapWriter(handle, compression=compression)
            writer.start(profile="ros2", library="axxb-bench")
            channel = writer.register_channel(
                TOPIC, "cdr", writer.register_schema(MSGTYPE, "ros2msg", schema)
            )
            for t, data in zip(times, cdr, strict=True):
                writer.add_message(channel, t, data, t)
            writer.finish()


def ensure_data(n: int, root: Path = DATA_ROOT) -> Path:
    """The cached directory of logs with n messages, written on first use."""
    directory = root / f"n{n}"
    if (directory / "complete").exists():
        return directory
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f"n{n}.", dir=root))
    try:
        started = time.perf_counter()
        print(f"writing {n} PoseStamped per format into {directory} ...", file=sys.stderr)
        _write_all(staging, n)
        (staging / "complete").write_text(f"{time.perf_counter() - started:.1f} s\n")
        if directory.exists():
            shutil.rmtree(directory)
        staging.rename(directory)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return directory


# ------------------------------------------------------------------- the two readers


def read_ours(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from axxb_cli.io.bulk import read_topic_fast

    result = read_topic_fast(path, TOPIC, MSGTYPE)
    if result is None:
        raise RuntimeError(f"bulk path declined {path}")
    return result[0], result[1]


def read_obvious(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """rosbags AnyReader + deserialize per message, then arrays."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from scipy.spatial.transform import Rotation

    t: list[float] = []
    rows: list[tuple[float, ...]] = []
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        connections = [c for c in reader.connections if c.topic == TOPIC]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp, p, q = msg.header.stamp, msg.pose.position, msg.pose.orientation
            t.append(stamp.sec + stamp.nanosec * 1e-9)
            rows.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    values = np.array(rows)
    poses = np.zeros((len(rows), 4, 4))
    poses[:, :3, :3] = Rotation.from_quat(values[:, 3:]).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    poses[:, 3, 3] = 1.0
    return np.array(t), poses


READERS: dict[str, Callable[[Path], tuple[np.ndarray, np.ndarray]]] = {
    "ours": read_ours,
    "obvious": read_obvious,
}


def _peak_rss_mb() -> float:
    """This process's peak resident set (VmHWM), in MiB.

    Not ``ru_maxrss``: on Linux that also counts the parent's memory at fork/exec time.
    """
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _worker(approach: str, path: Path, out: Path | None) -> None:
    """Child process: one read, its wall time and the process's peak RSS, as JSON."""
    import rosbags.highlevel  # noqa: F401  (imports are not part of the measurement)
    import scipy.spatial.transform  # noqa: F401

    import axxb_cli.io.bulk  # noqa: F401

    imports_mb = _peak_rss_mb()
    started = time.perf_counter()
    t, poses = READERS[approach](path)
    seconds = time.perf_counter() - started
    peak_mb = _peak_rss_mb()
    if out is not None:
        np.save(out / f"{approach}_t.npy", t)
        np.save(out / f"{approach}_poses.npy", poses)
    result = {"seconds": seconds, "n": int(t.size), "peak_mb": peak_mb, "imports_mb": imports_mb}
    print(json.dumps(result))


def _measure(approach: str, path: Path, out: Path | None) -> dict[str, float]:
    command = [sys.executable, "-m", "benchmarks.bench_ingest", "--worker", approach, str(path)]
    if out is not None:
        command += ["--out", str(out)]
    environment = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    done = subprocess.run(
        command, cwd=REPO_ROOT, env=environment, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"{approach} on {path} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _warm(path: Path) -> float:
    """Read the log's files once (warm page cache); their size in MB."""
    files = [p for p in path.rglob("*") if p.is_file()] if path.is_dir() else [path]
    total = 0
    for file in files:
        with file.open("rb") as handle:
            while block := handle.read(1 << 24):
                total += len(block)
    return total / 2**20


def machine() -> str:
    model = "unknown CPU"
    with open("/proc/cpuinfo") as handle:
        for line in handle:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}"


def run(n: int, repeat: int, formats: list[str]) -> str:
    """Measure every format; return the table (markdown)."""
    directory = ensure_data(n)
    lines = [
        f"Ingest of {n} geometry_msgs/PoseStamped, warm page cache; {machine()}.",
        "ours = axxb_cli.io.bulk.read_topic_fast; obvious = rosbags AnyReader + deserialize "
        "per message, then arrays; each run in a fresh process, peak = its peak RSS (VmHWM) "
        f"(imports alone: see 'base'); ours: median of {repeat} runs.",
        "",
        "| format | file MB | ours s | ours M msg/s | ours peak MB | obvious s "
        "| obvious k msg/s | obvious peak MB | speed-up | base MB | max abs diff |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in formats:
        path = directory / FORMATS[name]
        size_mb = _warm(path)
        with tempfile.TemporaryDirectory() as scratch:
            out = Path(scratch)
            ours_runs = [_measure("ours", path, out if k == 0 else None) for k in range(repeat)]
            obvious = _measure("obvious", path, out)
            difference = max(
                float(
                    np.max(
                        np.abs(
                            np.load(out / f"ours_{kind}.npy") - np.load(out / f"obvious_{kind}.npy")
                        )
                    )
                )
                for kind in ("t", "poses")
            )
        ours_s = float(np.median([r["seconds"] for r in ours_runs]))
        ours_peak = max(r["peak_mb"] for r in ours_runs)
        if any(r["n"] != n for r in [*ours_runs, obvious]):
            raise RuntimeError(f"{name}: message count differs from {n}")
        lines.append(
            f"| {name} | {size_mb:.0f} | {ours_s:.3f} | {n / ours_s / 1e6:.2f} | {ours_peak:.0f} "
            f"| {obvious['seconds']:.2f} | {n / obvious['seconds'] / 1e3:.0f} "
            f"| {obvious['peak_mb']:.0f} | {obvious['seconds'] / ours_s:.1f}x "
            f"| {ours_runs[0]['imports_mb']:.0f} | {difference:.1e} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_ingest", description=__doc__)
    parser.add_argument("--n", type=int, default=1_000_000, help="messages per log")
    parser.add_argument("--repeat", type=int, default=3, help="runs of ours per format")
    parser.add_argument(
        "--format", action="append", choices=list(FORMATS), help="only these formats"
    )
    parser.add_argument("--worker", choices=list(READERS), help=argparse.SUPPRESS)
    parser.add_argument("path", nargs="?", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _worker(args.worker, args.path, args.out)
        return
    print(run(args.n, args.repeat, args.format or list(FORMATS)))


if __name__ == "__main__":
    main()

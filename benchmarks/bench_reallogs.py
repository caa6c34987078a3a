"""What users run on real logs: public calls and the CLI end to end, against the obvious way.

Recordings (:mod:`benchmarks.recordings`, cached): a 3-link TF chain at 200 Hz on /tf,
/tf_static, a 30 Hz camera PoseStamped topic, 10 minutes and 1 hour, as ROS 1 bag, ROS 2
sqlite3 (db3) and zstd MCAP; plus a 300k-message PoseStamped log per format. Every row
runs in a fresh process (wall time, CPU time and peak RSS of that process); "the call
alone" is the timed call after the imports of its own side (ours: ``axxb_cli.io.reader``,
``.logs``, ``.bulk`` (with sqlite3, mcap, PyYAML); the obvious way: rosbags, its type
store and scipy):

* ``read_stream frames``: ``axxb_cli.io.reader.read_stream(path, frames="base:tool")``
  against the obvious rosbags way (``AnyReader`` + ``deserialize`` of every /tf and
  /tf_static message into a per-message TF buffer, then the chain composed at the
  shared stamps); both give the same poses (checked);
* ``read_stream topic``: ``read_stream(path, topic=...)`` on 300k PoseStamped against
  rosbags ``AnyReader`` + ``deserialize`` per message and evo's
  ``file_interface.read_bag_trajectory`` where evo is installed and reads the format;
* the CLI: ``axxb inspect``, ``axxb export --frames base:tool`` (against the rosbags
  loop above writing the same CSV with ``numpy.savetxt``), ``axxb solve A A
  --a-frames base:tool --b-topic /cam`` with every default (sync, robust, 200 bootstrap
  resamples);
* CSV: ``read_stream`` on a 10^6-row CSV (``recordings.make_csv_pair``) against
  ``pandas.read_csv`` + scipy's ``Rotation.from_quat`` (the poses compared), and ``axxb
  solve`` on the 10^6 + 3 x 10^5-row CSV pair with every default.

Run: ``python -m benchmarks.bench_reallogs [--minutes 10 60] [--formats bag db3 mcap]
[--repeat 1] [--skip-obvious] [--skip-csv]`` (``--minutes`` with no value: no recording
rows). evo cannot compose TF without ROS's tf2_py, which is not
installable from PyPI, so it has no TF row.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

from benchmarks import recordings

REPO = Path(__file__).resolve().parents[1]
AXXB = str(Path(sys.executable).with_name("axxb"))
N_POSES = 300_000

_RUNNER = r"""
import json, resource, sys, time
started, cpu = time.perf_counter(), time.process_time()
setup, _, work = sys.argv[1].partition("#--\n")
exec(compile(setup, "setup", "exec"))
call, call_cpu = time.perf_counter(), time.process_time()
exec(compile(work, "bench", "exec"))
end, end_cpu = time.perf_counter(), time.process_time()
print(json.dumps({"wall": end - started, "cpu": end_cpu - cpu, "call": end - call,
                  "call_cpu": end_cpu - call_cpu,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "extra": globals().get("EXTRA")}))
"""

_CLI = r"""
import json, resource, subprocess, sys, time
started = time.perf_counter()
done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
wall = time.perf_counter() - started
use = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"wall": wall, "cpu": use.ru_utime + use.ru_stime,
                  "peak_mb": use.ru_maxrss / 1024, "rc": done.returncode,
                  "stderr": done.stderr.decode()[-300:]}))
"""

OURS_FRAMES = """
import numpy as np
from axxb_cli.io import bulk, logs, tf
from axxb_cli.io.reader import read_stream
#--
s = read_stream(PATH, frames="base:tool")
np.save(OUT, s.poses[::997])
EXTRA = len(s)
"""

OBVIOUS_FRAMES = """
import numpy as np
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation
#--
p = Path(PATH)
edges = {}
static = {}
with AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
    conns = [c for c in reader.connections if c.topic in ("/tf", "/tf_static")]
    for conn, ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        for tr in msg.transforms:
            key = (tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/"))
            st = tr.header.stamp.sec + tr.header.stamp.nanosec * 1e-9
            v, q = tr.transform.translation, tr.transform.rotation
            row = (st, v.x, v.y, v.z, q.x, q.y, q.z, q.w)
            if conn.topic == "/tf_static":
                static[key] = row
            else:
                edges.setdefault(key, {})[st] = row
def mat(rows):
    rows = np.asarray(rows)
    out = np.zeros((len(rows), 4, 4)); out[:, 3, 3] = 1
    out[:, :3, :3] = Rotation.from_quat(rows[:, 4:]).as_matrix(); out[:, :3, 3] = rows[:, 1:4]
    return out
chain = [("base", "link1"), ("link1", "link2"), ("link2", "link3")]
stamps = sorted(set.intersection(*(set(edges[k]) for k in chain)))
result = None
for k in chain:
    m = mat([edges[k][s] for s in stamps])
    result = m if result is None else result @ m
result = result @ mat([static[("link3", "tool")]])[0]
np.save(OUT, result[::997])
EXTRA = len(stamps)
"""

OURS_TOPIC = """
from axxb_cli.io import bulk, logs
from axxb_cli.io.reader import read_stream
#--
s = read_stream(PATH, topic="/pose")
EXTRA = len(s)
"""

OBVIOUS_TOPIC = """
import numpy as np
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation
#--
rows = []
with AnyReader([Path(PATH)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
    conns = [c for c in reader.connections if c.topic == "/pose"]
    for conn, ns, raw in reader.messages(connections=conns):
        m = reader.deserialize(raw, conn.msgtype)
        p, q = m.pose.position, m.pose.orientation
        st = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        rows.append((st, p.x, p.y, p.z, q.x, q.y, q.z, q.w))
rows = np.asarray(rows)
poses = np.zeros((len(rows), 4, 4)); poses[:, 3, 3] = 1
poses[:, :3, :3] = Rotation.from_quat(rows[:, 4:]).as_matrix(); poses[:, :3, 3] = rows[:, 1:4]
EXTRA = len(rows)
"""

OBVIOUS_EXPORT = OBVIOUS_FRAMES.replace(
    "np.save(OUT, result[::997])",
    "table = np.column_stack([stamps, result[:, :3, 3], "
    "Rotation.from_matrix(result[:, :3, :3]).as_quat()])\n"
    "np.savetxt(OUT, table, fmt='%.17g', delimiter=',', header='t,x,y,z,qx,qy,qz,qw', "
    "comments='')",
)

OURS_CSV = """
import numpy as np
from axxb_cli.io import csvfile
from axxb_cli.io.reader import read_stream
#--
s = read_stream(PATH)
np.save(OUT, s.poses[::997])
EXTRA = len(s)
"""

OBVIOUS_CSV = """
import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation
#--
rows = pd.read_csv(PATH).to_numpy(dtype=np.float64)
poses = np.zeros((len(rows), 4, 4)); poses[:, 3, 3] = 1
poses[:, :3, :3] = Rotation.from_quat(rows[:, 4:8]).as_matrix(); poses[:, :3, 3] = rows[:, 1:4]
np.save(OUT, poses[::997])
EXTRA = len(rows)
"""

EVO_TOPIC = """
from pathlib import Path
from evo.tools import file_interface
from rosbags.rosbag1 import Reader as R1
from rosbags.rosbag2 import Reader as R2
#--
p = Path(PATH)
with (R1(p) if p.suffix == ".bag" else R2(p)) as reader:
    traj = file_interface.read_bag_trajectory(reader, "/pose")
EXTRA = traj.num_poses
"""


def _run_code(code: str, **values: str) -> dict:
    prelude = "".join(f"{k} = {v!r}\n" for k, v in values.items())
    done = subprocess.run(
        [sys.executable, "-c", _RUNNER, prelude + code],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _run_cli(*args: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _CLI, AXXB, *args], capture_output=True, text=True, cwd=REPO
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def pose_log(fmt: str) -> Path:
    """300k PoseStamped at 100 Hz on /pose (cached)."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from axxb_cli.core.stream import PoseStream
    from axxb_cli.io.logwriters import write_log

    _, _, suffix = recordings.FORMATS[fmt]
    path = recordings.cache_dir() / f"poses_300k{suffix}"
    if not path.exists():
        rng = np.random.default_rng(3)
        poses = np.zeros((N_POSES, 4, 4))
        poses[:, 3, 3] = 1
        poses[:, :3, :3] = Rotation.random(N_POSES, random_state=rng).as_matrix()
        poses[:, :3, 3] = rng.normal(size=(N_POSES, 3))
        t = 1_700_000_000.0 + np.arange(N_POSES) * 0.01
        write_format, compression, _ = recordings.FORMATS[fmt]
        write_log(path, {"/pose": PoseStream(t, poses)}, write_format, compression=compression)
    return path


def _best(runs: list[dict]) -> dict:
    good = [r for r in runs if "wall" in r]
    return min(good, key=lambda r: r["wall"]) if good else runs[0]


def _cell(r: dict) -> str:
    if "wall" not in r:
        return f"error: {r.get('error', r.get('stderr', ''))[:60]}"
    text = f"{r['wall']:.2f} / {r['cpu']:.2f} / {r['peak_mb']:.0f}"
    if "call" in r:
        text += (
            f"  (the call alone, imports done: {r['call']:.3f} s wall, {r['call_cpu']:.3f} s CPU)"
        )
    return text


def _ratio(slow: dict, fast: dict) -> str:
    if "wall" not in slow or "wall" not in fast:
        return "n/a"
    text = f"{slow['wall'] / fast['wall']:.1f}x wall, {slow['cpu'] / fast['cpu']:.1f}x CPU"
    if "call" in slow and "call" in fast:
        text += f"; the calls: {slow['call'] / fast['call']:.1f}x wall, "
        text += f"{slow['call_cpu'] / fast['call_cpu']:.1f}x CPU"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="*", default=[10.0, 60.0])
    parser.add_argument("--formats", nargs="+", default=list(recordings.FORMATS))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--skip-obvious", action="store_true")
    parser.add_argument("--skip-csv", action="store_true", help="no 10^6-row CSV rows")
    args = parser.parse_args()
    try:
        import evo  # noqa: F401

        has_evo = True
    except ImportError:
        has_evo = False
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.1f}; Python {platform.python_version()}"
    )
    print("cells: wall s / CPU s / peak RSS MB of the whole process (best of --repeat by wall)\n")
    out = recordings.cache_dir() / "bench-out"
    out.mkdir(exist_ok=True)
    rows = []

    def measure(label: str, fn) -> dict:
        result = _best([fn() for _ in range(args.repeat)])
        rows.append((label, result))
        print(f"{label}: {_cell(result)}", flush=True)
        return result

    for fmt in args.formats:
        path = str(pose_log(fmt))
        ours = measure(
            f"{fmt} 300k PoseStamped: read_stream", partial(_run_code, OURS_TOPIC, PATH=path)
        )
        if not args.skip_obvious:
            obvious = measure(
                f"{fmt} 300k PoseStamped: rosbags loop",
                partial(_run_code, OBVIOUS_TOPIC, PATH=path),
            )
            print(f"  ratio rosbags / ours: {_ratio(obvious, ours)}")
            if has_evo:
                evo_row = measure(
                    f"{fmt} 300k PoseStamped: evo read_bag_trajectory",
                    partial(_run_code, EVO_TOPIC, PATH=path),
                )
                print(f"  ratio evo / ours: {_ratio(evo_row, ours)}")
    for minutes in args.minutes:
        for fmt in args.formats:
            path = str(recordings.make_recording(minutes, fmt))
            tag = f"{fmt} {minutes:g} min"
            ours_out = str(out / f"ours_{fmt}_{minutes:g}.npy")
            ours = measure(
                f"{tag}: read_stream --frames",
                partial(_run_code, OURS_FRAMES, PATH=path, OUT=ours_out),
            )
            if not args.skip_obvious:
                obvious_out = str(out / f"obvious_{fmt}_{minutes:g}.npy")
                obvious = measure(
                    f"{tag}: rosbags + per-message TF buffer",
                    partial(_run_code, OBVIOUS_FRAMES, PATH=path, OUT=obvious_out),
                )
                if "wall" in ours and "wall" in obvious:
                    import numpy as np

                    diff = float(np.abs(np.load(ours_out) - np.load(obvious_out)).max())
                    print(
                        f"  ratio rosbags / ours: {_ratio(obvious, ours)}; max |dposes| {diff:.1e}"
                    )
            measure(f"{tag}: axxb inspect", partial(_run_cli, "inspect", path))
            csv = str(out / "export.csv")
            exported = measure(
                f"{tag}: axxb export --frames",
                partial(_run_cli, "export", path, "--frames", "base:tool", "-o", csv),
            )
            if not args.skip_obvious:
                obvious_csv = str(out / "export_obvious.csv")
                obvious = measure(
                    f"{tag}: rosbags + TF buffer + numpy.savetxt",
                    partial(_run_code, OBVIOUS_EXPORT, PATH=path, OUT=obvious_csv),
                )
                print(f"  ratio obvious / axxb export: {_ratio(obvious, exported)}")
            result = str(out / "X.yaml")
            solve = measure(
                f"{tag}: axxb solve (defaults)",
                partial(
                    _run_cli,
                    "solve",
                    path,
                    path,
                    "--a-frames",
                    "base:tool",
                    "--b-topic",
                    "/cam",
                    "-o",
                    result,
                ),
            )
            if solve.get("rc"):
                print("  solve failed:", solve.get("stderr"))
    if not args.skip_csv:
        hand, camera = (str(p) for p in recordings.make_csv_pair())
        ours_out = str(out / "ours_csv.npy")
        ours = measure(
            "CSV 10^6 rows: read_stream", partial(_run_code, OURS_CSV, PATH=hand, OUT=ours_out)
        )
        if not args.skip_obvious:
            obvious_out = str(out / "obvious_csv.npy")
            obvious = measure(
                "CSV 10^6 rows: pandas.read_csv + Rotation.from_quat",
                partial(_run_code, OBVIOUS_CSV, PATH=hand, OUT=obvious_out),
            )
            if "wall" in ours and "wall" in obvious:
                import numpy as np

                diff = float(np.abs(np.load(ours_out) - np.load(obvious_out)).max())
                print(f"  ratio pandas / ours: {_ratio(obvious, ours)}; max |dposes| {diff:.1e}")
        solve = measure(
            "CSV 10^6 + 3x10^5 rows: axxb solve (defaults)",
            partial(_run_cli, "solve", hand, camera, "-o", str(out / "X_csv.yaml")),
        )
        if solve.get("rc"):
            print("  solve failed:", solve.get("stderr"))
    print(f"\n(load at the end {os.getloadavg()[0]:.1f}; {time.strftime('%Y-%m-%d %H:%M')})")


if __name__ == "__main__":
    main()

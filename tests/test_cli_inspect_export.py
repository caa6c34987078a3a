"""`axxb inspect` and `axxb export` on a log with a TF chain and a camera pose topic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from axxb_cli.cli.main import cli
from axxb_cli.core import se3, simulate
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.stream import PoseStream
from axxb_cli.io.logwriters import DynamicTransform, StaticTransform, write_log
from axxb_cli.io.reader import read_stream

N = 40


def invoke(*args: object) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.stderr, result.exception)
    return result.stdout


@pytest.fixture(scope="module", params=["bag", "mcap"])
def tf_log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    """base -> link1 (dynamic, /tf) -> tool0 (static); /camera/pose = W P X in world."""
    fmt = request.param
    rng = np.random.default_rng(21)
    X = simulate.random_transform(rng)
    W = simulate.random_transform(rng, 2.0)
    flange = simulate.random_transform(rng, 0.3)  # link1 -> tool0, static
    t = 100.0 + 0.1 * np.arange(N)
    link = se3.exp(rng.normal(scale=0.7, size=(N, 6)))  # base -> link1
    hand = link @ flange  # base -> tool0
    camera = W @ hand @ X
    path = tmp_path_factory.mktemp(fmt) / ("run.bag" if fmt == "bag" else "run.mcap")
    write_log(
        path,
        {"/camera/pose": PoseStream(t, camera, frame_id="world")},
        fmt,
        tf=[DynamicTransform("base", "link1", PoseStream(t, link))],
        tf_static=[StaticTransform("link1", "tool0", flange, t=t[0])],
    )
    return path, X, hand, t


def test_inspect_lists_topics_and_the_tf_tree(tf_log) -> None:
    path, *_ = tf_log
    text = invoke("inspect", path)
    assert "/camera/pose" in text
    assert "geometry_msgs/msg/PoseStamped" in text
    lines = text.splitlines()
    camera = next(line for line in lines if line.startswith("/camera/pose"))
    assert f" {N} " in camera
    assert "--a-topic / --b-topic /camera/pose" in camera  # the flags solve takes
    assert "TF tree" in text
    tree = text[text.index("TF tree") :].splitlines()
    assert any(line.strip() == "base" for line in tree)
    link1 = next(line for line in tree if "link1" in line)
    assert f"dynamic, {N} samples" in link1
    tool0 = next(line for line in tree if "tool0" in line)
    assert "static" in tool0
    assert tree.index(tool0) > tree.index(link1)  # tool0 hangs below link1
    assert len(tool0) - len(tool0.lstrip(" |`-")) > len(link1) - len(link1.lstrip(" |`-"))


def test_inspect_json(tf_log) -> None:
    path, *_ = tf_log
    data = json.loads(invoke("inspect", path, "--json"))
    topics = {t["name"]: t for t in data["topics"]}
    assert topics["/camera/pose"]["count"] == N
    edges = {(e["parent"], e["child"]): e for e in data["tf"]["edges"]}
    assert edges[("link1", "tool0")]["static"] is True
    assert edges[("base", "link1")]["static"] is False


def test_inspect_csv(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "1", "--n", "10", "--out", tmp_path)
    text = invoke("inspect", tmp_path / "A.csv")
    assert "kind motions" in text
    assert "10 rows" in text


def test_solve_on_tf_frames_and_topic_is_exact(tf_log) -> None:
    path, X, _, _ = tf_log
    data = json.loads(
        invoke(
            "solve",
            path,
            path,
            "--a-frames",
            "base:tool0",
            "--b-topic",
            "/camera/pose",
            "--format",
            "json",
        )
    )
    assert rotation_error(np.array(data["X"]), X) <= 1e-12
    assert translation_error(np.array(data["X"]), X) <= 1e-12
    assert data["frames"]["hand"] == "tool0"
    assert data["frames"]["a_reference"] == "base"
    assert data["static_transform_publisher"]["ros1"].endswith(" tool0 eye")


def test_export_then_solve_equals_solve_on_the_log(tf_log, tmp_path: Path) -> None:
    path, _, hand, t = tf_log
    invoke("export", path, "--frames", "base:tool0", "-o", tmp_path / "hand.csv")
    invoke("export", path, "--topic", "/camera/pose", "-o", tmp_path / "camera.csv")
    lines = (tmp_path / "hand.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,z,qx,qy,qz,qw"
    exported = read_stream(tmp_path / "hand.csv")
    np.testing.assert_allclose(exported.t, t, rtol=0, atol=1e-9)  # nanosecond stamps
    np.testing.assert_allclose(exported.poses, hand, rtol=0, atol=1e-12)
    for method in ("batch", "batch2", "kronecker"):
        on_log = json.loads(
            invoke(
                "solve",
                path,
                path,
                "--a-frames",
                "base:tool0",
                "--b-topic",
                "/camera/pose",
                "-m",
                method,
                "--format",
                "json",
            )
        )
        on_csv = json.loads(
            invoke(
                "solve",
                tmp_path / "hand.csv",
                tmp_path / "camera.csv",
                "-m",
                method,
                "--format",
                "json",
            )
        )
        np.testing.assert_allclose(on_csv["X"], on_log["X"], rtol=0, atol=1e-12)
        assert on_csv["n_a"] == on_log["n_a"]


def test_export_to_stdout_with_window_and_invert(tf_log) -> None:
    path, _, _, t = tf_log
    text = invoke(
        "export",
        path,
        "--topic",
        "/camera/pose",
        "--start",
        t[10],
        "--end",
        t[19],
        "--invert",
        "-o",
        "-",
    )
    rows = [line.split(",") for line in text.splitlines()[1:]]
    assert len(rows) == 10
    log = read_stream(path, topic="/camera/pose")
    values = np.array([[float(v) for v in row] for row in rows])
    expected = se3.inverse(log.poses[10:20])
    np.testing.assert_allclose(values[:, 0], log.t[10:20], rtol=0, atol=0)
    np.testing.assert_allclose(values[:, 1:4], expected[:, :3, 3], rtol=0, atol=1e-14)
    R = Rotation.from_quat(values[:, 4:]).as_matrix()
    np.testing.assert_allclose(R, expected[:, :3, :3], rtol=0, atol=1e-14)


def test_log_and_csv_with_its_own_columns(tf_log, tmp_path: Path) -> None:
    """--columns / --quat-order apply to the CSV input only when the other input is a log."""
    path, X, _, _ = tf_log
    invoke("export", path, "--topic", "/camera/pose", "-o", tmp_path / "camera.csv")
    rows = [line.split(",") for line in (tmp_path / "camera.csv").read_text().splitlines()[1:]]
    scalar_first = ["stamp;qw;qx;qy;qz;px;py;pz"] + [
        ";".join([r[0], r[7], r[4], r[5], r[6], r[1], r[2], r[3]]) for r in rows
    ]
    (tmp_path / "camera_wxyz.csv").write_text("\n".join(scalar_first).replace(";", ",") + "\n")
    data = json.loads(
        invoke(
            "solve",
            path,
            tmp_path / "camera_wxyz.csv",
            "--a-frames",
            "base:tool0",
            "--columns",
            "stamp,px,py,pz,qw,qx,qy,qz",
            "--quat-order",
            "wxyz",
            "--format",
            "json",
        )
    )
    assert rotation_error(np.array(data["X"]), X) <= 1e-12
    assert translation_error(np.array(data["X"]), X) <= 1e-12

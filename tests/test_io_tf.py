"""TF tree composition: multi-hop chains, static edges, inversion, errors, through logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from logfixtures import (
    FORMATS,
    constant_twist_poses,
    fixed_pose,
    log_name,
    nanosecond_times,
    random_poses,
    tf_tree_log,
)
from scipy.spatial.transform import Rotation

from axxb_cli.core.stream import sort_and_deduplicate
from axxb_cli.errors import AxxbError
from axxb_cli.io.logs import read_log_stream, read_tf_buffer
from axxb_cli.io.tf import TfBuffer


def _add_series(
    buf: TfBuffer,
    parent: str,
    child: str,
    t: np.ndarray,
    poses: np.ndarray,
    static: bool = False,
) -> None:
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    topic = "/tf_static" if static else "/tf"
    for k in range(t.shape[0]):
        position = tuple(poses[k, :3, 3])
        buf.add(parent, child, float(t[k]), position, tuple(quats[k]), static=static, topic=topic)


def _tree() -> tuple[TfBuffer, dict[str, np.ndarray]]:
    """world -> base (100 Hz, random), base -> link (constant twist, 25 Hz, offset),
    link -> tool (static), world -> camera (static), x -> y (separate tree)."""
    buf = TfBuffer("mem")
    t_base = np.arange(100) * 0.01 + 5.0
    t_link = np.arange(30) * 0.04 + 4.983
    base = random_poses(100, 11)
    link = constant_twist_poses(t_link, 12)
    tool, camera = fixed_pose(13), fixed_pose(14)
    _add_series(buf, "world", "base", t_base, base)
    _add_series(buf, "/base", "link", t_link, link)  # leading slash: the same frame
    _add_series(buf, "link", "tool", np.array([0.0]), tool[None], static=True)
    _add_series(buf, "world", "camera", np.array([0.0]), camera[None], static=True)
    _add_series(buf, "x", "y", np.array([1.0, 2.0]), random_poses(2, 15))
    truth = {
        "t_base": t_base,
        "t_link": t_link,
        "base": base,
        "link": link,
        "tool": tool,
        "camera": camera,
    }
    return buf, truth


def _link_at(t_link: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """The exact constant-twist pose of base -> link at times tq."""
    return constant_twist_poses(np.concatenate([t_link[:1], tq]), 12)[1:]


def test_multi_hop_chain_with_static_edge() -> None:
    buf, truth = _tree()
    got = buf.lookup("world", "tool")
    t_base = truth["t_base"]
    # interval where both dynamic edges exist; the stamps are base's (most samples there)
    lo, hi = max(t_base[0], truth["t_link"][0]), min(t_base[-1], truth["t_link"][-1])
    inside = (t_base >= lo) & (t_base <= hi)
    np.testing.assert_array_equal(got.t, t_base[inside])
    expected = truth["base"][inside] @ _link_at(truth["t_link"], got.t) @ truth["tool"]
    np.testing.assert_allclose(got.poses, expected, rtol=0, atol=1e-12)
    assert got.frames == "world:tool" and got.frame_id == "world" and got.child_frame_id == "tool"
    assert [e.child for e, _ in buf.chain("world", "tool")] == ["base", "link", "tool"]


def test_inverted_lookup_gives_inverse_poses() -> None:
    buf, _ = _tree()
    forward = buf.lookup("world", "tool")
    backward = buf.lookup("tool", "world")
    np.testing.assert_array_equal(backward.t, forward.t)
    identity = np.tile(np.eye(4), (len(forward), 1, 1))
    np.testing.assert_allclose(backward.poses @ forward.poses, identity, rtol=0, atol=1e-12)
    np.testing.assert_allclose(backward.poses, np.linalg.inv(forward.poses), rtol=0, atol=1e-12)


def test_chain_through_a_common_ancestor() -> None:
    """camera -> tool walks world->camera backwards, then down the arm."""
    buf, truth = _tree()
    got = buf.lookup("camera", "tool")
    world_tool = buf.lookup("world", "tool")
    np.testing.assert_array_equal(got.t, world_tool.t)
    expected = np.linalg.inv(truth["camera"]) @ world_tool.poses
    np.testing.assert_allclose(got.poses, expected, rtol=0, atol=1e-12)
    assert [fwd for _, fwd in buf.chain("camera", "tool")] == [False, True, True, True]


def test_driver_edge_is_the_one_with_most_samples() -> None:
    buf, truth = _tree()
    # base -> link alone: its own stamps and poses, exactly
    got = buf.lookup("base", "link")
    np.testing.assert_array_equal(got.t, truth["t_link"])
    np.testing.assert_allclose(got.poses, truth["link"], rtol=0, atol=1e-15)
    # a chain where link has more samples inside the window than base: a short base edge
    short = TfBuffer("mem")
    _add_series(short, "world", "base", np.array([5.0, 5.5]), random_poses(2, 1))
    t_link = np.arange(30) * 0.04 + 4.983
    _add_series(short, "base", "link", t_link, constant_twist_poses(t_link, 12))
    got = short.lookup("world", "link")
    np.testing.assert_array_equal(got.t, t_link[(t_link >= 5.0) & (t_link <= 5.5)])


def test_not_connected_and_unknown_frames_list_frames() -> None:
    buf, _ = _tree()
    with pytest.raises(AxxbError) as err:
        buf.lookup("world", "y")
    message = str(err.value)
    assert "not connected" in message and "mem" in message
    for frame in ("base", "camera", "link", "tool", "world", "x", "y"):
        assert frame in message
    with pytest.raises(AxxbError, match=r"'nowhere' does not exist; known frames: base, camera"):
        buf.lookup("nowhere", "world")
    with pytest.raises(AxxbError, match="same frame"):
        buf.lookup("world", "/world")


def test_fully_static_chain_is_one_pose() -> None:
    buf, truth = _tree()
    got = buf.lookup("camera", "world")
    assert len(got) == 1
    np.testing.assert_allclose(got.poses[0], np.linalg.inv(truth["camera"]), rtol=0, atol=1e-12)
    assert any("static" in w and "single pose" in w for w in got.warnings)


def test_dynamic_edges_without_common_time() -> None:
    buf = TfBuffer("mem")
    _add_series(buf, "a", "b", np.array([0.0, 1.0]), random_poses(2, 1))
    _add_series(buf, "b", "c", np.array([2.0, 3.0]), random_poses(2, 2))
    with pytest.raises(AxxbError, match="never overlap in time"):
        buf.lookup("a", "c")


def test_latest_static_value_wins_and_duplicates_are_dropped() -> None:
    buf = TfBuffer("mem")
    first, second = fixed_pose(1), fixed_pose(2)
    _add_series(buf, "a", "b", np.array([0.0]), first[None], static=True)
    _add_series(buf, "a", "b", np.array([0.0]), second[None], static=True)
    np.testing.assert_allclose(buf.lookup("a", "b").poses[0], second, rtol=0, atol=1e-12)
    poses = random_poses(4, 3)
    _add_series(buf, "b", "c", np.array([2.0, 1.0, 1.0, 3.0]), poses)
    edge = next(e for e in buf.edges if e.child == "c")
    np.testing.assert_array_equal(edge.t, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(edge.poses, poses[[1, 0, 3]], rtol=0, atol=1e-12)
    assert edge.count == 4 and len(edge.warnings) == 2


def test_sort_and_deduplicate_rule() -> None:
    t = np.array([3.0, 1.0, 2.0, 1.0, 3.0])
    poses = np.arange(5, dtype=float)[:, None, None] * np.ones((5, 4, 4))
    t_out, p_out, warnings = sort_and_deduplicate(t, poses, "w", unit="message")
    np.testing.assert_array_equal(t_out, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(p_out[:, 0, 0], [1.0, 2.0, 0.0])  # first of each stamp
    assert len(warnings) == 2
    assert "backwards at 2 message(s) (first on message 2)" in warnings[0]
    assert "2 message(s) repeating an earlier timestamp dropped" in warnings[1]
    assert "first dropped: message 4" in warnings[1]
    assert sort_and_deduplicate(np.array([1.0, 2.0]), poses[:2], "w")[2] == []


# ------------------------------------------------------------------ through real logs


@pytest.mark.parametrize("fmt", FORMATS)
def test_frames_from_logs_of_every_format(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / log_name(fmt)
    truth = tf_tree_log(path, fmt)
    got = read_log_stream(path, frames="world:tool")
    base = truth["base"]
    t_link = truth["link"].t
    inside = (base.t >= t_link[0]) & (base.t <= t_link[-1])
    np.testing.assert_allclose(got.t, base.t[inside], rtol=0, atol=1e-12)
    expected = base.poses[inside] @ truth["link_fn"](got.t) @ truth["tool"]
    np.testing.assert_allclose(got.poses, expected, rtol=0, atol=1e-11)
    inverse = read_log_stream(path, frames="tool:world")
    np.testing.assert_allclose(inverse.poses, np.linalg.inv(expected), rtol=0, atol=1e-11)
    camera_base = read_log_stream(path, frames="/camera:base")
    np.testing.assert_allclose(
        camera_base.poses, np.linalg.inv(truth["camera"]) @ base.poses, rtol=0, atol=1e-11
    )
    with pytest.raises(AxxbError) as err:
        read_log_stream(path, frames="world:robot")
    assert "not connected" in str(err.value) and "odom" in str(err.value)


def test_frames_time_source_and_option_errors(tmp_path: Path) -> None:
    path = tmp_path / "t.bag"
    truth = tf_tree_log(path, "bag")
    logged = read_log_stream(path, frames="odom:robot", time_source="log")
    np.testing.assert_allclose(logged.t, truth["odom"].t, rtol=0, atol=1e-12)  # log = header here
    with pytest.raises(AxxbError, match="must be PARENT:CHILD"):
        read_log_stream(path, frames="world")
    with pytest.raises(AxxbError, match="not a TF topic"):
        read_log_stream(path, topic="/pose", frames="world:tool")
    # restricting TF to one topic keeps the static topic
    got = read_log_stream(path, topic="/tf", frames="world:tool")
    assert got.topic == "/tf" and len(got) > 0
    buffer = read_tf_buffer(path)
    assert {(e.parent, e.child) for e in buffer.edges if e.static} == {
        ("link", "tool"),
        ("world", "camera"),
    }


def test_frames_need_tf(tmp_path: Path) -> None:
    from logfixtures import random_stream

    from axxb_cli.io.logwriters import write_log

    path = write_log(tmp_path / "p.mcap", {"/p": random_stream(5)}, "mcap")
    with pytest.raises(AxxbError, match="no /tf or /tf_static topic"):
        read_log_stream(path, frames="a:b")


def test_nanosecond_stamps_survive(tmp_path: Path) -> None:
    """Stamps 1 ns apart stay distinct through write and read (no float rounding to us)."""
    from axxb_cli.core.stream import PoseStream
    from axxb_cli.io.logwriters import write_log

    t = nanosecond_times(3, 1000.0, 1)
    path = write_log(tmp_path / "n.bag", {"/p": PoseStream(t, random_poses(3, 1))}, "bag")
    got = read_log_stream(path)
    assert len(got) == 3 and np.all(np.diff(got.t) > 0)

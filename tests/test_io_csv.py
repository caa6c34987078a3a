"""CSV / TUM / ETH / EuRoC / 4x4 / 3x4 reader: round trips, overrides, timestamp rule, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from axxb_cli.errors import AxxbError
from axxb_cli.io.csvfile import read_csv_stream

ETH_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "eth-hand-eye"

EUROC_STATE_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
    "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
    "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
    "b_a_RS_S_z [m s^-2]"
)
EUROC_VICON_HEADER = (
    "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
)


# --- helpers ---------------------------------------------------------------------------------


def known_poses(n: int = 20, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, quaternions xyzw, translations) of random poses, t strictly increasing."""
    rng = np.random.default_rng(seed)
    t = 1491754479.0 + np.cumsum(rng.uniform(0.005, 0.05, n))
    quaternions = Rotation.random(n, random_state=rng).as_quat()
    translations = rng.normal(scale=2.0, size=(n, 3))
    return t, quaternions, translations


def expected_poses(quaternions: np.ndarray, translations: np.ndarray) -> np.ndarray:
    poses = np.zeros((quaternions.shape[0], 4, 4))
    poses[:, :3, :3] = Rotation.from_quat(quaternions).as_matrix()
    poses[:, :3, 3] = translations
    poses[:, 3, 3] = 1.0
    return poses


def fmt(values: np.ndarray | list[float], sep: str) -> str:
    return sep.join(repr(float(v)) for v in values)


def write(tmp_path: Path, text: str | bytes, name: str = "poses.csv") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def quaternion_rows(t, quaternions, translations, sep=", ", order="xyzw") -> list[str]:
    rows = []
    for ti, q, p in zip(t, quaternions, translations, strict=True):
        quat = q if order == "xyzw" else np.roll(q, 1)
        rows.append(fmt([ti, *p, *quat], sep))
    return rows


def assert_valid_stream(stream) -> None:
    """Finite, rigid poses and strictly increasing times."""
    assert stream.t.ndim == 1 and stream.poses.shape == (len(stream.t), 4, 4)
    assert len(stream) >= 1
    assert np.all(np.isfinite(stream.t)) and np.all(np.isfinite(stream.poses))
    assert np.all(np.diff(stream.t) > 0)
    rotations = stream.poses[:, :3, :3]
    gram = np.einsum("nji,njk->nik", rotations, rotations)
    assert np.allclose(gram, np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(rotations), 1.0, atol=1e-9)
    assert np.array_equal(stream.poses[:, 3, :], np.tile([0.0, 0.0, 0.0, 1.0], (len(stream), 1)))


def error_of(path: Path, **kwargs) -> str:
    with pytest.raises(AxxbError) as info:
        read_csv_stream(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    assert str(path) in message, message
    return message


# --- formats ---------------------------------------------------------------------------------


@pytest.mark.parametrize("sep", [", ", ",", " ", "\t", "  "])
def test_eth_tum_rows_round_trip(tmp_path: Path, sep: str) -> None:
    t, q, p = known_poses()
    path = write(tmp_path, "\n".join(quaternion_rows(t, q, p, sep)) + "\n")
    stream = read_csv_stream(path)
    assert stream.msgtype == "csv" and stream.kind == "poses" and stream.warnings == []
    assert stream.source == str(path) and stream.topic is None and stream.frames is None
    assert stream.frame_id is None and stream.child_frame_id is None
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


def test_comments_blank_lines_and_crlf(tmp_path: Path) -> None:
    t, q, p = known_poses(6)
    rows = quaternion_rows(t, q, p, " ")
    text = "# recorded by a tracker\n\n# timestamp tx ty tz qx qy qz qw\n"
    text += "\r\n".join(rows[:3]) + "\r\n# a comment between rows\n   \n" + "\n".join(rows[3:])
    stream = read_csv_stream(write(tmp_path, text, "traj.tum"))
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


@pytest.mark.parametrize("comment", ["", "# température in °C\n"])
@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"])
def test_bom_non_ascii_comments_and_line_endings(tmp_path: Path, comment: str, ending: str) -> None:
    t, q, p = known_poses(5)
    text = comment + ending.join(quaternion_rows(t, q, p, " ")) + ending
    path = write(tmp_path, b"\xef\xbb\xbf" + text.encode("utf-8"))
    stream = read_csv_stream(path)
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


def test_unicode_blank_is_not_a_separator(tmp_path: Path) -> None:
    t, q, p = known_poses(3)
    rows = quaternion_rows(t, q, p, " ")
    rows[1] = rows[1].replace(" ", "\u00a0", 1)  # no-break space joins two cells
    message = error_of(write(tmp_path, "\n".join(rows)))
    assert "line 2" in message and "found 7" in message


@pytest.mark.parametrize(
    ("header", "order"),
    [
        ("t,x,y,z,qx,qy,qz,qw", "xyzw"),
        ("time, tx, ty, tz, qw, qx, qy, qz", "wxyz"),  # named columns beat positional order
        ("timestamp px py pz ow ox oy oz", "wxyz"),
    ],
)
def test_header_line_names_the_columns(tmp_path: Path, header: str, order: str) -> None:
    t, q, p = known_poses(8)
    sep = " " if "," not in header else ","
    path = write(tmp_path, header + "\n" + "\n".join(quaternion_rows(t, q, p, sep, order)))
    stream = read_csv_stream(path)
    assert stream.msgtype == "csv"
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


def test_unrecognised_header_with_eight_columns_is_positional(tmp_path: Path) -> None:
    t, q, p = known_poses(5)
    path = write(tmp_path, "a b c d e f g h\n" + "\n".join(quaternion_rows(t, q, p, " ")))
    stream = read_csv_stream(path)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


def euroc_stamps(n: int) -> np.ndarray:
    return 1403636579758555392 + 5_000_000 * np.arange(n, dtype=np.int64)


def test_euroc_state_groundtruth(tmp_path: Path) -> None:
    _, q, p = known_poses(10, seed=3)
    stamps = euroc_stamps(10)
    extra = np.random.default_rng(1).normal(size=(10, 9))
    rows = [
        ",".join([str(int(s))] + [repr(float(v)) for v in [*pi, *np.roll(qi, 1), *ei]])
        for s, qi, pi, ei in zip(stamps, q, p, extra, strict=True)
    ]
    stream = read_csv_stream(write(tmp_path, EUROC_STATE_HEADER + "\n" + "\n".join(rows) + "\n"))
    assert stream.msgtype == "euroc"
    # 17 columns, but the header says EuRoC: not a 4x4 row.
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
    expected_t = (stamps // 10**9).astype(float) + (stamps % 10**9).astype(float) * 1e-9
    np.testing.assert_array_equal(stream.t, expected_t)
    assert abs(stream.t[0] - 1403636579.758555392) < 1e-6
    np.testing.assert_allclose(np.diff(stream.t), 5e-3, rtol=0, atol=1e-6)
    assert stream.warnings == []


def test_euroc_vicon_eight_columns_is_w_first(tmp_path: Path) -> None:
    _, q, p = known_poses(7, seed=4)
    stamps = euroc_stamps(7)
    rows = [
        ",".join([str(int(s))] + [repr(float(v)) for v in [*pi, *np.roll(qi, 1)]])
        for s, qi, pi in zip(stamps, q, p, strict=True)
    ]
    stream = read_csv_stream(write(tmp_path, EUROC_VICON_HEADER + "\n" + "\n".join(rows)))
    assert stream.msgtype == "euroc"
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stream.t, stamps / 1e9, rtol=0, atol=1e-6)


def test_rostopic_echo_header(tmp_path: Path) -> None:
    _, q, p = known_poses(4, seed=5)
    stamps = euroc_stamps(4)
    header = (
        "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.pose.position.x,"
        "field.pose.position.y,field.pose.position.z,field.pose.orientation.x,"
        "field.pose.orientation.y,field.pose.orientation.z,field.pose.orientation.w"
    )
    rows = [
        ",".join([str(int(s) + 777), str(i), str(int(s)), "world", fmt([*pi, *qi], ",")])
        for i, (s, qi, pi) in enumerate(zip(stamps, q, p, strict=True))
    ]
    stream = read_csv_stream(write(tmp_path, header + "\n" + "\n".join(rows)))
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stream.t, stamps / 1e9, rtol=0, atol=1e-6)  # header stamp used


def matrices(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    return expected_poses(q, p)


@pytest.mark.parametrize("sep", [",", " "])
def test_4x4_rows(tmp_path: Path, sep: str) -> None:
    t, q, p = known_poses(9, seed=6)
    poses = matrices(q, p)
    rows = [fmt([ti, *g.reshape(-1)], sep) for ti, g in zip(t, poses, strict=True)]
    stream = read_csv_stream(write(tmp_path, "\n".join(rows)))
    assert stream.msgtype == "csv-4x4"
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, poses, rtol=0, atol=1e-12)


def test_3x4_rows(tmp_path: Path) -> None:
    t, q, p = known_poses(9, seed=7)
    poses = matrices(q, p)
    rows = [fmt([ti, *g[:3].reshape(-1)], " ") for ti, g in zip(t, poses, strict=True)]
    stream = read_csv_stream(write(tmp_path, "# t r00 r01 r02 x ...\n" + "\n".join(rows)))
    assert stream.msgtype == "csv-3x4"
    np.testing.assert_allclose(stream.poses, poses, rtol=0, atol=1e-12)


# --- overrides -------------------------------------------------------------------------------


def test_quat_order_wxyz(tmp_path: Path) -> None:
    t, q, p = known_poses(6, seed=8)
    path = write(tmp_path, "\n".join(quaternion_rows(t, q, p, ",", "wxyz")))
    stream = read_csv_stream(path, quat_order="wxyz")
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
    # Read as xyzw, the same numbers are a different rotation.
    assert np.abs(read_csv_stream(path).poses - stream.poses).max() > 1e-3


def scrambled_rows(t, q, p) -> list[str]:
    """Columns: id, qw, qx, qy, qz, label-free extra, x, y, z, t."""
    return [
        fmt([i, qi[3], qi[0], qi[1], qi[2], 42.0, *pi, ti], ",")
        for i, (ti, qi, pi) in enumerate(zip(t, q, p, strict=True))
    ]


def test_columns_by_index(tmp_path: Path) -> None:
    t, q, p = known_poses(6, seed=9)
    path = write(tmp_path, "\n".join(scrambled_rows(t, q, p)))
    stream = read_csv_stream(path, columns="9,6,7,8,1,2,3,4", quat_order="wxyz")
    np.testing.assert_array_equal(stream.t, t)
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
    same = read_csv_stream(path, columns=[9, 6, 7, 8, 2, 3, 4, 1])  # default xyzw order
    np.testing.assert_allclose(same.poses, stream.poses, rtol=0, atol=0)


def test_columns_by_header_name(tmp_path: Path) -> None:
    t, q, p = known_poses(6, seed=10)
    header = "id,W,X,Y,Z,other,PX,PY,PZ,Time\n"
    path = write(tmp_path, header + "\n".join(scrambled_rows(t, q, p)))
    stream = read_csv_stream(path, columns="Time,PX,PY,PZ,x,y,z,w")  # names match loosely
    np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)


def test_kind_from_axxb_header_and_override(tmp_path: Path) -> None:
    t, q, p = known_poses(4)
    body = "t,x,y,z,qx,qy,qz,qw\n" + "\n".join(quaternion_rows(t, q, p, ","))
    motions = write(tmp_path, "# axxb kind: motions\n" + body, "a.csv")
    assert read_csv_stream(motions).kind == "motions"
    assert read_csv_stream(motions, kind="poses").kind == "poses"
    posed = write(tmp_path, "# axxb kind: poses\n" + body, "b.csv")
    assert read_csv_stream(posed).kind == "poses"
    plain = write(tmp_path, body, "c.csv")
    assert read_csv_stream(plain).kind == "poses"
    assert read_csv_stream(plain, kind="motions").kind == "motions"
    message = error_of(write(tmp_path, "# axxb kind: jumps\n" + body, "d.csv"))
    assert "jumps" in message
    assert "'sideways'" in error_of(plain, kind="sideways")


# --- timestamp rule --------------------------------------------------------------------------


def test_unsorted_and_duplicate_stamps(tmp_path: Path) -> None:
    t, q, p = known_poses(8, seed=11)
    rows = quaternion_rows(t, q, p, ",")
    # File order: 0 1 4 2 3 (dup of 3 with pose 6) 5 (dup of 0 with pose 7) 6 7 become extra.
    dup3 = fmt([t[3], *p[6], *q[6]], ",")
    dup0 = fmt([t[0], *p[7], *q[7]], ",")
    lines = [rows[0], rows[1], rows[4], rows[2], rows[3], dup3, rows[5], dup0]
    stream = read_csv_stream(write(tmp_path, "\n".join(lines)))
    np.testing.assert_array_equal(stream.t, t[:6])
    # The first row of each stamp in file order is kept.
    np.testing.assert_allclose(stream.poses, expected_poses(q[:6], p[:6]), rtol=0, atol=1e-12)
    backwards = [w for w in stream.warnings if "backwards" in w]
    dropped = [w for w in stream.warnings if "dropped" in w]
    assert len(backwards) == 1 and "2 row(s)" in backwards[0] and "line 4" in backwards[0]
    assert len(dropped) == 1 and "2 row(s)" in dropped[0]
    assert "line 8" in dropped[0]  # line 8 (dup of t0) sorts first among the dropped
    assert_valid_stream(stream)


def test_sorted_input_has_no_warnings(tmp_path: Path) -> None:
    t, q, p = known_poses(8)
    stream = read_csv_stream(write(tmp_path, "\n".join(quaternion_rows(t, q, p))))
    assert stream.warnings == []


# --- tolerances ------------------------------------------------------------------------------


def test_quaternion_norm_tolerances(tmp_path: Path) -> None:
    t, q, p = known_poses(3, seed=12)
    for scale, warned in ((1 + 5e-4, False), (1 - 5e-3, True)):
        path = write(tmp_path, "\n".join(quaternion_rows(t, q * scale, p)))
        stream = read_csv_stream(path)
        np.testing.assert_allclose(stream.poses, expected_poses(q, p), rtol=0, atol=1e-12)
        assert any("normalised" in w for w in stream.warnings) is warned
    rows = quaternion_rows(t, q, p)
    rows[1] = fmt([t[1], *p[1], *(q[1] * 1.3)], ", ")
    message = error_of(write(tmp_path, "\n".join(rows)))
    assert "line 2" in message and "norm 1.3" in message
    rows[1] = fmt([t[1], *p[1], 0.0, 0.0, 0.0, 0.0], ", ")
    assert "line 2" in error_of(write(tmp_path, "\n".join(rows)))


def test_rotation_block_tolerances(tmp_path: Path) -> None:
    t, q, p = known_poses(3, seed=13)
    poses = matrices(q, p)

    def rows_of(gs: np.ndarray) -> str:
        return "\n".join(fmt([ti, *g.reshape(-1)], " ") for ti, g in zip(t, gs, strict=True))

    slightly = poses.copy()
    slightly[:, :3, :3] *= 1 + 2e-4
    stream = read_csv_stream(write(tmp_path, rows_of(slightly)))
    np.testing.assert_allclose(stream.poses, poses, rtol=0, atol=1e-12)  # projected back
    assert stream.warnings == []
    more = poses.copy()
    more[:, :3, :3] *= 1 + 3e-3
    stream = read_csv_stream(write(tmp_path, rows_of(more)))
    np.testing.assert_allclose(stream.poses, poses, rtol=0, atol=1e-12)
    assert any("projected" in w for w in stream.warnings)

    reflected = poses.copy()
    reflected[2, :3, 0] *= -1
    message = error_of(write(tmp_path, rows_of(reflected)))
    assert "line 3" in message and "det -1" in message
    sheared = poses.copy()
    sheared[1, 0, 1] += 0.2
    message = error_of(write(tmp_path, rows_of(sheared)))
    assert "line 2" in message and "not a rotation" in message
    assert "0.2" in message  # the measured deviation
    bottom = poses.copy()
    bottom[0, 3, 0] = 0.5
    message = error_of(write(tmp_path, rows_of(bottom)))
    assert "line 1" in message and "0 0 0 1" in message


def test_nanosecond_stamps_without_unit_are_guessed(tmp_path: Path) -> None:
    _, q, p = known_poses(5)
    stamps = euroc_stamps(5)
    rows = [f"{int(s)},{fmt([*pi, *qi], ',')}" for s, qi, pi in zip(stamps, q, p, strict=True)]
    stream = read_csv_stream(write(tmp_path, "\n".join(rows)))
    np.testing.assert_allclose(stream.t, stamps / 1e9, rtol=0, atol=1e-6)
    assert any("read as ns" in w for w in stream.warnings)
    named = write(tmp_path, "t [ns],x,y,z,qx,qy,qz,qw\n" + "\n".join(rows), "named.csv")
    stream = read_csv_stream(named)
    np.testing.assert_allclose(stream.t, stamps / 1e9, rtol=0, atol=1e-6)
    assert stream.warnings == []


# --- errors ----------------------------------------------------------------------------------


def valid_text(n: int = 4) -> str:
    t, q, p = known_poses(n)
    return "\n".join(quaternion_rows(t, q, p, ",")) + "\n"


def test_missing_file(tmp_path: Path) -> None:
    assert "no such file" in error_of(tmp_path / "nope.csv")


def test_directory(tmp_path: Path) -> None:
    assert "directory" in error_of(tmp_path)


def test_unreadable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, valid_text())

    def denied(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", denied)
    assert "permission denied" in error_of(path)


def test_empty_comments_only_header_only(tmp_path: Path) -> None:
    assert "empty" in error_of(write(tmp_path, b"", "a.csv"))
    assert "no data rows" in error_of(write(tmp_path, "# only\n\n# comments\n", "b.csv"))
    message = error_of(write(tmp_path, "t,x,y,z,qx,qy,qz,qw\n\n", "c.csv"))
    assert "only a header on line 1" in message
    assert "no data rows" in error_of(write(tmp_path, EUROC_VICON_HEADER + "\n", "d.csv"))


def test_binary_content(tmp_path: Path) -> None:
    text = valid_text().encode()
    message = error_of(write(tmp_path, text[:50] + b"\x00\x01\x02" + text[50:], "a.csv"))
    assert "binary" in message and "line 1" in message
    lines = valid_text().encode().split(b"\n")
    lines[2] = lines[2] + b"\xff\xfe"
    message = error_of(write(tmp_path, b"\n".join(lines), "b.csv"))
    assert "UTF-8" in message and "line 3" in message


@pytest.mark.parametrize(
    ("magic", "what"),
    [
        (b"#ROSBAG V2.0\n", "ROS 1 bag"),
        (b"\x89MCAP0\r\n", "MCAP"),
        (b"SQLite format 3\x00", "SQLite"),
    ],
)
def test_log_bytes_given_as_csv(tmp_path: Path, magic: bytes, what: str) -> None:
    message = error_of(write(tmp_path, magic + b"\x00" * 64))
    assert what in message and "not a CSV" in message


def test_wrong_number_of_columns(tmp_path: Path) -> None:
    lines = valid_text(5).splitlines()
    lines[3] += ", 1.0"
    message = error_of(write(tmp_path, "\n".join(lines), "a.csv"))
    assert "line 4" in message and "expected 8" in message and "found 9" in message
    lines = ["t x y z qx qy qz qw", *valid_text(3).replace(",", " ").splitlines()]
    lines[2] = " ".join(lines[2].split()[:6])
    message = error_of(write(tmp_path, "\n".join(lines), "b.csv"))
    assert "line 3" in message and "found 6" in message and "header on line 1" in message


@pytest.mark.parametrize("count", [3, 7, 9, 12, 16])
def test_unknown_row_width(tmp_path: Path, count: int) -> None:
    row = ",".join(["1.0"] * count)
    message = error_of(write(tmp_path, f"# c\n{row}\n{row}\n"))
    assert "line 2" in message and f"has {count} values" in message and "--columns" in message
    if count in (12, 16):
        assert "without a time column" in message


def test_non_numeric_cell(tmp_path: Path) -> None:
    lines = valid_text(5).splitlines()
    cells = lines[2].split(",")
    cells[4] = " abc"
    lines[2] = ",".join(cells)
    message = error_of(write(tmp_path, "# header comment\n" + "\n".join(lines)))
    assert "line 4" in message and "column 5" in message and "'abc'" in message
    cells[4] = ""
    lines[2] = ",".join(cells)
    message = error_of(write(tmp_path, "\n".join(lines)))
    assert "line 3" in message and "column 5" in message


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf", "1e999"])
def test_nan_and_inf(tmp_path: Path, bad: str) -> None:
    lines = valid_text(5).splitlines()
    cells = lines[3].split(",")
    cells[2] = bad
    lines[3] = ",".join(cells)
    message = error_of(write(tmp_path, "\n".join(lines)))
    assert "line 4" in message and "column 3" in message
    assert "NaN" in message or "not finite" in message


def test_nan_time(tmp_path: Path) -> None:
    lines = valid_text(3).splitlines()
    lines[1] = "nan" + lines[1][lines[1].index(",") :]
    assert "line 2" in error_of(write(tmp_path, "\n".join(lines)))


def test_bad_options(tmp_path: Path) -> None:
    path = write(tmp_path, valid_text())
    assert "quaternion order" in error_of(path, quat_order="zyxw")
    assert "8 entries" in error_of(path, columns="0,1,2")
    assert "out of range" in error_of(path, columns="0,1,2,3,4,5,6,8")
    assert "twice" in error_of(path, columns="0,1,2,3,4,5,6,6")
    assert "out of range" in error_of(path, columns=[0, 1, 2, 3, 4, 5, 6, -1])
    assert "not a column index" in error_of(path, columns=[0, 1, 2, 3, 4, 5, 6, 7.0])
    assert "no header" in error_of(path, columns="0,1,2,3,4,5,6,²")
    assert "no header" in error_of(path, columns="t,x,y,z,qx,qy,qz,qw")
    named = write(tmp_path, "t,x,y,z,qx,qy,qz,qw\n" + valid_text(), "named.csv")
    assert "'stamp' is not in the header" in error_of(named, columns="stamp,x,y,z,qx,qy,qz,qw")


# --- properties ------------------------------------------------------------------------------


def read_or_error(path: Path) -> None:
    try:
        stream = read_csv_stream(path)
    except AxxbError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
    else:
        assert_valid_stream(stream)


PROPERTY = settings(
    max_examples=200, deadline=2000, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@PROPERTY
@given(st.text())
def test_arbitrary_text_reads_or_raises_axxb_error(tmp_path: Path, text: str) -> None:
    read_or_error(write(tmp_path, text, "fuzz.csv"))


@PROPERTY
@given(st.binary())
def test_arbitrary_bytes_read_or_raise_axxb_error(tmp_path: Path, data: bytes) -> None:
    read_or_error(write(tmp_path, data, "fuzz.csv"))


TOKENS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**20), max_value=10**20).map(str),
    st.sampled_from(["t", "x", "qw", "#", "", "nan", "0", "1", "p_RS_R_x", "True", "1_0", '"1"']),
)
ROWS = st.lists(
    st.tuples(
        st.lists(TOKENS, min_size=0, max_size=18),
        st.sampled_from([",", ", ", " ", "\t"]),
    ),
    min_size=0,
    max_size=8,
)


@PROPERTY
@given(ROWS)
def test_near_csv_text_reads_or_raises_axxb_error(tmp_path: Path, rows) -> None:
    text = "\n".join(sep.join(tokens) for tokens, sep in rows)
    read_or_error(write(tmp_path, text, "fuzz.csv"))


@PROPERTY
@given(
    st.lists(
        st.lists(st.floats(-2, 2, allow_nan=False), min_size=8, max_size=8), min_size=1, max_size=6
    )
)
def test_numeric_rows_read_or_raise_axxb_error(tmp_path: Path, rows) -> None:
    """Random numbers in the 8-column layout: rigid poses or a norm error, nothing else."""
    text = "\n".join(",".join(repr(v) for v in row) for row in rows)
    read_or_error(write(tmp_path, text, "fuzz.csv"))


# --- the real ETH recordings -----------------------------------------------------------------


@pytest.mark.skipif(not ETH_DIR.is_dir(), reason=f"ETH recordings not present at {ETH_DIR}")
def test_real_eth_files_read_cleanly() -> None:
    files = sorted(ETH_DIR.glob("*.csv"))
    assert files
    for path in files:
        stream = read_csv_stream(path)
        assert_valid_stream(stream)
        raw = np.loadtxt(path, delimiter=",")
        assert stream.msgtype == "csv" and len(stream) > 100
        # Nothing but exact duplicate stamps may be dropped.
        assert len(stream) == np.unique(raw[:, 0]).size
        assert all("repeating an earlier timestamp" in w for w in stream.warnings)
        first = raw[0]
        np.testing.assert_allclose(stream.poses[0, :3, 3], first[1:4], rtol=0, atol=0)
        expected = Rotation.from_quat(first[4:8]).as_matrix()
        np.testing.assert_allclose(stream.poses[0, :3, :3], expected, rtol=0, atol=1e-12)


POSE_ROWS = st.lists(
    st.tuples(
        st.integers(0, 5).map(float),  # few distinct stamps: unsorted and duplicate rows
        st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3),
        st.lists(st.floats(-1, 1), min_size=4, max_size=4),
        st.sampled_from([1.0, 1 + 5e-4, 1 - 5e-3, 1.5]),
    ),
    min_size=1,
    max_size=10,
)


@PROPERTY
@given(POSE_ROWS)
def test_pose_rows_keep_the_first_of_each_stamp(tmp_path: Path, rows) -> None:
    """Near-valid rows: either a norm error, or exactly the first row of each stamp, sorted."""
    lines, first_of = [], {}
    for t, p, q, scale in rows:
        norm = float(np.linalg.norm(q))
        q_unit = np.array(q) / norm if norm > 0.1 else np.array([0.0, 0.0, 0.0, 1.0])
        lines.append(fmt([t, *p, *(q_unit * scale)], ","))
        first_of.setdefault(t, (p, q_unit, scale))
    path = write(tmp_path, "\n".join(lines), "fuzz.csv")
    if any(scale == 1.5 for _, _, _, scale in rows):
        assert "far from 1" in error_of(path)
        return
    stream = read_csv_stream(path)
    assert_valid_stream(stream)
    stamps = sorted(first_of)
    np.testing.assert_array_equal(stream.t, stamps)
    quaternions = np.array([first_of[s][1] for s in stamps])
    translations = np.array([first_of[s][0] for s in stamps])
    expected = expected_poses(quaternions, translations)
    np.testing.assert_allclose(stream.poses, expected, rtol=0, atol=1e-12)
    assert any("dropped" in w for w in stream.warnings) is (len(stamps) < len(rows))

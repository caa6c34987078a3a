"""`axxb solve`: simulate -> solve round trips, --truth metrics, output schema, stream options."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from axxb_cli.cli.main import cli
from axxb_cli.core import se3, simulate
from axxb_cli.core.metrics import rotation_error, translation_error
from axxb_cli.core.solvers import SOLVERS, solve
from axxb_cli.io.writers import read_truth

METRIC_KEYS = {
    "rotation_residual_rad",
    "translation_residual",
    "covariance_residual",
    "eigengap_a",
    "eigengap_b",
    "spectrum_mismatch",
}
TOP_KEYS = {
    "method",
    "X",
    "translation",
    "quaternion_xyzw",
    "rotation_vector",
    "n_a",
    "n_b",
    "metrics",
    "warnings",
    "static_transform_publisher",
    "convergence",
    "motions",
    "inputs",
}


def run(*args: str) -> dict:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.exit_code, result.stderr, result.exception)
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    result = CliRunner().invoke(cli, ["simulate", "--seed", "7", "--n", "50", "--out", str(out)])
    assert result.exit_code == 0, result.stderr
    return out


def test_round_trip_batch_exact_in_rotation_and_translation(sim: Path) -> None:
    data = run(
        "solve", sim / "A.csv", sim / "B.csv", "--truth", sim / "truth.yaml", "--format", "json"
    )
    assert data["method"] == "batch"
    assert data["n_a"] == data["n_b"] == 50
    assert data["errors"]["rotation_rad"] <= 1e-12
    assert data["errors"]["translation_rel"] <= 1e-12
    assert data["warnings"] == []


def test_cli_result_equals_in_memory_solve_of_the_same_seed(sim: Path) -> None:
    # Regenerate simulate's draws (same order: X, B0, pairs, scramble) and solve in memory.
    rng = np.random.default_rng(7)
    X = simulate.random_transform(rng)
    B0 = simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 50, 0.9, X, B0, rng)
    B = simulate.scramble(B, 0.3, rng)
    np.testing.assert_allclose(read_truth(sim / "truth.yaml"), X, rtol=0, atol=1e-15)
    for method in [m for m in SOLVERS if not SOLVERS[m].needs_poses]:
        data = run(
            "solve", sim / "A.csv", sim / "B.csv", "-m", method, "--format", "json",
            "--no-refine",
        )  # fmt: skip
        expected = solve(A, B, method).X
        # CSV holds %.17g numbers and quaternions: the round trip costs ~1e-16 per entry.
        np.testing.assert_allclose(np.array(data["X"]), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", [m for m in SOLVERS if not SOLVERS[m].needs_poses])
def test_truth_errors_are_eqs_47_48(sim: Path, method: str) -> None:
    data = run(
        "solve",
        sim / "A.csv",
        sim / "B.csv",
        "--truth",
        sim / "truth.yaml",
        "-m",
        method,
        "--format",
        "json",
    )
    X = np.array(data["X"])
    X_true = np.array(yaml.safe_load((sim / "truth.yaml").read_text())["X"])
    assert data["errors"]["rotation_rad"] == rotation_error(X, X_true)
    assert data["errors"]["translation_rel"] == translation_error(X, X_true)
    assert data["errors"]["rotation_deg"] == pytest.approx(np.degrees(rotation_error(X, X_true)))
    # Independent of core.metrics: angle from the trace, relative norm by hand.
    R = X[:3, :3].T @ X_true[:3, :3]
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    assert data["errors"]["rotation_rad"] == pytest.approx(angle, abs=1e-7)
    rel = np.linalg.norm(X[:3, 3] - X_true[:3, 3]) / np.linalg.norm(X_true[:3, 3])
    assert data["errors"]["translation_rel"] == pytest.approx(rel, rel=1e-12, abs=1e-15)


def test_json_schema(sim: Path) -> None:
    data = run(
        "solve", sim / "A.csv", sim / "B.csv", "--truth", sim / "truth.yaml", "--format", "json"
    )
    assert TOP_KEYS | {"errors"} <= set(data)
    assert METRIC_KEYS <= set(data["metrics"])
    assert set(data["errors"]) >= {"rotation_rad", "translation_rel"}
    X = np.array(data["X"])
    assert X.shape == (4, 4)
    np.testing.assert_array_equal(X[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(data["translation"], X[:3, 3])
    q = np.array(data["quaternion_xyzw"])
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    assert q[3] >= 0
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), X[:3, :3], atol=1e-15)
    np.testing.assert_allclose(
        se3.so3_exp(np.array(data["rotation_vector"])), X[:3, :3], atol=1e-15
    )
    assert set(data["convergence"]) == {"a", "b"}
    assert data["motions"]["construction"] == "given"
    assert data["inputs"]["a"]["kind"] == "motions"


def test_static_transform_publisher_argument_order(sim: Path) -> None:
    data = run(
        "solve",
        sim / "A.csv",
        sim / "B.csv",
        "--format",
        "json",
        "--hand-frame",
        "tool0",
        "--eye-frame",
        "camera",
    )
    values = [*data["translation"], *data["quaternion_xyzw"]]
    ros1 = data["static_transform_publisher"]["ros1"].split()
    assert ros1[:3] == ["rosrun", "tf2_ros", "static_transform_publisher"]
    assert [float(v) for v in ros1[3:10]] == values
    assert ros1[10:] == ["tool0", "camera"]
    ros2 = data["static_transform_publisher"]["ros2"].split()
    assert ros2[:4] == ["ros2", "run", "tf2_ros", "static_transform_publisher"]
    named = dict(zip(ros2[4::2], ros2[5::2], strict=True))
    assert [
        float(named[k]) for k in ("--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw")
    ] == values
    assert named["--frame-id"] == "tool0"
    assert named["--child-frame-id"] == "camera"
    assert data["frames"]["hand"] == "tool0"


def test_yaml_and_json_outputs_hold_the_same_content(sim: Path) -> None:
    args = ["solve", str(sim / "A.csv"), str(sim / "B.csv"), "--truth", str(sim / "truth.yaml")]
    as_yaml = CliRunner().invoke(cli, args)
    as_json = CliRunner().invoke(cli, [*args, "--format", "json"])
    assert as_yaml.exit_code == as_json.exit_code == 0
    assert not as_yaml.stdout.lstrip().startswith("{")
    assert yaml.safe_load(as_yaml.stdout) == json.loads(as_json.stdout)


@pytest.mark.parametrize(("name", "loader"), [("X.json", json.loads), ("X.yml", yaml.safe_load)])
def test_output_file_format_from_extension(sim: Path, tmp_path: Path, name: str, loader) -> None:
    out = tmp_path / name
    result = CliRunner().invoke(
        cli, ["solve", str(sim / "A.csv"), str(sim / "B.csv"), "-o", str(out)]
    )
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    assert loader(out.read_text())["method"] == "batch"
    assert [p.name for p in tmp_path.iterdir()] == [name]


# --------------------------------------------------------------------------- pose streams


def _pose_csv(path: Path, t: np.ndarray, poses: np.ndarray, header: bool = True) -> Path:
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    rows = np.column_stack([t, poses[:, :3, 3], q])
    lines = (["t,x,y,z,qx,qy,qz,qw"] if header else []) + [
        ",".join(f"{v:.17g}" for v in row) for row in rows
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _hand_eye_poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand poses P_i in base, eye poses Q_i = W P_i X in a world frame, and X."""
    rng = np.random.default_rng(seed)
    X = simulate.random_transform(rng)
    W = simulate.random_transform(rng, 2.0)
    P = se3.exp(rng.normal(scale=0.8, size=(n, 6)))
    Q = W @ P @ X
    return P, Q, X


def test_pose_csv_streams_reference_motions_are_exact(tmp_path: Path) -> None:
    P, Q, X = _hand_eye_poses(40, seed=3)
    t = np.arange(40) * 0.1
    a = _pose_csv(tmp_path / "hand.csv", t, P)
    b = _pose_csv(tmp_path / "eye.csv", t, Q, header=False)
    data = run("solve", a, b, "--method", "batch", "--motions", "reference", "--format", "json")
    assert data["inputs"]["a"]["kind"] == "poses"
    assert data["motions"]["construction"] == "reference"
    assert data["n_a"] == data["n_b"] == 39  # the reference itself is not a motion
    assert rotation_error(np.array(data["X"]), X) <= 1e-12
    assert translation_error(np.array(data["X"]), X) <= 1e-12


def test_invert_b_and_time_offset_recover_the_same_x(tmp_path: Path) -> None:
    P, Q, X = _hand_eye_poses(40, seed=4)
    t = np.arange(40) * 0.1
    a = _pose_csv(tmp_path / "hand.csv", t, P)
    # Target-in-camera poses (inverted) on a clock running 2.5 s ahead.
    b = _pose_csv(tmp_path / "target_in_camera.csv", t + 2.5, se3.inverse(Q))
    data = run(
        "solve",
        a,
        b,
        "--method",
        "batch",
        "--invert-b",
        "--time-offset",
        "-2.5",
        "--format",
        "json",
    )
    assert rotation_error(np.array(data["X"]), X) <= 1e-10
    assert translation_error(np.array(data["X"]), X) <= 1e-10
    assert data["inputs"]["b"]["inverted"] is True
    forgotten = CliRunner().invoke(
        cli,
        ["solve", str(a), str(b), "--method", "batch", "--time-offset", "-2.5", "--format", "json"],
    )
    # written in full, but unusable (the orientation check): exit status 3
    assert forgotten.exit_code == 3, forgotten.stderr
    without = json.loads(forgotten.stdout)
    assert without["verdict"] == "unusable"
    assert rotation_error(np.array(without["X"]), X) > 1e-3


def test_start_end_window_counts(tmp_path: Path) -> None:
    P, Q, _ = _hand_eye_poses(40, seed=5)
    t = np.arange(40) * 0.1
    a = _pose_csv(tmp_path / "hand.csv", t, P)
    b = _pose_csv(tmp_path / "eye.csv", t, Q)
    data = run(
        "solve", a, b, "--method", "batch", "--start", "0.95", "--end", "3.05", "--format", "json"
    )
    # Samples 1.0 .. 3.0 are 21 poses; the first one is the reference.
    assert data["n_a"] == data["n_b"] == 20
    assert data["motions"]["window"] == pytest.approx([1.0, 3.0])


def test_consecutive_motions(tmp_path: Path) -> None:
    P, Q, X = _hand_eye_poses(30, seed=6)
    t = np.arange(30) * 0.1
    a = _pose_csv(tmp_path / "hand.csv", t, P)
    b = _pose_csv(tmp_path / "eye.csv", t, Q)
    data = run("solve", a, b, "--method", "batch", "--motions", "consecutive", "--format", "json")
    assert data["motions"]["construction"] == "consecutive"
    assert data["n_a"] == 29
    assert rotation_error(np.array(data["X"]), X) <= 1e-10


def test_kronecker_pairs_by_time_and_reports_pairs(tmp_path: Path) -> None:
    # Hand at 10 Hz with a gap (4.0, 5.0); eye at 5 Hz, offset by 0.05 s.
    t_hand = np.round(np.arange(101) * 0.1, 10)
    t_hand = t_hand[(t_hand <= 4.0) | (t_hand >= 5.0)]
    t_eye = 0.05 + 0.2 * np.arange(50)
    rng = np.random.default_rng(8)
    X = simulate.random_transform(rng)
    twist = np.array([0.3, -0.2, 0.25, 0.1, 0.05, -0.1])

    def hand(t: np.ndarray) -> np.ndarray:  # a screw motion plus a wobble
        return se3.exp(t[:, None] * twist) @ se3.exp(
            0.5 * np.sin(t)[:, None] * np.array([1.0, 0, 0, 0, 0.2, 0])
        )

    a = _pose_csv(tmp_path / "hand.csv", t_hand, hand(t_hand))
    b = _pose_csv(tmp_path / "eye.csv", t_eye, hand(t_eye) @ X)
    data = run(
        "solve",
        a,
        b,
        "-m",
        "kronecker",
        "--max-dt",
        "0.06",
        "--motions",
        "reference",
        "--format",
        "json",
    )
    gap = (t_eye > 4.0) & (t_eye < 5.0)
    assert data["motions"]["pairs_dropped"] == int(gap.sum()) == 5
    assert data["motions"]["pairs"] == 45
    assert data["n_a"] == data["n_b"] == 44
    assert data["motions"]["max_dt"] == 0.06
    assert rotation_error(np.array(data["X"]), X) < 5e-3  # interpolation error only


def test_eye_to_hand_as_documented_in_conventions(tmp_path: Path) -> None:
    """docs/conventions.md: hand in base inverted, marker-in-camera inverted -> camera in base."""
    rng = np.random.default_rng(12)
    C = simulate.random_transform(rng, 2.0)  # camera in base (the unknown)
    Y = simulate.random_transform(rng, 0.5)  # marker in hand
    P = se3.exp(rng.normal(scale=0.8, size=(30, 6)))  # hand in base
    M = se3.inverse(C) @ P @ Y  # marker in camera, as a detector reports it
    t = np.arange(30) * 0.1
    a = _pose_csv(tmp_path / "hand_in_base.csv", t, P)
    b = _pose_csv(tmp_path / "marker_in_camera.csv", t, M)
    data = run("solve", a, b, "--method", "batch", "--invert-a", "--invert-b", "--format", "json")
    assert rotation_error(np.array(data["X"]), C) <= 1e-10
    assert translation_error(np.array(data["X"]), C) <= 1e-10
    plain = run(
        "solve", a, b, "--method", "batch", "--format", "json"
    )  # no inversion: marker in hand
    assert rotation_error(np.array(plain["X"]), Y) <= 1e-10
    assert translation_error(np.array(plain["X"]), Y) <= 1e-10


def test_uniform_motions_for_streams_with_dropped_frames(tmp_path: Path) -> None:
    """Hand at 50 Hz, eye at 30 Hz with 2 s of dropped frames: uniform resampling keeps the
    two motion distributions alike, reference-relative samples do not (docs/conventions.md)."""
    rng = np.random.default_rng(8)
    X = simulate.random_transform(rng)
    twist = np.array([0.3, -0.2, 0.25, 0.1, 0.05, -0.1])
    wobble = np.array([1.0, 0, 0, 0, 0.2, 0])

    def hand(t: np.ndarray) -> np.ndarray:
        return se3.exp(np.sin(0.7 * t)[:, None] * twist) @ se3.exp(
            0.5 * np.sin(1.3 * t)[:, None] * wobble
        )

    t_hand = np.arange(0, 20, 0.02)
    t_eye = np.arange(0.01, 20, 1 / 30)
    t_eye = np.delete(t_eye, np.arange(100, 160))
    a = _pose_csv(tmp_path / "hand.csv", t_hand, hand(t_hand))
    b = _pose_csv(tmp_path / "eye.csv", t_eye, hand(t_eye) @ X)
    uniform = run("solve", a, b, "--method", "batch", "--motions", "uniform", "--format", "json")
    assert uniform["motions"]["construction"] == "uniform"
    assert uniform["motions"]["support_segments"] == 2
    assert rotation_error(np.array(uniform["X"]), X) < 2e-3
    assert translation_error(np.array(uniform["X"]), X) < 5e-3
    reference = run(
        "solve", a, b, "--method", "batch", "--motions", "reference", "--format", "json"
    )
    assert rotation_error(np.array(reference["X"]), X) > 1e-2

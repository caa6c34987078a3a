"""Issue 16: figures of the user's data, the setup in words, one file for both streams,
units, inspect for calibration, progress, and output for the next tool (TUM, rejected)."""

from __future__ import annotations

import io
import math
import re
import shlex
import shutil
import struct
import subprocess
import sys
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))

import rigfixtures as rig

from axxb_cli import figures
from axxb_cli.calibration import calibrate
from axxb_cli.cli.main import cli
from axxb_cli.io.reader import read_stream

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
A_FLAGS = ["--a-frames", "base_link:tool0", "--b-topic", "/target_pose"]


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def rotation_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Independent: scipy's angle of R1^T R2 in degrees."""
    return float(np.degrees(Rotation.from_matrix(R1.T @ R2).magnitude()))


@pytest.fixture(scope="module")
def rigs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    base = tmp_path_factory.mktemp("rig")
    out: dict[str, object] = {}
    for setup in ("eye-in-hand", "eye-to-hand"):
        path = base / f"{setup}.bag"
        out[setup] = (path, rig.write_rig(path, setup))
    return out


def run(args: list[str], code: int = 0) -> SimpleNamespace:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == code, (result.output, result.stderr, result.exception)
    return SimpleNamespace(stdout=result.stdout, stderr=result.stderr)


def solve_yaml(args: list[str], code: int = 0) -> dict:
    return yaml.safe_load(run(["solve", *args], code=code).stdout)


# --------------------------------------------------------------------------- setup


@pytest.mark.parametrize(
    ("setup", "raw"),
    [("eye-in-hand", ["--invert-b"]), ("eye-to-hand", ["--invert-a", "--invert-b"])],
)
def test_setup_flags_equal_the_inversions_and_name_x_and_y(rigs, setup, raw):
    path, truth = rigs[setup]
    common = [path, *A_FLAGS, "--bootstrap", "0"]
    words = run(["solve", *common, "--setup", setup, "--b-measures", "target"])
    inverted = solve_yaml([*common, *raw])
    doc = yaml.safe_load(words.stdout)
    assert np.array_equal(np.array(doc["X"]), np.array(inverted["X"]))
    X = np.array(doc["X"])
    # and it is the simulated X: camera in the hand (eye-in-hand) or in the base
    assert rotation_deg(X[:3, :3], truth["X"][:3, :3]) < 0.5
    assert np.linalg.norm(X[:3, 3] - truth["X"][:3, 3]) < 0.005
    meaning = doc["meaning"]
    assert meaning["setup"] == setup and meaning["b_measures"] == "target"
    if setup == "eye-in-hand":
        assert "camera (camera_optical) in the hand (tool0)" in meaning["X"]
        assert "robot base (base_link)" in meaning["Y"]
    else:
        assert "camera (camera_optical) in the robot base (base_link)" in meaning["X"]
        assert "in the hand (tool0)" in meaning["Y"]
    assert f"X: {meaning['X']}" in words.stderr


def test_without_the_inversion_x_is_not_the_camera(rigs):
    """The test above can fail: the detector's stream taken as the camera's pose."""
    path, truth = rigs["eye-in-hand"]
    doc = solve_yaml(
        [path, *A_FLAGS, "--bootstrap", "0", "--setup", "eye-in-hand", "--b-measures", "eye"],
        code=3,  # the orientation check's verdict: unusable (the answer is still written)
    )
    assert doc["verdict"] == "unusable"
    X = np.array(doc["X"])
    assert rotation_deg(X[:3, :3], truth["X"][:3, :3]) > 5.0


def test_setup_usage_errors_name_the_fix(rigs):
    path, _ = rigs["eye-in-hand"]
    result = run(["solve", path, *A_FLAGS, "--setup", "eye-in-hand"], code=1)
    assert "--b-measures" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    result = run(
        ["solve", path, *A_FLAGS, "--setup", "eye-to-hand", "--b-measures", "target", "--invert-b"],
        code=1,
    )
    assert "leave out --invert-a / --invert-b" in result.stderr


def test_setup_options_resolve_in_the_library():
    from axxb_cli.errors import UsageError
    from axxb_cli.options import CalibrationOptions

    opts = CalibrationOptions(setup="eye-to-hand", b_measures="eye")
    assert (opts.invert_a, opts.invert_b) == (True, False)
    assert opts.replace(method="batch2").invert_a  # replace keeps it consistent
    with pytest.raises(UsageError):
        CalibrationOptions(b_measures="target")


# --------------------------------------------------------------------------- one file


def test_one_file_equals_two_files(rigs):
    path, _ = rigs["eye-in-hand"]
    flags = [*A_FLAGS, "--bootstrap", "10", "--setup", "eye-in-hand", "--b-measures", "target"]
    one = solve_yaml([path, *flags])
    two = solve_yaml([path, path, *flags])
    assert one["X"] == two["X"]
    assert one["uncertainty"] == two["uncertainty"]
    result = run(["solve", path, "--a-frames", "base_link:tool0"], code=2)
    assert "--b-topic" in result.stderr


def test_compare_with_one_file(rigs):
    path, _ = rigs["eye-in-hand"]
    flags = [*A_FLAGS, "--methods", "batch,kronecker", "--invert-b"]
    one = run(["compare", path, *flags]).stdout
    two = run(["compare", path, path, *flags]).stdout
    # equal but for the side-by-side table's timing column
    timing = re.compile(r"\s+[0-9.]+\s*$", re.M)
    assert timing.sub("", one) == timing.sub("", two)


# --------------------------------------------------------------------------- units


def test_truth_in_degrees_and_absolute_translation():
    doc = solve_yaml(
        [SAMPLE / "A.csv", SAMPLE / "B.csv", "--truth", SAMPLE / "truth.yaml", "--method", "batch2"]
    )
    X = np.array(doc["X"])
    X_true = np.array(yaml.safe_load((SAMPLE / "truth.yaml").read_text())["X"])
    errors = doc["errors"]
    assert errors["rotation_deg"] == pytest.approx(
        rotation_deg(X[:3, :3], X_true[:3, :3]), rel=1e-6, abs=1e-9
    )
    absolute = float(np.sqrt(((X[:3, 3] - X_true[:3, 3]) ** 2).sum()))
    assert absolute > 1e-3  # batch2 is off on this data: the check has teeth
    assert errors["translation"] == pytest.approx(absolute, rel=1e-12)
    assert errors["translation_rel"] == pytest.approx(
        absolute / np.linalg.norm(X_true[:3, 3]), rel=1e-12
    )


def test_compare_tables_in_degrees_and_the_named_unit():
    out = run(
        [
            "compare",
            SAMPLE / "A.csv",
            SAMPLE / "B.csv",
            "--truth",
            SAMPLE / "truth.yaml",
            "--methods",
            "batch,kronecker",
            "--unit",
            "mm",
        ]
    ).stdout
    assert "rot. resid (deg)" in out and "trans. err (mm)" in out and "(rad)" not in out
    line = next(row for row in out.splitlines() if row.startswith("kronecker"))
    doc = yaml.safe_load(
        run(
            [
                "solve",
                SAMPLE / "A.csv",
                SAMPLE / "B.csv",
                "--truth",
                SAMPLE / "truth.yaml",
                "--method",
                "kronecker",
            ]
        ).stdout
    )
    resid_deg = math.degrees(doc["metrics"]["rotation_residual_rad"])
    assert f"{resid_deg:.4g}" in line.split()
    assert f"{doc['errors']['translation']:.4g}" in line.split()


def test_uncertainty_line_names_the_unit(rigs):
    path, _ = rigs["eye-in-hand"]
    result = run(["solve", path, *A_FLAGS, "--invert-b", "--bootstrap", "10", "--unit", "m"])
    line = next(x for x in result.stderr.splitlines() if "uncertainty" in x)
    assert re.search(r"translation [0-9.e-]+ m std \(p95 [0-9.e-]+ m\)", line), line
    assert yaml.safe_load(result.stdout)["unit"] == "m"


# --------------------------------------------------------------------------- figure data


def _exact_pairs(n: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rig.make_transform(rng.normal(size=3), rng.normal(size=3))
    Y = rig.make_transform(rng.normal(size=3), rng.normal(size=3))
    P = np.stack([rig.make_transform(rng.normal(size=3), rng.normal(size=3)) for _ in range(n)])
    Q = np.linalg.inv(Y) @ P @ X  # P X Q^-1 = Y
    return X, Y, P, Q


def test_estimate_y_and_residuals_by_value():
    X, Y, P, Q = _exact_pairs()
    np.testing.assert_allclose(figures.estimate_y(X, P, Q), Y, atol=1e-12)
    rot, trans = figures.residuals(X, Y, P, Q)
    assert rot.max() < 1e-6 and trans.max() < 1e-12
    # one hand pose turned by 2 deg about its own z and moved 3 cm: exactly that residual
    bad = P.copy()
    bad[5] = bad[5] @ rig.make_transform([0, 0, math.radians(2.0)], [0.0, 0.0, 0.0])
    bad[5, :3, 3] += [0.03, 0.0, 0.0]
    rot, trans = figures.residuals(X, Y, bad, Q)
    assert rot[5] == pytest.approx(2.0, abs=1e-9) and trans[5] == pytest.approx(0.03, abs=1e-12)
    assert np.delete(rot, 5).max() < 1e-6
    eye = figures.eye_as_hand(X, Y, Q)
    np.testing.assert_allclose(eye, P, atol=1e-10)


def test_bootstrap_methods_and_angle_panels_by_value():
    X = rig.make_transform([0.3, 0.1, -0.2], [1.0, 2.0, 3.0])
    turns = [0.5, 1.0, 2.0]
    samples = np.stack([X @ rig.make_transform([0, math.radians(d), 0], [0, 0, 0]) for d in turns])
    samples[:, :3, 3] += np.array([[0.01, 0, 0], [0, -0.02, 0], [0, 0, 0.03]])
    spread = SimpleNamespace(
        samples=samples,
        rotation_percentiles_deg={50.0: 1.0, 95.0: 1.9},
        translation_percentiles={50.0: 0.02, 95.0: 0.029},
        n_resamples=3,
        scheme="blocks",
    )
    panel = figures.bootstrap_panel(X, spread)
    np.testing.assert_allclose(panel.rotation_deg, turns, atol=1e-9)
    np.testing.assert_allclose(np.diag(panel.translation), [0.01, -0.02, 0.03], atol=1e-12)
    assert panel.rotation_percentiles_deg[95.0] == 1.9
    other = X @ rig.make_transform([math.radians(3.0), 0, 0], [0.0, 0.0, 0.0])
    other[:3, 3] += [0.0, 0.004, 0.0]
    methods = figures.methods_panel({"batch": X, "kronecker": other}, "batch")
    np.testing.assert_allclose(methods.rotation_deg, [0.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(methods.translation, [0.0, 0.004], atol=1e-12)
    A = np.stack([rig.make_transform([0, 0, math.radians(a)], [0, 0, 0]) for a in (10, 20)])
    angles = figures.angle_panel(A, A[::-1])
    np.testing.assert_allclose(angles.a_deg, [10, 20], atol=1e-9)
    np.testing.assert_allclose(angles.b_deg, [20, 10], atol=1e-9)


@pytest.fixture(scope="module")
def outlier_calibration(rigs, tmp_path_factory):
    """The eye-in-hand rig with one detection replaced by a wrong pose."""
    from axxb_cli.io.logwriters import DynamicTransform, write_log

    path, _ = rigs["eye-in-hand"]
    arm = read_stream(path, frames="base_link:tool0")
    cam = read_stream(path, topic="/target_pose")
    k = 300
    poses = cam.poses.copy()
    poses[k] = poses[k] @ rig.make_transform([0.0, 0.0, math.radians(25.0)], [0.1, 0, 0])
    out = tmp_path_factory.mktemp("outlier") / "outlier.bag"
    write_log(
        out,
        {"/target_pose": cam.replace(poses=poses)},
        "bag",
        frame_id="camera_optical",
        tf=[DynamicTransform("base_link", "tool0", arm)],
    )
    a = read_stream(out, frames="base_link:tool0")
    b = read_stream(out, topic="/target_pose")
    cal = calibrate(a, b, bootstrap=20, setup="eye-in-hand", b_measures="target")
    return cal, float(cam.t[k])


def test_rejected_poses_in_the_output_and_the_residual_panel(outlier_calibration):
    cal, stamp = outlier_calibration
    assert cal.rejected["b"] == [stamp]
    doc = cal.to_dict()
    assert doc["robust"]["b"]["rejected_t"] == [stamp]
    data = figures.solve_figure(cal)
    panel = data.residuals
    assert panel is not None and panel.rejected_stream == ["b"]
    offset = cal.sections["sync"]["offset_s"]
    assert offset == pytest.approx(rig.CLOCK_OFFSET, abs=2e-3)
    assert panel.rejected_t[0] == pytest.approx(stamp + offset, abs=1e-12)
    # the wrong detection is 25 deg off; the kept pairs are within a degree
    assert panel.rejected_rotation_deg[0] == pytest.approx(25.0, abs=1.5)
    assert panel.rotation_deg.max() < 1.0
    # sync panel: the chosen offset is the estimate, the correlation peaks there
    sync = data.sync
    assert sync is not None and sync.applied
    assert sync.chosen == pytest.approx(rig.CLOCK_OFFSET, abs=2e-3)
    peak = sync.offsets[int(np.argmax(sync.correlation))]
    assert peak == pytest.approx(rig.CLOCK_OFFSET, abs=0.02)
    assert sync.runner_up is not None and abs(sync.runner_up - sync.chosen) > 0.5
    both = ~np.isnan(sync.speed_a) & ~np.isnan(sync.speed_b)
    assert np.median(np.abs(sync.speed_a[both] - sync.speed_b[both])) < 0.01
    # trajectories: the mapped eye stream lies on the hand's path
    traj = data.trajectory
    assert traj is not None
    gaps = np.linalg.norm(traj.eye[:, None, :] - traj.hand[None, ::5, :], axis=2).min(axis=1)
    assert np.median(gaps) < 0.01


# --------------------------------------------------------------------------- --plot


def _assert_png(path: Path) -> None:
    data = path.read_bytes()
    width, height = png_size(data)
    assert width >= 800 and height >= 400 and len(data) > 20_000


def test_plot_solve_and_compare_on_a_recording(rigs, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "TkAgg")  # a GUI backend asked for: still headless
    path, _ = rigs["eye-in-hand"]
    flags = [*A_FLAGS, "--setup", "eye-in-hand", "--b-measures", "target"]
    run(["solve", path, *flags, "--bootstrap", "20", "--plot", tmp_path / "solve.png"])
    _assert_png(tmp_path / "solve.png")
    result = run(
        [
            "compare",
            path,
            *flags,
            "--methods",
            "batch,kronecker",
            "--plot",
            tmp_path / "compare.svg",
        ]
    )
    assert (tmp_path / "compare.svg").read_text().lstrip().startswith("<?xml")
    assert f"wrote {tmp_path / 'compare.svg'}" in result.stderr


def test_plot_on_motion_files_leaves_out_the_timed_panels(tmp_path):
    from axxb_cli.io.reader import read_stream as read

    run(["solve", SAMPLE / "A.csv", SAMPLE / "B.csv", "--plot", tmp_path / "m.png"])
    _assert_png(tmp_path / "m.png")
    run(["compare", SAMPLE / "A.csv", SAMPLE / "B.csv", "--plot", tmp_path / "c.png"])
    _assert_png(tmp_path / "c.png")
    cal = calibrate(read(SAMPLE / "A.csv"), read(SAMPLE / "B.csv"))
    data = figures.solve_figure(cal)
    assert data.sync is None and data.residuals is None and data.trajectory is None
    assert any("carry no times" in note for note in data.notes)
    assert data.angles is not None


def test_plot_needs_a_known_extension(rigs, tmp_path):
    result = run(
        ["solve", SAMPLE / "A.csv", SAMPLE / "B.csv", "--plot", tmp_path / "x.jpg"], code=1
    )
    assert ".png, .pdf or .svg" in result.stderr
    assert not (tmp_path / "x.jpg").exists()


def test_help_does_not_import_matplotlib():
    code = (
        "import sys\nfrom axxb_cli.cli.main import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print('matplotlib' in sys.modules, 'numpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False False"


# --------------------------------------------------------------------------- TUM


def test_save_trajectories_for_evo(rigs, tmp_path):
    from axxb_cli.core.interpolate import interpolate_poses
    from axxb_cli.io.tum import read_tum

    path, truth = rigs["eye-in-hand"]
    run(
        [
            "solve",
            path,
            *A_FLAGS,
            "--setup",
            "eye-in-hand",
            "--b-measures",
            "target",
            "--bootstrap",
            "0",
            "--save-trajectories",
            tmp_path / "traj",
        ]
    )
    t_hand, hand = read_tum(tmp_path / "traj" / "hand.tum")
    arm = read_stream(path, frames="base_link:tool0")
    np.testing.assert_array_equal(t_hand, arm.t)
    np.testing.assert_allclose(hand, arm.poses, atol=1e-12)
    t_eye, eye = read_tum(tmp_path / "traj" / "eye_as_hand.tum")
    cam = read_stream(path, topic="/target_pose")
    np.testing.assert_allclose(t_eye, cam.t + rig.CLOCK_OFFSET, atol=2e-3)
    inside = (t_eye > t_hand[0]) & (t_eye < t_hand[-1])
    at = interpolate_poses(t_hand, hand, t_eye[inside])
    assert np.median(np.linalg.norm(eye[inside, :3, 3] - at[:, :3, 3], axis=1)) < 0.002
    # eye.tum: the camera in the base = hand pose times X
    _, camera = read_tum(tmp_path / "traj" / "eye.tum")
    expected = (at @ truth["X"])[:, :3, 3]
    assert np.median(np.linalg.norm(camera[inside, :3, 3] - expected, axis=1)) < 0.003


# --------------------------------------------------------------------------- inspect


def test_inspect_for_calibration_and_the_suggested_command_solves(rigs):
    path, truth = rigs["eye-in-hand"]
    out = run(["inspect", path]).stdout
    row = next(
        x for x in out.splitlines() if x.startswith("/target_pose") and "camera_optical" in x
    )
    assert "30 Hz" in row and "2 (1.33 s, longest 0.833 s)" in row
    assert "--a-topic /target_pose | --b-topic /target_pose" in row
    assert "TF chain for A: base_link:tool0: 1200 poses, 50 Hz median, gaps none" in out
    assert "world" in out and "base_link  (static)" in out and "tool0  (dynamic" in out
    command = next(x for x in out.splitlines() if x.startswith("suggested: "))
    args = shlex.split(command.removeprefix("suggested: "))
    assert args[:2] == ["axxb", "solve"]
    assert "--b-measures" in args and args[args.index("--b-measures") + 1] == "target"
    doc = solve_yaml([*args[2:], "--bootstrap", "0"])
    X = np.array(doc["X"])
    assert rotation_deg(X[:3, :3], truth["X"][:3, :3]) < 0.5


def test_suggest_a_frames_prefers_the_tool():
    from axxb_cli.cli.inspect_cmd import suggest_a_frames

    def edge(parent: str, child: str, static: bool) -> dict:
        return {"parent": parent, "child": child, "static": static}

    tf = {
        "edges": [
            edge("world", "base_link", True),
            edge("base_link", "link1", False),
            edge("link1", "link2", False),
            edge("link2", "tool0", True),
            edge("link2", "camera_link", True),
            edge("odom", "base_footprint", False),
        ]
    }
    assert suggest_a_frames(tf) == "base_link:tool0"
    assert suggest_a_frames({"edges": [edge("a", "b", True)]}) is None


# --------------------------------------------------------------------------- progress


def test_progress_only_on_terminals(rigs, tmp_path):
    from axxb_cli.cli import progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    sink = progress.Counter("bootstrap", 3, stream=Tty())
    for _ in range(3):
        sink(1)
    sink.close()
    assert "bootstrap 3/3" in sink.stream.getvalue()
    assert not progress.interactive(io.StringIO())
    path, _ = rigs["eye-in-hand"]
    flags = [path, *A_FLAGS, "--invert-b", "--bootstrap", "5", "-o", tmp_path / "X.yaml"]
    loud = run(["solve", *flags])
    assert "clock offset" in loud.stderr and "\r" not in loud.stderr  # notes, no progress
    assert run(["solve", *flags, "--quiet"]).stderr == ""
    assert yaml.safe_load((tmp_path / "X.yaml").read_text())["X"]


# --------------------------------------------------------------------------- README


def test_readme_quick_start_plot_command_runs(tmp_path):
    dependencies = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("matplotlib") for d in dependencies["dependencies"])
    readme = (ROOT / "README.md").read_text()
    line = next(x for x in readme.splitlines() if x.startswith("pip install . && axxb"))
    command = line.removeprefix("pip install . && ")
    assert "--plot" in command
    shutil.copytree(SAMPLE, tmp_path / "sample_data")
    args = shlex.split(command)
    assert args[0] == "axxb"
    result = subprocess.run(
        [sys.executable, "-c", "from axxb_cli.cli.main import main; main()", *args[1:]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
    )
    assert result.returncode == 0, result.stderr
    plot = args[args.index("--plot") + 1]
    _assert_png(tmp_path / plot)


def test_library_y_is_used_in_either_convention_and_checked():
    X, Y, P, Q = _exact_pairs(seed=4)
    for given, expected in ((Y, Y), (np.linalg.inv(Y), Y)):
        cal = SimpleNamespace(X=X, Y=given)
        np.testing.assert_allclose(
            figures.calibration_y(cal, P[:, 0, 0], P, Q), expected, atol=1e-9
        )
    wrong = SimpleNamespace(X=X, Y=rig.make_transform([1.0, 0, 0], [0, 0, 0]))
    np.testing.assert_allclose(figures.calibration_y(wrong, P[:, 0, 0], P, Q), Y, atol=1e-9)


def test_sync_panel_without_an_estimate_marks_nothing(rigs):
    path, _ = rigs["eye-in-hand"]
    a = read_stream(path, frames="base_link:tool0")
    b = read_stream(path, topic="/target_pose")
    cal = calibrate(a, b, invert_b=True, bootstrap=0, sync="off")
    data = figures.solve_figure(cal)
    assert data.sync is not None and data.sync.chosen is None and data.sync.runner_up is None
    assert any(note.startswith("sync off") for note in data.notes)
    # the curve itself still peaks at the true offset: the user can see the sync is needed
    peak = data.sync.offsets[int(np.argmax(data.sync.correlation))]
    assert peak == pytest.approx(rig.CLOCK_OFFSET, abs=0.02)


def test_inspect_on_mcap_suggests_the_same(tmp_path):
    path = tmp_path / "run.mcap"
    rig.write_rig(path, "eye-to-hand", fmt="mcap")
    out = run(["inspect", path]).stdout
    assert "camera_optical" in out and "2 (1.33 s, longest 0.833 s)" in out
    assert (
        f"suggested: axxb solve {path} --a-frames base_link:tool0 --b-topic /target_pose "
        "--setup eye-in-hand --b-measures target"
    ) in out
    assert "use --setup eye-to-hand if the camera is fixed" in out


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_y_is_what_the_words_say(rigs, setup):
    """Y: the target in the base (eye-in-hand), the marker in the hand (eye-to-hand)."""
    path, truth = rigs[setup]
    a = read_stream(path, frames="base_link:tool0")
    b = read_stream(path, topic="/target_pose")
    cal = calibrate(a, b, setup=setup, b_measures="target", bootstrap=0)
    Y = figures.aligned(cal).Y
    assert rotation_deg(Y[:3, :3], truth["Y"][:3, :3]) < 0.5
    assert np.linalg.norm(Y[:3, 3] - truth["Y"][:3, 3]) < 0.01

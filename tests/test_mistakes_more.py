"""The remaining silent mistakes and bad-input defects of issue 14 (the adversarial pass).

Quaternions read in the wrong component order, the exit status of an unusable answer, a
stream that does not move, a NaN position in TF, absurd magnitudes in logs, Ctrl-C during
start-up, option names in core messages, two camera topics in ``inspect``, and orientation
hints that name the setup-level options the user gave. Realistic recordings from
:mod:`recordings` (fixtures ``realistic_logs`` / ``realistic_streams``).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from recordings import HAND_FRAMES
from reliability_common import assert_cli_error, run_cli
from scipy.spatial.transform import Rotation

from axxb_cli import calibrate
from axxb_cli.core import se3
from axxb_cli.core.orientation import QUAT_MISTAKE_RATIO
from axxb_cli.core.stream import PoseStream
from axxb_cli.io.logwriters import DynamicTransform, write_log
from axxb_cli.io.writers import write_stream_csv


def x_error_deg(X: np.ndarray, truth: np.ndarray) -> float:
    E = se3.inverse(truth) @ X
    return math.degrees(float(se3.rotation_angle(E[None, :3, :3])[0]))


def write_wxyz_csv(path: Path, stream: PoseStream) -> Path:
    """``t x y z qw qx qy qz`` rows without a header (a scalar-first exporter)."""
    q = Rotation.from_matrix(stream.poses[:, :3, :3]).as_quat()  # x y z w
    table = np.column_stack([stream.t, stream.poses[:, :3, 3], q[:, 3], q[:, :3]])
    path.write_text("\n".join(" ".join(f"{v:.17g}" for v in row) for row in table) + "\n")
    return path


# --------------------------------------------------------------------------- quaternion order


@pytest.fixture(scope="module")
def csv_recording(
    realistic_logs: dict[str, Any], realistic_streams: dict[str, Any], tmp_path_factory: Any
) -> dict[str, Any]:
    """The bag's hand (xyzw CSV with header) and eye-in-hand camera, as xyzw and as wxyz
    CSV files without a header."""
    directory = tmp_path_factory.mktemp("quat")
    streams = realistic_streams["bag"]
    return {
        "rec": realistic_logs["bag"]["eye_in_hand"],
        "hand": write_stream_csv(directory / "hand.csv", streams["hand"]),
        "hand_wxyz": write_wxyz_csv(directory / "hand_wxyz.txt", streams["hand"]),
        "eye_xyzw": write_stream_csv(directory / "eye.csv", streams["eye_in_hand"]),
        "eye_wxyz": write_wxyz_csv(directory / "eye_wxyz.txt", streams["eye_in_hand"]),
    }


def _solve_json(*args: object) -> tuple[Any, dict[str, Any]]:
    result = run_cli("solve", *args, "--bootstrap", "0", "--format", "json")
    assert "Traceback" not in result.stderr, result.stderr
    return result, json.loads(result.stdout)


def test_wrong_quaternion_order_names_the_per_stream_flag(csv_recording: dict[str, Any]) -> None:
    rec = csv_recording["rec"]
    result, data = _solve_json(csv_recording["hand"], csv_recording["eye_wxyz"], "--invert-b")
    # the answer is written in full, and the exit status says it is unusable
    assert result.exit_code == 3, result.stderr
    assert x_error_deg(np.asarray(data["X"]), rec.X) > 20.0  # the mistake is real
    assert data["verdict"] == "unusable"
    [reason] = [r["reason"] for r in data["verdict_reasons"] if r["check"] == "orientation"]
    # only B is misread and A is a CSV too: --quat-order would break A
    assert "read with --b-quat-order wxyz" in reason
    assert "stored w x y z but was read as x y z w" in reason
    assert "--invert" not in reason.split("read with")[1]  # no inversion is to be changed
    section = data["orientation"]["quat_order"]
    assert section["best"] == {"a": None, "b": "wxyz"}
    # both residuals are given, and they differ by more than the threshold
    fixed, as_read = section["translation_residual"], section["translation_residual_as_read"]
    assert as_read > QUAT_MISTAKE_RATIO * fixed
    assert (
        f"{100 * fixed:.1f} % of the motions' translation against {100 * as_read:.1f} %" in reason
    )
    assert "axxb: verdict unusable: exit status 3" in result.stderr

    # the named fix gives the right X, without the warning
    fixed_run, fixed_data = _solve_json(
        csv_recording["hand"], csv_recording["eye_wxyz"], "--invert-b", "--b-quat-order", "wxyz"
    )
    assert fixed_run.exit_code == 0, fixed_run.stderr
    assert "quat_order" not in fixed_data["orientation"]
    assert x_error_deg(np.asarray(fixed_data["X"]), rec.X) < 1.0
    assert fixed_data["verdict"] != "unusable"


def test_wrong_quaternion_order_of_a_alone_names_quat_order(
    csv_recording: dict[str, Any], realistic_logs: dict[str, Any]
) -> None:
    """A from a CSV in w x y z, B from the bag: --quat-order touches only the CSV."""
    rec = realistic_logs["bag"]["eye_in_hand"]
    result, data = _solve_json(
        csv_recording["hand_wxyz"], rec.path, "--b-topic", rec.topic, "--invert-b"
    )
    assert result.exit_code == 3, result.stderr
    [reason] = [r["reason"] for r in data["verdict_reasons"] if r["check"] == "orientation"]
    assert "A (" in reason and "read with --quat-order wxyz" in reason
    assert "quat_order='wxyz'" in reason  # the library's spelling too
    assert data["orientation"]["quat_order"]["best"] == {"a": "wxyz", "b": None}
    fixed_run, fixed_data = _solve_json(
        csv_recording["hand_wxyz"], rec.path, "--b-topic", rec.topic, "--invert-b",
        "--quat-order", "wxyz",
    )  # fmt: skip
    assert fixed_run.exit_code == 0, fixed_run.stderr
    assert x_error_deg(np.asarray(fixed_data["X"]), rec.X) < 1.0


def test_right_quaternion_order_raises_no_quat_warning(csv_recording: dict[str, Any]) -> None:
    rec = csv_recording["rec"]
    result, data = _solve_json(csv_recording["hand"], csv_recording["eye_xyzw"], "--invert-b")
    assert result.exit_code == 0, result.stderr
    assert "quat_order" not in data["orientation"]
    assert not any("component order" in w for w in data["warnings"])
    assert x_error_deg(np.asarray(data["X"]), rec.X) < 1.0


# --------------------------------------------------------------------------- --fail-on


def test_fail_on_exit_status(csv_recording: dict[str, Any], tmp_path: Path) -> None:
    """An unusable answer: exit 3 by default, the output still written in full; 0 with
    --fail-on never; a doubtful-or-better answer exits 0 unless --fail-on doubtful."""
    hand, eye = csv_recording["hand"], csv_recording["eye_xyzw"]
    out = tmp_path / "X.json"
    # forgotten --invert-b: unusable
    refused = run_cli("solve", hand, eye, "--bootstrap", "0", "-o", out)
    assert refused.exit_code == 3, refused.stderr
    written = json.loads(out.read_text())
    assert written["verdict"] == "unusable" and len(written["X"]) == 4
    # the forgotten inversion (not the quaternion order, which is right here) is named
    [reason] = [r["reason"] for r in written["verdict_reasons"] if r["check"] == "orientation"]
    assert "add --invert-b (invert_b=True) fits far better" in reason
    assert "quat_order" not in written["orientation"]
    kept = run_cli("solve", hand, eye, "--bootstrap", "0", "--fail-on", "never", "--format", "json")
    assert kept.exit_code == 0, kept.stderr
    assert json.loads(kept.stdout)["verdict"] == "unusable"
    assert "exit status" not in kept.stderr
    good = run_cli("solve", hand, eye, "--invert-b", "--bootstrap", "0", "--format", "json")
    verdict = json.loads(good.stdout)["verdict"]
    assert good.exit_code == 0, good.stderr
    strict = run_cli("solve", hand, eye, "--invert-b", "--bootstrap", "0", "--fail-on", "doubtful")
    assert strict.exit_code == (3 if verdict == "doubtful" else 0), strict.stderr
    assert run_cli("solve", hand, eye, "--fail-on", "sometimes").exit_code == 2


def test_readme_main_command_exits_0(tmp_path: Path) -> None:
    repo = Path(__file__).resolve().parent.parent
    data = repo / "sample_data"
    result = run_cli(
        "solve", data / "A.csv", data / "B.csv", "--truth", data / "truth.yaml",
        "-o", tmp_path / "X.yaml",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr


def test_library_calibrate_returns_the_verdict_without_raising(
    realistic_streams: dict[str, Any],
) -> None:
    streams = realistic_streams["bag"]
    cal = calibrate(streams["hand"], streams["eye_in_hand"], bootstrap=0)
    assert cal.verdict == "unusable"  # --invert-b forgotten; no exception, no exit


# --------------------------------------------------------------------------- a still stream


def test_a_stream_that_does_not_move_is_named(
    realistic_logs: dict[str, Any], realistic_streams: dict[str, Any], tmp_path: Path
) -> None:
    """B a static detection (a marker nobody moves, the detector's noise only): not "0
    motions, record more" but which stream does not move, its ranges, and what to check."""
    rec = realistic_logs["bag"]["eye_in_hand"]
    eye = realistic_streams["bag"]["eye_in_hand"]
    rng = np.random.default_rng(3)
    still = np.repeat(eye.poses[:1], len(eye), axis=0)
    noise = Rotation.from_rotvec(rng.normal(scale=np.radians(0.05), size=(len(eye), 3)))
    still[:, :3, :3] = still[:, :3, :3] @ noise.as_matrix()
    static = write_stream_csv(tmp_path / "static.csv", PoseStream(eye.t, still))
    for method in ("auto", "batch", "kronecker"):
        result = run_cli(
            "solve", rec.path, static, "--a-frames", HAND_FRAMES, "--invert-b", "-m", method,
            "--bootstrap", "0",
        )  # fmt: skip
        message = assert_cli_error(result, 1, "stream B does not move", str(static))
        assert f"axxb inspect {static}" in message
        assert "record more" not in message
        # the ranges: B within the noise, A the arm's
        turn = float(message.split("turns by ")[1].split(" deg")[0])
        assert 0.05 < turn < 1.0
        assert f"while A ({rec.path} [{HAND_FRAMES}]) turns by" in message


# --------------------------------------------------------------------------- logs: bad values


def _bag_with(tmp_path: Path, name: str, position: np.ndarray, tf: bool) -> Path:
    """A small bag whose pose topic (or TF edge) has ``position`` at message 7."""
    t = 100.0 + np.arange(20) * 0.1
    poses = np.repeat(np.eye(4)[None], 20, axis=0)
    poses[:, :3, :3] = Rotation.from_rotvec(np.outer(np.arange(20), [0.01, 0.02, 0.0])).as_matrix()
    poses[7, :3, 3] = position
    stream = PoseStream(t, poses)
    path = tmp_path / name
    if tf:
        write_log(path, {}, "bag", tf=[DynamicTransform("base_link", "tool0", stream)])
    else:
        write_log(path, {"/pose": stream}, "bag")
    return path


@pytest.mark.parametrize("tf", [False, True])
def test_nan_position_names_the_field_topic_and_stamp(tmp_path: Path, tf: bool) -> None:
    path = _bag_with(tmp_path, "nan.bag", np.array([0.0, math.nan, 0.0]), tf)
    args = ["--frames", HAND_FRAMES] if tf else ["--topic", "/pose"]
    result = run_cli("export", path, *args, "-o", tmp_path / "out.csv")
    field = "transform.translation.y" if tf else "position.y"
    message = assert_cli_error(result, 1, f"has a non-finite {field} (nan)", "stamp 100.7")
    assert "quaternion" not in message
    if tf:
        assert "/tf" in message and "base_link -> tool0" in message


@pytest.mark.parametrize("tf", [False, True])
def test_absurd_position_in_a_log_is_refused(tmp_path: Path, tf: bool) -> None:
    path = _bag_with(tmp_path, "far.bag", np.array([1e300, 0.0, 0.0]), tf)
    args = ["--frames", HAND_FRAMES] if tf else ["--topic", "/pose"]
    result = run_cli("export", path, *args, "-o", tmp_path / "out.csv")
    message = assert_cli_error(result, 1, "1e+300", "beyond 1e+12")
    assert str(path) in message
    assert not (tmp_path / "out.csv").exists()


# --------------------------------------------------------------------------- Ctrl-C at start-up


def test_ctrl_c_soon_after_spawn_never_shows_a_traceback_of_axxb() -> None:
    """SIGINT 0, 20, 50, 100, 200 and 500 ms after spawning the console script.

    From the first line of axxb's code on (``axxb_cli/__init__.py`` installs the handler
    before importing anything that needs a file) the outcome is exit 130 and the one line
    ``axxb: interrupted``. Earlier, while Python itself starts (``site``, the console
    script's import lookup), the signal is Python's: the process ends by the signal (no
    output) or with Python's own KeyboardInterrupt traceback, which never shows a frame of
    axxb's code (docs/troubleshooting.md, Interrupts).
    """
    import signal
    import subprocess
    import time

    from reliability_common import CONSOLE_SCRIPT, interruptible, stderr_lines

    data = Path(__file__).resolve().parent.parent / "sample_data"
    args = [str(CONSOLE_SCRIPT), "solve", str(data / "A.csv"), str(data / "B.csv")]
    outcomes = {}
    for delay in (0.0, 0.02, 0.05, 0.1, 0.2, 0.5):
        with interruptible([*args, "--bootstrap", "2000"]) as process:
            time.sleep(delay)
            process.send_signal(signal.SIGINT)
            try:
                stdout, stderr = process.communicate(timeout=60)
            except subprocess.TimeoutExpired:  # pragma: no cover - reported below
                stdout, stderr = b"", b"no exit within 60 s"
        text = stderr.decode(errors="replace")
        outcomes[delay] = (process.returncode, text)
        assert stdout == b"", (delay, stdout)
        if "Traceback" in text:
            # Python's own start-up: no frame of axxb's package
            # (the console script's own line importing the package may show; no file of it)
            assert f"{os.sep}axxb_cli{os.sep}" not in text, (delay, text)
            assert text.rstrip().endswith("KeyboardInterrupt"), (delay, text)
            assert process.returncode in (1, -signal.SIGINT), (delay, process.returncode)
        elif process.returncode == -signal.SIGINT:  # before Python's handler existed
            assert text == "", (delay, text)
        else:
            assert process.returncode == 130, (delay, process.returncode, text)
            assert stderr_lines(text) == ["axxb: interrupted"], (delay, text)
    # half a second in, axxb's code is running (the solve takes seconds)
    code, text = outcomes[0.5]
    assert code == 130 and stderr_lines(text) == ["axxb: interrupted"], outcomes


# --------------------------------------------------------------------------- option names


def _messages(path: Path) -> list[tuple[int, str]]:
    """The string literals of a module (f-strings joined, docstrings left out)."""
    import ast

    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    inner = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            inner.update(id(v) for v in node.values)
    out = []
    for node in ast.walk(tree):
        if id(node) in docstrings or id(node) in inner:
            continue
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            out.append((node.lineno, node.value))
        elif isinstance(node, ast.JoinedStr):
            text = "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
            out.append((node.lineno, text))
    return out


#: Modules whose messages name CLI-only options (the figure's --plot; the limits' option
#: names as typed, for the CLI's usage errors) or spell flags (errors.py).
CLI_ONLY = {"figures.py", "limits.py", "errors.py"}


def test_library_messages_name_options_with_their_keywords() -> None:
    """Every message of the core and the library modules that names a flag also names its
    keyword (``--max-dt (max_dt)``), or spells it through errors.option / both_spellings."""
    import re

    package = Path(__file__).resolve().parent.parent / "axxb_cli"
    modules = [*package.glob("*.py"), *(package / "core").glob("*.py")]
    bare = []
    for module in modules:
        if module.name in CLI_ONLY:
            continue
        for line, text in _messages(module):
            for flag in re.findall(r"--([a-z][a-z-]*)", text):
                name = flag.removeprefix("no-").replace("-", "_")
                # --a-topic / --b-frames: read_stream's topic= / frames= per stream
                names = {name, re.sub(r"^[ab]_", "", name)}
                rest = re.sub(r"--[a-z][a-z-]*", "", text)
                if not any(re.search(rf"\b{n}\b", rest) for n in names):
                    bare.append(f"{module.relative_to(package)}:{line}: --{flag}")
    assert bare == [], bare


# ---------------------------------------------------------------- two cameras, setup words


def test_inspect_with_two_cameras_lists_both_and_how_to_choose(
    realistic_logs: dict[str, Any],
) -> None:
    recs = realistic_logs["bag"]
    path = recs["eye_in_hand"].path
    result = run_cli("inspect", path)
    assert result.exit_code == 0, result.stderr
    text = result.stdout
    assert "suggested: " not in text  # no guess
    assert "2 camera topics" in text and "choose it with --b-topic" in text
    commands = [line.split(": ", 1)[1] for line in text.splitlines() if "axxb solve" in line]
    for setup, rec in recs.items():
        words = "eye-in-hand" if setup == "eye_in_hand" else "eye-to-hand"
        right = f"--b-topic {rec.topic} --setup {words} --b-measures target"
        assert any(c.endswith(right) for c in commands), (right, commands)
    data = json.loads(run_cli("inspect", path, "--json").stdout)
    choices = data["calibration"]["suggested"]["choices"]
    assert sorted(c["b"] for c in choices) == sorted(f"--b-topic {r.topic}" for r in recs.values())
    # each camera's right command (from the list) solves to its own X
    for setup, rec in recs.items():
        [choice] = [c for c in choices if c["b"] == f"--b-topic {rec.topic}"]
        command = choice["eye_in_hand" if setup == "eye_in_hand" else "eye_to_hand"]
        args = command.split()[2:]  # drop "axxb solve"
        solved = run_cli("solve", *args, "--bootstrap", "0", "--format", "json")
        assert solved.exit_code == 0, solved.stderr
        assert x_error_deg(np.asarray(json.loads(solved.stdout)["X"]), rec.X) < 1.0


@pytest.mark.parametrize(
    ("setup", "words", "fix"),
    [
        # a detector's target-in-camera poses described as the camera's pose
        ("eye_in_hand", ["--setup", "eye-in-hand", "--b-measures", "eye"],
         "use --b-measures target (b_measures='target') instead of eye"),
        # the hand's camera described as a fixed one
        ("eye_in_hand", ["--setup", "eye-to-hand", "--b-measures", "target"],
         "use --setup eye-in-hand (setup='eye-in-hand') instead of eye-to-hand"),
        ("eye_to_hand", ["--setup", "eye-in-hand", "--b-measures", "target"],
         "use --setup eye-to-hand (setup='eye-to-hand') instead of eye-in-hand"),
    ],
)  # fmt: skip
def test_orientation_hint_names_the_setup_words_used(
    realistic_logs: dict[str, Any], setup: str, words: list[str], fix: str
) -> None:
    rec = realistic_logs["bag"][setup]
    args = [rec.path, "--a-frames", HAND_FRAMES, "--b-topic", rec.topic, *words]
    result, data = _solve_json(*args)
    assert result.exit_code == 3, result.stderr
    [reason] = [r["reason"] for r in data["verdict_reasons"] if r["check"] == "orientation"]
    assert reason.startswith(f"the poses are the wrong way round for AX = XB: {fix} fits far")
    assert "--invert" not in reason
    # --orient auto applies it as setup words: the meaning describes the right rig
    auto, fixed = _solve_json(*args, "--orient", "auto")
    assert auto.exit_code == 0, auto.stderr
    assert f"applied: {fix}" in auto.stderr
    right = "eye-in-hand" if setup == "eye_in_hand" else "eye-to-hand"
    assert fixed["meaning"]["setup"] == right and fixed["meaning"]["b_measures"] == "target"
    assert x_error_deg(np.asarray(fixed["X"]), rec.X) < 1.0

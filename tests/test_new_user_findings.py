"""Mistakes found by trying the tool as a new user (each was a traceback, a destroyed
file or an unreadable message before)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import axxb_cli
from axxb_cli.cli.main import cli
from axxb_cli.core import se3, simulate


def _trajectory_csv(path: Path, poses: np.ndarray, t: np.ndarray) -> None:
    from axxb_cli.io.writers import write_stream_csv

    write_stream_csv(path, axxb_cli.PoseStream(t, poses))


@pytest.fixture(scope="module")
def tum_pair(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A hand and an eye stream as CSV files in one directory (names of the TUM outputs)."""
    rng = np.random.default_rng(2)
    folder = tmp_path_factory.mktemp("tum")
    t = np.arange(0.0, 20.0, 0.02)
    xi = np.stack(
        [
            0.6 * np.sin(0.7 * t),
            0.5 * np.sin(1.1 * t + 1),
            0.4 * np.sin(0.5 * t + 2),
            0.2 * np.sin(0.9 * t),
            0.2 * np.sin(0.6 * t + 1),
            0.1 * np.sin(1.3 * t),
        ],
        1,
    )
    P = se3.exp(xi)
    X = simulate.random_transform(rng)
    Y = simulate.random_transform(rng)
    Q = se3.inverse(Y) @ P @ X
    hand, eye = folder / "hand.tum", folder / "eye.tum"
    _trajectory_csv(hand, P, t)
    _trajectory_csv(eye, Q, t)
    return hand, eye


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_save_trajectories_never_overwrites_an_input(tum_pair: tuple[Path, Path]) -> None:
    hand, eye = tum_pair
    before = (_digest(hand), _digest(eye))
    result = CliRunner().invoke(
        cli,
        ["solve", str(hand), str(eye), "--bootstrap", "0", "--save-trajectories", str(hand.parent)],
    )
    assert result.exit_code == 1
    assert "same file as" in result.stderr and "--save-trajectories" in result.stderr
    assert (_digest(hand), _digest(eye)) == before


def test_save_trajectories_onto_a_file_is_a_clear_error(
    tum_pair: tuple[Path, Path], tmp_path: Path
) -> None:
    hand, eye = tum_pair
    existing = tmp_path / "taken"
    existing.write_text("keep me\n")
    result = CliRunner().invoke(
        cli,
        ["solve", str(hand), str(eye), "--bootstrap", "0", "--save-trajectories", str(existing)],
    )
    assert result.exit_code in (1, 2)
    assert "internal error" not in result.stderr
    assert "directory" in result.stderr
    assert existing.read_text() == "keep me\n"
    written = tmp_path / "out"
    ok = CliRunner().invoke(
        cli, ["solve", str(hand), str(eye), "--bootstrap", "0", "--save-trajectories", str(written)]
    )
    assert ok.exit_code == 0, ok.stderr
    assert sorted(p.name for p in written.iterdir()) == ["eye.tum", "eye_as_hand.tum", "hand.tum"]


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("bootstrap", "200"),
        ("time_offset", "0.1"),
        ("seed", 1.5),
        ("invert_b", "yes"),
        ("bootstrap", True),
    ],
)
def test_library_option_types_are_usage_errors(option: str, value: object) -> None:
    with pytest.raises(axxb_cli.UsageError, match=option):
        axxb_cli.CalibrationOptions(**{option: value})


def test_epoch_times_in_messages_are_readable() -> None:
    with pytest.raises(axxb_cli.UsageError) as err:
        axxb_cli.CalibrationOptions(start=1700000030.0, end=1700000010.0)
    assert "1700000010.000" in str(err.value) and "1700000030.000" in str(err.value)
    assert "e+09" not in str(err.value)


def test_compare_recordings_takes_a_comma_list() -> None:
    rng = np.random.default_rng(0)
    X = simulate.random_transform(rng)
    A, B = simulate.generate("eq44", 30, 0.9, X, simulate.random_transform(rng), rng)
    comparison = axxb_cli.compare_recordings(A, B, methods="batch,kronecker")
    assert list(comparison.methods) == ["batch", "kronecker"]


def test_exchanged_streams_are_unusable(realistic_logs: dict) -> None:
    """A = the camera's detections, B = the arm's TF chain: warned, verdict unusable (the
    answer is another transform of the rig), exit status 3, the document written."""
    from reliability_common import run_cli

    rec = realistic_logs["bag"]["eye_in_hand"]
    args = rec.args()
    topic = args[args.index("--b-topic") + 1]
    frames = args[args.index("--a-frames") + 1]
    result = run_cli(
        "solve", rec.path, "--a-topic", topic, "--b-frames", frames, "--invert-a",
        "--bootstrap", "0", "--format", "json",
    )  # fmt: skip
    assert result.exit_code == 3, result.stderr
    import json

    data = json.loads(result.stdout)
    assert data["verdict"] == "unusable"
    assert any(f"--a-frames {frames}" in w for w in data["warnings"])
    correct = run_cli("solve", rec.path, *args, "--bootstrap", "0", "--format", "json")
    assert not any("TF chain" in w for w in json.loads(correct.stdout)["warnings"])


def test_solver_warnings_make_the_verdict_doubtful_or_unusable() -> None:
    """Absolute poses given as motions: the angle check's warning makes X unusable; an
    ambiguous or unsatisfied key equation makes it doubtful (it was 'ok' before)."""
    rng = np.random.default_rng(4)
    X = se3.exp(np.array([0.3, -0.2, 0.5, 0.1, 0.2, 0.3]))
    Y = se3.exp(np.array([1.0, 1.5, -0.5, 0.8, 0.2, 0.1]))
    P = se3.exp(np.concatenate([rng.normal(0, 0.4, (60, 3)), rng.normal(0, 0.2, (60, 3))], 1))
    Q = se3.inverse(Y) @ P @ X
    poses_as_motions = axxb_cli.calibrate(P, Q, method="batch")
    assert poses_as_motions.verdict == "unusable"
    assert any(f.check == "solver" for f in poses_as_motions.findings)
    from axxb_cli.calibration import solver_findings

    found = solver_findings(["X is ambiguous: two sign choices in Eq. (21) ..."], [])
    assert [f.level for f in found] == ["doubtful"]
    assert solver_findings(["A: timestamps go backwards at 2 rows; sorted by time"], []) == []
    motions = axxb_cli.calibrate(se3.inverse(P[:1]) @ P[1:], se3.inverse(Q[:1]) @ Q[1:])
    assert motions.verdict == "ok", motions.findings

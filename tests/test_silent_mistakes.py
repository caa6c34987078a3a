"""The user's silent mistakes of issue 14 (orientation, same source, sync honesty).

On the realistic recording of :mod:`recordings` (UR arm on /tf at 200 Hz, detector cameras
at 30 Hz with noise, a 35 ms clock offset, drops and outliers; bag and MCAP) and on small
synthetic streams where a case needs a motion the arm does not make (periodic, far apart).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from recordings import CLOCK_OFFSET, FORMATS, SETUPS, simulate, single_topic_log
from reliability_common import run_cli
from scipy.spatial.transform import Rotation

from axxb_cli import calibrate
from axxb_cli.checks import refuse_offset
from axxb_cli.core import se3, sync
from axxb_cli.core.orientation import MISTAKE_RATIO, check_orientation
from axxb_cli.core.solvers import SOLVERS
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import SyncError, UsageError
from axxb_cli.io.writers import write_stream_csv
from axxb_cli.options import CalibrationOptions

#: batch and every method of the registry that needs pairs.
METHODS = ["batch", *(name for name, spec in SOLVERS.items() if spec.needs_correspondence)]
#: The usual mistake per setup: (invert_a, invert_b) given, and the fix the warning names.
MISTAKES = {
    "eye_in_hand": ((False, False), "add --invert-b (invert_b=True)"),
    "eye_to_hand": ((False, True), "add --invert-a (invert_a=True)"),
}
CORRECT = {"eye_in_hand": (False, True), "eye_to_hand": (True, True)}


def x_error(X: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(rotation deg, translation m) of X against the truth."""
    E = se3.inverse(truth) @ X
    return math.degrees(se3.rotation_angle(E[None, :3, :3])[0]), float(np.linalg.norm(E[:3, 3]))


def residual_of(section: dict[str, Any], choice: tuple[bool, bool]) -> float:
    """The orientation section's residual (deg) of an (invert_a, invert_b) choice."""
    for row in section["residuals"]:
        if (row["invert_a"], row["invert_b"]) == choice:
            return float(row["residual_deg"])
    raise KeyError(choice)


@pytest.fixture(scope="module")
def correct_runs(realistic_streams: dict[str, Any]) -> dict[str, Any]:
    """calibrate() on the bag's streams with the correct flags, both setups."""
    streams = realistic_streams["bag"]
    return {
        setup: calibrate(
            streams["hand"],
            streams[setup],
            invert_a=CORRECT[setup][0],
            invert_b=CORRECT[setup][1],
            bootstrap=0,
        )
        for setup in SETUPS
    }


# --------------------------------------------------------------------------- orientation


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("fmt", FORMATS)
def test_forgotten_inversion_is_named_and_unusable(
    realistic_logs: dict[str, Any],
    realistic_streams: dict[str, Any],
    fmt: str,
    setup: str,
    method: str,
) -> None:
    rec = realistic_logs[fmt][setup]
    streams = realistic_streams[fmt]
    (ia, ib), fix = MISTAKES[setup]
    cal = calibrate(
        streams["hand"], streams[setup], method=method, invert_a=ia, invert_b=ib, bootstrap=0
    )
    # the mistake is real: X as given is far from the truth
    assert x_error(cal.X, rec.X)[0] > 10.0
    assert cal.verdict == "unusable"
    [finding] = [f for f in cal.findings if f.check == "orientation"]
    assert finding.level == "unusable"
    assert fix in finding.reason
    assert finding.reason in cal.warnings
    section = cal.sections["orientation"]
    fixed = (not ia, ib) if setup == "eye_to_hand" else (ia, not ib)
    assert section["best"] == {"invert_a": fixed[0], "invert_b": fixed[1]}
    given, best = residual_of(section, (ia, ib)), residual_of(section, fixed)
    # noise of 0.25 deg per axis: the right parity fits to about 0.6-1.1 deg (the wrong
    # parity misleads the sync refinement a little); the wrong one is off by > 5 deg
    assert best < 1.5 and given > 5.0
    assert f"{best:.2f} deg against {given:.2f} deg as given" in finding.reason


def test_orient_auto_applies_the_fix_cli(realistic_logs: dict[str, Any]) -> None:
    rec = realistic_logs["bag"]["eye_in_hand"]
    result = run_cli(
        "solve", rec.path, rec.path, *rec.args(invert_b=False), "--orient", "auto",
        "--bootstrap", "0", "--format", "json",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["orientation"]["applied"] is True
    assert data["orientation"]["best"] == {"invert_a": False, "invert_b": True}
    assert data["inputs"]["b"].get("inverted") is True
    assert "orientation" not in {r["check"] for r in data["verdict_reasons"]}
    assert any("applied: add --invert-b" in w for w in data["warnings"])
    assert "applied: add --invert-b" in result.stderr
    rotation, translation = x_error(np.asarray(data["X"]), rec.X)
    assert rotation < 0.5 and translation < 0.003


def test_orient_auto_applies_the_fix_eye_to_hand(
    realistic_logs: dict[str, Any], realistic_streams: dict[str, Any]
) -> None:
    rec = realistic_logs["mcap"]["eye_to_hand"]
    streams = realistic_streams["mcap"]
    cal = calibrate(
        streams["hand"], streams["eye_to_hand"], invert_b=True, orient="auto", bootstrap=0
    )
    assert (cal.options.invert_a, cal.options.invert_b) == (True, True)
    assert not [f for f in cal.findings if f.check == "orientation"]
    rotation, translation = x_error(cal.X, rec.X)
    assert rotation < 0.5 and translation < 0.005


@pytest.mark.parametrize("setup", SETUPS)
def test_correct_inversions_raise_no_orientation_warning(
    correct_runs: dict[str, Any], realistic_logs: dict[str, Any], setup: str
) -> None:
    cal = correct_runs[setup]
    assert not [f for f in cal.findings if f.check == "orientation"]
    assert not [w for w in cal.warnings if "wrong way round" in w]
    assert cal.sections["orientation"]["mistaken"] is False
    rotation, translation = x_error(cal.X, realistic_logs["bag"][setup].X)
    assert rotation < 0.5 and translation < 0.005


def test_orientation_check_across_seeds_no_false_alarm_and_no_miss() -> None:
    """The numerical check alone (B on A's clock by the true offset, outliers kept):
    correct flags never flagged, the forgotten inversion always, on 6 recordings."""
    ratios_right, ratios_wrong = [], []
    for seed in range(1, 7):
        data = simulate(seed, 40.0)
        hand = data.hand
        for setup in SETUPS:
            b = sync.shift_stream(data.cameras[setup].detections, CLOCK_OFFSET)
            inv_a, _ = CORRECT[setup]
            a = PoseStream(hand.t, se3.inverse(hand.poses)) if inv_a else hand
            right = check_orientation(a, PoseStream(b.t, se3.inverse(b.poses)), 0.015)
            wrong = check_orientation(a, b, 0.015)  # --invert-b forgotten
            assert not right.mistaken and wrong.mistaken, (seed, setup)
            ratios_right.append(right.given / right.best_other)
            ratios_wrong.append(wrong.given / wrong.best_other)
    assert max(ratios_right) < 1.0 / MISTAKE_RATIO < MISTAKE_RATIO < min(ratios_wrong)


def test_same_source_from_a_log_is_refused_listing_candidates(tmp_path: Any) -> None:
    rec = single_topic_log(tmp_path / "one.bag", "bag")
    result = run_cli("solve", rec.path, rec.path, "--b-topic", rec.topic, "--invert-b")
    assert result.exit_code == 1
    message = result.stderr.strip().splitlines()[-1]
    assert message.startswith("axxb: error: A and B are both")
    for needle in ("--a-frames", rec.topic, "TF frames", "base_link", "tool0"):
        assert needle in message, needle
    assert "Traceback" not in result.stderr


def test_same_stream_object_is_refused() -> None:
    hand = simulate(0, 20.0).hand
    with pytest.raises(UsageError, match="same stream"):
        calibrate(hand, hand)
    copy = PoseStream(hand.t, hand.poses, source="hand.csv")
    with pytest.raises(UsageError, match=r"A and B are both hand\.csv"):
        calibrate(copy, copy.replace())


# --------------------------------------------------------------------------- sync


def trajectory(t: np.ndarray, seed: int, period: float | None = None) -> np.ndarray:
    """Smooth poses; with ``period`` periodic, plus a 1 % aperiodic part."""
    rng = np.random.default_rng(seed)
    out = np.tile(np.eye(4), (t.shape[0], 1, 1))
    if period is None:
        freq = rng.uniform(0.05, 0.3, size=(6, 3))
    else:
        freq = np.vstack([np.full(3, k / period) for k in (1, 2, 1, 3, 1, 2)]).reshape(6, 3)
    phase = rng.uniform(0, 2 * np.pi, size=(6, 3))
    waves = np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]).sum(axis=2)
    if period is not None:
        waves += 0.01 * np.sin(2 * np.pi * 0.0137 * t[:, None] + phase[None, :, 0])
    out[:, :3, :3] = Rotation.from_rotvec(0.25 * waves[:, :3]).as_matrix()
    out[:, :3, 3] = 0.1 * waves[:, 3:]
    return out


X_SYNC = se3.exp(np.array([0.3, -0.5, 0.9, 0.05, 0.02, -0.04]))
Y_SYNC = se3.exp(np.array([-1.0, 0.2, 0.4, 0.5, -0.3, 1.2]))


def synthetic_pair(
    offset: float, period: float | None = None, duration: float = 40.0, seed: int = 3
) -> tuple[PoseStream, PoseStream]:
    """Hand at 100 Hz, eye Y^-1 P X at 30 Hz with noise, stamped ``offset`` s behind A."""
    rng = np.random.default_rng(seed)
    t_a = np.arange(0.0, duration, 0.01)
    t_b = np.arange(0.2, duration - 0.2, 1 / 30)
    t_b = t_b + rng.normal(scale=3e-4, size=t_b.shape)
    P = trajectory(t_a, seed, period)
    from axxb_cli.core.interpolate import interpolate_poses

    Q = se3.inverse(Y_SYNC) @ interpolate_poses(t_a, P, t_b) @ X_SYNC
    noise = Rotation.from_rotvec(rng.normal(scale=0.002, size=(t_b.shape[0], 3))).as_matrix()
    Q[:, :3, :3] = Q[:, :3, :3] @ noise
    return PoseStream(t_a, P, source="hand"), PoseStream(t_b - offset, Q, source="eye")


def test_ambiguity_warns_with_the_second_offset_when_it_pairs_as_well() -> None:
    a, b = synthetic_pair(0.035, period=4.0)
    cal = calibrate(a, b, bootstrap=0)
    section = cal.sync
    assert section is not None and section["applied"]
    assert abs(section["offset_s"] - 0.035) < 0.002
    # the second peak is a whole number of half periods (2 s) away: a half period negates
    # the odd harmonics, i.e. conjugates the rotations by a half turn, which another X
    # fits as well; it pairs the streams nearly as well
    second = section["second_offset_s"]
    halves = (second - 0.035) / 2.0
    assert round(halves) != 0 and abs(halves - round(halves)) * 2.0 < 0.05
    assert section["ambiguous"] is True
    assert section["second_residual_rad"] < 2.0 * section["residual_rad"]
    [warning] = [w for w in cal.warnings if w.startswith(sync.AMBIGUOUS_MESSAGE)]
    assert f"{second:+.3f} s" in warning and "nearly as well" in warning
    # another seed: the correlation's best peak itself is a period off; the bound refuses it
    a, b = synthetic_pair(0.035, period=4.0, seed=4)
    with pytest.raises(SyncError, match=r"offset -3\.965 s exceeds the bound of 2 s"):
        calibrate(a, b, bootstrap=0)


def test_no_ambiguity_false_alarm_on_the_realistic_eye_in_hand_recording(
    correct_runs: dict[str, Any],
) -> None:
    cal = correct_runs["eye_in_hand"]
    section = cal.sync
    assert abs(section["offset_s"] - CLOCK_OFFSET) < 0.003
    assert not [w for w in cal.warnings if w.startswith(sync.AMBIGUOUS_MESSAGE)]
    assert section["ambiguous"] is False
    # the flank of the peak correlates almost as well but pairs far worse
    assert section["second_residual_rad"] > 2.0 * section["residual_rad"]
    assert any("not ambiguous" in n and "s, correlates" in n for n in cal.notes)


def test_offset_removing_more_than_half_the_overlap_is_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    a, b = synthetic_pair(0.0, duration=40.0)  # both cover 0.2 .. 39.8 s
    options = CalibrationOptions(max_offset=100.0)
    with pytest.raises(SyncError, match=r"leave 15\.\d s of the 39\.\d s both streams cover"):
        refuse_offset(a, b, 24.0, options)
    refuse_offset(a, b, 15.0, options)  # 24.6 s of 39.6 s left: accepted
    # through the pipeline: a wrong peak (as a periodic motion's) that the pairs accept
    estimate = sync.OffsetEstimate(24.0, 0.9, 0.5, 15.0, 0.005, 0.1, residual_rad=0.01)
    monkeypatch.setattr(
        sync, "auto_offset", lambda *args: sync.AutoOffset(estimate, float("inf"), True)
    )
    with pytest.raises(SyncError, match="more than half of the data dropped"):
        calibrate(a, b, bootstrap=0, max_offset=100.0)


def test_offset_beyond_the_bound_needs_max_offset(tmp_path: Any) -> None:
    a, b = synthetic_pair(5.0)
    with pytest.raises(SyncError, match="exceeds the bound of 2 s"):
        calibrate(a, b, bootstrap=0)
    write_stream_csv(tmp_path / "a.csv", a)
    write_stream_csv(tmp_path / "b.csv", b)
    refused = run_cli("solve", tmp_path / "a.csv", tmp_path / "b.csv", "--bootstrap", "0")
    assert refused.exit_code == 1 and "--max-offset SECONDS" in refused.stderr
    result = run_cli(
        "solve", tmp_path / "a.csv", tmp_path / "b.csv", "--max-offset", "10",
        "--bootstrap", "0", "--format", "json",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert abs(data["sync"]["offset_s"] - 5.0) < 0.002
    rotation, translation = x_error(np.asarray(data["X"]), X_SYNC)
    assert rotation < 0.5 and translation < 0.005


def test_huge_offset_between_streams_that_never_overlap_is_an_error() -> None:
    a, b = synthetic_pair(-100_000.0)  # B's clock 10^5 s ahead: no overlap at all
    assert b.t[0] > a.t[-1]
    with pytest.raises(SyncError, match="never overlap in time") as err:
        calibrate(a, b, bootstrap=0)
    assert "time_offset" in str(err.value)
    cal = calibrate(a, b, bootstrap=0, max_offset=2e5)  # explicitly accepted
    assert cal.sync is not None and abs(cal.sync["offset_s"] + 100_000.0) < 0.002
    rotation, translation = x_error(cal.X, X_SYNC)
    assert rotation < 0.5 and translation < 0.005


def test_unpaired_fallback_on_independent_draws(tmp_path: Any) -> None:
    """Simulated logs hold independent draws (no trajectory to pair by time): the
    orientation test falls back to the batch method's Eq. (17) residual per choice."""
    from axxb_cli.io.reader import read_stream

    out = tmp_path / "sim"
    made = run_cli(
        "simulate", "--seed", "2", "--format", "bag", "--noise-rot", "0.01",
        "--noise-trans", "0.01", "--out", out,
    )  # fmt: skip
    assert made.exit_code == 0, made.stderr
    a = read_stream(out / "sim.bag", topic="/hand/pose")
    b = read_stream(out / "sim.bag", topic="/eye/pose")
    right = calibrate(a, b)
    section = right.sections["orientation"]
    assert section["basis"] == "motions" and section["mistaken"] is False
    assert not [f for f in right.findings if f.check == "orientation"]
    wrong = calibrate(a, b, invert_b=True)
    assert wrong.verdict == "unusable"
    [finding] = [f for f in wrong.findings if f.check == "orientation"]
    assert "drop --invert-b (invert_b=False)" in finding.reason
    assert "Eq. (17) rotation residual (batch, unpaired)" in finding.reason
    given = residual_of(wrong.sections["orientation"], (False, True))
    fixed = residual_of(wrong.sections["orientation"], (False, False))
    assert given > MISTAKE_RATIO * fixed and fixed < 1.0  # measured: 0.40 vs 12.97 deg


def test_uninverted_detector_poses_are_named_even_when_they_fit(
    realistic_logs: dict[str, Any], realistic_streams: dict[str, Any]
) -> None:
    """Eye-to-hand without any inversion fits AX = XB (X = marker in tool0), but B is a
    camera's detections: a warning says X is the marker's pose and how to get the camera's."""
    rec = realistic_logs["bag"]["eye_to_hand"]
    streams = realistic_streams["bag"]
    cal = calibrate(streams["hand"], streams["eye_to_hand"], bootstrap=0)
    assert not [f for f in cal.findings if f.check == "orientation"]
    [warning] = [w for w in cal.warnings if "not of the camera" in w]
    assert "cell_camera_optical_frame" in warning
    assert "add --invert-a (invert_a=True) and add --invert-b (invert_b=True)" in warning
    # indeed X is then the marker in tool0: the camera's pose is far away
    assert x_error(cal.X, rec.X)[0] > 10.0


def test_orient_and_max_offset_are_checked() -> None:
    assert CalibrationOptions().orient == "given" and CalibrationOptions().max_offset is None
    assert CalibrationOptions().sync_max_offset == 2.0
    with pytest.raises(UsageError, match="choose one of given, auto"):
        CalibrationOptions(orient="guess")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(UsageError, match="max_offset"):
            CalibrationOptions(max_offset=bad)
    result = run_cli("solve", "a.csv", "b.csv", "--orient", "guess")
    assert result.exit_code == 2 and "guess" in result.stderr


def test_orient_auto_with_wrong_setup_words(realistic_logs: dict[str, Any]) -> None:
    """--orient auto replaces the (wrong) setup words' inversions by the choice that fits
    (it used to fail with 'leave out --invert-a / --invert-b')."""
    rec = realistic_logs["bag"]["eye_in_hand"]
    topic = rec.args()[rec.args().index("--b-topic") + 1]
    result = run_cli(
        "solve", rec.path, "--a-frames", "base_link:tool0", "--b-topic", topic,
        "--setup", "eye-in-hand", "--b-measures", "eye", "--orient", "auto",
        "--bootstrap", "0", "--format", "json",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["orientation"]["applied"] is True
    rotation, translation = x_error(np.asarray(data["X"]), rec.X)
    assert rotation < 0.5 and translation < 0.003

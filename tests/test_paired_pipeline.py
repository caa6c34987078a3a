"""Issue 13 through the front doors: the paired methods in the registry, method auto, the
refinement and consensus in calibrate(), Y and residuals, trust findings, compare."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from axxb_cli import calibrate, compare_recordings
from axxb_cli.cli.main import cli
from axxb_cli.core import handeye, se3
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.paired import poses_to_motions
from axxb_cli.core.solvers import SOLVERS, solve
from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import AxxbError, DegenerateMotionError, UsageError
from tests.paired_common import (
    SETUPS,
    camera_noise,
    corrupt,
    opencv_inputs_handeye,
    opencv_inputs_robotworld,
    oracle_x,
    recording,
    robot_noise,
    station,
)

#: Seeds of the statistical station tests: 30, the issue's count (both station tests: about
#: 60 s of CPU time, bootstrap off); AXXB_QUICK_TESTS=1 runs 10.
SEEDS = 10 if os.environ.get("AXXB_QUICK_TESTS") else 30
HANDEYE = ["tsai", "park", "horaud", "andreff", "daniilidis"]
ROBOTWORLD = ["shah", "li"]


def streams_of(P: np.ndarray, Q: np.ndarray) -> tuple[PoseStream, PoseStream]:
    """Synchronous station streams (stamps 0, 1, 2, ...)."""
    t = np.arange(P.shape[0], dtype=np.float64)
    return PoseStream(t, P), PoseStream(t.copy(), Q)


# --------------------------------------------------------------------------- registry


def test_the_registry_lists_every_method() -> None:
    assert [m for m in SOLVERS if SOLVERS[m].needs_correspondence] == [
        "kronecker",
        *HANDEYE,
        *ROBOTWORLD,
    ]
    assert [m for m in SOLVERS if SOLVERS[m].needs_poses] == ROBOTWORLD


@pytest.mark.parametrize("method", HANDEYE + ROBOTWORLD)
def test_registry_equals_opencv(method: str) -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(31)
    P, Q, X, _Y = station(20, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng, scale=3.0)
    if method in ROBOTWORLD:
        code = getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{method.upper()}")
        R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
            *opencv_inputs_robotworld(P, Q), method=code
        )
        X_cv = se3.inverse(se3.make_transform(R_gc, t_gc.ravel()))
        Y_cv = se3.inverse(se3.make_transform(R_bw, t_bw.ravel()))
        result = solve(P, Q, method)  # absolute poses
        assert result.Y is not None
        rot, trans = transform_difference(result.Y, Y_cv)
        assert rot < 1e-8 and trans < 1e-8 * np.linalg.norm(Y_cv[:3, 3])
    else:
        code = getattr(cv2, f"CALIB_HAND_EYE_{method.upper()}")
        R, t = cv2.calibrateHandEye(*opencv_inputs_handeye(P, Q), method=code)
        X_cv = se3.make_transform(R, t.ravel())
        result = solve(*handeye.all_pairs(P, Q), method)
    assert result.method == method
    rot, trans = transform_difference(result.X, X_cv)
    assert rot < 1e-8 and trans < 1e-8 * max(1.0, np.linalg.norm(X_cv[:3, 3]))
    # the noise is real: OpenCV and we are far closer to each other than to the truth
    assert transform_difference(result.X, X)[0] > 1e4 * max(rot, 1e-16)
    assert result.metrics["rotation_residual_rad"] > 0
    assert 0 < result.metrics["axis_spread"] <= 1


def _single_axis_motions(n: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(5)
    X = se3.exp(np.array([0.3, -0.2, 0.5, 0.1, 0.05, -0.2]))
    xi = np.zeros((n, 6))
    xi[:, 2] = rng.uniform(-1.0, 1.0, n)  # rotations about z only
    xi[:, 3:] = rng.normal(size=(n, 3)) * 0.2
    A = se3.exp(xi)
    B = se3.inverse(X) @ A @ X
    B = B @ se3.exp(np.c_[rng.normal(size=(n, 3)) * 1e-3, rng.normal(size=(n, 3)) * 1e-3])
    return A, B, X


@pytest.mark.parametrize("method", list(SOLVERS))
def test_single_axis_motions_every_method_refuses_or_warns(method: str) -> None:
    A, B, X = _single_axis_motions()
    if SOLVERS[method].needs_poses:
        # poses whose all-pairs motions share one axis: P_i = A_i, Q_i = Y^-1 A_i X
        Y = se3.exp(np.array([0.1, 0.2, 0.3, 1.0, 0.0, 0.5]))
        A, B = A, se3.inverse(Y) @ A @ X
    try:
        result = solve(A, B, method)
    except DegenerateMotionError as err:
        assert "single axis" in str(err) or "too few axes" in str(err), str(err)
        return
    assert result.warnings, f"{method}: single-axis X {result.X} without a warning"


# --------------------------------------------------------------------------- calibrate


@pytest.mark.parametrize("setup", SETUPS)
def test_y_is_exact_on_exact_data(setup: str) -> None:
    P, Q, X, Y = station(15, np.random.default_rng(2), setup)
    for method in ("auto", "park", "shah", "batch"):
        cal = calibrate(*streams_of(P, Q), method=method, bootstrap=0)
        if method == "batch":
            continue  # batch on 15 station poses is not exact; its Y follows its X
        assert cal.Y is not None
        rot, trans = transform_difference(cal.Y, Y)
        assert rot < 1e-10 and trans < 1e-10 * max(1.0, np.linalg.norm(Y[:3, 3])), method
        rot, trans = transform_difference(cal.X, X)
        assert rot < 1e-10 and trans < 1e-10 * max(1.0, np.linalg.norm(X[:3, 3])), method
        assert cal.residuals is not None and cal.residuals["translation"]["max"] < 1e-9


@dataclass
class StationRun:
    """One simulated station data set: the default answer's errors (rotation rad,
    translation) and its references, all on the true (inlier) pairs."""

    ours: tuple[float, float]
    classical: dict[str, tuple[float, float]]  # each of the five closed forms
    oracle: tuple[float, float]  # ML with the noise covariance known (paired_common)
    bad: set[int]
    listed: set[int]
    method: str

    def ratios(self) -> tuple[float, float]:
        """Against the per-seed best classical method, rotation and translation each."""
        best = [min(e[k] for e in self.classical.values()) for k in (0, 1)]
        return self.ours[0] / best[0], self.ours[1] / best[1]

    def oracle_ratios(self) -> tuple[float, float]:
        """The oracle's ratios against the same per-seed best."""
        best = [min(e[k] for e in self.classical.values()) for k in (0, 1)]
        return self.oracle[0] / best[0], self.oracle[1] / best[1]


def _station_run(n: int, seed: int, setup: str, outliers: float = 0.0) -> StationRun:
    """The default answer on simulated station data against the five classical methods
    and the oracle fed the true (inlier) pairs; the outliers made and the ones listed."""
    rng = np.random.default_rng(seed)
    P, Q, X, Y = station(n, rng, setup)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    bad = rng.choice(n, round(outliers * n), replace=False) if outliers else []
    Q = corrupt(Q, np.asarray(bad, dtype=int), rng)
    good = np.setdiff1d(np.arange(n), bad)
    A, B = handeye.all_pairs(P[good], Q[good])
    classical = {m: transform_difference(f(A, B), X) for m, f in handeye.METHODS.items()}
    oracle = transform_difference(oracle_x(P[good], Q[good], X, Y), X)
    cal = calibrate(*streams_of(P, Q), bootstrap=0)
    listed = set(cal.sections.get("consensus", {}).get("rejected_indices", []))
    listed |= set(cal.sections.get("refinement", {}).get("rejected_indices", []))
    return StationRun(
        transform_difference(cal.X, X),
        classical,
        oracle,
        {int(k) for k in bad},
        listed,
        cal.method,
    )


def _rms(errors: list[tuple[float, float]]) -> np.ndarray:
    return np.sqrt(np.mean(np.square(errors), axis=0))


#: The issue asks for "within 1.2x of the per-seed best of the five classical methods in
#: >= 90 % of seeds". No estimator reaches that here: the maximum-likelihood X with the
#: true noise covariance (``paired_common.oracle_x``, which no real estimator has) is
#: within 1.2x in only 70-78 % of 100 seeds per cell (docs/math.md, "Measured"); the
#: per-seed minimum of five estimators with independent errors is a moving target. What
#: the tests ask instead, with independent references from the simulation's truth:
#: the default answer is (1) as accurate as the oracle: RMS error over the seeds within
#: ORACLE_FACTOR of the oracle's, rotation and translation each (measured 0.99-1.06 on 30
#: seeds per cell; the isotropic pose refinement gives 1.4-2.0, the MAD scales alone up to
#: 1.4 at 10 stations, the classical methods 1.5-4.0); (2) better than every classical
#: method: RMS at most CLASSICAL_FACTOR times each one's (measured 0.4-0.7); (3) within
#: 1.2x of the per-seed best as often as the oracle, but for at most SHARE_SLACK of the
#: seeds fewer; (4) in the median better than the per-seed best.
ORACLE_FACTOR = 1.2
CLASSICAL_FACTOR = 0.8
SHARE_SLACK = 0.1
#: With 20 % gross outliers (references on the inliers only): the oracle's RMS within
#: OUTLIER_ORACLE_FACTOR (measured 0.98-1.13), within 2x of the per-seed best in
#: OUTLIER_SHARE of the seeds (30 seeds: 83-97 %, the oracle 90-97 %; 8 inliers of 10
#: stations are few), and every outlier listed in every seed (30 of 30 in every cell;
#: before the short-synchronous rule in pairs.pose_pairs: 28-29 of 30 at 10 stations).
OUTLIER_ORACLE_FACTOR = 1.3
OUTLIER_SHARE = 0.8


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("n", [10, 20, 50])
def test_station_data_default_answer_is_as_good_as_the_best_classical(n: int, setup: str) -> None:
    runs = [_station_run(n, seed, setup) for seed in range(SEEDS)]
    assert {r.method for r in runs} == {"park"}  # auto chose the refined paired answer
    ours = _rms([r.ours for r in runs])
    assert np.all(ours <= ORACLE_FACTOR * _rms([r.oracle for r in runs])), ours
    for method in handeye.METHODS:
        assert np.all(ours <= CLASSICAL_FACTOR * _rms([r.classical[method] for r in runs]))
    within = sum(max(r.ratios()) <= 1.2 for r in runs)
    oracle_within = sum(max(r.oracle_ratios()) <= 1.2 for r in runs)
    assert within >= oracle_within - max(1, round(SHARE_SLACK * SEEDS)), (within, oracle_within)
    # in the median it is better than the best classical method of each seed
    assert np.median([r.ratios()[0] for r in runs]) <= 1.0
    assert np.median([r.ratios()[1] for r in runs]) <= 1.0


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("n", [10, 20, 50])
def test_station_data_with_gross_outliers(n: int, setup: str) -> None:
    runs = [_station_run(n, seed, setup, outliers=0.2) for seed in range(SEEDS)]
    ours = _rms([r.ours for r in runs])
    assert np.all(ours <= OUTLIER_ORACLE_FACTOR * _rms([r.oracle for r in runs])), ours
    ratio = np.array([max(r.ratios()) for r in runs])
    assert np.mean(ratio <= 2.0) >= OUTLIER_SHARE, np.sort(ratio)
    assert np.median(ratio) <= 1.5
    assert all(r.bad <= r.listed for r in runs), [(r.bad, r.listed) for r in runs]


def test_outliers_are_listed_in_the_output() -> None:
    rng = np.random.default_rng(4)
    P, Q, _X, _ = station(20, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    Q = corrupt(Q, np.array([3, 11]), rng)
    cal = calibrate(*streams_of(P, Q), bootstrap=0)
    document = cal.to_dict()
    assert document["method"] == "park"
    assert document["consensus"]["rejected_stamps"] == [3.0, 11.0]
    worst = document["residuals"]["worst_stamps"][:2]
    assert sorted(worst) == [3.0, 11.0]
    assert document["residuals"]["worst_rotation_deg"][0] > 4.0  # a 5-30 deg error
    assert document["residuals"]["rotation_deg"]["median"] < 0.5
    # --no-robust keeps them: no consensus, nothing left out by the refinement
    kept = calibrate(*streams_of(P, Q), bootstrap=0, robust=False)
    assert "consensus" not in kept.sections
    assert kept.sections["refinement"]["rejected_stamps"] == []
    assert kept.sections["refinement"]["samples"] == 20


@pytest.mark.parametrize("seed", [0, 1])
def test_recording_with_a_clock_offset(seed: int) -> None:
    data = recording(seed)
    a = PoseStream(data["t_a"], data["P"])
    b = PoseStream(data["t_b"], data["Q"])
    cal = calibrate(a, b, bootstrap=0)
    assert cal.method == "park" and cal.sections["refinement"]["applied"]
    total = cal.sections["sync"]["total_offset_s"] + cal.sections["refinement"]["offset_s"]
    assert abs(total - data["offset"]) < 0.1 * data["period_fast"]
    A, B = poses_to_motions(data["P_oracle"], data["Q_oracle"])
    oracle = [transform_difference(f(A, B), data["X"]) for f in handeye.METHODS.values()]
    rot, trans = transform_difference(cal.X, data["X"])
    assert rot <= 1.2 * min(o[0] for o in oracle)
    assert trans <= 1.2 * min(o[1] for o in oracle)
    assert cal.choice is not None and cal.choice["method"] == "park"
    assert {c["method"] for c in cal.choice["candidates"]} == {"park", "batch"}


def test_explicit_method_forces_it_and_no_refine_keeps_the_closed_form() -> None:
    rng = np.random.default_rng(9)
    P, Q, _X, _ = station(20, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    a, b = streams_of(P, Q)
    cal = calibrate(a, b, method="tsai", refine=False, bootstrap=0)
    assert cal.method == "tsai" and cal.choice is None
    # the closed form on the pairs (the stamps' interpolation costs ~1e-16)
    np.testing.assert_allclose(cal.X, handeye.tsai(*handeye.all_pairs(P, Q)), atol=1e-12)
    refined = calibrate(a, b, method="tsai", bootstrap=0)
    assert refined.sections["refinement"]["applied"]
    assert not np.array_equal(refined.X, cal.X)


def test_shah_on_motion_files_is_a_usage_error() -> None:
    A, B, _ = _single_axis_motions()
    with pytest.raises(UsageError, match="absolute poses"):
        calibrate(A, B, method="shah")


def test_batch_answer_on_station_data_is_doubtful() -> None:
    """Forced batch on 20 noisy station poses: the residuals against the pairs are far
    above the refined paired answer's, and the verdict says so."""
    rng = np.random.default_rng(12)
    P, Q, X, _ = station(20, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    cal = calibrate(*streams_of(P, Q), method="batch", bootstrap=0)
    paired = calibrate(*streams_of(P, Q), bootstrap=0)
    assert transform_difference(cal.X, X)[0] > 3 * transform_difference(paired.X, X)[0]
    assert cal.verdict == "doubtful"
    assert {f.check for f in cal.findings} >= {"residuals"}
    assert paired.verdict == "ok", paired.findings


@pytest.mark.parametrize("setup", SETUPS)
def test_forced_batch_on_stations_is_never_ok_while_auto_is(setup: str) -> None:
    """Measured (docs/math.md): forced batch on 20-50 station poses is 0.1-2 deg / 1-41 mm
    off where the refined paired answer is 0.01-0.14 deg / ~1 mm; the residual check
    flags all of them (20 of 20 per setup), and none of the auto answers."""
    for seed in range(4):
        rng = np.random.default_rng(seed)
        P, Q, X, _ = station(20, rng, setup)
        P, Q = robot_noise(P, rng), camera_noise(Q, rng)
        forced = calibrate(*streams_of(P, Q), method="batch", bootstrap=0)
        auto = calibrate(*streams_of(P, Q), bootstrap=0)
        assert transform_difference(forced.X, X)[0] > 2 * transform_difference(auto.X, X)[0]
        assert forced.verdict == "doubtful" and "residuals" in {f.check for f in forced.findings}
        assert auto.verdict == "ok", auto.findings


# --------------------------------------------------------------------------- CLI


def run_cli(*args: object) -> dict:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.stderr, result.exception)
    return json.loads(result.stdout)


def test_auto_picks_batch_on_scrambled_motion_files(tmp_path: Path) -> None:
    done = CliRunner().invoke(cli, ["simulate", "--seed", "7", "--n", "50", "--out", tmp_path])
    assert done.exit_code == 0
    data = run_cli(
        "solve", tmp_path / "A.csv", tmp_path / "B.csv", "--truth", tmp_path / "truth.yaml",
        "--format", "json",
    )  # fmt: skip
    assert data["method"] == "batch"
    assert data["choice"]["method"] == "batch"
    assert "motion files" in data["choice"]["reason"]
    assert data["errors"]["rotation_rad"] < 1e-12
    assert data["errors"]["translation_rel"] < 1e-12


def test_solve_cli_writes_y_residuals_and_choice(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    P, Q, _X, Y = station(20, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    from axxb_cli.io.writers import write_stream_csv

    write_stream_csv(tmp_path / "hand.csv", PoseStream(np.arange(20.0), P))
    write_stream_csv(tmp_path / "eye.csv", PoseStream(np.arange(20.0), Q))
    data = run_cli("solve", tmp_path / "hand.csv", tmp_path / "eye.csv", "--format", "json")
    assert data["method"] == "park"
    assert data["choice"]["candidates"][0]["method"] == "park"
    rot, trans = transform_difference(np.array(data["Y"]["X"]), Y)
    assert rot < np.deg2rad(0.5) and trans < 0.01
    assert set(data["residuals"]) >= {"rotation_deg", "translation", "worst_stamps"}
    assert data["verdict"] == "ok"
    forced = run_cli(
        "solve", tmp_path / "hand.csv", tmp_path / "eye.csv", "--format", "json",
        "-m", "daniilidis", "--no-refine",
    )  # fmt: skip
    assert forced["method"] == "daniilidis" and "choice" not in forced
    assert "refinement" not in forced


def test_compare_shows_every_method_and_marks_the_choice() -> None:
    rng = np.random.default_rng(8)
    P, Q, X, _ = station(20, rng, "eye_to_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    comparison = compare_recordings(*streams_of(P, Q))
    assert list(comparison.methods) == list(SOLVERS)
    assert comparison.choice is not None and comparison.choice["method"] == "park"
    for method in HANDEYE + ROBOTWORLD:
        entry = comparison.methods[method]
        assert entry["family"] == "paired" and entry["time_s"] > 0
        assert entry["residuals"]["rotation_deg"]["median"] < 0.5
        assert 0 < entry["uncertainty"]["rotation_std_deg"] < 0.5
        assert transform_difference(np.array(entry["X"]), X)[0] < np.deg2rad(0.5)
    assert comparison.methods["batch"]["family"] == "correspondence-free"
    # batch has its bootstrap too; on 20 noisy stations it is far less certain than park
    spread = comparison.methods["batch"]["uncertainty"]
    park_spread = comparison.methods["park"]["uncertainty"]
    assert spread["resamples"] == 50 and spread["rotation_std_deg"] > 0
    assert spread["rotation_std_deg"] > 2 * park_spread["rotation_std_deg"]
    from axxb_cli.cli.tables import format_side_by_side

    text = format_side_by_side(comparison.methods, comparison.choice)
    assert "park*" in text and "shah" in text and "batch" in text


def test_paired_methods_need_pairs() -> None:
    a = PoseStream(np.arange(20.0), se3.exp(np.random.default_rng(1).normal(size=(20, 6))))
    b = PoseStream(np.arange(20.0) + 100.0, a.poses)
    with pytest.raises(AxxbError):
        calibrate(a, b, method="park", sync="off")

"""`axxb solve` / `axxb compare A B` on recordings: clock sync, outlier rejection, bootstrap
uncertainty, the time-aligned answer and the half-vs-half stability (docs/real-data.md).

The simulated recording: a smooth hand trajectory (sums of sinusoids in the Lie algebra),
the hand stream at 50 Hz, the eye stream at 30 Hz on a clock 0.2 s behind, with jitter,
dropped frames, gaps, Gaussian pose noise and three gross outliers; X known. The real one:
the 16 s excerpt of the ETH PrimeSense recording in tests/data (BSD-3-Clause).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from axxb_cli.cli import options
from axxb_cli.cli.main import cli
from axxb_cli.core import likelihood, motions, se3, simulate, uncertainty
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.stream import PoseStream
from axxb_cli.core.sync import TRAJECTORY_GROWTH, trajectory_growth

DATA = Path(__file__).parent / "data"
CLOCK_OFFSET = 0.2  # seconds to add to the eye's stamps
EYE_RATE = 30.0


def invoke(*args: object) -> tuple[str, str]:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, (result.exit_code, result.stderr, result.exception)
    return result.stdout, result.stderr


def solve_json(*args: object) -> tuple[dict, str]:
    """``axxb solve ARGS --format json``; these tests are about the correspondence-free
    pipeline, so ``--method batch`` unless a method is given (``auto`` would pick the
    refined paired answer on these recordings: tests/test_paired_pipeline.py)."""
    if "-m" not in args and "--method" not in args:
        args = (*args, "--method", "batch")
    stdout, stderr = invoke("solve", *args, "--format", "json")
    return json.loads(stdout), stderr


def write_pose_csv(path: Path, t: np.ndarray, poses: np.ndarray) -> Path:
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    rows = np.column_stack([t, poses[:, :3, 3], q])
    path.write_text(
        "t,x,y,z,qx,qy,qz,qw\n" + "\n".join(",".join(f"{v:.17g}" for v in r) for r in rows) + "\n"
    )
    return path


def _random_transform(rng: np.random.Generator, spread: float) -> np.ndarray:
    rotation = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    return se3.make_transform(rotation, rng.normal(0.0, spread, 3))


def recording(directory: Path, seed: int, duration: float = 24.0) -> tuple[Path, Path, np.ndarray]:
    """(hand CSV, eye CSV, X): the realistic recording described in the module docstring."""
    rng = np.random.default_rng(seed)
    X = _random_transform(rng, 0.08)
    target = _random_transform(rng, 1.0)  # the eye's world frame in the hand's base
    start = _random_transform(rng, 0.5)
    amplitude = np.zeros((3, 6))
    amplitude[:, :3] = np.array([0.6, 0.35, 0.2]) / np.sqrt(3) * rng.uniform(0.6, 1.4, (3, 3))
    amplitude[:, 3:] = 0.25 / np.sqrt(3) * rng.uniform(0.5, 1.5, (3, 3))
    frequency = rng.uniform(0.05, 0.4, (3, 6))
    phase = rng.uniform(0.0, 2.0 * np.pi, (3, 6))

    def hand(t: np.ndarray) -> np.ndarray:
        waves = np.sin(2 * np.pi * frequency * t[:, None, None] + phase)
        return start @ se3.exp(np.einsum("kc,nkc->nc", amplitude, waves))

    t_a = np.arange(0.0, duration, 1.0 / 50.0)
    noise_a = np.concatenate(
        [rng.normal(0, np.radians(0.02), (t_a.size, 3)), rng.normal(0, 2e-4, (t_a.size, 3))], 1
    )
    poses_a = hand(t_a) @ se3.exp(noise_a)
    t_b = np.arange(0.3, duration - 0.3, 1.0 / EYE_RATE) + rng.normal(0.0, 5e-4)
    keep = rng.random(t_b.size) > 0.05  # dropped frames
    for _ in range(4):  # gaps: the target out of view
        g0 = rng.uniform(0.0, duration)
        keep &= ~((t_b > g0) & (t_b < g0 + rng.uniform(0.4, 1.5)))
    t_b = t_b[keep]
    noise_b = np.concatenate(
        [rng.normal(0, np.radians(0.3), (t_b.size, 3)), rng.normal(0, 0.003, (t_b.size, 3))], 1
    )
    poses_b = se3.inverse(target) @ hand(t_b) @ X @ se3.exp(noise_b)
    bad = rng.choice(np.arange(3, t_b.size - 3), 3, replace=False)
    gross = rng.normal(0.0, 1.0, (3, 6))
    gross[:, :3] *= np.radians(30.0) / np.linalg.norm(gross[:, :3], axis=1, keepdims=True)
    gross[:, 3:] *= 0.3 / np.linalg.norm(gross[:, 3:], axis=1, keepdims=True)
    poses_b[bad] = poses_b[bad] @ se3.exp(gross)
    a = write_pose_csv(directory / "hand.csv", t_a, poses_a)
    b = write_pose_csv(directory / "eye.csv", t_b - CLOCK_OFFSET, poses_b)
    return a, b, X


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, np.ndarray]:
    return recording(tmp_path_factory.mktemp("recording"), seed=1)


@pytest.fixture(scope="module")
def default_solve(rec: tuple[Path, Path, np.ndarray]) -> tuple[dict, str]:
    a, b, _ = rec
    return solve_json(a, b, "--bootstrap", "50")


# --------------------------------------------------------------------------- solve


def test_defaults_find_the_clock_offset(default_solve: tuple[dict, str]) -> None:
    data, stderr = default_solve
    sync = data["sync"]
    assert sync["mode"] == "auto" and sync["applied"] is True
    assert abs(sync["offset_s"] - CLOCK_OFFSET) < 1.0 / EYE_RATE
    assert abs(sync["offset_s"] - CLOCK_OFFSET) < 2e-3  # in fact within 2 ms
    assert sync["total_offset_s"] == sync["offset_s"] and sync["time_offset_s"] == 0.0
    assert sync["correlation"] > 0.9
    # the offset pairs the streams better than no shift (that is why it was applied)
    assert sync["residual_rad"] < sync["residual_without_rad"]
    assert "clock offset +" in stderr and "added to B's stamps" in stderr


def test_defaults_reject_the_gross_outliers(default_solve: tuple[dict, str]) -> None:
    data, stderr = default_solve
    robust = data["robust"]
    assert robust["mode"] == "temporal"
    assert robust["b"]["rejected"] >= 3
    assert robust["b"]["rejected"] <= 6  # and barely any good pose
    assert robust["a"]["rejected"] <= 2
    assert data["inputs"]["b"]["samples"] == robust["b"]["kept"]
    # a few outliers are normal for a tracker: a note on stderr, not a warning
    assert not any("rejected as isolated outliers" in w for w in data["warnings"])
    total = robust["b"]["rejected"] + robust["b"]["kept"]
    assert f"{robust['b']['rejected']} of {total} poses rejected as isolated outliers" in stderr


def test_batch_defaults_recover_x_within_the_reported_uncertainty(
    rec: tuple[Path, Path, np.ndarray],
) -> None:
    """The correspondence-free pipeline (batch with its defaults: uniform motions, block
    bootstrap); the automatic choice may pick a paired answer on this recording."""
    a, b, X = rec
    data, stderr = solve_json(a, b, "--bootstrap", "50", "--method", "batch")
    assert data["motions"]["construction"] == "uniform"
    rotation, translation = transform_difference(np.array(data["X"]), X)
    assert np.degrees(rotation) < 1.0 and translation < 0.01
    spread = data["uncertainty"]
    assert spread["resamples"] == 50 and spread["scheme"] == "blocks" and spread["seed"] == 0
    assert spread["failed"] == 0
    assert np.degrees(rotation) <= spread["rotation_percentiles_deg"]["p95"]
    assert translation <= spread["translation_percentiles"]["p95"]
    # informative, not just huge
    assert spread["rotation_percentiles_deg"]["p95"] < 10 * max(np.degrees(rotation), 0.1)
    line = [s for s in stderr.splitlines() if "uncertainty (50 bootstrap resamples" in s]
    assert len(line) == 1
    assert f"rotation {spread['rotation_std_deg']:.3g} deg std" in line[0]


def test_uncertainty_covers_the_true_error_over_seeds(tmp_path: Path) -> None:
    """The time-block bootstrap's p95 covers the actual error in >= 90 % of recordings."""
    covered = []
    for seed in range(10, 30):
        directory = tmp_path / str(seed)
        directory.mkdir()
        a, b, X = recording(directory, seed, duration=16.0)
        data, _ = solve_json(a, b, "--bootstrap", "40", "--seed", seed)
        rotation, translation = transform_difference(np.array(data["X"]), X)
        spread = data["uncertainty"]
        covered.append(
            np.degrees(rotation) <= spread["rotation_percentiles_deg"]["p95"]
            and translation <= spread["translation_percentiles"]["p95"]
        )
        assert abs(data["sync"]["offset_s"] - CLOCK_OFFSET) < 1.0 / EYE_RATE
    assert np.mean(covered) >= 0.9, covered


def test_the_pipeline_steps_can_be_switched_off(
    rec: tuple[Path, Path, np.ndarray], default_solve: tuple[dict, str]
) -> None:
    a, b, X = rec
    data, stderr = solve_json(a, b, "--sync", "off", "--no-robust", "--bootstrap", "0")
    assert data["sync"] == {
        "mode": "off",
        "applied": False,
        "offset_s": 0.0,
        "time_offset_s": 0.0,
        "total_offset_s": 0.0,
    }
    assert data["robust"] == {"mode": "off"}
    assert "uncertainty" not in data and "uncertainty" not in stderr
    robust = default_solve[0]["robust"]["b"]
    assert data["inputs"]["b"]["samples"] == robust["kept"] + robust["rejected"]
    # batch without the clock offset and with the outliers is worse than with the defaults
    # (the refined paired answer, which fits the offset itself, is not)
    off, _ = solve_json(a, b, "--sync", "off", "--no-robust", "--bootstrap", "0", "-m", "batch")
    on, _ = solve_json(a, b, "--bootstrap", "0", "-m", "batch")
    wrong, _ = transform_difference(np.array(off["X"]), X)
    right, _ = transform_difference(np.array(on["X"]), X)
    assert wrong > 2 * right


def test_time_offset_is_applied_first_and_the_total_reported(
    rec: tuple[Path, Path, np.ndarray],
) -> None:
    a, b, _ = rec
    data, stderr = solve_json(a, b, "--time-offset", "0.15", "--bootstrap", "0")
    sync = data["sync"]
    assert sync["time_offset_s"] == 0.15
    assert abs(sync["offset_s"] - 0.05) < 2e-3
    assert sync["total_offset_s"] == pytest.approx(0.15 + sync["offset_s"])
    assert abs(sync["total_offset_s"] - CLOCK_OFFSET) < 2e-3
    assert "with --time-offset" in stderr


def test_bootstrap_is_seeded_and_its_scheme_selectable(rec: tuple[Path, Path, np.ndarray]) -> None:
    a, b, _ = rec
    common = ("--sync", "off", "--time-offset", str(CLOCK_OFFSET), "--bootstrap", "20")
    first, _ = solve_json(a, b, *common, "--seed", "4")
    again, _ = solve_json(a, b, *common, "--seed", "4")
    other, _ = solve_json(a, b, *common, "--seed", "5")
    assert first["uncertainty"] == again["uncertainty"]
    assert first["uncertainty"]["rotation_std_deg"] != other["uncertainty"]["rotation_std_deg"]
    independent, _ = solve_json(a, b, *common, "--bootstrap-scheme", "independent")
    assert independent["uncertainty"]["scheme"] == "independent"
    assert independent["uncertainty"]["block_s"] is None
    assert first["uncertainty"]["block_s"] > 0


def test_kronecker_on_the_synchronised_streams(rec: tuple[Path, Path, np.ndarray]) -> None:
    a, b, X = rec
    data, _ = solve_json(a, b, "-m", "kronecker", "--bootstrap", "20")
    assert data["sync"]["applied"] is True
    assert data["motions"]["pairs"] > 500
    rotation, translation = transform_difference(np.array(data["X"]), X)
    assert np.degrees(rotation) < 0.5 and translation < 0.01
    assert data["uncertainty"]["method"] == "kronecker"


def test_yaml_output_holds_the_same_sections(rec: tuple[Path, Path, np.ndarray]) -> None:
    a, b, _ = rec
    stdout, _ = invoke("solve", a, b, "--bootstrap", "10", "--method", "batch")
    data = yaml.safe_load(stdout)
    keys = list(data)
    assert keys.index("motions") < keys.index("sync") < keys.index("robust")
    assert keys.index("robust") < keys.index("uncertainty") < keys.index("inputs")
    as_json, _ = solve_json(a, b, "--bootstrap", "10")
    assert data == as_json


# --------------------------------------------------------------------------- no trajectory


def test_independent_draws_skip_sync_and_outlier_rejection(tmp_path: Path) -> None:
    """Logs of `axxb simulate` hold independent draws at integer stamps: sync and outlier
    rejection do not apply, the offset stays 0 and X is exact (the paper's accuracy)."""
    invoke("simulate", "--seed", "3", "--n", "40", "--format", "mcap", "--out", tmp_path)
    log, truth = tmp_path / "sim.mcap", tmp_path / "truth.yaml"
    data, stderr = solve_json(
        log, log, "--a-topic", "/hand/pose", "--b-topic", "/eye/pose", "--truth", truth,
        "--method", "batch",
    )  # fmt: skip
    assert data["sync"]["applied"] is False and data["sync"]["offset_s"] == 0.0
    assert "not a sampled trajectory" in data["sync"]["note"]
    assert data["robust"]["a"]["rejected"] == data["robust"]["b"]["rejected"] == 0
    assert "skipped" in data["robust"]["a"]
    assert data["errors"]["rotation_rad"] <= 1e-12
    assert data["errors"]["translation_rel"] <= 1e-12
    assert data["warnings"] == []
    # no bootstrap by default for independent draws; asked for, it resamples A and B
    # independently (time blocks would break the scrambled sets' equal distributions)
    assert "uncertainty" not in data
    assert "clock offset" not in stderr and "uncertainty" not in stderr
    asked, _ = solve_json(
        log, log, "--a-topic", "/hand/pose", "--b-topic", "/eye/pose", "--bootstrap", "20",
        "--method", "batch", "--fail-on", "never",
    )  # fmt: skip
    assert asked["uncertainty"]["scheme"] == "independent"
    # asked for explicitly, the skip is a warning
    explicit, stderr = solve_json(
        log, log, "--a-topic", "/hand/pose", "--b-topic", "/eye/pose", "--sync", "auto",
        "--robust", "--bootstrap", "0", "--method", "batch",
    )  # fmt: skip
    assert explicit["X"] == data["X"]
    assert sum("not a sampled trajectory" in w for w in explicit["warnings"]) == 3
    assert "axxb: warning:" in stderr
    # the default (auto) pairs the logs by their stamps: the consensus drops the pairs
    # that lost their partner (30 % of 40, simulate's default rate) and X stays exact
    auto, _ = solve_json(
        log, log, "--a-topic", "/hand/pose", "--b-topic", "/eye/pose", "--truth", truth,
        "--bootstrap", "0", "--method", "auto",
    )  # fmt: skip
    assert auto["method"] == "park"
    assert auto["errors"]["rotation_rad"] <= 1e-12
    assert auto["errors"]["translation_rel"] <= 1e-12
    assert auto["consensus"]["rejected"] == 12


def test_trajectory_growth_separates_recordings_from_draws() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(200) * 0.02
    smooth = PoseStream(t, se3.exp(np.outer(np.sin(t), [0.5, 0.2, -0.3, 0.1, 0.0, 0.2])))
    draws = PoseStream(t, se3.exp(rng.normal(scale=0.2, size=(200, 6))))
    assert trajectory_growth(smooth) > 3.5  # ~4 for a dense smooth trajectory
    assert trajectory_growth(draws) < 1.2  # ~1 for independent draws
    assert trajectory_growth(draws) < TRAJECTORY_GROWTH < trajectory_growth(smooth)


# --------------------------------------------------------------------------- motion files


def test_motion_files_robust_only_when_asked(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "2", "--n", "80", "--scramble", "0", "--out", tmp_path)
    a, b, truth = tmp_path / "A.csv", tmp_path / "B.csv", tmp_path / "truth.yaml"
    plain, stderr = solve_json(a, b, "--truth", truth)
    assert {"sync", "robust", "uncertainty"}.isdisjoint(plain) and stderr == ""
    # replace 3 B motions by gross errors
    rows = b.read_text().splitlines()
    header, body = rows[:2], rows[2:]
    rng = np.random.default_rng(1)
    for k in (5, 30, 61):
        t = body[k].split(",")[0]
        bad = se3.exp(np.concatenate([rng.normal(size=3), 40 * rng.normal(size=3)]))
        q = Rotation.from_matrix(bad[:3, :3]).as_quat()
        body[k] = ",".join([t, *(f"{v:.17g}" for v in (*bad[:3, 3], *q))])
    noisy = tmp_path / "B_outliers.csv"
    noisy.write_text("\n".join(header + body) + "\n")
    spoiled, _ = solve_json(a, noisy, "--truth", truth)
    trimmed, _ = solve_json(a, noisy, "--truth", truth, "--robust")
    assert trimmed["robust"]["mode"] == "mahalanobis"
    assert trimmed["robust"]["b"]["rejected"] >= 3
    assert trimmed["robust"]["a"]["rejected"] == 0
    assert trimmed["n_b"] == 80 - trimmed["robust"]["b"]["rejected"]
    # the outliers' translations spoil t_X; trimmed, it is back near the truth (A keeps
    # the outliers' partners, so the sets are not exactly conjugate any more)
    assert trimmed["errors"]["translation_rel"] < spoiled["errors"]["translation_rel"] / 10
    # kronecker pairs rows: a pair goes when either motion is cut, the rest still correspond
    kron, _ = solve_json(a, noisy, "--truth", truth, "--robust", "-m", "kronecker")
    assert kron["robust"]["pairs_rejected"] >= 3
    assert kron["n_a"] == kron["n_b"] == 80 - kron["robust"]["pairs_rejected"]
    assert kron["errors"]["rotation_rad"] < 1e-9


def test_motion_files_bootstrap_independent_on_request(tmp_path: Path) -> None:
    invoke(
        "simulate", "--seed", "2", "--n", "60", "--noise-rot", "0.01", "--noise-trans", "0.01",
        "--out", tmp_path,
    )  # fmt: skip
    a, b = tmp_path / "A.csv", tmp_path / "B.csv"
    # about the bootstrap's scheme: the verdict (flipping replicates) is not the point here
    data, stderr = solve_json(a, b, "--bootstrap", "30", "--fail-on", "never")
    assert data["uncertainty"]["scheme"] == "independent"
    assert data["uncertainty"]["rotation_std_deg"] > 0
    assert "uncertainty (30 bootstrap resamples, independent)" in stderr


def test_options_that_need_pose_streams_are_refused_on_motion_files(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "2", "--out", tmp_path)
    a, b = tmp_path / "A.csv", tmp_path / "B.csv"
    runner = CliRunner()
    for extra, needle in (
        (["--sync", "auto"], "--sync auto needs pose streams"),
        (["--bootstrap", "10", "--bootstrap-scheme", "blocks"], "--bootstrap-scheme independent"),
    ):
        result = runner.invoke(cli, ["solve", str(a), str(b), *extra])
        assert result.exit_code == 1, result.stderr
        assert result.stderr.startswith("axxb: error: ") and needle in result.stderr
        assert str(a) in result.stderr
        assert result.stdout == ""
    result = runner.invoke(cli, ["solve", str(a), str(b), "--bootstrap", "1"])
    assert result.exit_code == 2 and "at least 2" in result.stderr


def test_cli_constants_follow_the_core() -> None:
    """options.py repeats the core's names so that --help does not import numpy."""
    assert options.CONSTRUCTIONS == motions.CONSTRUCTIONS
    assert options.DEFAULT_CONSTRUCTION == motions.DEFAULT_CONSTRUCTION
    assert set(options.BOOTSTRAP_SCHEMES) == set(uncertainty.SCHEMES)
    assert options.DEFAULT_BOOTSTRAP == uncertainty.DEFAULT_RESAMPLES
    assert options.FITS == likelihood.FITS
    assert options.GENERATORS == simulate.GENERATORS
    assert options.DEFAULT_FIT == likelihood.DEFAULT_FIT
    from axxb_cli import options as library_options
    from axxb_cli.choice import AUTO
    from axxb_cli.core import solvers

    assert options.default_method() == library_options.DEFAULT_METHOD == solvers.DEFAULT_METHOD
    assert solvers.DEFAULT_METHOD == AUTO


# --------------------------------------------------------------------------- compare A B


def test_compare_shows_the_time_aligned_answer_and_the_stability(
    rec: tuple[Path, Path, np.ndarray], tmp_path: Path
) -> None:
    a, b, X = rec
    out = tmp_path / "compare.json"
    text, _ = invoke("compare", a, b, "-o", out)
    assert "time-aligned answer: kronecker on" in text
    assert "each method against the time-aligned answer" in text
    assert "stability: X of the first half against X of the second half" in text
    data = json.loads(out.read_text())
    assert abs(data["sync"]["offset_s"] - CLOCK_OFFSET) < 2e-3
    assert data["robust"]["b"]["rejected"] >= 3
    aligned = data["aligned"]
    assert aligned["offset_s"] == data["sync"]["total_offset_s"]
    assert aligned["pairs"] > 500
    rotation, translation = transform_difference(np.array(aligned["X"]), X)
    assert np.degrees(rotation) < 0.5 and translation < 0.01
    for method, result in data["methods"].items():
        d = aligned["differences"][method]
        expected = transform_difference(np.array(result["X"]), np.array(aligned["X"]))
        assert d["rotation_deg"] == pytest.approx(np.degrees(expected[0]))
        assert d["translation"] == pytest.approx(expected[1])
        assert d["rotation_deg"] < 1.0 and d["translation"] < 0.015
        assert f"{d['rotation_deg']:.3g}" in text
    stability = data["stability"]
    assert set(stability["methods"]) == set(data["methods"])
    for method, entry in stability["methods"].items():
        first, second = np.array(entry["first"]["X"]), np.array(entry["second"]["X"])
        rotation, translation = transform_difference(first, second)
        assert entry["rotation_deg"] == pytest.approx(np.degrees(rotation))
        assert entry["translation"] == pytest.approx(translation)
        # each half still recovers X
        for half in (first, second):
            assert np.degrees(transform_difference(half, X)[0]) < 3.0
        assert 0 < entry["first"]["n_a"] < data["methods"][method]["n_a"]


def test_compare_on_the_real_excerpt(tmp_path: Path) -> None:
    """16 s of the ETH PrimeSense recording: offset ~10 ms, batch within 1 deg / 25 mm of
    the time-aligned answer (the excerpt's measured agreement, with a margin)."""
    out = tmp_path / "excerpt.json"
    text, _ = invoke(
        "compare",
        DATA / "primesense_excerpt_hand.csv",
        DATA / "primesense_excerpt_eye.csv",
        "-o",
        out,
    )
    data = json.loads(out.read_text())
    assert data["sync"]["applied"] is True
    assert 0.004 < data["sync"]["offset_s"] < 0.020
    assert data["sync"]["correlation"] > 0.9
    assert "clock offset added to B's stamps: +" in text
    aligned = data["aligned"]
    assert aligned["pairs"] > 350
    assert np.degrees(aligned["metrics"]["rotation_residual_rad"]) < 3.0
    batch = aligned["differences"]["batch"]
    assert batch["rotation_deg"] < 1.0 and batch["translation"] < 0.025
    for method, entry in data["stability"]["methods"].items():
        assert "error" not in entry, (method, entry)
        assert np.isfinite(entry["rotation_deg"]) and np.isfinite(entry["translation"])
    # kronecker's halves agree within a few degrees; so do the batch methods' on 8 s each
    assert data["stability"]["methods"]["kronecker"]["rotation_deg"] < 3.0
    assert data["stability"]["methods"]["batch"]["rotation_deg"] < 10.0


def test_compare_on_motion_files_has_no_time_sections(tmp_path: Path) -> None:
    invoke("simulate", "--seed", "7", "--out", tmp_path)
    out = tmp_path / "all.json"
    invoke("compare", tmp_path / "A.csv", tmp_path / "B.csv", "-o", out)
    data = json.loads(out.read_text())
    assert {"aligned", "stability", "sync", "robust"}.isdisjoint(data)


def test_fit_is_selectable_and_reported(
    rec: tuple[Path, Path, np.ndarray],
) -> None:
    a, b, X = rec
    default, _ = solve_json(a, b, "--bootstrap", "20")
    paper, _ = solve_json(a, b, "--bootstrap", "20", "--fit", "paper")
    # the default fit (windows) is the gated one while the CLI passes no motion times
    assert default["fit"] in ("windows", "gated")
    assert paper["fit"] == "paper"
    # different t_X; both near the truth on this recording
    assert np.linalg.norm(np.array(default["X"])[:3, 3] - np.array(paper["X"])[:3, 3]) > 1e-5
    for data in (default, paper):
        assert transform_difference(np.array(data["X"]), X)[1] < 0.01
    # the bootstrap uses the estimator of the estimate
    assert default["uncertainty"] != paper["uncertainty"]
    kronecker, _ = solve_json(a, b, "-m", "kronecker", "--bootstrap", "0")
    assert "fit" not in kronecker


def test_experiment_accepts_the_fit(tmp_path: Path) -> None:
    out = tmp_path / "sweep.json"
    args = ["compare", "--trials", "2", "--rates", "0,0.5", "--methods", "batch1"]
    result = CliRunner().invoke(cli, [*args, "--fit", "paper", "-o", str(out)])
    assert result.exit_code == 0, result.stderr
    data = json.loads(out.read_text())
    assert data["parameters"]["fit"] == "paper"
    result = CliRunner().invoke(cli, [*args, "-o", str(out)])
    assert json.loads(out.read_text())["parameters"]["fit"] == likelihood.DEFAULT_FIT


def test_experiment_mode_refuses_the_stream_options() -> None:
    for extra in (["--sync", "off"], ["--no-robust"]):
        result = CliRunner().invoke(cli, ["compare", "--trials", "1", *extra])
        assert result.exit_code == 2
        assert "applies to files A B" in result.stderr

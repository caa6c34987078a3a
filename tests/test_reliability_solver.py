"""Issue 5, solvers: data the solvers cannot use is refused or warned about, with numbers.

Thresholds (axxb_cli.core.solvers, documented in docs/troubleshooting.md):
EIGENGAP_REFUSE (refuse: R_X undefined), EIGENGAP_WARN (warn: X poorly determined),
SPECTRUM_MISMATCH_WARN (the rotation-covariance spectra of A and B differ, Eq. 18),
RESIDUAL_WARN_RAD (Eq. 17 unsatisfied), CANDIDATE_TIE_RATIO (Eq. 21 sign choice tied).
Every case goes through `axxb solve` and checks exit code, message and output file.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from reliability_common import (
    OutputGuard,
    assert_cli_error,
    assert_rigid,
    json_output,
    run_cli,
    stderr_lines,
    write_motions,
    write_poses,
)

from axxb_cli.core import se3
from axxb_cli.core.keyequations import (
    EIGENGAP_REFUSE,
    EIGENGAP_WARN,
    RESIDUAL_WARN_RAD,
    SPECTRUM_MISMATCH_WARN,
)
from axxb_cli.core.simulate import add_noise, generate, random_transform
from axxb_cli.core.solvers import SOLVERS

#: The paper's methods (the paired classical methods have their own tests:
#: test_core_handeye.py, test_paired_pipeline.py).
METHODS = ["batch", "batch1", "batch2", "kronecker"]
BATCH_METHODS = [name for name, spec in SOLVERS.items() if not spec.needs_correspondence]


@pytest.fixture
def guard(tmp_path: Path) -> OutputGuard:
    return OutputGuard(tmp_path / "results")


@pytest.fixture(scope="module")
def truth() -> np.ndarray:
    return random_transform(np.random.default_rng(11))


def conjugate(X: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A_i = X B_i X^-1 (Eq. 46): exact partners of the B_i."""
    return X @ B @ se3.inverse(X)


def simulated(
    tmp_path: Path, truth: np.ndarray, n: int = 40, seed: int = 3
) -> tuple[Path, Path, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A, B = generate("eq44", n, 0.9, truth, random_transform(rng), rng)
    return write_motions(tmp_path / "A.csv", A), write_motions(tmp_path / "B.csv", B), A, B


def whitened_rotations(
    n: int, variances: tuple[float, float, float], rng: np.random.Generator
) -> np.ndarray:
    """(n, 3) rotation vectors with zero mean and exactly the given covariance."""
    w = rng.normal(size=(n, 3))
    w -= w.mean(axis=0)
    w = w @ np.linalg.inv(np.linalg.cholesky(np.cov(w.T))).T
    return w * np.sqrt(np.asarray(variances))


# --------------------------------------------------------------------------- counts


@pytest.mark.parametrize("method", METHODS)
def test_fewer_motions_than_the_method_needs(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray, method: str
) -> None:
    need = SOLVERS[method].min_motions
    a, _, _, B = simulated(tmp_path, truth)
    few = write_motions(tmp_path / "few.csv", B[: need - 1])
    result = run_cli("solve", a, few, "--method", method, "-o", guard.path)
    message = assert_cli_error(result, 1, f"{need - 1} motions", f"{method} needs at least {need}")
    assert str(few) in message, f"the message does not name the file: {message}"
    guard.assert_untouched()


def test_kronecker_with_unequal_counts(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray
) -> None:
    a, _, _, B = simulated(tmp_path, truth, n=30)
    b = write_motions(tmp_path / "B20.csv", B[:20])
    result = run_cli("solve", a, b, "--method", "kronecker", "--kind", "motions", "-o", guard.path)
    assert_cli_error(result, 1, "kronecker needs corresponding pairs", "30 A and 20 B")
    guard.assert_untouched()


def test_kronecker_without_pairs_within_max_dt(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray
) -> None:
    rng = np.random.default_rng(4)
    P = se3.exp(0.6 * rng.normal(size=(30, 6)))
    hand = write_poses(tmp_path / "hand.csv", P, np.arange(30.0))
    eye = write_poses(tmp_path / "eye.csv", P @ truth, np.arange(30.0) + 0.5)
    result = run_cli(
        "solve", hand, eye, "--method", "kronecker", "--max-dt", "0.1", "-o", guard.path
    )
    assert_cli_error(result, 1, str(hand), str(eye), "only 0 time-aligned pairs", "--max-dt 0.1")
    guard.assert_untouched()
    # The same streams pair up once --max-dt spans the offset, and X is recovered.
    ok = json_output(
        run_cli("solve", hand, eye, "--method", "kronecker", "--max-dt", "1", "--format", "json")
    )
    assert ok["motions"]["pairs"] >= 28


def test_streams_whose_time_ranges_do_not_overlap(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray
) -> None:
    rng = np.random.default_rng(5)
    P = se3.exp(0.6 * rng.normal(size=(30, 6)))
    hand = write_poses(tmp_path / "hand.csv", P, np.arange(30.0))
    eye = write_poses(tmp_path / "eye.csv", P @ truth, np.arange(30.0) + 100.0)
    for method in ("batch", "kronecker"):
        result = run_cli("solve", hand, eye, "--method", method, "-o", guard.path)
        assert_cli_error(result, 1, str(hand), str(eye), "do not overlap", "--time-offset")
        guard.assert_untouched()


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("method", METHODS)
def test_all_rotations_about_one_axis_are_refused(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray, method: str
) -> None:
    """Rotations about one axis: Eqs. (19)-(21) (and kronecker's null space) are undefined."""
    rng = np.random.default_rng(6)
    xi = np.zeros((30, 6))
    xi[:, 2] = rng.uniform(-1.0, 1.0, 30)
    xi[:, 3:] = rng.normal(size=(30, 3))
    B = se3.exp(xi)
    a = write_motions(tmp_path / "A.csv", conjugate(truth, B))
    b = write_motions(tmp_path / "B.csv", B)
    result = run_cli("solve", a, b, "--method", method, "-o", guard.path)
    message = assert_cli_error(result, 1)
    if method == "kronecker":
        assert "single axis" in message, message
    else:
        gap = re.search(r"relative eigen-gap of their rotation covariance is ([0-9.e+-]+)", message)
        assert gap is not None, message
        assert float(gap.group(1)) < EIGENGAP_REFUSE
        assert f"(< {EIGENGAP_REFUSE:g})" in message and "Eqs. 19-21" in message
    assert str(a) in message or str(b) in message, f"the message names no file: {message}"
    guard.assert_untouched()


def test_rotations_nearly_about_one_axis_are_refused(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray
) -> None:
    """Rotations about z plus 1e-5 rad wobble: two tiny, nearly equal eigenvalues."""
    rng = np.random.default_rng(7)
    xi = np.zeros((30, 6))
    xi[:, :3] = whitened_rotations(30, (1e-10, 1.0000001e-10, 0.3), rng)
    xi[:, 3:] = rng.normal(size=(30, 3))
    B = se3.exp(xi)
    a = write_motions(tmp_path / "A.csv", conjugate(truth, B))
    b = write_motions(tmp_path / "B.csv", B)
    result = run_cli("solve", a, b, "-o", guard.path)
    assert_cli_error(result, 1, "span too few axes", "relative eigen-gap")
    guard.assert_untouched()


@pytest.mark.parametrize("method", METHODS)
def test_motions_without_rotation_are_refused(
    tmp_path: Path, guard: OutputGuard, truth: np.ndarray, method: str
) -> None:
    """Pure translations (a gantry, a linear stage): no rotation at all, R_X undefined."""
    rng = np.random.default_rng(10)
    B = np.tile(np.eye(4), (20, 1, 1))
    B[:, :3, 3] = rng.normal(size=(20, 3))
    a = write_motions(tmp_path / "A.csv", conjugate(truth, B))
    b = write_motions(tmp_path / "B.csv", B)
    result = run_cli("solve", a, b, "--method", method, "-o", guard.path)
    message = assert_cli_error(result, 1)
    assert (
        "undetermined" in message
        or "span too few axes" in message
        or "cannot determine X" in message  # the paired methods' axis-spread check
    ), message
    guard.assert_untouched()


@pytest.mark.parametrize("relative_gap", [1e-4, 3e-3])
def test_nearly_coinciding_eigenvalues_warn_with_the_number(
    tmp_path: Path, truth: np.ndarray, relative_gap: float
) -> None:
    """Two rotation-covariance eigenvalues within EIGENGAP_WARN: X returned, with a warning."""
    rng = np.random.default_rng(8)
    n = 400
    xi = np.zeros((n, 6))
    xi[:, :3] = whitened_rotations(n, (0.2, 0.2 * (1.0 + relative_gap), 0.08), rng)
    xi[:, 3:] = rng.normal(size=(n, 3))
    B = se3.exp(xi)
    a = write_motions(tmp_path / "A.csv", conjugate(truth, B))
    b = write_motions(tmp_path / "B.csv", B)
    result = run_cli("solve", a, b, "--format", "json")
    out = json_output(result)
    assert_rigid(out["X"])
    measured = out["metrics"]["eigengap_b"]
    assert EIGENGAP_REFUSE < measured < EIGENGAP_WARN
    assert measured == pytest.approx(relative_gap / (1.0 + relative_gap), rel=1e-6)
    poorly = [w for w in out["warnings"] if "poorly determined" in w]
    assert len(poorly) == 2, out["warnings"]  # one for A, one for B
    assert f"relative eigen-gap {measured:.2e}" in poorly[1]
    assert f"< {EIGENGAP_WARN:g}" in poorly[1]
    assert all(f"axxb: warning: {w}" in stderr_lines(result.stderr) for w in poorly)


# --------------------------------------------------------------------------- fit


def test_unrelated_b_stream_warns_with_the_spectrum_mismatch(
    tmp_path: Path, truth: np.ndarray
) -> None:
    """B from another simulation (another X, another B0): Eq. (18) spectra differ."""
    a, _, _, _ = simulated(tmp_path, truth, seed=3)
    rng = np.random.default_rng(99)
    _, B_other = generate("eq45", 40, 0.9, random_transform(rng), random_transform(rng), rng)
    other = write_motions(tmp_path / "other.csv", B_other)
    result = run_cli("solve", a, other, "--format", "json")
    out = json_output(result)
    assert_rigid(out["X"])
    mismatch = out["metrics"]["spectrum_mismatch"]
    assert mismatch > SPECTRUM_MISMATCH_WARN
    warning = [w for w in out["warnings"] if "spectra of A and B differ" in w]
    assert len(warning) == 1, out["warnings"]
    assert f"differ by {mismatch:.0%}" in warning[0]
    assert f"threshold {SPECTRUM_MISMATCH_WARN:.0%}" in warning[0]
    assert f"axxb: warning: {warning[0]}" in stderr_lines(result.stderr)


def test_matching_streams_have_no_mismatch_and_no_warning(
    tmp_path: Path, truth: np.ndarray
) -> None:
    a, b, _, _ = simulated(tmp_path, truth)
    result = run_cli("solve", a, b, "--format", "json")
    out = json_output(result)
    assert out["metrics"]["spectrum_mismatch"] < 1e-9
    assert out["warnings"] == [] and result.stderr == ""
    np.testing.assert_allclose(out["X"], truth, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_inverted_eye_poses_are_never_silent(tmp_path: Path, truth: np.ndarray, seed: int) -> None:
    """Eye poses recorded the other way round (target-in-camera), used without --invert-b.

    Inversion keeps the rotation-covariance spectrum (log R^-1 = -log R, and the reference
    motions are conjugate to inverses), so spectrum_mismatch stays ~0 and is reported as
    such; the Eq. (17) residual or the Eq. (18) covariance residual must catch it, and the
    warning must give the number. (Seed 2: Eq. 17 rotation residual 0.03 rad, below
    RESIDUAL_WARN_RAD, while the Eq. 18 covariance residual is 0.29.)
    """
    rng = np.random.default_rng(seed)
    P = se3.exp(0.6 * rng.normal(size=(60, 6)))
    t = np.arange(60.0)
    hand = write_poses(tmp_path / "hand.csv", P, t)
    eye_inverted = write_poses(tmp_path / "target_in_camera.csv", se3.inverse(P @ truth), t)
    # the forgotten inversion: written in full, verdict unusable, exit status 3
    auto_run = run_cli("solve", hand, eye_inverted, "--format", "json")
    assert auto_run.exit_code == 3, auto_run.stderr
    auto = json.loads(auto_run.stdout)
    assert auto["warnings"] and auto["verdict"] == "unusable"  # the default is not silent
    result = run_cli("solve", hand, eye_inverted, "--format", "json", "--method", "batch")
    assert result.exit_code == 3, result.stderr
    out = json.loads(result.stdout)
    assert_rigid(out["X"])
    assert (
        out["metrics"]["spectrum_mismatch"] < 1e-6
    )  # inversion is invisible to Eq. (18)'s spectra
    metrics = out["metrics"]
    eq17 = [w for w in out["warnings"] if "Eq. 17" in w and "not satisfied" in w]
    eq18 = [w for w in out["warnings"] if "Eq. 18" in w and "not satisfied" in w]
    assert eq17 or eq18, (metrics, out["warnings"])
    if metrics["rotation_residual_rad"] > RESIDUAL_WARN_RAD:
        assert f"{np.degrees(metrics['rotation_residual_rad']):.1f} deg" in eq17[0]
    fixed = json_output(run_cli("solve", hand, eye_inverted, "--invert-b", "--format", "json"))
    np.testing.assert_allclose(fixed["X"], truth, atol=1e-8)
    assert fixed["warnings"] == []


def test_kronecker_on_pairs_that_do_not_correspond_warns(tmp_path: Path, truth: np.ndarray) -> None:
    """Row i of A is not the partner of row i of B (B shuffled): kronecker's X is far off
    (about 2 rad here) and its pair residual says so; it must not be printed silently."""
    a, _, _, B = simulated(tmp_path, truth, n=50)
    shuffled = write_motions(tmp_path / "shuffled.csv", np.roll(B, 7, axis=0))
    out = json_output(run_cli("solve", a, shuffled, "--method", "kronecker", "--format", "json"))
    assert_rigid(out["X"])
    residual = out["metrics"]["rotation_residual_rad"]
    assert residual > RESIDUAL_WARN_RAD
    assert any("residual" in w and f"{np.degrees(residual):.1f}" in w for w in out["warnings"]), (
        out["metrics"],
        out["warnings"],
    )


@pytest.mark.parametrize("method", BATCH_METHODS)
def test_heavy_outliers_are_warned_about(tmp_path: Path, truth: np.ndarray, method: str) -> None:
    """Half of B replaced by unrelated motions: the metrics show it and a warning says why."""
    a, _, _, B = simulated(tmp_path, truth)
    rng = np.random.default_rng(12)
    B_bad = B.copy()
    B_bad[::2] = se3.exp(1.5 * rng.normal(size=(B[::2].shape[0], 6)))
    b = write_motions(tmp_path / "outliers.csv", B_bad)
    out = json_output(run_cli("solve", a, b, "--method", method, "--format", "json"))
    assert_rigid(out["X"])
    assert out["warnings"], out["metrics"]
    assert any("spectra of A and B differ" in w or "Eq. 17" in w for w in out["warnings"])


def test_noisy_sensor_on_one_side_only(tmp_path: Path, truth: np.ndarray) -> None:
    """Noise 0.3 rad on B only inflates B's spectrum: reported as a mismatch."""
    a, _, _, B = simulated(tmp_path, truth, n=60)
    noisy = add_noise(B, 0.3, 0.0, np.random.default_rng(13))
    b = write_motions(tmp_path / "noisy.csv", noisy)
    out = json_output(run_cli("solve", a, b, "--format", "json"))
    assert_rigid(out["X"])
    assert out["metrics"]["spectrum_mismatch"] > SPECTRUM_MISMATCH_WARN
    assert any("spectra of A and B differ" in w for w in out["warnings"])

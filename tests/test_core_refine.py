"""Nonlinear refinement: exactness, unit independence, robust loss, clock offset recovery."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import handeye, refine, robotworld, se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.metrics import transform_difference
from tests.paired_common import (
    camera_noise,
    corrupt,
    recording,
    robot_noise,
    smooth_trajectory,
    station,
)

X_TRUE = se3.exp(np.r_[0.3, -0.2, 0.5, 0.05, 0.02, 0.1])
Y_TRUE = se3.exp(np.r_[0.1, 0.4, -0.2, 1.0, 0.3, 0.2])
START_ERROR = np.r_[0.02, -0.01, 0.03, 0.01, 0.01, -0.02]


def relative(X_hat: np.ndarray, X: np.ndarray) -> tuple[float, float]:
    rot, trans = transform_difference(X_hat, X)
    return rot, trans / float(np.linalg.norm(X[:3, 3]))


def exact_streams(step: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    at, _ = smooth_trajectory(np.zeros(1), np.random.default_rng(0))
    t = np.arange(0.0, 10.0, step)
    P = at(t)
    return t, P, se3.inverse(Y_TRUE) @ P @ X_TRUE


def test_exact_data_does_not_move() -> None:
    t, P, Q = exact_streams()
    for estimate_offset in (False, True):
        result = refine.refine_streams(
            t, P, t, Q, X_TRUE, Y_TRUE, 0.0, estimate_offset=estimate_offset
        )
        assert result.success
        assert max(transform_difference(result.X, X_TRUE)) < 1e-10
        assert max(transform_difference(result.Y, Y_TRUE)) < 1e-10
        assert abs(result.offset) < 1e-10
        assert np.max(result.rotation_residual_rad) < 1e-10
    result = refine.refine_poses(P, Q, X_TRUE, Y_TRUE)
    assert max(transform_difference(result.X, X_TRUE)) < 1e-10
    A, B = handeye.all_pairs(P[::10], Q[::10])
    result = refine.refine_motions(A, B, X_TRUE)
    assert result.success
    assert max(transform_difference(result.X, X_TRUE)) < 1e-10
    assert result.Y is None and result.offset == 0.0


def test_exact_data_from_a_wrong_start_converges_to_the_truth() -> None:
    _t, P, Q = exact_streams()
    X0 = X_TRUE @ se3.exp(START_ERROR)
    result = refine.refine_poses(P, Q, X0)  # Y0 from y_from_x of the wrong X0
    assert result.success
    assert max(transform_difference(result.X, X_TRUE)) < 1e-9
    assert max(transform_difference(result.Y, Y_TRUE)) < 1e-9
    A, B = handeye.all_pairs(P[::10], Q[::10])
    assert max(transform_difference(refine.refine_motions(A, B, X0).X, X_TRUE)) < 1e-9


def test_refinement_improves_a_closed_form_start() -> None:
    rng = np.random.default_rng(30)
    P, Q, _X, _Y = station(30, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    A, B = handeye.all_pairs(P, Q)
    start = handeye.tsai(A, B)
    result = refine.refine_poses(P, Q, start)
    before = robotworld.pose_residuals(P, Q, start, robotworld.y_from_x(P, Q, start))
    after = robotworld.pose_residuals(P, Q, result.X, result.Y)
    assert result.cost < result.initial_cost
    assert np.median(after[1]) < np.median(before[1])
    # the noise scales are the camera's (per component: about 1e-3 .. 3e-3 rad)
    assert 5e-4 < result.sigma_rotation_rad < 5e-3


def test_translation_unit_does_not_change_the_answer() -> None:
    rng = np.random.default_rng(31)
    P, Q, _, _ = station(25, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    X0, _ = robotworld.shah(P, Q)
    metres = refine.refine_poses(P, Q, X0)
    Pm, Qm, X0m = P.copy(), Q.copy(), X0.copy()
    for T in (Pm, Qm):
        T[:, :3, 3] *= 1000.0
    X0m[:3, 3] *= 1000.0
    millimetres = refine.refine_poses(Pm, Qm, X0m)
    np.testing.assert_allclose(millimetres.X[:3, :3], metres.X[:3, :3], atol=1e-8)
    np.testing.assert_allclose(millimetres.X[:3, 3], 1000.0 * metres.X[:3, 3], rtol=1e-6)
    assert millimetres.sigma_translation == pytest.approx(
        1000.0 * metres.sigma_translation, rel=1e-4
    )
    # ... which is not a property of an unnormalised fit: the 12x12 Andreff system differs
    A, B = handeye.all_pairs(P, Q)
    Am, Bm = handeye.all_pairs(Pm, Qm)
    diff = transform_difference(handeye.andreff(Am, Bm), handeye.andreff(A, B))[0]
    assert diff > 1e-6


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_resists_gross_errors(loss: str) -> None:
    rng = np.random.default_rng(32)
    P, Q, X, _ = station(30, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    clean = refine.refine_poses(P, Q, X, loss=loss)
    bad = corrupt(Q, np.array([3, 17]), rng)
    robust = refine.refine_poses(P, bad, X, loss=loss)
    plain = refine.refine_poses(P, bad, X, loss="linear")
    e_clean = transform_difference(clean.X, X)[0]
    e_robust = transform_difference(robust.X, X)[0]
    e_plain = transform_difference(plain.X, X)[0]
    assert e_robust < 0.3 * e_plain
    assert e_robust < 3.0 * e_clean
    # the bad samples have the largest residuals
    assert set(np.argsort(robust.rotation_residual_rad)[-2:]) == {3, 17}


def test_unknown_loss_and_too_few_samples() -> None:
    t, P, Q = exact_streams()
    with pytest.raises(ValueError, match="unknown loss"):
        refine.refine_poses(P, Q, X_TRUE, loss="tukey")
    with pytest.raises(ValueError, match="samples"):
        refine.refine_streams(t, P, t + 100.0, Q, X_TRUE, Y_TRUE)


SEEDS = [0, 1, 2, 3]


@pytest.fixture(scope="module")
def recordings() -> list[dict[str, object]]:
    """Each seed: the refined stream answer from a naive start, and the oracle answers."""
    out = []
    for seed in SEEDS:
        d = recording(seed)
        # naive start: pairs at offset 0 (the 35 ms offset ignored), shah's closed form
        P0 = interpolate_poses(d["t_a"], d["P"], d["t_b"])
        X0, _ = robotworld.shah(P0, d["Q"])
        stream = refine.refine_streams(d["t_a"], d["P"], d["t_b"], d["Q"], X0, offset0=0.0)
        oracle_X0, _ = robotworld.shah(d["P_oracle"], d["Q_oracle"])
        oracle = refine.refine_poses(d["P_oracle"], d["Q_oracle"], oracle_X0)
        classical = {
            name: relative(f(d["P_oracle"], d["Q_oracle"])[0], d["X"])
            for name, f in robotworld.METHODS.items()
        }
        A, B = handeye.all_pairs(d["P_oracle"][::4], d["Q_oracle"][::4])
        classical.update({name: relative(f(A, B), d["X"]) for name, f in handeye.METHODS.items()})
        out.append(
            {
                "data": d,
                "start": relative(X0, d["X"]),
                "stream": stream,
                "stream_error": relative(stream.X, d["X"]),
                "oracle_error": relative(oracle.X, d["X"]),
                "classical": classical,
            }
        )
    return out


def test_clock_offset_is_recovered(recordings: list[dict[str, object]]) -> None:
    for case in recordings:
        d, stream = case["data"], case["stream"]
        assert stream.success
        assert not stream.offset_at_bound
        # within a tenth of the faster stream's period (200 Hz: 0.5 ms)
        assert abs(stream.offset - d["offset"]) < 0.1 * d["period_fast"]
        # the naive start was far off, the refined answer is not
        assert case["stream_error"][0] < 0.2 * case["start"][0]
        assert stream.stamps is not None and stream.stamps.shape == (stream.n,)


def test_refined_x_is_as_good_as_with_the_true_pairs(recordings: list[dict[str, object]]) -> None:
    """Per seed: within 1.2x of the same refinement fed the true pairs (oracle offset), in
    rotation and translation."""
    for case in recordings:
        rot, trans = case["stream_error"]
        rot_oracle, trans_oracle = case["oracle_error"]
        assert rot <= 1.2 * rot_oracle
        assert trans <= 1.2 * trans_oracle


def test_refined_x_beats_the_classical_methods_on_true_pairs(
    recordings: list[dict[str, object]],
) -> None:
    """Over the seeds: the median error is within 1.2x of the best classical method's
    median error, that method being fed the true pairs."""
    methods = list(recordings[0]["classical"])
    for component in (0, 1):
        ours = np.median([case["stream_error"][component] for case in recordings])
        best = min(
            np.median([case["classical"][m][component] for case in recordings]) for m in methods
        )
        assert ours <= 1.2 * best


def test_noisy_dense_camera_and_sparse_robot() -> None:
    """The camera is the denser and the noisier stream: the smoother (robot) stream is
    interpolated, so the cost is not rough in the offset, and the offset is still found."""
    d = recording(0, rate_a=30.0, rate_b=200.0, offset=-0.02)
    assert refine.roughness(d["t_a"], d["P"]) < refine.roughness(d["t_b"], d["Q"])
    Q0 = interpolate_poses(d["t_b"], d["Q"], d["t_a"])
    X0, _ = robotworld.shah(d["P"], Q0)
    result = refine.refine_streams(d["t_a"], d["P"], d["t_b"], d["Q"], X0, offset0=0.0)
    assert result.info["interpolated"] == "A"
    assert abs(result.offset - d["offset"]) < 0.1 * d["period_fast"]
    assert transform_difference(result.X, d["X"])[0] < 0.2 * transform_difference(X0, d["X"])[0]


def test_roughness_measures_noise() -> None:
    t, P, _ = exact_streams(step=0.005)
    smooth = refine.roughness(t, P)
    noisy = refine.roughness(t, robot_noise(P, np.random.default_rng(1), scale=10.0))
    assert smooth < 1e-4
    assert noisy > 10.0 * smooth

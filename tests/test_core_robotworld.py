"""Robot-world solvers (P X = Y Q) against OpenCV and exact identities; Y and residuals."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import robotworld, se3
from axxb_cli.core.metrics import transform_difference
from tests.paired_common import (
    SETUPS,
    camera_noise,
    opencv_inputs_robotworld,
    robot_noise,
    station,
)

cv2 = pytest.importorskip("cv2")

CV_CODES = {"shah": "CALIB_ROBOT_WORLD_HAND_EYE_SHAH", "li": "CALIB_ROBOT_WORLD_HAND_EYE_LI"}


def opencv_xy(P: np.ndarray, Q: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV returns base->world (= Y^-1) and gripper->cam (= X^-1)."""
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
        *opencv_inputs_robotworld(P, Q), method=getattr(cv2, CV_CODES[method])
    )
    Y = se3.inverse(se3.make_transform(R_bw, t_bw.ravel()))
    X = se3.inverse(se3.make_transform(R_gc, t_gc.ravel()))
    return X, Y


def close(T1: np.ndarray, T2: np.ndarray, tol: float) -> None:
    rot, trans = transform_difference(T1, T2)
    assert rot < tol
    assert trans < tol * max(1.0, float(np.linalg.norm(T2[:3, 3])))


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", list(robotworld.METHODS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equals_opencv_on_noisy_data(method: str, setup: str, seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    P, Q, X, _Y = station(20, rng, setup)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng, scale=3.0)
    X_ours, Y_ours = robotworld.METHODS[method](P, Q)
    X_cv, Y_cv = opencv_xy(P, Q, method)
    close(X_ours, X_cv, 1e-8)
    close(Y_ours, Y_cv, 1e-8)
    assert transform_difference(X_ours, X)[0] > 1e-5  # the data are noisy


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", list(robotworld.METHODS))
def test_exact_data_gives_x_and_y(method: str, setup: str) -> None:
    rng = np.random.default_rng(9)
    P, Q, X, Y = station(10, rng, setup)
    X_hat, Y_hat = robotworld.METHODS[method](P, Q)
    close(X_hat, X, 1e-10)
    close(Y_hat, Y, 1e-10)


@pytest.mark.parametrize("setup", SETUPS)
def test_y_from_x_exact_and_optimal(setup: str) -> None:
    rng = np.random.default_rng(10)
    P, Q, X, Y = station(15, rng, setup)
    close(robotworld.y_from_x(P, Q, X), Y, 1e-12)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng, scale=3.0)
    Y_hat = robotworld.y_from_x(P, Q, X)

    def cost(Y_try: np.ndarray) -> float:
        return float(np.sum((P @ X - Y_try @ Q) ** 2))

    best = cost(Y_hat)
    for _ in range(20):  # every small perturbation of the chordal optimum costs more
        xi = rng.normal(size=6) * 1e-3
        assert cost(Y_hat @ se3.exp(xi)) > best


def test_pose_residuals_point_at_the_bad_sample() -> None:
    rng = np.random.default_rng(12)
    P, Q, X, Y = station(12, rng)
    rot0, trans0 = robotworld.pose_residuals(P, Q, X, Y)
    assert np.max(rot0) < 1e-9 and np.max(trans0) < 1e-12
    k = 7
    delta_angle = 2.0
    delta_t = np.array([0.003, -0.004, 0.0])  # 5 mm
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    bad = Q.copy()
    bad[k] = Q[k] @ se3.make_transform(se3.so3_exp(np.deg2rad(delta_angle) * axis), delta_t)
    rot, trans = robotworld.pose_residuals(P, bad, X, Y)
    assert rot[k] == pytest.approx(delta_angle, rel=1e-9)
    assert trans[k] == pytest.approx(0.005, rel=1e-9)
    assert np.max(np.delete(rot, k)) < 1e-9
    stamps = 100.0 + 0.5 * np.arange(12)
    summary = robotworld.summarize_residuals(rot, trans, stamps, worst=3)
    assert summary["worst_indices"][0] == k
    assert summary["worst_stamps"][0] == pytest.approx(103.5)
    assert summary["rotation_deg"]["max"] == pytest.approx(delta_angle, rel=1e-9)
    assert summary["translation"]["max"] == pytest.approx(0.005, rel=1e-9)
    assert summary["rotation_deg"]["median"] < 1e-9
    assert summary["n"] == 12
    assert len(summary["worst_indices"]) == 3


def test_residual_units_follow_the_input() -> None:
    rng = np.random.default_rng(13)
    P, Q, _, _ = station(10, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    X, Y = robotworld.shah(P, Q)
    rot, trans = robotworld.pose_residuals(P, Q, X, Y)
    Pm, Qm = P.copy(), Q.copy()
    Pm[:, :3, 3] *= 1000.0
    Qm[:, :3, 3] *= 1000.0
    Xm, Ym = robotworld.shah(Pm, Qm)
    rot_m, trans_m = robotworld.pose_residuals(Pm, Qm, Xm, Ym)
    np.testing.assert_allclose(rot_m, rot, rtol=1e-6)
    np.testing.assert_allclose(trans_m, 1000.0 * trans, rtol=1e-6)


def test_shape_checks() -> None:
    P = np.tile(np.eye(4), (5, 1, 1))
    with pytest.raises(ValueError, match="paired"):
        robotworld.shah(P, P[:4])
    with pytest.raises(ValueError, match="at least 3"):
        robotworld.li(P[:2], P[:2])

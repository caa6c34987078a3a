"""Classical paired hand-eye solvers against OpenCV and exact identities; axis spread."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import handeye, se3
from axxb_cli.core.metrics import transform_difference
from tests.paired_common import (
    SETUPS,
    camera_noise,
    opencv_inputs_handeye,
    robot_noise,
    station,
)

cv2 = pytest.importorskip("cv2")

METHODS = list(handeye.METHODS)
CV_CODES = {
    "tsai": "CALIB_HAND_EYE_TSAI",
    "park": "CALIB_HAND_EYE_PARK",
    "horaud": "CALIB_HAND_EYE_HORAUD",
    "andreff": "CALIB_HAND_EYE_ANDREFF",
    "daniilidis": "CALIB_HAND_EYE_DANIILIDIS",
}


def opencv_x(P: np.ndarray, Q: np.ndarray, method: str) -> np.ndarray:
    R, t = cv2.calibrateHandEye(*opencv_inputs_handeye(P, Q), method=getattr(cv2, CV_CODES[method]))
    return se3.make_transform(R, t.ravel())


def max_pair_angle_deg(A: np.ndarray) -> float:
    return float(np.rad2deg(se3.rotation_angle(A[:, :3, :3]).max()))


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equals_opencv_on_noisy_data(method: str, setup: str, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    P, Q, X, _ = station(20, rng, setup)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng, scale=3.0)
    A, B = handeye.all_pairs(P, Q)
    assert max_pair_angle_deg(A) < 120.0  # OpenCV's quaternion sign is consistent below
    ours = handeye.METHODS[method](A, B)
    theirs = opencv_x(P, Q, method)
    rot, trans = transform_difference(ours, theirs)
    assert rot < 1e-8
    assert trans < 1e-8 * max(1.0, np.linalg.norm(theirs[:3, 3]))
    # the noise is real: both are away from the truth by far more than they differ
    assert transform_difference(ours, X)[0] > 1e4 * max(rot, 1e-16)


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", METHODS)
def test_exact_data_gives_the_truth(method: str, setup: str) -> None:
    rng = np.random.default_rng(7)
    P, Q, X, _ = station(12, rng, setup)
    A, B = handeye.all_pairs(P, Q)
    rot, trans = transform_difference(handeye.METHODS[method](A, B), X)
    assert rot < 1e-10
    assert trans < 1e-10 * max(1.0, np.linalg.norm(X[:3, 3]))


@pytest.mark.parametrize("method", METHODS)
def test_exact_with_large_rotations(method: str) -> None:
    """Motions up to ~170 deg: quaternions with w >= 0 for A and B keep the signs consistent
    (where OpenCV's largest-diagonal branch can disagree between A and B)."""
    rng = np.random.default_rng(3)
    P, Q, X, _ = station(16, rng, rot_spread=1.5)
    A, B = handeye.all_pairs(P, Q)
    assert max_pair_angle_deg(A) > 150.0
    X_hat = handeye.tsai(A, B, select=False) if method == "tsai" else handeye.METHODS[method](A, B)
    rot, trans = transform_difference(X_hat, X)
    assert rot < 1e-9
    assert trans < 1e-9


def test_all_pairs_is_opencvs_motion_set() -> None:
    rng = np.random.default_rng(4)
    P, Q, X, _ = station(6, rng)
    A, B = handeye.all_pairs(P, Q)
    assert A.shape == (15, 4, 4)
    # first pair (0, 1): A = P_1^-1 P_0, B = Q_1^-1 Q_0; last pair (4, 5)
    np.testing.assert_allclose(A[0], se3.inverse(P[1]) @ P[0], atol=1e-15)
    np.testing.assert_allclose(B[-1], se3.inverse(Q[5]) @ Q[4], atol=1e-15)
    np.testing.assert_allclose(A @ X, X @ B, atol=1e-12)


def test_tsai_selection_drops_small_rotations_like_opencv() -> None:
    """Stations close together: many motions below 17 deg, which OpenCV's Tsai discards."""
    rng = np.random.default_rng(11)
    P, Q, _, _ = station(15, rng, rot_spread=0.25)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng, scale=3.0)
    A, B = handeye.all_pairs(P, Q)
    p = 2 * np.sin(se3.rotation_angle(A[:, :3, :3]) / 2)
    assert np.mean(p < handeye.TSAI_P_RANGE[0]) > 0.2
    theirs = opencv_x(P, Q, "tsai")
    assert transform_difference(handeye.tsai(A, B), theirs)[0] < 1e-8
    assert transform_difference(handeye.tsai(A, B, select=False), theirs)[0] > 1e-6


@pytest.mark.parametrize("method", ["tsai", "park", "horaud"])
def test_length_unit_does_not_matter(method: str) -> None:
    rng = np.random.default_rng(5)
    P, Q, _, _ = station(12, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    A, B = handeye.all_pairs(P, Q)
    Am, Bm = A.copy(), B.copy()
    Am[:, :3, 3] *= 1000.0
    Bm[:, :3, 3] *= 1000.0
    X_m = handeye.METHODS[method](A, B)
    X_mm = handeye.METHODS[method](Am, Bm)
    np.testing.assert_allclose(X_mm[:3, :3], X_m[:3, :3], atol=1e-11)
    np.testing.assert_allclose(X_mm[:3, 3], 1000.0 * X_m[:3, 3], rtol=1e-9, atol=1e-9)


def test_shape_checks() -> None:
    A = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match="paired"):
        handeye.park(A, A[:2])
    with pytest.raises(ValueError, match="at least 2"):
        handeye.park(A[:1], A[:1])


# ----------------------------------------------------------------------------- degeneracy


def single_axis_station(n: int, rng: np.random.Generator, noise: float = 0.0):
    """The hand only turns about one axis (a turntable / one wrist joint)."""
    axis = np.array([0.3, -0.5, 0.8])
    axis /= np.linalg.norm(axis)
    angles = rng.uniform(-1.2, 1.2, n)
    base = se3.exp(np.r_[0.2, 0.1, -0.3, 0.5, 0.2, 0.6])
    P = base @ se3.exp(np.c_[angles[:, None] * axis, rng.normal(size=(n, 3)) * 0.2])
    X = se3.exp(np.r_[0.5, -0.4, 0.3, 0.05, 0.02, 0.1])
    Y = se3.exp(np.r_[0.1, 0.7, -0.2, 1.0, 0.3, 0.2])
    Q = se3.inverse(Y) @ P @ X
    if noise:
        P = robot_noise(P, rng, noise)
        Q = camera_noise(Q, rng, noise)
    return P, Q, X


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_single_axis_is_flagged_for_every_method(method: str, noise: float) -> None:
    rng = np.random.default_rng(21)
    P, Q, X = single_axis_station(15, rng, noise)
    A, B = handeye.all_pairs(P, Q)
    check = handeye.axis_spread(A, B)
    assert check.level == "unusable" if noise == 0 else check.level in ("unusable", "doubtful")
    assert any("axis" in reason for reason in check.reasons)
    assert check.spread < handeye.DOUBTFUL_SPREAD
    if noise == 0:
        # and rightly so: even on exact data the method does not find X (R_X is free about
        # the axis and t_X along it)
        with np.errstate(all="ignore"):
            X_hat = handeye.METHODS[method](A, B)
        if np.all(np.isfinite(X_hat)):
            rot, trans = transform_difference(X_hat, X)
            assert rot > 1e-3 or trans > 1e-3


def test_two_axes_are_ok_and_spread_is_tan_half_angle() -> None:
    """Motions about two axes phi apart with equal angles: spread = tan(phi / 2)."""
    phi = np.deg2rad(40.0)
    axes = np.array([[1.0, 0.0, 0.0], [np.cos(phi), np.sin(phi), 0.0]])
    omega = np.repeat(axes, 5, axis=0) * 0.6
    A = se3.exp(np.c_[omega, np.zeros((10, 3))])
    check = handeye.axis_spread(A)
    assert check.level == "ok"
    assert check.reasons == []
    assert check.spread == pytest.approx(np.tan(phi / 2), rel=1e-9)
    assert check.rms_angle_rad == pytest.approx(0.6, rel=1e-12)


def test_near_parallel_axes_and_small_rotations_are_doubtful() -> None:
    phi = np.deg2rad(4.0)  # spread tan(2 deg) = 0.035 < 0.05
    axes = np.array([[1.0, 0.0, 0.0], [np.cos(phi), np.sin(phi), 0.0]])
    A = se3.exp(np.c_[np.repeat(axes, 5, axis=0) * 0.6, np.zeros((10, 3))])
    check = handeye.axis_spread(A)
    assert check.level == "doubtful"
    assert "nearly parallel" in check.reasons[0]
    small = se3.exp(np.c_[np.repeat(np.eye(3), 4, axis=0) * np.deg2rad(0.3), np.zeros((12, 3))])
    check = handeye.axis_spread(small)
    assert check.level == "doubtful"
    assert "too small" in check.reasons[0]
    none = np.tile(np.eye(4), (5, 1, 1))
    assert handeye.axis_spread(none).level == "unusable"
    assert handeye.axis_spread(none[:1]).level == "unusable"


def test_spread_is_frame_independent() -> None:
    rng = np.random.default_rng(8)
    P, Q, _, _ = station(10, rng)
    A, B = handeye.all_pairs(P, Q)
    a, b = handeye.axis_spread(A), handeye.axis_spread(B)
    assert a.spread == pytest.approx(b.spread, rel=1e-9)
    assert handeye.axis_spread(A, B).as_dict()["level"] == "ok"

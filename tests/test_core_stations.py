"""core.stations: the station refinement (robust, rejection, efficient per-axis scales)."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import handeye, robotworld, se3
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.paired import refine_station_poses
from axxb_cli.core.robotworld import y_from_x
from axxb_cli.core.stations import BETA, proposal2_scales, refine_stations
from tests.paired_common import (
    SETUPS,
    camera_noise,
    corrupt,
    eye_frame_covariance,
    oracle_x,
    robot_noise,
    station,
)


def _noisy(n: int, seed: int, setup: str = "eye_in_hand") -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    P, Q, X, Y = station(n, rng, setup)
    return robot_noise(P, rng), camera_noise(Q, rng), X, Y


def _start(P: np.ndarray, Q: np.ndarray, method: str = "park") -> tuple[np.ndarray, np.ndarray]:
    if method in robotworld.METHODS:
        X0 = robotworld.METHODS[method](P, Q)[0]
    else:
        X0 = handeye.METHODS[method](*handeye.all_pairs(P, Q))
    return X0, y_from_x(P, Q, X0)


def test_beta_is_the_clipped_second_moment_of_a_standard_normal() -> None:
    z = np.random.default_rng(0).normal(size=2_000_000)
    assert BETA == pytest.approx(np.mean(np.minimum(z**2, 9.0)), abs=2e-3)


def test_proposal2_scales_are_consistent_and_bounded() -> None:
    rng = np.random.default_rng(1)
    sigma = np.array([1e-3, 2e-3, 5e-3, 1e-4, 3e-4, 1e-2])
    r = rng.normal(size=(20_000, 6)) * sigma
    s = proposal2_scales(r, 0.5 * sigma, np.zeros(6))
    np.testing.assert_allclose(s, sigma, rtol=0.02)
    # one gross outlier per component among 50 samples moves the scale by a bounded amount
    r = rng.normal(size=(50, 6)) * sigma
    r[0] = 1e3 * sigma
    s = proposal2_scales(r, sigma, np.zeros(6))
    assert np.all(s < 1.6 * sigma) and np.all(s > 0.6 * sigma)


@pytest.mark.parametrize("setup", SETUPS)
def test_exact_data_stays_exact(setup: str) -> None:
    P, Q, X, Y = station(12, np.random.default_rng(3), setup)
    X0 = X @ se3.exp(np.r_[1e-3, -2e-3, 1e-3, 1e-3, 2e-3, -1e-3])
    X_r, Y_r, info = refine_stations(P, Q, X0, y_from_x(P, Q, X0))
    rot, trans = transform_difference(X_r, X)
    assert rot < 1e-10 and trans < 1e-10 * max(1.0, np.linalg.norm(X[:3, 3]))
    rot, trans = transform_difference(Y_r, Y)
    assert rot < 1e-10 and trans < 1e-10 * max(1.0, np.linalg.norm(Y[:3, 3]))
    assert info["rejected"] == []


def test_the_answer_does_not_depend_on_the_closed_form_it_starts_from() -> None:
    """The MAD passes' fixed point depends on the start: on these 10 stations up to 1e-3
    rad between the starts, as large as X's error; the Proposal-2 scales settle to one."""
    spread_old, spread_new = [], []
    for seed in range(6):
        P, Q, _X, _ = _noisy(10, seed)
        old, new = [], []
        for method in ("park", "daniilidis", "tsai", "shah"):
            X0, Y0 = _start(P, Q, method)
            old.append(refine_station_poses(P, Q, X0, Y0)[0])
            new.append(refine_stations(P, Q, X0, Y0)[0])
        spread_old.append(max(transform_difference(old[0], x)[0] for x in old))
        spread_new.append(max(transform_difference(new[0], x)[0] for x in new))
    assert max(spread_new) < 1e-4, spread_new
    assert max(spread_old) > 5 * max(spread_new)  # the test tells the two apart


@pytest.mark.parametrize("setup", SETUPS)
def test_as_accurate_as_the_oracle(setup: str) -> None:
    """RMS error over 20 seeds of 10 stations within 1.15x of the maximum-likelihood X
    that knows the noise covariance (measured 1.02-1.07); the MAD scales: 1.06-1.13."""
    errors, oracle = [], []
    for seed in range(20):
        P, Q, X, Y = _noisy(10, seed, setup)
        errors.append(transform_difference(refine_stations(P, Q, *_start(P, Q))[0], X))
        oracle.append(transform_difference(oracle_x(P, Q, X, Y), X))
    ratio = np.sqrt(np.mean(np.square(errors), axis=0) / np.mean(np.square(oracle), axis=0))
    assert np.all(ratio < 1.15), ratio


def test_scales_estimate_the_noise() -> None:
    """The final scales are the eye-frame noise (the simulation's covariance) within a
    factor 1.5 on 50 stations."""
    P, Q, X, _ = _noisy(50, 4)
    _X, _Y, info = refine_stations(P, Q, *_start(P, Q))
    truth = np.sqrt(np.diag(eye_frame_covariance(X)))
    ratio = np.asarray(info["sigma"]) / truth
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio


def test_a_gross_outlier_is_rejected_and_listed() -> None:
    """One 5-30 deg outlier among 10 stations, the start from the inliers' closed form:
    the rejection finds it and X is the answer on the inliers alone."""
    rng = np.random.default_rng(11)
    P, Q, _X, _ = station(10, rng, "eye_in_hand")
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    Q = corrupt(Q, np.array([6]), rng)
    good = np.setdiff1d(np.arange(10), [6])
    X0, Y0 = _start(P[good], Q[good])
    X_r, _Y, info = refine_stations(P, Q, X0, Y0)
    assert info["rejected"] == [6]
    X_in = refine_stations(P[good], Q[good], X0, Y0)[0]
    assert transform_difference(X_r, X_in)[0] < 1e-5  # the scales settle to 1e-3
    # reject=False (--no-robust) keeps it, and X moves
    X_all, _Y, info = refine_stations(P, Q, X0, Y0, reject=False)
    assert info["rejected"] == []
    assert transform_difference(X_all, X_in)[0] > 100 * transform_difference(X_r, X_in)[0]


def test_unit_free() -> None:
    P, Q, _X, _ = _noisy(15, 5)
    X0, Y0 = _start(P, Q)
    X_m, _Y_m, _ = refine_stations(P, Q, X0, Y0)
    k = 1000.0

    def scaled(T: np.ndarray) -> np.ndarray:
        T = T.copy()
        T[..., :3, 3] *= k
        return T

    X_mm, _Y_mm, _ = refine_stations(scaled(P), scaled(Q), scaled(X0), scaled(Y0))
    # the same fit up to the iterations' tolerances (the scales settle to 1e-3)
    assert transform_difference(X_mm, scaled(X_m))[0] < 1e-7
    np.testing.assert_allclose(X_mm[:3, 3], k * X_m[:3, 3], rtol=1e-5)

"""Consensus (LMedS) over paired motions and station poses with gross outliers."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import consensus, handeye, se3
from axxb_cli.core.metrics import transform_difference
from tests.paired_common import SETUPS, camera_noise, corrupt, robot_noise, station

SEEDS = range(10)


def station_case(seed: int, setup: str = "eye_in_hand", n: int = 20, bad: int = 4):
    rng = np.random.default_rng(seed)
    P, Q, X, _ = station(n, rng, setup)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    outliers = np.sort(rng.choice(n, bad, replace=False))
    return P, Q, corrupt(Q, outliers, rng), X, outliers


@pytest.fixture(scope="module", params=SETUPS)
def station_runs(request: pytest.FixtureRequest) -> list[dict[str, object]]:
    runs = []
    for seed in SEEDS:
        P, Q_clean, Q_bad, X, outliers = station_case(seed, request.param)
        result = consensus.consensus_poses(P, Q_bad, seed=0)
        good = np.setdiff1d(np.arange(P.shape[0]), outliers)
        runs.append(
            {
                "P": P,
                "Q_bad": Q_bad,
                "X": X,
                "outliers": outliers,
                "result": result,
                "clean_all": transform_difference(handeye.park(*handeye.all_pairs(P, Q_clean)), X),
                "clean_good": transform_difference(
                    handeye.park(*handeye.all_pairs(P[good], Q_clean[good])), X
                ),
                "naive": transform_difference(handeye.park(*handeye.all_pairs(P, Q_bad)), X),
            }
        )
    return runs


def test_outlier_poses_are_listed(station_runs: list[dict[str, object]]) -> None:
    for run in station_runs:
        result = run["result"]
        np.testing.assert_array_equal(result.rejected, run["outliers"])
        assert np.count_nonzero(result.inliers) == 16
        assert result.Y is not None
        # each rejected pose is worse than every kept one, in rotation or in translation
        keep = result.inliers
        for k in run["outliers"]:
            assert (
                result.rotation_residual_rad[k] > result.rotation_residual_rad[keep].max()
                or result.translation_residual[k] > result.translation_residual[keep].max()
            )


def test_x_does_not_move(station_runs: list[dict[str, object]]) -> None:
    """Within 2x of the clean-data error: exactly the outlier-free answer (the same solver on
    the good stations), and within 2x of the answer on all 20 uncorrupted stations in at
    least 80 % of the seeds (dropping 4 of 20 stations costs information by itself)."""
    within = 0
    for run in station_runs:
        rot, trans = transform_difference(run["result"].X, run["X"])
        assert rot <= 2.0 * run["clean_good"][0] and trans <= 2.0 * run["clean_good"][1]
        if rot <= 2.0 * run["clean_all"][0] and trans <= 2.0 * run["clean_all"][1]:
            within += 1
        # without consensus the same solver is far off
        assert run["naive"][0] > 5.0 * rot
    assert within >= 0.8 * len(station_runs)


def test_clean_station_data_keeps_every_pose() -> None:
    kept = 0
    for seed in SEEDS:
        P, Q_clean, _, X, _ = station_case(seed)
        result = consensus.consensus_poses(P, Q_clean, seed=0)
        kept += int(result.rejected.size == 0)
        rot, _ = transform_difference(result.X, X)
        assert rot < 2.0 * transform_difference(handeye.park(*handeye.all_pairs(P, Q_clean)), X)[0]
    assert kept >= 9


def test_deterministic_for_a_seed() -> None:
    P, _, Q_bad, _, outliers = station_case(3)
    first = consensus.consensus_poses(P, Q_bad, seed=5)
    second = consensus.consensus_poses(P, Q_bad, seed=5)
    np.testing.assert_array_equal(first.X, second.X)
    np.testing.assert_array_equal(first.inliers, second.inliers)
    other = consensus.consensus_poses(P, Q_bad, seed=6)
    np.testing.assert_array_equal(other.rejected, outliers)


def test_motion_consensus_with_outlier_motions() -> None:
    """Station data as motions: 20 % of the motions corrupted (not whole poses)."""
    rng = np.random.default_rng(40)
    P, Q, X, _ = station(14, rng)
    P, Q = robot_noise(P, rng), camera_noise(Q, rng)
    A, B = handeye.all_pairs(P, Q)
    bad = np.sort(rng.choice(A.shape[0], A.shape[0] // 5, replace=False))
    B_bad = corrupt(B, bad, rng)
    result = consensus.consensus_motions(A, B_bad, handeye.tsai, seed=1)
    assert set(bad.tolist()) <= set(result.rejected.tolist())
    assert result.rejected.size <= bad.size + 3
    clean = transform_difference(handeye.tsai(A, B), X)
    rot, trans = transform_difference(result.X, X)
    assert rot <= 2.0 * clean[0] and trans <= 2.0 * clean[1]
    assert result.hypotheses > 50
    assert result.rotation_residual_rad.shape == (A.shape[0],)


def test_motion_residuals_vectorised() -> None:
    rng = np.random.default_rng(41)
    P, Q, X, _ = station(6, rng)
    A, B = handeye.all_pairs(P, Q)
    rot, trans = consensus.motion_residuals(A, B, X)
    assert np.max(rot) < 1e-7 and np.max(trans) < 1e-12
    wrong = X @ se3.make_transform(se3.so3_exp(np.r_[0.0, 0.0, 0.01]), np.r_[0.0, 0.0, 0.0])
    stack_rot, stack_trans = consensus.motion_residuals(A, B, np.stack([X, wrong]))
    assert stack_rot.shape == (2, A.shape[0])
    np.testing.assert_allclose(stack_rot[0], rot, atol=1e-15)
    assert np.min(stack_rot[1]) > 1e-6
    # one motion at a time gives the same numbers
    for k in (0, 7):
        r, s = consensus.motion_residuals(A[k : k + 1], B[k : k + 1], wrong)
        assert r[0] == pytest.approx(stack_rot[1, k], rel=1e-12)
        assert s[0] == pytest.approx(stack_trans[1, k], rel=1e-12)


def test_single_axis_is_refused() -> None:
    axis = np.array([0.0, 0.6, 0.8])
    angles = np.linspace(-1.0, 1.0, 12)
    P = se3.exp(np.c_[angles[:, None] * axis, np.zeros((12, 3))])
    X = se3.exp(np.r_[0.3, 0.2, 0.1, 0.1, 0.0, 0.05])
    Q = P @ X
    with pytest.raises(ValueError, match="axes"):
        consensus.consensus_poses(P, Q)

"""The pose-pair bootstrap by summed terms (core.pairstats, pairs.pair_bootstrap).

- every paired closed form on summed, weighted per-motion (per-pose) terms equals the
  closed form on the motion set with each motion repeated by its weight (1e-9);
- per cell of resampling units, the sums reproduce those of the motions themselves;
- on stations (all pairs, n <= 60) the replicates equal the previous definition (a
  resample of the poses, duplicates dropped, the closed form on all their pairs) draw for
  draw;
- on simulated trajectories the reported p95 covers the refined answer's true error.
"""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli import pairs as pairs_mod
from axxb_cli.choice import fit_paired
from axxb_cli.core import handeye, paired, pairstats, robotworld
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.metrics import transform_difference
from tests.paired_common import camera_noise, recording, robot_noise, station


def _noisy_station(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    P, Q, X, _ = station(n, rng)
    return robot_noise(P, rng), camera_noise(Q, rng), X


@pytest.mark.parametrize("n", [12, 80])
@pytest.mark.parametrize("method", list(handeye.METHODS))
def test_weighted_terms_equal_closed_form_on_repeated_motions(method: str, n: int) -> None:
    P, Q, _ = _noisy_station(n, 3)
    A, B = paired.poses_to_motions(P, Q)
    rng = np.random.default_rng(n)
    for _ in range(3):
        w = rng.integers(0, 4, size=A.shape[0])
        got = pairstats.solve_sums(method, w @ pairstats.motion_features(method, A, B))
        want = handeye.METHODS[method](np.repeat(A, w, 0), np.repeat(B, w, 0))
        np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("method", list(robotworld.METHODS))
def test_weighted_terms_equal_closed_form_on_repeated_poses(method: str) -> None:
    P, Q, _ = _noisy_station(15, 4)
    rng = np.random.default_rng(1)
    for _ in range(3):
        w = rng.integers(0, 4, size=P.shape[0])
        got = pairstats.solve_sums(method, w @ pairstats.pose_features(method, P, Q))
        want = robotworld.METHODS[method](np.repeat(P, w, 0), np.repeat(Q, w, 0))[0]
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_tsai_falls_back_to_all_motions_like_the_closed_form() -> None:
    """Weights leaving fewer than two selected motions: Tsai uses all (handeye.tsai)."""
    P, Q, _ = _noisy_station(12, 5)
    A, B = paired.poses_to_motions(P, Q)
    F = pairstats.motion_features("tsai", A, B)
    selected = F[:, 104] > 0
    assert selected.sum() >= 1 and (~selected).sum() >= 3
    w = (~selected).astype(np.int64)
    w[np.flatnonzero(selected)[0]] = 1  # one selected motion only
    got = pairstats.solve_sums("tsai", w @ F)
    want = handeye.tsai(np.repeat(A, w, 0), np.repeat(B, w, 0))
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_cell_sums_are_the_motion_sums_per_cell() -> None:
    P, Q, _ = _noisy_station(90, 6)
    first, second = paired.motion_indices(90)
    A, B = paired.poses_to_motions(P, Q)
    np.testing.assert_allclose(np.linalg.inv(P[first]) @ P[second], A, atol=1e-12)
    unit = np.arange(90) // 10
    cells = pairstats.cell_sums("park", P, Q, unit, first, second)
    weights = np.random.default_rng(2).integers(0, 3, size=(4, 9)).astype(float)
    per_motion = weights[:, unit[first]] * weights[:, unit[second]]
    want = per_motion @ pairstats.motion_features("park", A, B)
    np.testing.assert_allclose(pairstats.replicate_sums(cells, weights), want, rtol=1e-10)


def _previous_station_replicates(P: np.ndarray, Q: np.ndarray, N: int, seed: int) -> np.ndarray:
    """The previous definition: n draws, duplicates dropped, park on all their pairs."""
    rng = np.random.default_rng(seed)
    n = P.shape[0]
    out = []
    for _ in range(N):
        index = np.unique(rng.integers(0, n, size=n))
        out.append(handeye.park(*handeye.all_pairs(P[index], Q[index])))
    return np.stack(out)


def test_station_replicates_unchanged() -> None:
    P, Q, _ = _noisy_station(25, 7)
    pairs = pairs_mod.PosePairs(np.arange(25.0), P, Q, True, False, 0, 0.05)
    X, _ = fit_paired(P, Q, False, False)
    spread = pairs_mod.pair_bootstrap(pairs, X, "park", 40, 3)
    assert spread.failed == 0 and spread.scheme == "pairs-independent"
    np.testing.assert_allclose(spread.samples, _previous_station_replicates(P, Q, 40, 3), atol=1e-9)


def test_trajectory_p95_covers_the_true_error() -> None:
    """>= 90 % of 12 simulated recordings: the refined X's error within the reported p95,
    and the spread informative (p95 below 20 times the error's scale)."""
    covered, ratio = [], []
    for seed in range(12):
        rec = recording(seed, duration=20.0)
        t = rec["t_b"] + rec["offset"]
        P = interpolate_poses(rec["t_a"], rec["P"], t)
        pairs = pairs_mod.PosePairs(t, P, rec["Q"], False, True, 0, 0.05)
        X, _ = fit_paired(P, rec["Q"], True, False)
        spread = pairs_mod.pair_bootstrap(pairs, X, "park", 100, seed)
        assert spread.scheme == "pairs-blocks" and spread.block_s is not None
        rot, trans = transform_difference(X, rec["X"])
        covered.append(spread.covers(np.degrees(rot), trans, 95.0))
        ratio.append(spread.rotation_percentiles_deg[95.0] / max(np.degrees(rot), 1e-6))
    assert np.mean(covered) >= 0.9, covered
    assert np.median(ratio) < 20.0, ratio

"""The pipeline on a real recording: 16 s of the ETH PrimeSense data (tests/data, BSD-3).

Hand: a Vicon body on a hand-held camera, in the Vicon frame (100 Hz). Eye: the camera's
pose in the calibration target's frame from target detection (~30 Hz, gaps, noise,
a few gross errors). No ground truth: the correspondence-free answer is compared with the
time-aligned correspondence answer (offset by cross-correlation, pairs, kronecker).
The tolerances are the measured agreement (0.35 deg, 15 mm; see docs/real-data.md) with
a margin, and the reported bootstrap spread must cover the difference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axxb_cli.core import motions, robust, se3, sync, uncertainty
from axxb_cli.core.metrics import transform_difference
from axxb_cli.core.solvers import solve
from axxb_cli.core.stream import PoseStream

DATA = Path(__file__).parent / "data"


def load(name: str) -> PoseStream:
    rows = np.loadtxt(DATA / name, delimiter=",", comments="#")
    # the Vicon export repeats a few stamps; keep the first, as the CSV reader does
    _, first = np.unique(rows[:, 0], return_index=True)
    rows = rows[first]
    poses = se3.make_transform(Rotation.from_quat(rows[:, 4:8]).as_matrix(), rows[:, 1:4])
    return PoseStream(rows[:, 0], poses, source=name)


@pytest.fixture(scope="module")
def streams() -> tuple[PoseStream, PoseStream]:
    hand, _ = robust.reject_temporal_outliers(load("primesense_excerpt_hand.csv"))
    eye, _ = robust.reject_temporal_outliers(load("primesense_excerpt_eye.csv"))
    return hand, eye


def test_excerpt_is_small_and_licensed() -> None:
    size = sum(p.stat().st_size for p in DATA.iterdir())
    assert size <= 200_000
    assert "BSD 3-Clause" in (DATA / "LICENSE").read_text()


def test_clock_offset_and_time_aligned_answer(streams: tuple[PoseStream, PoseStream]) -> None:
    hand, eye = streams
    aligned = sync.time_aligned_solution(hand, eye)
    # the two recorders' clocks differ by about 12 ms on this stretch
    assert 0.004 < aligned.offset.offset < 0.020
    assert aligned.offset.correlation > 0.9
    assert aligned.motions.info["pairs"] > 350
    assert np.degrees(aligned.result.metrics["rotation_residual_rad"]) < 3.0


def test_correspondence_free_agrees_with_time_aligned(
    streams: tuple[PoseStream, PoseStream],
) -> None:
    hand, eye = streams
    aligned = sync.time_aligned_solution(hand, eye)
    sets = motions.build_motions(hand, sync.shift_stream(eye, aligned.offset.offset))
    result = solve(sets.A, sets.B, "batch")
    rot, trans = transform_difference(result.X, aligned.result.X)
    assert np.degrees(rot) < 1.0 and trans < 0.025
    spread = uncertainty.bootstrap(
        sets.A,
        sets.B,
        result.X,
        method="batch",
        n_resamples=60,
        seed=0,
        scheme="blocks",
        t_a=sets.t_a,
        t_b=sets.t_b,
    )
    # The time-aligned answer is an estimate too (on this 16 s stretch kronecker is 0.6 deg
    # / 10 mm from its answer on the whole recording): |X_batch - X_aligned| is bounded by
    # the sum of the two estimates' distances from the truth, so by the sum of their p95s.
    pairs = aligned.motions
    aligned_spread = uncertainty.bootstrap(
        pairs.A,
        pairs.B,
        aligned.result.X,
        method="kronecker",
        n_resamples=60,
        seed=0,
        scheme="blocks",
        t_a=pairs.t_a,
        t_b=pairs.t_b,
    )
    assert np.degrees(rot) <= (
        spread.rotation_percentiles_deg[95.0] + aligned_spread.rotation_percentiles_deg[95.0]
    )
    assert (
        trans <= spread.translation_percentiles[95.0] + aligned_spread.translation_percentiles[95.0]
    )
    # the raw reference-relative construction (every sample, gaps and dropped frames
    # included) is further from the time-aligned answer
    raw = motions.build_motions(hand, sync.shift_stream(eye, aligned.offset.offset), "reference")
    rot_raw, _ = transform_difference(solve(raw.A, raw.B, "batch").X, aligned.result.X)
    assert rot_raw > rot

"""The fast forms of the preparation stages (issue 17) against independent references.

Quaternions against scipy's ``Rotation.from_matrix``, the neighbour deviations against
scipy ``Rotation`` products, the running-sum correlations against the FFT ones, the
thinned pair residual against explicitly thinned streams, the shared quaternion cache.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from axxb_cli.core import interpolate, robust, se3, sync
from axxb_cli.core.solvers import _median
from axxb_cli.core.stream import PoseStream
from axxb_cli.core.validation import validate_motions
from axxb_cli.errors import AxxbError


def _trajectory(n: int, seed: int = 0, rate: float = 100.0) -> PoseStream:
    """A smooth trajectory (angles up to past pi/2 about changing axes) sampled at ``rate``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + rng.uniform(0, 1e-4, n)
    t.sort()
    phase = rng.uniform(0, 2 * np.pi, 6)
    xi = np.stack([np.sin(0.7 * (k + 1) * t + phase[k]) for k in range(6)], axis=1)
    xi[:, :3] *= 1.8
    return PoseStream(t, se3.exp(xi))


def test_quaternion_rows_are_scipys_quaternions_on_every_case():
    rng = np.random.default_rng(3)
    R = Rotation.random(4000, random_state=5).as_matrix()
    # the four cases of Shepperd's method: large trace and each diagonal entry largest
    for axis in range(3):
        rotvec = np.zeros((50, 3))
        rotvec[:, axis] = np.pi - rng.uniform(0, 0.1, 50)
        R = np.concatenate([R, Rotation.from_rotvec(rotvec).as_matrix()])
    R = np.concatenate([R, np.eye(3)[None], Rotation.from_rotvec([[1e-9, 0, 0]]).as_matrix()])
    poses = se3.make_transform(R, rng.normal(size=(R.shape[0], 3)))
    # not orthogonal to 1e-12: scipy projects those first, and so must we
    poses[7, :3, :3] *= 1.0 + 1e-7
    poses[11, 0, 1] += 3e-9
    expected = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    got = interpolate.quaternion_rows(poses).T
    # up to the hemisphere alignment of consecutive quaternions
    sign = np.sign(np.einsum("ij,ij->i", got, expected))
    assert np.all(np.abs(sign) == 1)
    np.testing.assert_allclose(got, expected * sign[:, None], rtol=0, atol=1e-15)
    assert np.all(np.einsum("ij,ij->i", got[1:], got[:-1]) >= 0)


def _scipy_deviation(stream: PoseStream, offsets: tuple[int, int], i: int) -> tuple[float, float]:
    """Rotation / translation deviation of pose i from the prediction through i + offsets,
    with scipy's Rotation (independent of the quaternion rows)."""
    t, P = stream.t, stream.poses
    lo, hi = i + offsets[0], i + offsets[1]
    alpha = (t[i] - t[lo]) / (t[hi] - t[lo])
    r_lo, r_hi = Rotation.from_matrix(P[lo, :3, :3]), Rotation.from_matrix(P[hi, :3, :3])
    predicted = r_lo * Rotation.from_rotvec(alpha * (r_lo.inv() * r_hi).as_rotvec())
    rot = (predicted.inv() * Rotation.from_matrix(P[i, :3, :3])).magnitude()
    trans = np.linalg.norm(P[i, :3, 3] - ((1 - alpha) * P[lo, :3, 3] + alpha * P[hi, :3, 3]))
    return float(rot), float(trans)


def test_neighbour_deviation_matches_scipy_rotations():
    stream = _trajectory(300, seed=1)
    poses = stream.poses.copy()
    poses[100, :3, :3] = poses[100, :3, :3] @ se3.so3_exp(np.array([0.3, -0.2, 0.1]))
    poses[200, :3, 3] += 0.5
    stream = PoseStream(stream.t, poses)
    t = stream.t
    max_gap = 3.0 * float(np.median(np.diff(t)))
    rot, trans, judged = robust.neighbour_deviation(t, poses, max_gap)
    assert judged.all()
    for i in (0, 1, 2, 57, 99, 100, 101, 200, 297, 298, 299):
        candidates = []
        for offsets, factor in robust.PREDICTORS:
            if 0 <= i + min(offsets) and i + max(offsets) < len(t):
                r, tr = _scipy_deviation(stream, offsets, i)
                candidates.append((r / factor, tr / factor))
        assert rot[i] == pytest.approx(min(c[0] for c in candidates), rel=1e-9, abs=1e-14)
        assert trans[i] == pytest.approx(min(c[1] for c in candidates), rel=1e-9, abs=1e-14)
    kept = robust.temporal_outliers(stream).keep
    assert np.flatnonzero(~kept).tolist() == [100, 200]


def test_running_sum_correlation_equals_the_fft_correlation(monkeypatch):
    rng = np.random.default_rng(2)
    for trial in range(6):
        nf, ng = rng.integers(80, 2500, 2)
        f = np.abs(rng.normal(size=nf)).cumsum() % 3.0
        g = np.abs(rng.normal(size=ng)).cumsum() % 3.0
        mf, mg = np.ones(nf, bool), np.ones(ng, bool)
        mf[: rng.integers(0, 30)] = False
        mg[ng - rng.integers(1, 30) :] = False
        if trial % 2:  # a few runs each
            mf[nf // 2 : nf // 2 + 7] = False
            mg[ng // 3 : ng // 3 + 11] = False
        lags, fast, n_fast = sync.masked_ncc(f, mf, g, mg)
        monkeypatch.setattr(sync, "MAX_MASK_RUNS", 0)
        lags_fft, slow, n_slow = sync.masked_ncc(f, mf, g, mg)
        monkeypatch.undo()
        np.testing.assert_array_equal(lags, lags_fft)
        np.testing.assert_array_equal(n_fast, n_slow)
        enough = n_slow > 20
        np.testing.assert_allclose(fast[enough], slow[enough], rtol=0, atol=1e-11)
        assert np.argmax(np.where(enough, fast, -2)) == np.argmax(np.where(enough, slow, -2))


def test_clipped_range_is_the_clipped_gather():
    values = np.arange(12.0) ** 2
    for start in (-30, -5, -1, 0, 4, 11, 12, 40):
        for count in (1, 5, 30):
            for step in (1, -1):
                index = np.clip(start + step * np.arange(count), 0, values.shape[0] - 1)
                got = sync._clipped_range(values, start, count, step)
                np.testing.assert_array_equal(got, values[index])


def test_pair_residual_uses_the_same_thinned_pairs_for_every_caller():
    a = _trajectory(9000, seed=4, rate=200.0)
    b = _trajectory(6000, seed=4, rate=200.0)
    # thinned to 1000 pairs: every 6th sample of the sparser stream, B
    limited = sync.pair_residual(a, b, 0.001, 0.02, max_pairs=1000)
    thinned = b.replace(t=b.t[::6], poses=b.poses[::6])
    assert limited == sync.pair_residual(a, thinned, 0.001, 0.02, max_pairs=None)
    assert limited != sync.pair_residual(a, b, 0.001, 0.02, max_pairs=None)
    assert np.isfinite(limited)


def test_shared_quaternions_convert_once_inside_the_block_only():
    stream = _trajectory(50)
    outside = interpolate.quaternion_rows(stream.poses)
    assert interpolate.quaternion_rows(stream.poses) is not outside
    with interpolate.shared_quaternions():
        first = interpolate.quaternion_rows(stream.poses)
        shifted = stream.replace(t=stream.t + 1.0)  # a new view of the same poses
        assert interpolate.quaternion_rows(shifted.poses) is first
        assert not first.flags.writeable
        other = interpolate.quaternion_rows(stream.poses[::2])
        assert other is not first and other.shape == (4, 25)
    np.testing.assert_array_equal(first, outside)
    assert interpolate.quaternion_rows(stream.poses) is not first


def test_median_is_numpys_median():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 49, 50, 51):
        values = rng.uniform(size=n)
        assert _median(values) == float(np.median(values))


def test_validation_still_names_the_first_bad_matrix():
    motions = se3.exp(np.random.default_rng(1).normal(size=(40, 6)))
    assert validate_motions(motions, "A") is not None
    bad = motions.copy()
    bad[13, :3, :3] *= 1.001
    bad[20, 3, 0] = 0.1
    with pytest.raises(AxxbError, match=r"A\[13\] is not a rigid transform"):
        validate_motions(bad, "A")
    bad[5, 0, 0] = np.nan
    with pytest.raises(AxxbError, match=r"A\[5\] contains NaN"):
        validate_motions(bad, "A")
    assert validate_motions(np.zeros((0, 4, 4)), "A").shape == (0, 4, 4)

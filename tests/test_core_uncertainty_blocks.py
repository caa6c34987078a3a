"""The bootstrap's block-form weights give the dense weights' statistics (to round-off)."""

from __future__ import annotations

import numpy as np
import pytest

from axxb_cli.core import uncertainty
from axxb_cli.core.means import batch_mean
from axxb_cli.core.simulate import generate, random_transform


@pytest.mark.parametrize("method", ["batch", "batch1"])
def test_block_weights_sums_equal_dense(method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(4)
    A, _ = generate(
        "eq44", n=700, sigma=0.3, X=random_transform(rng), B0=random_transform(rng), rng=rng
    )
    t = np.sort(rng.uniform(0.0, 50.0, A.shape[0]))
    monkeypatch.setattr(uncertainty, "_MOTION_CHUNK", 128)  # several chunks
    blocks, _, _ = uncertainty._block_weights(t, t, 30, np.random.default_rng(1))
    dense, _, _ = uncertainty.block_weights(t, t, 30, np.random.default_rng(1))
    np.testing.assert_array_equal(blocks.dense(), dense)
    np.testing.assert_array_equal(blocks.nonzero_per_row(), np.count_nonzero(dense, axis=1))
    center = batch_mean(A).mean
    m_block, c_block = uncertainty.linearized_weighted_statistics(A, blocks, method, center)
    m_dense, c_dense = uncertainty.linearized_weighted_statistics(A, dense, method, center)
    assert np.abs(m_block - m_dense).max() < 1e-13
    assert np.abs(c_block - c_dense).max() < 1e-13 * max(1.0, np.abs(c_dense).max())
    # and the replicates differ from each other (the test is not about constants)
    assert np.ptp(m_dense[:, 0, 3]) > 1e-4

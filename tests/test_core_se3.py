"""Property tests for the batched SE(3) primitives (axxb_cli.core.se3)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from axxb_cli.core import se3

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
twists = arrays(np.float64, (6,), elements=finite)
matrices3 = arrays(np.float64, (3, 3), elements=st.floats(-5, 5, allow_nan=False))


def _twist_with_angle(axis: np.ndarray, angle: float, v: np.ndarray) -> np.ndarray:
    return np.concatenate([angle * axis / np.linalg.norm(axis), v])


@settings(max_examples=200, deadline=None)
@given(twists)
def test_exp_log_round_trip(xi: np.ndarray) -> None:
    theta = np.linalg.norm(xi[:3])
    if theta >= np.pi - 1e-6:  # log returns the principal value; compare through exp instead
        g = se3.exp(xi)
        assert np.allclose(se3.exp(se3.log(g)), g, atol=1e-12)
        return
    assert np.allclose(se3.log(se3.exp(xi)), xi, atol=1e-11 * max(1.0, np.linalg.norm(xi)))


@settings(max_examples=200, deadline=None)
@given(twists, twists)
def test_adjoint_conjugation(xi: np.ndarray, eta: np.ndarray) -> None:
    g = se3.exp(eta)
    lhs = se3.exp(se3.adjoint(g) @ xi)
    rhs = g @ se3.exp(xi) @ se3.inverse(g)
    assert np.allclose(lhs, rhs, atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(matrices3)
def test_projection_is_nearest_rotation(M: np.ndarray) -> None:
    if np.linalg.svd(M, compute_uv=False)[-1] < 1e-6:
        return
    R = se3.project_to_so3(M)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0, atol=1e-12)
    # No random rotation is closer to M than the projection.
    others = Rotation.random(50, random_state=0).as_matrix()
    d_proj = np.linalg.norm(M - R)
    assert np.all(np.linalg.norm(M - others, axis=(1, 2)) >= d_proj - 1e-9)


def test_projection_fixes_negative_determinant() -> None:
    M = np.diag([1.0, 2.0, -3.0])
    R = se3.project_to_so3(M)
    assert np.isclose(np.linalg.det(R), 1.0)
    # nearest rotation to diag(1, 2, -3) flips the axis of the smallest singular value
    assert np.allclose(R, np.diag([-1.0, 1.0, -1.0]), atol=1e-12)


def test_hat_vee_inverse_and_commutator() -> None:
    rng = np.random.default_rng(1)
    xi = rng.standard_normal((20, 6))
    assert np.allclose(se3.vee(se3.hat(xi)), xi)
    w, x = rng.standard_normal(3), rng.standard_normal(3)
    assert np.allclose(se3.so3_hat(w) @ x, np.cross(w, x))


def test_exp_matches_matrix_exponential() -> None:
    from scipy.linalg import expm

    rng = np.random.default_rng(2)
    for scale in (1e-9, 1e-4, 1e-2, 0.5, 2.0, 3.1):
        xi = scale * rng.standard_normal(6)
        assert np.allclose(se3.exp(xi), expm(se3.hat(xi)), atol=1e-13)


def test_log_near_zero_and_pi() -> None:
    rng = np.random.default_rng(3)
    axis = rng.standard_normal(3)
    v = rng.standard_normal(3)
    for angle in (0.0, 1e-12, 1e-8, 1e-5, 1e-3, np.pi - 1e-3, np.pi - 1e-7, np.pi - 1e-10):
        xi = _twist_with_angle(axis, angle, v) if angle > 0 else np.concatenate([np.zeros(3), v])
        back = se3.log(se3.exp(xi))
        assert np.allclose(back, xi, atol=1e-9), angle
    # exactly pi: the axis sign may flip, but exp(log(g)) == g
    g = se3.exp(_twist_with_angle(axis, np.pi, v))
    assert np.allclose(se3.exp(se3.log(g)), g, atol=1e-12)
    assert np.isclose(np.linalg.norm(se3.log(g)[:3]), np.pi)


def test_inverse_and_batching() -> None:
    rng = np.random.default_rng(4)
    g = se3.exp(rng.standard_normal((2, 5, 6)))
    assert g.shape == (2, 5, 4, 4)
    assert np.allclose(g @ se3.inverse(g), np.eye(4), atol=1e-13)
    assert se3.log(g).shape == (2, 5, 6)
    assert se3.adjoint(g).shape == (2, 5, 6, 6)

"""Shared simulated data for the paired-method tests (handeye, robotworld, refine, consensus).

Station data: the hand at n stations around a nominal pose, the eye rigidly attached
(``Q_i = Y^-1 P_i X``). ``setup="eye_in_hand"``: X a camera close to the flange, Y the target
about a metre from the base. ``setup="eye_to_hand"``: the streams as conventions.md
prescribes (A = base in hand, B = camera in marker), so X is the camera in the base (about
a metre away) and Y the marker in the hand (close).
"""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses

SETUPS = ("eye_in_hand", "eye_to_hand")


def _random_pose(rng: np.random.Generator, rot: float, trans: float) -> np.ndarray:
    return se3.exp(np.r_[rng.normal(size=3) * rot, rng.normal(size=3) * trans])


def station(
    n: int,
    rng: np.random.Generator,
    setup: str = "eye_in_hand",
    rot_spread: float = 0.5,
    trans_spread: float = 0.2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact paired poses (P, Q) with P_i X = Y Q_i, and (X, Y).

    Stations: the hand rotated by up to ``rot_spread`` rad about each axis from a nominal
    pose, so that pairwise motion angles stay below 120 deg (OpenCV's quaternion branch).
    """
    hand_in_base = se3.exp(np.r_[rng.normal(size=3), 0.5, 0.2, 0.6]) @ se3.exp(
        np.c_[rng.uniform(-rot_spread, rot_spread, (n, 3)), rng.normal(size=(n, 3)) * trans_spread]
    )
    camera_in_hand = _random_pose(rng, 0.8, 0.1)
    target_in_base = _random_pose(rng, 0.8, 1.0)
    if setup == "eye_in_hand":
        P = hand_in_base
        X, Y = camera_in_hand, target_in_base
    elif setup == "eye_to_hand":
        # camera fixed in the cell (X: camera in base), marker on the hand (Y: marker in hand)
        X = target_in_base
        Y = camera_in_hand
        P = se3.inverse(hand_in_base)  # base in hand
    else:
        raise ValueError(setup)
    Q = se3.inverse(Y) @ P @ X
    return P, Q, X, Y


def add_pose_noise(
    T: np.ndarray,
    rng: np.random.Generator,
    rot: float | np.ndarray,
    trans: float | np.ndarray,
) -> np.ndarray:
    """Right-multiplied noise exp(xi), xi ~ N(0, diag(rot^2, trans^2)) (per-axis allowed)."""
    n = T.shape[0]
    xi = np.c_[rng.normal(size=(n, 3)) * rot, rng.normal(size=(n, 3)) * trans]
    return T @ se3.exp(xi)


#: Standard deviations of :func:`camera_noise` (rotation rad, translation) per axis of
#: the camera frame, and of :func:`robot_noise`.
CAMERA_SIGMA = np.array([1e-3, 1e-3, 3e-3, 5e-4, 5e-4, 3e-3])
ROBOT_SIGMA = np.full(6, 2e-4)


def camera_noise(Q: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """Camera-like anisotropic noise: depth (z) three times the lateral noise."""
    return add_pose_noise(Q, rng, scale * CAMERA_SIGMA[:3], scale * CAMERA_SIGMA[3:])


def robot_noise(P: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    return add_pose_noise(P, rng, scale * ROBOT_SIGMA[:3], scale * ROBOT_SIGMA[3:])


def eye_frame_covariance(X: np.ndarray) -> np.ndarray:
    """The true (first-order) covariance (6, 6) of the eye-frame residual
    ``(Y Q_i)^-1 P_i X`` under :func:`camera_noise` and :func:`robot_noise`: with
    ``Q_i exp(xi)`` and ``P_i exp(eta)`` it is ``exp(-xi) exp(Ad(X^-1) eta)``, so
    ``Sigma = C + Ad(X^-1) R Ad(X^-1)^T`` (Eq. 16's adjoint)."""
    Ad = se3.adjoint(se3.inverse(X))
    return np.diag(CAMERA_SIGMA**2) + Ad @ np.diag(ROBOT_SIGMA**2) @ Ad.T


def oracle_x(P: np.ndarray, Q: np.ndarray, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The maximum-likelihood X with the noise covariance known (the simulation's truth):
    weighted least squares of the eye-frame residuals whitened by
    :func:`eye_frame_covariance`, started at the truth. No estimator that does not know
    the noise does better in the mean; the tests measure the default answer against it."""
    from scipy.optimize import least_squares

    L = np.linalg.cholesky(np.linalg.inv(eye_frame_covariance(X)))

    def fun(p: np.ndarray) -> np.ndarray:
        E = se3.inverse(Y @ se3.exp(p[6:]) @ Q) @ P @ X @ se3.exp(p[:6])
        r = np.concatenate([se3.so3_log(E[:, :3, :3]), E[:, :3, 3]], axis=1)
        return (r @ L).ravel()

    fit = least_squares(fun, np.zeros(12), method="lm", xtol=1e-14, ftol=1e-14)
    return X @ se3.exp(fit.x[:6])


def corrupt(Q: np.ndarray, indices: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Gross errors at ``indices``: 5-30 deg and 5-20 cm (a wrong detection)."""
    Q = Q.copy()
    for k in indices:
        w = rng.normal(size=3)
        w *= np.deg2rad(rng.uniform(5, 30)) / np.linalg.norm(w)
        v = rng.normal(size=3)
        v *= rng.uniform(0.05, 0.2) / np.linalg.norm(v)
        Q[k] = Q[k] @ se3.exp(np.r_[w, v])
    return Q


def opencv_inputs_handeye(P: np.ndarray, Q: np.ndarray) -> tuple[list, list, list, list]:
    """cv2.calibrateHandEye's inputs: gripper->base = P, target->camera = Q^-1."""
    T = se3.inverse(Q)
    return (
        [r.copy() for r in P[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in P[:, :3, 3]],
        [r.copy() for r in T[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in T[:, :3, 3]],
    )


def opencv_inputs_robotworld(P: np.ndarray, Q: np.ndarray) -> tuple[list, list, list, list]:
    """cv2.calibrateRobotWorldHandEye's inputs: world->cam = Q^-1, base->gripper = P^-1."""
    Qi, Pi = se3.inverse(Q), se3.inverse(P)
    return (
        [r.copy() for r in Qi[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in Qi[:, :3, 3]],
        [r.copy() for r in Pi[:, :3, :3]],
        [t.reshape(3, 1).copy() for t in Pi[:, :3, 3]],
    )


def smooth_trajectory(t: np.ndarray, rng: np.random.Generator) -> tuple[object, np.ndarray]:
    """A smooth multi-axis hand trajectory sampler f(t) -> (n, 4, 4) (sums of sinusoids)."""
    amp = np.r_[rng.uniform(0.2, 0.5, 3), rng.uniform(0.05, 0.2, 3)][:, None] * np.ones((6, 2))
    amp = amp * rng.uniform(0.5, 1.0, (6, 2))
    freq = rng.uniform(0.05, 0.3, (6, 2))
    phase = rng.uniform(0, 2 * np.pi, (6, 2))
    base = se3.exp(np.r_[0.1, 0.2, 0.3, 0.5, 0.1, 0.6])

    def at(times: np.ndarray) -> np.ndarray:
        xi = np.einsum("km,nkm->nk", amp, np.sin(2 * np.pi * freq * times[:, None, None] + phase))
        return base @ se3.exp(xi)

    return at, at(t)


def recording(
    seed: int,
    duration: float = 15.0,
    rate_a: float = 200.0,
    rate_b: float = 30.0,
    offset: float = 0.035,
    noise: float = 1.0,
) -> dict[str, object]:
    """A continuous recording: A at rate_a (robot /tf), B at rate_b (camera), B's clock
    ``offset`` seconds behind (B stamp + offset = A clock), noise on both.

    Also returns the oracle pairs: every B sample with A interpolated at its true instant.
    """
    rng = np.random.default_rng(seed)
    at, _ = smooth_trajectory(np.zeros(1), rng)
    X = _random_pose(rng, 0.8, 0.1)
    Y = _random_pose(rng, 0.8, 1.0)
    t_a = np.arange(0.0, duration, 1.0 / rate_a) + rng.uniform(0, 1.0 / rate_a)
    t_true_b = np.arange(0.5, duration - 0.5, 1.0 / rate_b) + rng.uniform(0, 1.0 / rate_b)
    P = add_pose_noise(at(t_a), rng, noise * 2e-4, noise * 2e-4)
    Q = add_pose_noise(se3.inverse(Y) @ at(t_true_b) @ X, rng, noise * 2e-3, noise * 1e-3)
    return {
        "t_a": t_a,
        "P": P,
        "t_b": t_true_b - offset,
        "Q": Q,
        "X": X,
        "Y": Y,
        "offset": offset,
        "P_oracle": interpolate_poses(t_a, P, t_true_b),
        "Q_oracle": Q,
        "period_fast": 1.0 / max(rate_a, rate_b),
    }

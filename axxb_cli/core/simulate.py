"""The paper's data generators, Eqs. (44)-(46), scrambling and sensor noise."""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3

GENERATORS = ("eq44", "eq45")


def random_transform(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """exp of a random twist of norm ``scale`` (direction uniform on the 5-sphere)."""
    xi = rng.standard_normal(6)
    return se3.exp(scale * xi / np.linalg.norm(xi))


def sample_b(
    generator: str, n: int, sigma: float, B0: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """n motions B_i (n, 4, 4) around the baseline B0.

    ``eq44``: B_i = B0 exp(delta_i) exp(gamma_i), delta_i = (0, sigma n1),
    gamma_i = (sigma n2 / ||n2||, 0), n1, n2 ~ N(0, I_3) (Eq. 44).
    ``eq45``: B_i = B0 exp(delta_i), delta_i ~ N(0, sigma I_6) (Eq. 45; sigma is the variance).
    """
    if generator == "eq44":
        n1 = rng.standard_normal((n, 3))
        n2 = rng.standard_normal((n, 3))
        delta = np.concatenate([np.zeros((n, 3)), sigma * n1], axis=1)
        gamma = np.concatenate(
            [sigma * n2 / np.linalg.norm(n2, axis=1, keepdims=True), np.zeros((n, 3))], axis=1
        )
        return B0 @ se3.exp(delta) @ se3.exp(gamma)
    if generator == "eq45":
        delta = np.sqrt(sigma) * rng.standard_normal((n, 6))
        return B0 @ se3.exp(delta)
    raise ValueError(f"unknown generator {generator!r}; choose one of {GENERATORS}")


def generate(
    generator: str,
    n: int,
    sigma: float,
    X: np.ndarray,
    B0: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Corresponding pairs: B_i from :func:`sample_b`, A_i = X B_i X^-1 (Eq. 46)."""
    B = sample_b(generator, n, sigma, B0, rng)
    A = X @ B @ se3.inverse(X)
    return A, B


def scramble(motions: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Move exactly round(rate n) entries so that each of them loses its partner.

    The chosen indices are cyclically shifted among themselves (a derangement of
    them); every other entry stays in place. A count of one is raised to two, as a
    single entry cannot move alone.
    """
    n = motions.shape[0]
    k = round(rate * n)
    if k == 1:
        k = 2
    out = motions.copy()
    if k < 2:
        return out
    chosen = rng.choice(n, size=k, replace=False)
    out[chosen] = motions[np.roll(chosen, 1)]
    return out


def add_noise(
    motions: np.ndarray, rot_sigma: float, trans_sigma: float, rng: np.random.Generator
) -> np.ndarray:
    """Right-multiply by exp of Gaussian noise in the Lie algebra (rad, length units)."""
    n = motions.shape[0]
    if rot_sigma == 0 and trans_sigma == 0:
        return motions.copy()
    noise = np.concatenate(
        [rot_sigma * rng.standard_normal((n, 3)), trans_sigma * rng.standard_normal((n, 3))],
        axis=1,
    )
    return motions @ se3.exp(noise)


# ------------------------------------------- a recording with a systematic camera error

#: Principal standard deviations of the camera noise measured on a real arm + camera
#: recording (issue 15): rotation (deg) about the camera's x, y and optical axis z,
#: translation (length units: metres) along x, y, z.
CAMERA_ROT_STD_DEG = (0.36, 0.39, 0.08)
CAMERA_TRANS_STD = (0.0062, 0.0070, 0.0013)


def _sinusoid_trajectory(
    rng: np.random.Generator, variances: np.ndarray, freq: tuple[float, float], terms: int = 4
):
    """A smooth twist trajectory t -> xi(t) (n, 6): per component a sum of ``terms``
    sinusoids with random frequencies in ``freq`` (Hz) and phases, scaled so that the
    component's time variance is ``variances`` (6,)."""
    f = rng.uniform(freq[0], freq[1], (6, terms))
    phase = rng.uniform(0.0, 2.0 * np.pi, (6, terms))
    weights = rng.uniform(0.5, 1.5, (6, terms))
    amp = weights * np.sqrt(2.0 * variances[:, None] / (weights**2).sum(axis=1, keepdims=True))

    def xi(t: np.ndarray) -> np.ndarray:
        return np.einsum("ck,nck->nc", amp, np.sin(2 * np.pi * f * t[:, None, None] + phase))

    return xi


def systematic_error_recording(
    seed: int,
    duration: float = 60.0,
    rate_a: float = 50.0,
    rate_b: float = 30.0,
    gap: float | None = None,
    systematic_deg: float = 0.2,
    noise_scale: float = 1.0,
):
    """A hand + camera recording whose camera has a pose-dependent systematic rotation error.

    Returns (hand stream, eye stream, X, info). The failure of issue 15: a smooth hand
    trajectory (sums of sinusoids of 0.05-0.4 Hz in the Lie algebra) whose rotation
    covariance has two near-equal eigenvalues (relative gap ``gap`` of the largest, drawn
    from 0.05-0.12 when None), a 50 Hz hand stream (0.02 deg / 0.2 mm white noise) and a
    30 Hz camera stream with the measured anisotropic noise (:data:`CAMERA_ROT_STD_DEG`,
    :data:`CAMERA_TRANS_STD`, times ``noise_scale``) and a systematic rotation error
    e(pose) of ``systematic_deg`` rms: a smooth random function of the camera's
    orientation (a linear and a sinusoidal part), so it is correlated over the ~1 s in
    which the orientation changes and correlated with the motions themselves. It enters
    the Eq. (14b) rotation covariance at first order through 2 sym Cov(xi, e), which
    Eq. (21) turns into an error of about dSigma_12 / (lambda_2 - lambda_1) about the
    distinct eigenvector. Both streams share one clock and have no gaps.
    """
    from axxb_cli.core.stream import PoseStream

    rng = np.random.default_rng(seed)
    X = random_transform(rng, 0.3)
    X[:3, 3] = rng.normal(0.0, 0.08, 3)
    Y = random_transform(rng, 1.0)  # the target in the hand's base frame
    P0 = random_transform(rng, 0.5)
    top = 0.1  # rad^2: the largest rotation variance
    rel_gap = float(rng.uniform(0.05, 0.12)) if gap is None else gap
    low = top * rng.uniform(0.25, 0.4)
    variances = np.array([low, low + rel_gap * top, top, 0.02, 0.015, 0.01])
    axes = se3.so3_exp(rng.normal(size=(1, 3)))[0]
    xi = _sinusoid_trajectory(rng, variances, (0.05, 0.4))
    # the rotation part's covariance over the recording made exactly diag(variances[:3]):
    # sums of sinusoids over a finite duration are slightly correlated
    dense = xi(np.arange(0.0, duration, 0.01))[:, :3]
    lam, V = np.linalg.eigh(np.cov(dense.T, bias=True))
    whiten = np.diag(np.sqrt(variances[:3])) @ V @ np.diag(lam**-0.5) @ V.T
    mean_rot = dense.mean(axis=0)

    def hand(t: np.ndarray) -> np.ndarray:
        twist = xi(t)
        twist[:, :3] = (twist[:, :3] - mean_rot) @ whiten.T
        twist[:, :3] = twist[:, :3] @ axes.T
        twist[:, 3:] = twist[:, 3:] @ axes.T
        return P0 @ se3.exp(twist)

    t_a = np.arange(0.0, duration, 1.0 / rate_a)
    white_a = np.concatenate(
        [rng.normal(0, np.radians(0.02), (t_a.size, 3)), rng.normal(0, 2e-4, (t_a.size, 3))], 1
    )
    poses_a = hand(t_a) @ se3.exp(white_a)
    t_b = np.arange(0.1, duration - 0.1, 1.0 / rate_b)
    true_b = se3.inverse(Y) @ hand(t_b) @ X
    # the systematic error: a smooth function of the camera's orientation
    w = se3.so3_log(true_b[0, :3, :3].T @ true_b[:, :3, :3])
    C = rng.normal(size=(3, 3))
    D = rng.normal(size=(3, 3)) * 4.0
    phase = rng.uniform(0.0, 2.0 * np.pi, 3)
    e = w @ C.T + np.sin(w @ D.T + phase) * np.linalg.norm(C) * 0.15
    e -= e.mean(axis=0)
    e *= np.radians(systematic_deg) / np.sqrt(np.mean(np.sum(e * e, axis=1)))
    white_b = np.concatenate(
        [
            rng.normal(0, 1, (t_b.size, 3)) * np.radians(CAMERA_ROT_STD_DEG),
            rng.normal(0, 1, (t_b.size, 3)) * np.array(CAMERA_TRANS_STD),
        ],
        1,
    )
    error = white_b * noise_scale
    error[:, :3] += e
    poses_b = true_b @ se3.exp(error)
    info = {"relative_gap": rel_gap, "systematic_rms_rad": float(np.radians(systematic_deg))}
    return (
        PoseStream(t_a, poses_a, source="sim-hand"),
        PoseStream(t_b, poses_b, source="sim-camera"),
        X,
        info,
    )

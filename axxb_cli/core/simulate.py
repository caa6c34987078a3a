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

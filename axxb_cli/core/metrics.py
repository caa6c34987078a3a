"""Error metrics of the paper's Sec. IV."""

from __future__ import annotations

import numpy as np

from axxb_cli.core import se3


def rotation_error(X: np.ndarray, X_true: np.ndarray) -> float:
    """Eq. (47): ||log^v(R_X^T R_X_true)||_2 in radians."""
    X, X_true = np.asarray(X), np.asarray(X_true)
    return float(se3.rotation_angle(X[:3, :3].T @ X_true[:3, :3]))


def translation_error(X: np.ndarray, X_true: np.ndarray) -> float:
    """Eq. (48): ||t_X - t_X_true||_2 / ||t_X_true||_2 (relative, unit-free)."""
    X, X_true = np.asarray(X), np.asarray(X_true)
    return float(np.linalg.norm(X[:3, 3] - X_true[:3, 3]) / np.linalg.norm(X_true[:3, 3]))


def transform_difference(X1: np.ndarray, X2: np.ndarray) -> tuple[float, float]:
    """Rotation angle (rad) and translation distance between two transforms."""
    X1, X2 = np.asarray(X1), np.asarray(X2)
    return (
        float(se3.rotation_angle(X1[:3, :3].T @ X2[:3, :3])),
        float(np.linalg.norm(X1[:3, 3] - X2[:3, 3])),
    )

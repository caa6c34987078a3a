"""Checks of motion stacks before any solver runs: shape, finite, rigid, enough motions."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from axxb_cli.core import se3
from axxb_cli.errors import AxxbError, DegenerateMotionError

#: Tolerances for accepting an input matrix as a rigid transform.
RIGID_TOLERANCE = 1e-6


def rigid_defects(
    arr: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """|R^T R - I|_F, det R, bottom-row deviation and the flag of each matrix (..., 4, 4)."""
    R = arr[..., :3, :3]
    gram = np.swapaxes(R, -1, -2) @ R - _EYE3
    ortho = np.sqrt(se3.einsum("...ij,...ij->...", gram, gram))
    det = se3.stack_det(R)
    bottom = np.abs(arr[..., 3, :] - _BOTTOM_ROW).max(axis=-1)
    bad = (ortho > RIGID_TOLERANCE) | (det <= 0) | (bottom > RIGID_TOLERANCE)
    return ortho, det, bottom, bad


_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


#: Entries (row-major in a 4 x 4) R[1, c], R[2, c] for c = 1, 2, 0, 1: cyc[i] * cyc[5 + i] -
#: cyc[1 + i] * cyc[4 + i] (i < 3) is (r1 x r2)_i.
_DET_ROWS = np.array([5, 6, 4, 5, 9, 10, 8, 9])
#: Matrices per block when validating large inputs (bounds the temporaries).
_VALIDATE_BLOCK = 1 << 15


def all_rigid(arr: np.ndarray) -> bool:
    """True when every matrix of ``arr`` (..., 4, 4) passes :func:`validate_motions`.

    One pass over blocks of the flattened matrices, each transposed so that every entry is
    a contiguous row: |R R^T - I|_F^2 (equal to |R^T R - I|_F^2) from the row dot
    products (one einsum), det R as the triple product r0 . (r1 x r2), the bottom row
    directly.
    """
    flat = arr.reshape(-1, 16)
    tol2 = RIGID_TOLERANCE**2
    for lo in range(0, flat.shape[0], _VALIDATE_BLOCK):
        e = np.ascontiguousarray(flat[lo : lo + _VALIDATE_BLOCK].T)
        if not math.isfinite(np.add.reduce(e, axis=None)):  # (an overflow only costs the
            return False  # slow path of _validate_stack, which then accepts)
        rows = e[:12].reshape(3, 4, -1)[:, :3]  # rows[r, c] = R[r, c] of every matrix
        gram = se3.einsum("rcm,scm->rsm", rows, rows)  # R R^T
        gram -= _EYE3[:, :, None]
        if se3.einsum("rsm,rsm->m", gram, gram).max() > tol2:
            return False
        cyc = e.take(_DET_ROWS, 0)  # rows 1 and 2 of R, components cycled (se3._cross)
        det = se3.einsum("cm,cm->m", e[0:3], cyc[0:3] * cyc[5:8] - cyc[1:4] * cyc[4:7])
        if det.min() <= 0:
            return False
        bottom = np.abs(e[12:16] - _BOTTOM_ROW[:, None]).max()
        if bottom > RIGID_TOLERANCE:
            return False
    return True


def validate_motions(motions: np.ndarray, label: str) -> np.ndarray:
    """Check a motion set (n, 4, 4): finite, rigid, bottom row (0, 0, 0, 1).

    The one-pass test :func:`all_rigid` first; only when it fails are the defects of
    every matrix computed (:func:`rigid_defects`), to name the first bad one.
    """
    arr = np.asarray(motions, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise AxxbError(f"{label}: expected an array of shape (n, 4, 4), got {arr.shape}")
    if arr.shape[0] == 0 or all_rigid(arr):
        return arr
    if not np.isfinite(arr).all():
        finite = np.isfinite(arr).all(axis=(1, 2))
        i = int(np.argmin(finite))
        raise AxxbError(f"{label}[{i}] contains NaN or infinite values")
    ortho, det, bottom, bad = rigid_defects(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise AxxbError(
            f"{label}[{i}] is not a rigid transform: |R^T R - I| = {ortho[i]:.3g}, "
            f"det R = {det[i]:.6g}, bottom row deviates by {bottom[i]:.3g} "
            f"(tolerance {RIGID_TOLERANCE:g})"
        )
    return arr


def validate_stack(arr: np.ndarray, labels: Sequence[str]) -> None:
    """Validate S motion sets at once, ``arr`` (S, n, 4, 4); errors name ``labels[s]``.

    One pass over all sets; only when something is wrong are the sets re-checked one by
    one (in order), so that the error is the one :func:`validate_motions` would raise.
    """
    if arr.size and all_rigid(arr):
        return
    for s, label in enumerate(labels):
        validate_motions(arr[s], label)


def check_count(motions: np.ndarray, label: str, method: str, min_motions: int) -> None:
    """Refuse a set with fewer than ``min_motions`` motions for ``method``."""
    if motions.shape[-3] < min_motions:
        raise DegenerateMotionError(
            f"{label}: {motions.shape[-3]} motions, but {method} needs at least {min_motions}",
            hint="record more motions",
        )

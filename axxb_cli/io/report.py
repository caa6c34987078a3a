"""The output documents of ``axxb solve`` and ``axxb compare``, as plain Python data.

The one place where results become the keys documented in ``docs/output.md``:
:func:`result_to_dict` (one solver result with its sections), :func:`aligned_to_dict`
(the time-aligned answer of ``compare``) and the small pieces they share. The writers
(:mod:`axxb_cli.io.writers`) render them as YAML or JSON.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

#: Placeholder frame names used in ``static_transform_publisher`` when none are known.
DEFAULT_HAND_FRAME = "hand"
DEFAULT_EYE_FRAME = "eye"


def plain(value: Any) -> Any:
    """Recursively convert numpy scalars / arrays and tuples to JSON-safe Python values.

    Non-finite floats become None (JSON has no NaN), numpy booleans become bool.
    """
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


def quaternion_xyzw(X: np.ndarray) -> list[float]:
    """The Hamilton unit quaternion (x, y, z, w) of X's rotation, with w >= 0."""
    q = Rotation.from_matrix(np.asarray(X)[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return [float(v) for v in q]


def transform_summary(X: np.ndarray) -> dict[str, Any]:
    """X as a 4x4 list plus translation, quaternion (xyzw) and rotation vector (rad)."""
    X = np.asarray(X, dtype=np.float64)
    return {
        "X": plain(X),
        "translation": plain(X[:3, 3]),
        "quaternion_xyzw": quaternion_xyzw(X),
        "rotation_vector": plain(Rotation.from_matrix(X[:3, :3]).as_rotvec()),
    }


def static_transform_publisher(X: np.ndarray, parent: str, child: str) -> dict[str, str]:
    """Commands that publish X as the static TF edge ``parent -> child``.

    X is the pose of ``child`` (the eye) in ``parent`` (the hand). ROS 1 takes positional
    ``x y z qx qy qz qw frame_id child_frame_id``; ROS 2 (Humble and later) takes named
    ``--x --y --z --qx --qy --qz --qw --frame-id --child-frame-id``.
    """
    x, y, z = (repr(float(v)) for v in np.asarray(X)[:3, 3])
    qx, qy, qz, qw = (repr(v) for v in quaternion_xyzw(X))
    return {
        "ros1": (
            f"rosrun tf2_ros static_transform_publisher {x} {y} {z} {qx} {qy} {qz} {qw} "
            f"{parent} {child}"
        ),
        "ros2": (
            f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} "
            f"--qx {qx} --qy {qy} --qz {qz} --qw {qw} --frame-id {parent} "
            f"--child-frame-id {child}"
        ),
    }


def truth_errors(X: np.ndarray, X_true: np.ndarray) -> dict[str, float]:
    """X against a ground truth: the paper's Eq. (47) (radians and degrees), the absolute
    translation error |t_X - t_true| (input unit) and Eq. (48) (relative)."""
    from axxb_cli.core.metrics import rotation_error, translation_error

    rot = rotation_error(X, X_true)
    X, X_true = np.asarray(X, dtype=np.float64), np.asarray(X_true, dtype=np.float64)
    return {
        "rotation_rad": rot,
        "rotation_deg": math.degrees(rot),
        "translation": float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])),
        "translation_rel": translation_error(X, X_true),
    }


def result_to_dict(
    result: Any,
    *,
    truth: np.ndarray | None = None,
    frames: Mapping[str, str | None] | None = None,
    motions: Mapping[str, Any] | None = None,
    inputs: Mapping[str, Any] | None = None,
    warnings: Iterable[str] = (),
    sections: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The documented output of ``axxb solve`` (docs/output.md) as plain data.

    Args:
        result: a :class:`~axxb_cli.core.solvers.Result`.
        truth: ground-truth X (4, 4) to add ``errors`` (Eqs. 47-48).
        frames: ``hand`` / ``eye`` (X's parent and child frame) and the streams'
            reference frames; keys with value None are left out, and placeholders
            ``hand`` / ``eye`` are used in ``static_transform_publisher`` when unknown.
        motions: how the motion sets were made (construction, window, pairs, ...).
        inputs: per stream (``a``, ``b``), where it came from.
        warnings: warnings from reading and pairing, listed before the solver's.
        sections: further sections written after ``motions`` in their order (``sync``,
            ``robust``, ``uncertainty``: the real-data steps, docs/output.md); None
            values are left out.
    """
    out: dict[str, Any] = {"method": result.method}
    out.update(transform_summary(result.X))
    out["n_a"] = int(result.n_a)
    out["n_b"] = int(result.n_b)
    if getattr(result, "fit", None):
        out["fit"] = result.fit
    out["metrics"] = plain(result.metrics)
    if truth is not None:
        out["errors"] = truth_errors(result.X, truth)
    out["warnings"] = [*warnings, *result.warnings]
    known_frames = {k: v for k, v in (frames or {}).items() if v}
    if known_frames:
        out["frames"] = known_frames
    out["static_transform_publisher"] = static_transform_publisher(
        result.X,
        known_frames.get("hand", DEFAULT_HAND_FRAME),
        known_frames.get("eye", DEFAULT_EYE_FRAME),
    )
    out["convergence"] = plain(result.convergence)
    if motions is not None:
        out["motions"] = plain(motions)
    for key, value in (sections or {}).items():
        if value is not None:
            out[key] = plain(value)
    if inputs is not None:
        out["inputs"] = plain(inputs)
    return out


def pairwise_differences(transforms: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """Rotation (deg) and translation differences between every two methods' X."""
    from axxb_cli.core.metrics import transform_difference

    names = list(transforms)
    out = []
    for i, first in enumerate(names):
        for second in names[i + 1 :]:
            rot, trans = transform_difference(transforms[first], transforms[second])
            out.append(
                {
                    "methods": [first, second],
                    "rotation_deg": math.degrees(rot),
                    "translation": trans,
                }
            )
    return out

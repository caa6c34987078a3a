"""TUM trajectory files (``t x y z qx qy qz qw``, one pose a line) for evo and friends.

:func:`save_trajectories` writes, after a calibration, the hand stream and the eye stream
mapped into the hand's base by X and Y (on A's clock, after the clock offset), so that
``evo_traj tum hand.tum eye_as_hand.tum --plot`` or ``evo_ape tum hand.tum eye_as_hand.tum``
show how well they agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

#: The files :func:`save_trajectories` writes, and what each holds.
TRAJECTORY_FILES = {
    "hand.tum": "the hand stream A as used (after inversion and outliers): P_i",
    "eye_as_hand.tum": "the eye stream mapped to hand poses in the hand's base: Y Q_j X^-1",
    "eye.tum": "the eye (B's body) in the hand's base: Y Q_j",
}


def tum_text(t: np.ndarray, poses: np.ndarray) -> str:
    """TUM lines: stamp, position, quaternion x y z w (full float precision)."""
    t = np.asarray(t, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
    rows = np.column_stack([t, poses[:, :3, 3], q])
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in rows)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, poses) of a TUM file (for tests and round trips)."""
    rows = np.loadtxt(path, ndmin=2)
    poses = np.tile(np.eye(4), (rows.shape[0], 1, 1))
    poses[:, :3, :3] = Rotation.from_quat(rows[:, 4:8]).as_matrix()
    poses[:, :3, 3] = rows[:, 1:4]
    return rows[:, 0], poses


def save_trajectories(
    directory: str | Path, calibration: Any, inputs: Sequence[tuple[str, Any]] = ()
) -> list[Path]:
    """Write :data:`TRAJECTORY_FILES` into ``directory`` (created) for a calibration of
    pose streams; returns the paths. UsageError for motion files (no times); AxxbError
    when the directory cannot be made or a file would overwrite one of ``inputs``
    ((label, path) pairs, as :func:`axxb_cli.io.writers.check_output_not_input`)."""
    from axxb_cli.errors import AxxbError, UsageError
    from axxb_cli.figures import aligned, eye_as_hand
    from axxb_cli.io.writers import check_output_not_input, write_atomic

    streams = calibration.streams
    if streams is None or streams.kind != "poses":
        raise UsageError(
            "--save-trajectories needs pose streams: motion files carry no times or poses"
        )
    pairs = aligned(calibration)
    out = Path(directory)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: --save-trajectories needs a directory, and this is a file")
    for name in ("hand.tum", "eye_as_hand.tum", "eye.tum"):
        check_output_not_input(out / name, inputs, option="--save-trajectories")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise AxxbError(
            f"{out}: cannot create the --save-trajectories directory: {err.strerror or err}"
        ) from err
    a, b = streams.a, streams.b
    contents = {
        "hand.tum": tum_text(a.t, a.poses),
        "eye_as_hand.tum": tum_text(b.t, eye_as_hand(calibration.X, pairs.Y, b.poses)),
        "eye.tum": tum_text(b.t, pairs.Y @ b.poses),
    }
    return [write_atomic(out / name, text) for name, text in contents.items()]

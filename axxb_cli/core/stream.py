"""The in-memory pose stream: timestamps, poses and where they came from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from axxb_cli.errors import AxxbError

#: Largest position magnitude a reader accepts (in the input's length unit): no unit used
#: for hand-eye calibration gets near it, and beyond it the solvers' squared and higher
#: products of positions approach float64's range (1e300 positions overflowed).
MAX_POSITION = 1e12
#: Largest |time| a reader accepts, in seconds (year 5138; the CSV reader takes unlabelled
#: values >= 1e11 to be milliseconds).
MAX_TIME_S = 1e11


def sort_and_deduplicate(
    t: np.ndarray,
    poses: np.ndarray,
    where: str,
    positions: np.ndarray | None = None,
    unit: str = "sample",
    position_unit: str | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The readers' one rule for stamps: stable sort, then drop repeated stamps.

    Out-of-order stamps are sorted (stably, so equal stamps keep the file's order) and of
    several samples with exactly the same stamp only the first in file order is kept.
    Each change is reported in a warning starting with ``where`` that counts ``unit``s
    and cites the first one affected: ``positions`` gives each sample's position in the
    file, named ``position_unit`` (default ``unit``; e.g. the line numbers of CSV rows;
    default positions 1, 2, ...). Returns (t, poses, warnings).
    """
    t = np.asarray(t, dtype=np.float64)
    warnings: list[str] = []
    if t.shape[0] < 2 or np.all(t[1:] > t[:-1]):
        return t, poses, warnings
    if positions is None:
        positions = np.arange(1, t.shape[0] + 1)
    at = position_unit or unit
    backwards = np.flatnonzero(np.diff(t) < 0)
    if backwards.size:
        warnings.append(
            f"{where}: timestamps go backwards at {backwards.size} {unit}(s) (first on "
            f"{at} {positions[backwards[0] + 1]}); sorted by time"
        )
    order = np.argsort(t, kind="stable")
    t, poses, positions = t[order], poses[order], positions[order]
    keep = np.ones(t.shape[0], dtype=bool)
    keep[1:] = t[1:] != t[:-1]
    dropped = np.flatnonzero(~keep)
    if dropped.size:
        warnings.append(
            f"{where}: {dropped.size} {unit}(s) repeating an earlier timestamp dropped, the "
            f"first of each stamp kept (first dropped: {at} {positions[dropped[0]]})"
        )
    return t[keep], poses[keep], warnings


@dataclass
class PoseStream:
    """A time series of rigid-body poses.

    Attributes:
        t: (n,) float64 timestamps in seconds, sorted ascending, no duplicates.
        poses: (n, 4, 4) float64 homogeneous transforms.
        source: the file (or directory) the stream was read from, "" if built in memory.
        topic: the log topic, or None for files without topics.
        frames: "PARENT:CHILD" when the stream was composed from TF, else None.
        msgtype: the message type (e.g. "geometry_msgs/msg/PoseStamped") or the
            file format name ("csv", "euroc", ...).
        frame_id: the parent frame of each pose when known.
        child_frame_id: the frame whose pose is given, when known.
        kind: "poses" (absolute poses) or "motions" (each row already is an A_i / B_j).
        warnings: human-readable notes made while reading (sorted, dropped duplicates, ...).
    """

    t: np.ndarray
    poses: np.ndarray
    source: str = ""
    topic: str | None = None
    frames: str | None = None
    msgtype: str | None = None
    frame_id: str | None = None
    child_frame_id: str | None = None
    kind: str = "poses"
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 4, 4)
        if self.t.shape[0] != self.poses.shape[0]:
            raise ValueError(
                f"PoseStream: {self.t.shape[0]} timestamps but {self.poses.shape[0]} poses"
            )

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def name(self) -> str:
        """A short description for messages: file, plus topic or frames."""
        where = self.topic or self.frames
        return f"{self.source} [{where}]" if where else self.source

    def window(self, start: float | None = None, end: float | None = None) -> PoseStream:
        """The sub-stream with start <= t <= end (either bound may be None)."""
        keep = np.ones(len(self), dtype=bool)
        if start is not None:
            keep &= self.t >= start
        if end is not None:
            keep &= self.t <= end
        return self.replace(t=self.t[keep], poses=self.poses[keep])

    def replace(self, **changes: object) -> PoseStream:
        """A copy with some fields changed (warnings list is copied)."""
        values = {
            "t": self.t,
            "poses": self.poses,
            "source": self.source,
            "topic": self.topic,
            "frames": self.frames,
            "msgtype": self.msgtype,
            "frame_id": self.frame_id,
            "child_frame_id": self.child_frame_id,
            "kind": self.kind,
            "warnings": list(self.warnings),
        }
        values.update(changes)
        return PoseStream(**values)  # type: ignore[arg-type]


def require_distinct_stamps(stream: PoseStream, minimum: int = 2) -> None:
    """Refuse a pose stream with fewer than ``minimum`` poses of distinct stamps.

    The documented message ``<stream>: at least two poses with distinct stamps are
    needed``, with how many there are and, when the reader dropped rows repeating a
    stamp (all-equal stamps), that warning too, since a failing run prints no warnings.
    Streams of motions (``kind == "motions"``) are not checked: the solvers count them.

    Raises:
        AxxbError: the stream has no pose, or fewer than ``minimum`` distinct stamps.
    """
    if stream.kind != "poses" or len(stream) >= minimum:
        return
    if len(stream) == 0:
        raise AxxbError(f"{stream.name}: the stream has no poses")
    dropped = [w for w in stream.warnings if "repeating an earlier timestamp" in w]
    detail = f"; {dropped[0]}" if dropped else ""
    prefix = f"{stream.name}: "
    if detail.startswith(f"; {prefix}"):
        detail = "; " + detail[len(prefix) + 2 :]
    if any("every edge of the chain is static" in w for w in stream.warnings):
        # a TF chain of /tf_static edges only: it never moves (the frames chosen by mistake?)
        detail += (
            "; every edge of this TF chain is static (/tf_static), so it never moves: check "
            f"the frames (`axxb inspect {stream.source or 'FILE'}` lists the moving ones)"
        )
    count = "1 pose" if len(stream) == 1 else f"{len(stream)} poses"
    raise AxxbError(
        f"{stream.name}: at least two poses with distinct stamps are needed, the stream has "
        f"{count} (stamp {stream.t[0]:.6f} s){detail}"
    )


def check_magnitudes(stream: PoseStream, unit: str = "sample") -> None:
    """Refuse stamps beyond MAX_TIME_S and positions beyond MAX_POSITION (also NaN / inf).

    For readers that cannot name a file line (logs, TF chains): the message names the
    stream and the 1-based ``unit`` (e.g. ``"message"``). The CSV reader checks the same
    bounds with line and column.

    Raises:
        AxxbError: ``<stream>: <unit> <k>: position <v> is beyond 1e+12 ...`` or the time.
    """
    t = np.asarray(stream.t, dtype=np.float64)
    positions = np.asarray(stream.poses, dtype=np.float64)[:, :3, 3]
    with np.errstate(invalid="ignore"):
        late = np.flatnonzero(~(np.abs(t) <= MAX_TIME_S))
        far = np.flatnonzero(~np.all(np.abs(positions) <= MAX_POSITION, axis=1))
    if late.size:
        k = int(late[0])
        raise AxxbError(
            f"{stream.name}: {unit} {k + 1}: time {t[k]:.6g} s is beyond {MAX_TIME_S:g} s or "
            "not finite; check the stamps and their unit"
        )
    if far.size:
        k = int(far[0])
        shown = ", ".join(f"{v:.6g}" for v in positions[k])
        raise AxxbError(
            f"{stream.name}: {unit} {k + 1}: position ({shown}) "
            f"is beyond {MAX_POSITION:g} in magnitude or not finite; check the length unit"
        )

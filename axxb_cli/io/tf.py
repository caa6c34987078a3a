"""The TF tree of a log: compose ``PARENT:CHILD`` pose streams from /tf and /tf_static.

Each TF edge is a ``geometry_msgs/TransformStamped`` giving the pose of ``child`` in
``parent`` (``header.frame_id`` -> ``child_frame_id``). Edges from ``/tf`` are dynamic
(time series); edges from ``/tf_static`` are static (the last value received holds for all
time, as in tf2). Frame names are compared without leading slashes (``/base_link`` and
``base_link`` are the same frame, as in tf2).

Lookup rule (:meth:`TfBuffer.lookup`):

* The chain is the shortest path of edges between the two frames in the undirected tree;
  an edge walked from child to parent contributes its inverse, so ``CHILD:PARENT`` gives
  the inverse poses of ``PARENT:CHILD`` at the same stamps.
* Output stamps: the chain can be evaluated on ``[max_e t_e[0], min_e t_e[-1]]`` over its
  dynamic edges e. Inside that interval, the stamps of the dynamic edge with the most
  samples there are used (ties: the edge nearest ``PARENT``); that edge's poses are used
  as recorded, every other dynamic edge is interpolated at those stamps (slerp for
  rotation, linear for translation, :func:`axxb_cli.core.interpolate.interpolate_poses`).
  Static edges are constant.
* A fully static chain gives a one-pose stream stamped with the latest header stamp of its
  edges, with a warning; the caller decides whether one pose is enough.
* Frames that do not exist, or are not connected, raise :class:`AxxbError` listing the
  frames that exist.

The composition is vectorised: one batched matmul per edge of the chain.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from axxb_cli.core import se3
from axxb_cli.core.interpolate import interpolate_poses
from axxb_cli.core.stream import MAX_POSITION, PoseStream, sort_and_deduplicate
from axxb_cli.errors import AxxbError

TF_MSGTYPE = "tf2_msgs/msg/TFMessage"

QUAT_NORM_TOLERANCE = 1e-2
"""Quaternions with | |q| - 1 | <= this are normalised; beyond it they are rejected."""

_MAX_LISTED = 40


def normalize_frame(name: str) -> str:
    """A frame id as tf2 compares it: surrounding whitespace and leading '/' removed."""
    return name.strip().lstrip("/")


def list_names(names: list[str], limit: int = _MAX_LISTED) -> str:
    """Comma-separated names, truncated with a count after ``limit`` entries."""
    if not names:
        return "(none)"
    shown = ", ".join(names[:limit])
    return shown if len(names) <= limit else f"{shown}, ... ({len(names) - limit} more)"


class RowBuffer:
    """A growable (n, width) float64 array: amortised O(1) appends, memory ~ rows kept."""

    def __init__(self, width: int, capacity: int = 256) -> None:
        self._data = np.empty((capacity, width), dtype=np.float64)
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row: tuple[float, ...] | list[float]) -> None:
        """Add one row."""
        if self._n == self._data.shape[0]:
            grown = np.empty((2 * self._data.shape[0], self._data.shape[1]), dtype=np.float64)
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n] = row
        self._n += 1

    def array(self) -> np.ndarray:
        """The rows appended so far, (n, width) (a view)."""
        return self._data[: self._n]

    @classmethod
    def wrap(cls, rows: np.ndarray) -> RowBuffer:
        """A buffer holding ``rows`` (n, width) float64 as its first n rows, uncopied."""
        buffer = cls(rows.shape[1], 1)
        buffer._data = np.asarray(rows, dtype=np.float64)
        buffer._n = rows.shape[0]
        return buffer

    def extend(self, rows: np.ndarray) -> None:
        """Add (m, width) rows at once."""
        m = rows.shape[0]
        if self._n + m > self._data.shape[0]:
            grown = np.empty(
                (max(2 * self._data.shape[0], self._n + m), self._data.shape[1]),
                dtype=np.float64,
            )
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n : self._n + m] = rows
        self._n += m


#: The fields of a pose row ``x y z qx qy qz qw`` as a pose message names them.
POSE_FIELDS = (
    "position.x",
    "position.y",
    "position.z",
    "orientation.x",
    "orientation.y",
    "orientation.z",
    "orientation.w",
)
#: ... and as a TF message (``geometry_msgs/TransformStamped.transform``) names them.
TF_FIELDS = (
    "translation.x",
    "translation.y",
    "translation.z",
    "rotation.x",
    "rotation.y",
    "rotation.z",
    "rotation.w",
)


def _stamp_text(k: int, stamps: np.ndarray | None) -> str:
    """`` at stamp <t> s`` for message ``k`` when its stamp is known, else ``""``."""
    if stamps is not None and k < len(stamps) and np.isfinite(stamps[k]):
        return f" at stamp {float(stamps[k]):.9f} s"
    return ""


def poses_from_rows(
    rows: np.ndarray,
    where: str,
    warnings: list[str] | None = None,
    stamps: np.ndarray | None = None,
    fields: tuple[str, ...] = POSE_FIELDS,
) -> np.ndarray:
    """(n, 4, 4) poses from (n, 7) rows ``x y z qx qy qz qw``.

    Quaternions within :data:`QUAT_NORM_TOLERANCE` of unit norm are normalised (with a
    note in ``warnings`` when some are off by more than 1e-6, i.e. more than float32
    rounding); others, and non-finite values, raise AxxbError naming ``where``, the index
    of the first bad message, its stamp (``stamps``, when given) and, for a non-finite
    value, the field (``fields``: the names of the row's seven values).
    """
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 7)
    finite = np.all(np.isfinite(rows), axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.linalg.norm(rows[:, 3:], axis=1)
    bad = ~finite | ~(np.abs(norms - 1.0) <= QUAT_NORM_TOLERANCE)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        at = _stamp_text(k, stamps)
        if not finite[k]:
            column = int(np.flatnonzero(~np.isfinite(rows[k]))[0])
            raise AxxbError(
                f"{where}: message {k} has a non-finite {fields[column]} ({rows[k, column]}){at}; "
                "the log may be damaged, or the publisher wrote an invalid pose"
            )
        raise AxxbError(
            f"{where}: message {k} has a quaternion of norm {norms[k]:.6g}{at} (expected unit "
            f"quaternions, tolerance {QUAT_NORM_TOLERANCE}); the log may be damaged or the "
            "poses are not rotations"
        )
    far = np.flatnonzero(~np.all(np.abs(rows[:, :3]) <= MAX_POSITION, axis=1))
    if far.size:
        k = int(far[0])
        column = int(np.flatnonzero(~(np.abs(rows[k, :3]) <= MAX_POSITION))[0])
        at = _stamp_text(k, stamps)
        raise AxxbError(
            f"{where}: message {k} has {fields[column]} = {rows[k, column]:.6g}{at}, beyond "
            f"{MAX_POSITION:g} in magnitude; check the length unit, or the log is damaged"
        )
    off = np.abs(norms - 1.0) > 1e-6
    if warnings is not None and np.any(off):
        warnings.append(
            f"{where}: normalised {int(np.count_nonzero(off))} quaternion(s) whose norm was off "
            f"by up to {float(np.max(np.abs(norms - 1.0))):.3g}"
        )
    from axxb_cli.io.bulk.payloads import _allocate_populated

    poses = _allocate_populated((rows.shape[0], 4, 4))  # pages mapped at once, not faulted
    poses[:, 3, :3] = 0.0
    poses[:, 3, 3] = 1.0
    poses[:, :3, 3] = rows[:, :3]
    if rows.shape[0]:
        poses[:, :3, :3] = Rotation.from_quat(rows[:, 3:]).as_matrix()
    return poses


@dataclass
class TfEdge:
    """One parent -> child edge of the tree, after sorting and de-duplication.

    Attributes:
        parent, child: frame ids (normalised).
        static: True when every sample came from a static topic (/tf_static).
        t: (n,) sorted unique stamps; a static edge keeps only its last sample.
        poses: (n, 4, 4) poses of ``child`` in ``parent``.
        count: messages received for this edge (before de-duplication).
        topics: the topics the edge was seen on.
        warnings: notes made while building the edge.
    """

    parent: str
    child: str
    static: bool
    t: np.ndarray
    poses: np.ndarray
    count: int
    topics: tuple[str, ...]
    warnings: list[str] = field(default_factory=list)

    @property
    def rate(self) -> float | None:
        """Mean sample rate in Hz over the edge's stamps; None for static / single samples."""
        if self.static or self.t.shape[0] < 2 or self.t[-1] <= self.t[0]:
            return None
        return float((self.t.shape[0] - 1) / (self.t[-1] - self.t[0]))


@dataclass
class _EdgeSamples:
    rows: RowBuffer
    static: bool
    topics: set[str]


class TfBuffer:
    """All TF edges of a log, built by :meth:`add` and queried by :meth:`lookup`."""

    def __init__(self, source: str = "") -> None:
        self.source = source
        self._samples: dict[tuple[str, str], _EdgeSamples] = {}
        self._edges: dict[tuple[str, str], TfEdge] | None = {}

    # ----------------------------------------------------------------- building

    def add(
        self,
        parent: str,
        child: str,
        t: float,
        translation: tuple[float, float, float],
        quaternion_xyzw: tuple[float, float, float, float],
        *,
        static: bool,
        topic: str = "",
    ) -> None:
        """Record one transform sample (the pose of ``child`` in ``parent`` at ``t``)."""
        key = (normalize_frame(parent), normalize_frame(child))
        entry = self._samples.get(key)
        if entry is None:
            entry = _EdgeSamples(RowBuffer(8, 16 if static else 256), static, set())
            self._samples[key] = entry
        entry.static = entry.static and static
        entry.topics.add(topic)
        entry.rows.append((t, *translation, *quaternion_xyzw))
        self._edges = {}

    def add_rows(
        self,
        parent: str,
        child: str,
        rows: np.ndarray,
        *,
        static: bool,
        topics: tuple[str, ...] | list[str] = (),
    ) -> None:
        """Record many samples of one edge at once, in message order: ``rows`` (m, 8)
        ``t x y z qx qy qz qw`` (kept, not copied, for a new edge); the same as m calls
        of :meth:`add`."""
        key = (normalize_frame(parent), normalize_frame(child))
        entry = self._samples.get(key)
        if entry is None:
            self._samples[key] = _EdgeSamples(RowBuffer.wrap(rows), static, set(topics))
        else:
            entry.static = entry.static and static
            entry.topics.update(topics)
            entry.rows.extend(rows)
        self._edges = {}

    def _edge(self, key: tuple[str, str]) -> TfEdge:
        """One edge, built (poses from its rows) on first use."""
        if self._edges is None:
            self._edges = {}
        built = self._edges.get(key)
        if built is not None:
            return built
        parent, child = key
        entry = self._samples[key]
        rows = entry.rows.array()
        where = f"{self.source} [TF {parent} -> {child}]"
        warnings: list[str] = []
        topics = ", ".join(sorted(entry.topics)) or "TF"
        poses = poses_from_rows(
            rows[:, 1:],
            f"{self.source} [{topics}: frames {parent} -> {child}]",
            warnings,
            stamps=rows[:, 0],
            fields=tuple(f"transform.{name}" for name in TF_FIELDS),
        )
        t = rows[:, 0].copy()
        if entry.static:
            # tf2 semantics: the latest static transform replaces earlier ones.
            t, poses = t[-1:], poses[-1:]
        else:
            t, poses, more = sort_and_deduplicate(t, poses, where, unit="message")
            warnings.extend(more)
        built = TfEdge(
            parent,
            child,
            entry.static,
            t,
            poses,
            int(rows.shape[0]),
            tuple(sorted(entry.topics)),
            warnings,
        )
        self._edges[key] = built
        return built

    def _build(self) -> dict[tuple[str, str], TfEdge]:
        return {key: self._edge(key) for key in self._samples}

    def tree_warnings(self) -> list[str]:
        """Notes on a TF graph that is not a tree: a frame with two parents, or a cycle.

        tf2 rejects both (a frame has one parent); here the lookup takes the shortest path,
        which may not be what the recorder meant, so the frames are named.
        """
        notes: list[str] = []
        parents: dict[str, list[str]] = {}
        for parent, child in sorted(self._samples):
            parents.setdefault(child, []).append(parent)
        for child, names in sorted(parents.items()):
            if len(names) > 1:
                notes.append(
                    f"{self.source}: TF frame {child!r} has {len(names)} parents "
                    f"({', '.join(names)}); tf2 allows one, lookups take the shortest chain"
                )
        # A cycle in the undirected graph: union-find over the edges.
        root: dict[str, str] = {}

        def find(x: str) -> str:
            root.setdefault(x, x)
            while root[x] != x:
                root[x] = root[root[x]]
                x = root[x]
            return x

        for parent, child in sorted(self._samples):
            if parent == child:
                notes.append(f"{self.source}: TF edge {parent} -> {child} joins a frame to itself")
                continue
            a, b = find(parent), find(child)
            if a == b:
                notes.append(
                    f"{self.source}: TF edges form a cycle through {parent} -> {child}; "
                    "tf2 needs a tree, lookups take the shortest chain"
                )
            else:
                root[a] = b
        return notes

    # ----------------------------------------------------------------- queries

    @property
    def edges(self) -> list[TfEdge]:
        """All edges, sorted by (parent, child)."""
        built = self._build()
        return [built[k] for k in sorted(built)]

    @property
    def frames(self) -> list[str]:
        """All frame ids, sorted."""
        return sorted({f for key in self._samples for f in key})

    def _adjacency(self) -> dict[str, list[tuple[str, tuple[str, str], bool]]]:
        adj: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
        for parent, child in sorted(self._samples):
            adj.setdefault(parent, []).append((child, (parent, child), True))
            adj.setdefault(child, []).append((parent, (parent, child), False))
        return adj

    def chain(self, parent: str, child: str) -> list[tuple[TfEdge, bool]]:
        """Edges from ``parent`` to ``child``: (edge, forward), forward = walked parent->child.

        Raises:
            AxxbError: a frame is unknown, the two are the same, or not connected.
        """
        parent, child = normalize_frame(parent), normalize_frame(child)
        frames = self.frames
        known = f"known frames: {list_names(frames)}"
        for name in (parent, child):
            if name not in frames:
                raise AxxbError(f"{self.source}: TF frame {name!r} does not exist; {known}")
        if parent == child:
            raise AxxbError(
                f"{self.source}: --frames {parent}:{child} names the same frame twice; "
                "give two different frames PARENT:CHILD"
            )
        adj = self._adjacency()
        previous: dict[str, tuple[str, tuple[str, str], bool]] = {}
        queue = deque([parent])
        seen = {parent}
        while queue and child not in seen:
            node = queue.popleft()
            for nxt, key, forward in adj.get(node, []):
                if nxt not in seen:
                    seen.add(nxt)
                    previous[nxt] = (node, key, forward)
                    queue.append(nxt)
        if child not in seen:
            raise AxxbError(
                f"{self.source}: TF frames {parent!r} and {child!r} are not connected "
                f"(no chain of /tf or /tf_static edges joins them); {known}"
            )
        steps: list[tuple[TfEdge, bool]] = []
        node = child
        while node != parent:
            prev, key, forward = previous[node]
            steps.append((self._edge(key), forward))
            node = prev
        steps.reverse()
        return steps

    def lookup(self, parent: str, child: str) -> PoseStream:
        """The poses of ``child`` in ``parent`` composed along the chain (rule: module doc)."""
        parent, child = normalize_frame(parent), normalize_frame(child)
        steps = self.chain(parent, child)
        frames = f"{parent}:{child}"
        where = f"{self.source} [--frames {frames}]"
        warnings = [w for edge, _ in steps for w in edge.warnings] + self.tree_warnings()
        dynamic = [edge for edge, _ in steps if not edge.static]
        if not dynamic:
            t_out = np.array([max(float(edge.t[-1]) for edge, _ in steps)])
            warnings.append(
                f"{where}: every edge of the chain is static; the stream is a single pose"
            )
            driver: TfEdge | None = None
            mask = None
        else:
            lo = max(float(edge.t[0]) for edge in dynamic)
            hi = min(float(edge.t[-1]) for edge in dynamic)
            if lo > hi:
                spans = ", ".join(
                    f"{e.parent}->{e.child} [{e.t[0]:.9g}, {e.t[-1]:.9g}]" for e in dynamic
                )
                raise AxxbError(
                    f"{where}: the dynamic TF edges of the chain never overlap in time "
                    f"({spans}); no pose can be composed"
                )
            inside = [np.count_nonzero((e.t >= lo) & (e.t <= hi)) for e in dynamic]
            driver = dynamic[int(np.argmax(inside))]
            mask = (driver.t >= lo) & (driver.t <= hi)
            t_out = driver.t[mask]
        n = t_out.shape[0]
        # The product of the edges' poses in chain order, in two buffers used in turn (the
        # first factor as it is: I @ P == P exactly, as the product used to start; an
        # edge's own poses are never written to).
        result: np.ndarray | None = None
        spare: np.ndarray | None = None
        borrowed = False
        for edge, forward in steps:
            pose: np.ndarray
            if edge.static:
                pose = edge.poses[-1]
            elif edge is driver:
                pose = edge.poses if mask is None or mask.all() else edge.poses[mask]
            elif edge.t.shape == t_out.shape and np.array_equal(edge.t, t_out):
                pose = edge.poses  # sampled at the output stamps: nothing to interpolate
            else:
                pose = interpolate_poses(edge.t, edge.poses, t_out)
            if not forward:
                pose = se3.inverse(pose)
            if result is None:
                borrowed = pose.shape == (n, 4, 4)
                result = pose if borrowed else np.array(np.broadcast_to(pose, (n, 4, 4)))
                continue
            if spare is None:
                from axxb_cli.io.bulk.payloads import _allocate_populated

                spare = _allocate_populated((n, 4, 4))
            np.matmul(result, pose, out=spare)
            if borrowed:
                result, spare, borrowed = spare, None, False
            else:
                result, spare = spare, result
        assert result is not None
        if borrowed:
            result = result.copy()
        return PoseStream(
            t=t_out,
            poses=result,
            source=self.source,
            frames=frames,
            msgtype=TF_MSGTYPE,
            frame_id=parent,
            child_frame_id=child,
            warnings=warnings,
        )

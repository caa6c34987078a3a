"""The figure of ``axxb solve --plot`` and ``axxb compare A B --plot``: the user's own data.

Panel data are computed by pure functions (tested by their values); :func:`render`
draws them with matplotlib (imported lazily, Agg backend: never needs a display).

Panels:

* :func:`sync_panel`: both streams' angular speed on the common clock after the sync, and
  the correlation of the angular speeds against the clock offset, with the chosen offset
  and the runner-up (the best offset at least ``PEAK_EXCLUSION`` s away);
* :func:`residual_panel`: per time-aligned pair, the rotation (deg) and translation
  (input unit) residual of ``P_i`` against ``Y Q_i X^-1``; rejected poses marked;
* :func:`trajectory_panel`: hand positions and the eye stream mapped into the hand's base,
  ``Y Q_j X^-1`` (coincides with ``P`` when X and Y are right);
* :func:`bootstrap_panel`: the bootstrap replicates' rotation deviation (deg) and
  translation deviation per axis, with the reported percentiles;
* :func:`angle_panel`: the rotation angles of the motions A_i and B_j (equal in
  distribution when AX = XB holds; needs no times);
* :func:`methods_panel` (compare): every method's X difference from the chosen answer.

``Y = T_{F_a F_b}`` (the B stream's reference frame in A's) is the SO(3)-projected mean of
``P_i X Q_i^-1`` over time-aligned pairs (:func:`estimate_y`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from axxb_cli.core.stream import PoseStream
from axxb_cli.errors import UsageError

#: File extensions --plot writes, and matplotlib's format names.
FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg"}
#: Points drawn per curve at most (curves are thinned evenly beyond this).
MAX_POINTS = 4000


def plot_format(path: str) -> str:
    """matplotlib's format for ``path`` by its extension; UsageError for others."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise UsageError(f"--plot {path}: give a file ending in .png, .pdf or .svg")
    return FORMATS[suffix]


# --------------------------------------------------------------------------- geometry


def _inv(T: np.ndarray) -> np.ndarray:
    out = np.zeros_like(T)
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _angle_deg(R: np.ndarray) -> np.ndarray:
    from axxb_cli.core.se3 import rotation_angle

    return np.degrees(rotation_angle(R))


def estimate_y(X: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Y, the B stream's frame in the A stream's, from time-aligned poses (n, 4, 4).

    ``P_i X Q_i^-1`` is the same constant for every instant when the poses are exact;
    Y is its rotation mean projected onto SO(3) and its mean translation.
    """
    from axxb_cli.core.se3 import project_to_so3

    P, Q = np.asarray(P, dtype=np.float64), np.asarray(Q, dtype=np.float64)
    if P.shape[0] == 0:
        raise UsageError("no time-aligned poses to estimate Y from")
    M = P @ np.asarray(X, dtype=np.float64) @ _inv(Q)
    Y = np.eye(4)
    Y[:3, :3] = project_to_so3(M[:, :3, :3].mean(axis=0))
    Y[:3, 3] = M[:, :3, 3].mean(axis=0)
    return Y


def calibration_y(calibration: Any, t: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``calibration.Y`` where the library provides it, else :func:`estimate_y`.

    The figures need ``Y = P X Q^-1`` (B's frame in A's); a library Y is taken when it
    (or its inverse, the other convention) is that transform to within 1 deg and 1 % of
    the hand's excursion; otherwise the estimate from the pairs is used.
    """
    own = estimate_y(calibration.X, P, Q)
    given = getattr(calibration, "Y", None)
    if given is None:
        return own
    scale = max(float(np.ptp(P[:, :3, 3], axis=0).max()), 1e-9)
    for candidate in (
        np.asarray(given, dtype=np.float64),
        _inv(np.asarray(given, dtype=np.float64)),
    ):
        angle = float(_angle_deg(candidate[:3, :3].T @ own[:3, :3]))
        if angle < 1.0 and np.linalg.norm(candidate[:3, 3] - own[:3, 3]) < 0.01 * scale:
            return candidate
    return own


def residuals(
    X: np.ndarray, Y: np.ndarray, P: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (deg) and translation residual of ``P_i`` against ``Y Q_i X^-1``."""
    predicted = Y @ np.asarray(Q, dtype=np.float64) @ _inv(np.asarray(X, dtype=np.float64))
    E = _inv(np.asarray(P, dtype=np.float64)) @ predicted
    return _angle_deg(E[:, :3, :3]), np.linalg.norm(predicted[:, :3, 3] - P[:, :3, 3], axis=1)


def eye_as_hand(X: np.ndarray, Y: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The eye stream mapped into the hand's base as hand poses: ``Y Q_j X^-1``."""
    return Y @ np.asarray(Q, dtype=np.float64) @ _inv(np.asarray(X, dtype=np.float64))


# --------------------------------------------------------------------------- panels


@dataclass
class SyncPanel:
    """Angular speeds on the common clock and the correlation against the offset."""

    t: np.ndarray
    speed_a: np.ndarray  # rad/s, NaN where not covered
    speed_b: np.ndarray
    offsets: np.ndarray  # seconds added to B's stamps
    correlation: np.ndarray
    chosen: float | None
    chosen_correlation: float | None
    runner_up: float | None
    runner_up_correlation: float | None
    applied: bool


def _thin(*arrays: np.ndarray, limit: int = MAX_POINTS) -> tuple[np.ndarray, ...]:
    n = arrays[0].shape[0]
    if n <= limit:
        return arrays
    keep = np.unique(np.linspace(0, n - 1, limit).round().astype(np.int64))
    return tuple(a[keep] for a in arrays)


def sync_panel(a: PoseStream, b: PoseStream, sync: Mapping[str, Any] | None) -> SyncPanel:
    """The sync panel's data: ``a``, ``b`` as prepared (B shifted by the applied offset).

    The correlation is recomputed as :func:`axxb_cli.core.sync.estimate_offset` does,
    over B on its clock before the applied offset; offsets are reported as added to
    those stamps, so the chosen one is the estimate.
    """
    from axxb_cli.core import sync as core_sync

    sync = sync or {}
    applied_offset = float(sync.get("offset_s") or 0.0)
    period_a, period_b = core_sync.median_period(a), core_sync.median_period(b)
    h = core_sync.HALF_WINDOW_FACTOR * max(period_a, period_b)
    step = core_sync.GRID_FRACTION * min(period_a, period_b)
    start, end = max(a.t[0], b.t[0]), min(a.t[-1], b.t[-1])
    if end <= start:
        start, end = min(a.t[0], b.t[0]), max(a.t[-1], b.t[-1])
    n = min(math.floor((end - start) / step) + 1, MAX_POINTS)
    t = np.linspace(start, end, max(n, 2))
    speeds = []
    for stream, period in ((a, period_a), (b, period_b)):
        speed, valid = core_sync.angular_speed(stream, t, h, core_sync.GAP_FACTOR * period)
        speeds.append(np.where(valid, speed, np.nan))
    b0 = core_sync.shift_stream(b, -applied_offset)
    span = max(a.t[-1] - a.t[0], b0.t[-1] - b0.t[0])
    if span / step > core_sync.MAX_GRID_POINTS:
        step = span / core_sync.MAX_GRID_POINTS
    grid_a = a.t[0] + step * np.arange(int(np.floor((a.t[-1] - a.t[0]) / step)) + 1)
    grid_b = b0.t[0] + step * np.arange(int(np.floor((b0.t[-1] - b0.t[0]) / step)) + 1)
    f, mf = core_sync.angular_speed(a, grid_a, h, core_sync.GAP_FACTOR * period_a)
    g, mg = core_sync.angular_speed(b0, grid_b, h, core_sync.GAP_FACTOR * period_b)
    lags, ncc, overlap = core_sync.masked_ncc(f, mf, g, mg)
    offsets = grid_a[0] - grid_b[0] + lags * step
    allowed = overlap >= core_sync.MIN_OVERLAP_FRACTION * min(mf.sum(), mg.sum())
    offsets, ncc = offsets[allowed], ncc[allowed]
    chosen = sync.get("estimated_offset_s")
    chosen_corr = sync.get("correlation")
    runner_up = runner_corr = None
    if offsets.size and chosen is not None:  # no estimate (sync off, skipped): no runner-up
        far = np.abs(offsets - float(chosen)) > core_sync.PEAK_EXCLUSION
        if far.any():
            k = int(np.argmax(np.where(far, ncc, -np.inf)))
            runner_up, runner_corr = float(offsets[k]), float(ncc[k])
    offsets, ncc = _thin(offsets, ncc)
    return SyncPanel(
        t=t,
        speed_a=speeds[0],
        speed_b=speeds[1],
        offsets=offsets,
        correlation=ncc,
        chosen=None if chosen is None else float(chosen),
        chosen_correlation=None if chosen_corr is None else float(chosen_corr),
        runner_up=runner_up,
        runner_up_correlation=runner_corr,
        applied=bool(sync.get("applied")),
    )


@dataclass
class ResidualPanel:
    """Per-pair residuals after calibration, and those of the rejected poses."""

    t: np.ndarray
    rotation_deg: np.ndarray
    translation: np.ndarray
    rejected_t: np.ndarray
    rejected_rotation_deg: np.ndarray
    rejected_translation: np.ndarray
    rejected_stream: list[str] = field(default_factory=list)


@dataclass
class Aligned:
    """Time-aligned poses of the prepared streams and the Y they give."""

    t: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    Y: np.ndarray


def aligned(calibration: Any, max_dt: float | None = None) -> Aligned:
    """Time-aligned poses of the calibration's prepared streams, and Y."""
    from axxb_cli import pipeline
    from axxb_cli.core.motions import pair_by_time

    streams = calibration.streams
    gap = pipeline.sync_max_dt(streams) if max_dt is None else max_dt
    t, P, Q, _ = pair_by_time(streams.a, streams.b, gap)
    if t.shape[0] == 0:
        raise UsageError("the streams have no time-aligned poses")
    return Aligned(t, P, Q, calibration_y(calibration, t, P, Q))


def residual_panel(
    X: np.ndarray,
    pairs: Aligned,
    prepared: tuple[PoseStream, PoseStream],
    conditioned: tuple[PoseStream, PoseStream] | None,
    rejected: Mapping[str, Sequence[float]],
    b_offset: float = 0.0,
) -> ResidualPanel:
    """Residuals of the time-aligned pairs and of each rejected pose against the other
    (prepared) stream interpolated at its stamp. ``b_offset``: the clock offset the sync
    added to B's stamps after ``conditioned`` (the rejected B stamps get it too)."""
    from axxb_cli.core.interpolate import interpolate_poses

    rot, trans = residuals(X, pairs.Y, pairs.P, pairs.Q)
    rej_t: list[float] = []
    rej_rot: list[float] = []
    rej_trans: list[float] = []
    labels: list[str] = []
    if conditioned is not None:
        for label, index in (("a", 0), ("b", 1)):
            stamps = np.asarray(rejected.get(label) or [], dtype=np.float64)
            if stamps.size == 0:
                continue
            raw = conditioned[index]
            where = np.searchsorted(raw.t, stamps)
            ok = (where < len(raw)) & (raw.t[np.minimum(where, len(raw) - 1)] == stamps)
            poses = raw.poses[where[ok]]
            t_on_a = stamps[ok] + (b_offset if label == "b" else 0.0)
            other = prepared[1 - index]
            inside = (t_on_a >= other.t[0]) & (t_on_a <= other.t[-1])
            if not inside.any():
                continue
            t_on_a, poses = t_on_a[inside], poses[inside]
            partner = interpolate_poses(other.t, other.poses, t_on_a)
            P, Q = (poses, partner) if label == "a" else (partner, poses)
            r, tr = residuals(X, pairs.Y, P, Q)
            rej_t += t_on_a.tolist()
            rej_rot += r.tolist()
            rej_trans += tr.tolist()
            labels += [label] * len(r)
    t, rot, trans = _thin(pairs.t, rot, trans)
    return ResidualPanel(
        t=t,
        rotation_deg=rot,
        translation=trans,
        rejected_t=np.asarray(rej_t),
        rejected_rotation_deg=np.asarray(rej_rot),
        rejected_translation=np.asarray(rej_trans),
        rejected_stream=labels,
    )


@dataclass
class TrajectoryPanel:
    """Hand positions and the eye stream mapped into the hand's base (Y Q X^-1)."""

    hand: np.ndarray  # (n, 3)
    eye: np.ndarray  # (m, 3)
    axes: tuple[int, int]  # the two coordinates drawn (largest spread of the hand)


def trajectory_panel(X: np.ndarray, Y: np.ndarray, a: PoseStream, b: PoseStream) -> TrajectoryPanel:
    """The trajectory panel's data from the prepared streams."""
    hand = a.poses[:, :3, 3]
    eye = eye_as_hand(X, Y, b.poses)[:, :3, 3]
    spread = np.ptp(hand, axis=0) if len(hand) else np.zeros(3)
    first, second = (int(i) for i in np.sort(np.argsort(spread)[::-1][:2]))
    (hand,) = _thin(hand)
    (eye,) = _thin(eye)
    return TrajectoryPanel(hand=hand, eye=eye, axes=(first, second))


@dataclass
class BootstrapPanel:
    """Bootstrap replicates' deviation from X and the reported percentiles."""

    rotation_deg: np.ndarray  # (n,)
    translation: np.ndarray  # (n, 3): t_rep - t_X per axis
    rotation_percentiles_deg: dict[float, float]
    translation_percentiles: dict[float, float]
    resamples: int
    scheme: str


def bootstrap_panel(X: np.ndarray, uncertainty: Any) -> BootstrapPanel:
    """The bootstrap panel's data from an :class:`~axxb_cli.core.uncertainty.Uncertainty`."""
    samples = np.asarray(uncertainty.samples, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    rotation = _angle_deg(X[:3, :3].T @ samples[:, :3, :3])
    return BootstrapPanel(
        rotation_deg=rotation,
        translation=samples[:, :3, 3] - X[:3, 3],
        rotation_percentiles_deg=dict(uncertainty.rotation_percentiles_deg),
        translation_percentiles=dict(uncertainty.translation_percentiles),
        resamples=int(uncertainty.n_resamples),
        scheme=str(uncertainty.scheme),
    )


@dataclass
class AnglePanel:
    """Rotation angles (deg) of the motions A_i and B_j."""

    a_deg: np.ndarray
    b_deg: np.ndarray


def angle_panel(A: np.ndarray, B: np.ndarray) -> AnglePanel:
    """Rotation angles of both motion sets: AX = XB keeps a motion's angle."""
    return AnglePanel(
        _angle_deg(np.asarray(A, dtype=np.float64)[:, :3, :3]),
        _angle_deg(np.asarray(B, dtype=np.float64)[:, :3, :3]),
    )


@dataclass
class MethodsPanel:
    """Each method's X difference from the chosen answer."""

    chosen: str
    methods: list[str]
    rotation_deg: np.ndarray
    translation: np.ndarray


def methods_panel(transforms: Mapping[str, np.ndarray], chosen: str) -> MethodsPanel:
    """Rotation (deg) and translation differences of every method's X from ``chosen``'s."""
    from axxb_cli.core.metrics import transform_difference

    reference = transforms[chosen]
    names = list(transforms)
    diffs = [transform_difference(transforms[m], reference) for m in names]
    return MethodsPanel(
        chosen=chosen,
        methods=names,
        rotation_deg=np.degrees([d[0] for d in diffs]),
        translation=np.asarray([d[1] for d in diffs]),
    )


# --------------------------------------------------------------------------- the figure


@dataclass
class FigureData:
    """Everything one figure shows; panels that do not apply are None, with a note."""

    title: str
    unit: str
    sync: SyncPanel | None = None
    residuals: ResidualPanel | None = None
    trajectory: TrajectoryPanel | None = None
    bootstrap: BootstrapPanel | None = None
    angles: AnglePanel | None = None
    methods: MethodsPanel | None = None
    notes: list[str] = field(default_factory=list)


def _files(streams: Any) -> str:
    a, b = streams.a, streams.b
    a_name, b_name = (
        Path(a.source).name if a.source else "A",
        Path(b.source).name if b.source else "B",
    )
    a_where = f" [{a.topic or a.frames}]" if (a.topic or a.frames) else ""
    b_where = f" [{b.topic or b.frames}]" if (b.topic or b.frames) else ""
    return f"A: {a_name}{a_where}  B: {b_name}{b_where}"


def _time_panels(data: FigureData, calibration: Any) -> None:
    """Sync, residual and trajectory panels (pose streams), or the note why not."""
    streams = calibration.streams
    if streams is None or streams.kind != "poses":
        data.notes.append(
            "motion files carry no times: the sync, residual and trajectory panels are left out"
        )
        return
    sync = calibration.sections.get("sync") or {}
    try:
        data.sync = sync_panel(streams.a, streams.b, sync)
    except Exception as err:  # a panel never fails the run
        data.notes.append(f"no sync panel: {' '.join(str(err).split())}")
    if sync.get("note"):
        data.notes.append(f"sync {sync.get('mode')}: {' '.join(str(sync['note']).split())}")
    elif sync.get("mode") == "off":
        data.notes.append("sync off: no clock offset estimated; B's stamps as given")
    try:
        pairs = aligned(calibration)
    except Exception as err:
        data.notes.append(f"no residual or trajectory panel: {' '.join(str(err).split())}")
        return
    data.residuals = residual_panel(
        calibration.X,
        pairs,
        (streams.a, streams.b),
        streams.conditioned,
        calibration.rejected,
        float(sync.get("offset_s") or 0.0),
    )
    data.trajectory = trajectory_panel(calibration.X, pairs.Y, streams.a, streams.b)


def solve_figure(calibration: Any) -> FigureData:
    """The figure of ``axxb solve --plot``."""
    streams = calibration.streams
    data = FigureData(
        title=(
            f"axxb solve: {calibration.method}, verdict {calibration.verdict}\n"
            + (_files(streams) if streams is not None else "")
        ),
        unit=calibration.options.unit_label,
    )
    _time_panels(data, calibration)
    if calibration.uncertainty is not None:
        data.bootstrap = bootstrap_panel(calibration.X, calibration.uncertainty)
    else:
        data.notes.append("no bootstrap (--bootstrap 0, motion files or independent draws)")
    data.angles = angle_panel(calibration.motions.A, calibration.motions.B)
    return data


def compare_figure(comparison: Any, calibration: Any) -> FigureData:
    """The figure of ``axxb compare A B --plot``: the chosen method's panels (``calibration``)
    and every method's difference from it."""
    data = solve_figure(calibration)
    data.title = data.title.replace("axxb solve:", "axxb compare: chosen", 1).replace(
        f"verdict {calibration.verdict}", f"verdict {calibration.verdict} (without bootstrap)", 1
    )
    data.methods = methods_panel(comparison.transforms, calibration.method)
    return data


def _note_line(text: str, width: int = 150) -> str:
    return text if len(text) <= width else text[: width - 3] + "..."


def render(data: FigureData, fmt: str = "png") -> bytes:
    """The figure as bytes in ``fmt`` (png, pdf, svg); matplotlib with the Agg backend."""
    import io

    try:
        import matplotlib
    except ImportError:
        raise UsageError(
            "--plot needs matplotlib, a dependency of axxb that is missing here; reinstall "
            "axxb (pip install .) or pip install matplotlib"
        ) from None
    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    panels: list[tuple[str, Any]] = []
    if data.sync is not None:
        panels += [("speed", data.sync), ("correlation", data.sync)]
    if data.residuals is not None:
        panels += [("rotation residual", data.residuals), ("translation residual", data.residuals)]
    if data.trajectory is not None:
        panels.append(("trajectory", data.trajectory))
    if data.bootstrap is not None:
        panels += [
            ("bootstrap rotation", data.bootstrap),
            ("bootstrap translation", data.bootstrap),
        ]
    if data.angles is not None:
        panels.append(("angles", data.angles))
    if data.methods is not None:
        panels += [("methods rotation", data.methods), ("methods translation", data.methods)]
    columns = 2
    rows = max(1, math.ceil(len(panels) / columns))
    figure = Figure(figsize=(12.0, 3.3 * rows + 1.2 + 0.2 * len(data.notes)), dpi=100)
    figure.suptitle(data.title, fontsize=11)
    unit = data.unit
    for k, (kind, panel) in enumerate(panels):
        ax = figure.add_subplot(rows, columns, k + 1)
        if kind == "speed":
            ax.plot(panel.t, panel.speed_a, lw=0.8, label="A (hand)")
            ax.plot(panel.t, panel.speed_b, lw=0.8, label="B (eye), after sync")
            ax.set(xlabel="time on A's clock (s)", ylabel="angular speed (rad/s)")
            ax.set_title("angular speed on the common clock", fontsize=10)
            ax.legend(fontsize=8)
        elif kind == "correlation":
            ax.plot(panel.offsets, panel.correlation, lw=0.8, color="0.3")
            if panel.chosen is not None:
                state = "applied" if panel.applied else "not applied"
                ax.axvline(
                    panel.chosen,
                    color="C3",
                    lw=1.0,
                    label=f"chosen {panel.chosen:+.4f} s ({state})",
                )
            if panel.runner_up is not None:
                ax.axvline(
                    panel.runner_up,
                    color="C1",
                    ls="--",
                    lw=1.0,
                    label=f"runner-up {panel.runner_up:+.4f} s",
                )
            ax.set(xlabel="offset added to B's stamps (s)", ylabel="correlation")
            ax.set_title("angular-speed correlation vs. clock offset", fontsize=10)
            if panel.chosen is not None:
                ax.legend(fontsize=8)
            else:
                ax.text(
                    0.02, 0.92, "no offset estimated (see note)", transform=ax.transAxes, fontsize=8
                )
        elif kind in ("rotation residual", "translation residual"):
            rotation = kind.startswith("rotation")
            values = panel.rotation_deg if rotation else panel.translation
            ax.plot(panel.t, values, ".", ms=2, label="time-aligned pairs")
            if panel.rejected_t.size:
                rejected = panel.rejected_rotation_deg if rotation else panel.rejected_translation
                ax.plot(panel.rejected_t, rejected, "x", color="C3", ms=5, label="rejected poses")
            ax.set(xlabel="time on A's clock (s)", ylabel="deg" if rotation else unit)
            ax.set_title(
                f"{'rotation' if rotation else 'translation'} residual after calibration "
                "(P vs. Y Q X^-1)",
                fontsize=10,
            )
            ax.legend(fontsize=8)
        elif kind == "trajectory":
            i, j = panel.axes
            names = "xyz"
            ax.plot(panel.hand[:, i], panel.hand[:, j], lw=1.0, label="hand (A)")
            ax.plot(panel.eye[:, i], panel.eye[:, j], lw=0.8, ls="--", label="eye mapped: Y Q X^-1")
            ax.set(xlabel=f"{names[i]} ({unit})", ylabel=f"{names[j]} ({unit})")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title("trajectories in the hand's base", fontsize=10)
            ax.legend(fontsize=8)
        elif kind == "bootstrap rotation":
            ax.hist(panel.rotation_deg, bins=30, color="0.6")
            for p, v in panel.rotation_percentiles_deg.items():
                ax.axvline(v, color="C3", lw=0.8, ls="--")
                ax.text(v, ax.get_ylim()[1] * 0.9, f"p{p:g}", fontsize=7, color="C3")
            ax.set(xlabel="rotation deviation from X (deg)", ylabel="replicates")
            ax.set_title(f"bootstrap ({panel.resamples} resamples, {panel.scheme})", fontsize=10)
        elif kind == "bootstrap translation":
            for axis, name in enumerate("xyz"):
                ax.hist(panel.translation[:, axis], bins=30, histtype="step", label=name)
            for p, v in panel.translation_percentiles.items():
                ax.axvline(v, color="C3", lw=0.6, ls="--")
                ax.axvline(-v, color="C3", lw=0.6, ls="--")
                ax.text(v, ax.get_ylim()[1] * 0.9, f"p{p:g}", fontsize=7, color="C3")
            ax.set(
                xlabel=f"translation deviation per axis ({unit}); lines: |dt| percentiles",
                ylabel="replicates",
            )
            ax.set_title("bootstrap translation", fontsize=10)
            ax.legend(fontsize=8)
        elif kind == "angles":
            bins = np.histogram_bin_edges(
                np.concatenate([panel.a_deg, panel.b_deg]), bins=30
            ).tolist()
            ax.hist(panel.a_deg, bins=bins, histtype="step", density=True, lw=2.5, label="A_i")
            ax.hist(panel.b_deg, bins=bins, histtype="step", density=True, label="B_j")
            ax.set(xlabel="motion rotation angle (deg)", ylabel="density")
            ax.set_title("motion angles (equal in distribution when AX = XB)", fontsize=10)
            ax.legend(fontsize=8)
        elif kind in ("methods rotation", "methods translation"):
            rotation = kind.endswith("rotation")
            values = panel.rotation_deg if rotation else panel.translation
            ax.bar(panel.methods, values, color="C0")
            ax.set(ylabel="deg" if rotation else unit)
            ax.set_title(
                f"{'rotation' if rotation else 'translation'} difference from {panel.chosen}",
                fontsize=10,
            )
    if data.notes:
        figure.text(
            0.01,
            0.005,
            "\n".join("note: " + _note_line(n) for n in data.notes),
            fontsize=8,
            va="bottom",
        )
    bottom = min(0.4, (0.25 + 0.2 * len(data.notes)) / (3.3 * rows + 1.2))
    figure.subplots_adjust(
        hspace=0.55, wspace=0.25, top=1 - 0.9 / (3.3 * rows + 1.2), bottom=bottom + 0.05
    )
    buffer = io.BytesIO()
    figure.savefig(buffer, format=fmt)
    return buffer.getvalue()

"""The figure of ``axxb compare --plot``: error vs. scrambling rate, as the paper's Figs. 2-7."""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

from axxb_cli.errors import AxxbError

#: Errors below this are drawn at this value (exact zeros cannot be shown on a log axis).
LOG_FLOOR = 1e-17

_GENERATOR_LABELS = {"eq44": "Eq. (44)", "eq45": "Eq. (45)"}


def experiment_figure_png(summary: Sequence[Mapping[str, Any]], trials: int) -> bytes:
    """PNG bytes: one panel per generator (columns) and error type (rows), log-scale
    mean error vs. scrambling rate, one line per method."""
    try:
        import matplotlib
    except ImportError:
        raise AxxbError(
            "--plot needs matplotlib, a dependency of axxb that is missing here; reinstall "
            "axxb (pip install .) or pip install matplotlib"
        ) from None
    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    generators = list(dict.fromkeys(row["generator"] for row in summary))
    methods = list(dict.fromkeys(row["method"] for row in summary))
    figure = Figure(figsize=(5.0 * len(generators), 7.5), dpi=100, layout="constrained")
    axes = figure.subplots(2, len(generators), squeeze=False)
    markers = "osD^vx+*"
    for col, generator in enumerate(generators):
        for row_index, (error, ylabel) in enumerate(
            (
                ("rotation_mean", "rotation error (rad), Eq. (47)"),
                ("translation_mean", "translation error, Eq. (48)"),
            )
        ):
            ax = axes[row_index][col]
            for k, method in enumerate(methods):
                rows = sorted(
                    (r for r in summary if r["generator"] == generator and r["method"] == method),
                    key=lambda r: r["rate"],
                )
                ax.plot(
                    [100 * r["rate"] for r in rows],
                    [max(r[error], LOG_FLOOR) for r in rows],
                    marker=markers[k % len(markers)],
                    label=method,
                )
            ax.set_yscale("log")
            ax.set_xlabel("scrambling rate (%)")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{_GENERATOR_LABELS.get(generator, generator)}, mean of {trials} trials")
            ax.grid(True, which="major", alpha=0.3)
            ax.legend(fontsize="small")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()

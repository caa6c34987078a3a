"""Tables for ``axxb compare``: summaries of the paper's experiment and side-by-side results.

The functions here build plain rows and strings; the commands only print them.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

RAW_FIELDS = (
    "generator",
    "rate",
    "trial",
    "method",
    "rotation_error",
    "translation_error",
    "warnings",
)


def format_table(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    title: str = "",
    align: str | None = None,
) -> str:
    """A plain-text table; ``align`` has one 'l' or 'r' per column (default: first
    column left-aligned, the others right-aligned)."""
    if align is None:
        align = "l" + "r" * (len(headers) - 1)
    widths = [len(h) for h in headers]
    for row in rows:
        for k, cell in enumerate(row):
            widths[k] = max(widths[k], len(cell))

    def line(cells: Sequence[str]) -> str:
        parts = [
            cell.ljust(widths[k]) if align[k] == "l" else cell.rjust(widths[k])
            for k, cell in enumerate(cells)
        ]
        return "  ".join(parts).rstrip()

    out = [title] if title else []
    out.append(line(headers))
    out.append("  ".join("-" * w for w in widths))
    out.extend(line(row) for row in rows)
    return "\n".join(out) + "\n"


def sci(value: float | None, digits: int = 1) -> str:
    """A compact scientific number, '-' for None / NaN."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}e}"


# --------------------------------------------------------------------------- experiment


def summarize_experiment(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Mean and median errors per (generator, method, rate), in first-seen order."""
    groups: dict[tuple[str, str, float], list[Mapping[str, Any]]] = {}
    for record in records:
        key = (str(record["generator"]), str(record["method"]), float(record["rate"]))
        groups.setdefault(key, []).append(record)
    summary = []
    for (generator, method, rate), group in groups.items():
        rot = np.array([r["rotation_error"] for r in group], dtype=np.float64)
        trans = np.array([r["translation_error"] for r in group], dtype=np.float64)
        summary.append(
            {
                "generator": generator,
                "method": method,
                "rate": rate,
                "trials": len(group),
                "rotation_mean": float(rot.mean()),
                "rotation_median": float(np.median(rot)),
                "translation_mean": float(trans.mean()),
                "translation_median": float(np.median(trans)),
                "with_warnings": int(sum(1 for r in group if r.get("warnings"))),
            }
        )
    return summary


def format_experiment_summary(summary: Sequence[Mapping[str, Any]]) -> str:
    """One table per generator and error type: rows are rates, cells 'mean / median'."""
    generators = list(dict.fromkeys(row["generator"] for row in summary))
    methods = list(dict.fromkeys(row["method"] for row in summary))
    rates = sorted({row["rate"] for row in summary})
    index = {(row["generator"], row["method"], row["rate"]): row for row in summary}
    trials = max((row["trials"] for row in summary), default=0)
    blocks = []
    for generator in generators:
        for error, label in (
            ("rotation", "rotation error (rad), Eq. (47)"),
            ("translation", "relative translation error, Eq. (48)"),
        ):
            rows = []
            for rate in rates:
                cells = [f"{100 * rate:.0f}%"]
                for method in methods:
                    row = index.get((generator, method, rate))
                    if row is None:
                        cells.append("-")
                    else:
                        cells.append(f"{sci(row[error + '_mean'])} / {sci(row[error + '_median'])}")
                rows.append(cells)
            title = f"{generator}: {label}, mean / median over {trials} trials"
            blocks.append(format_table(["rate", *methods], rows, title))
    return "\n".join(blocks)


def experiment_csv(records: Sequence[Mapping[str, Any]]) -> str:
    """The raw per-trial records as CSV (floats at full precision)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(RAW_FIELDS)
    for record in records:
        writer.writerow(
            [repr(record[f]) if isinstance(record[f], float) else record[f] for f in RAW_FIELDS]
        )
    return buffer.getvalue()


# --------------------------------------------------------------------------- user files


def _deg(value: float | None) -> str:
    return "-" if value is None else f"{math.degrees(value):.4g}"


def _length(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def format_method_results(
    results: Mapping[str, Mapping[str, Any]], unit: str = "input units"
) -> str:
    """Side-by-side text for ``axxb compare A B``: residuals, X, differences; rotations in
    degrees, translations in the input's length unit (``unit`` names it)."""
    blocks = []
    has_truth = any("errors" in r for r in results.values())
    headers = [
        "method",
        "n_a",
        "n_b",
        "rot. resid (deg)",
        f"trans. resid ({unit})",
        "cov. resid",
    ]
    if has_truth:
        headers += ["rot. err (deg)", f"trans. err ({unit})", "trans. err (rel)"]
    headers.append("warnings")
    rows = []
    for method, result in results.items():
        if "error" in result:
            rows.append([method, *["-"] * (len(headers) - 2), "failed"])
            continue
        metrics = result["metrics"]
        row = [
            method,
            str(result["n_a"]),
            str(result["n_b"]),
            _deg(metrics.get("rotation_residual_rad")),
            _length(metrics.get("translation_residual")),
            sci(metrics.get("covariance_residual"), 3),
        ]
        if has_truth:
            errors = result.get("errors", {})
            row += [
                _deg(errors.get("rotation_rad")),
                _length(errors.get("translation")),
                sci(errors.get("translation_rel"), 3),
            ]
        row.append(str(len(result["warnings"])))
        rows.append(row)
    blocks.append(format_table(headers, rows, "residuals of Eqs. (17)-(18)"))

    pose_rows = []
    for method, result in results.items():
        if "error" in result:
            continue
        values = [*result["translation"], *result["quaternion_xyzw"]]
        pose_rows.append([method, *(f"{v:.6f}" for v in values)])
    if pose_rows:
        blocks.append(
            format_table(
                ["method", "x", "y", "z", "qx", "qy", "qz", "qw"],
                pose_rows,
                "X: translation and quaternion (xyzw) of the eye in the hand frame",
            )
        )
    for method, result in results.items():
        if "error" in result:
            blocks.append(f"{method}: failed: {result['error']}\n")
            continue
        matrix = "\n".join("  " + "  ".join(f"{v: .9f}" for v in row) for row in result["X"])
        text = f"X ({method}):\n{matrix}\n"
        for warning in result["warnings"]:
            text += f"  warning: {warning}\n"
        blocks.append(text)

    transforms = {m: np.array(r["X"]) for m, r in results.items() if "error" not in r}
    from axxb_cli.io.report import pairwise_differences

    differences = pairwise_differences(transforms)
    if differences:
        names = list(transforms)
        lookup = {tuple(d["methods"]): d for d in differences}
        rows = []
        for first in names:
            cells = [first]
            for second in names:
                d = lookup.get((first, second)) or lookup.get((second, first))
                cells.append(
                    "-" if d is None else f"{d['rotation_deg']:.3g} deg / {d['translation']:.3g}"
                )
            rows.append(cells)
        blocks.append(
            format_table(
                ["", *names],
                rows,
                f"pairwise differences: rotation (deg) / translation ({unit})",
            )
        )
    return "\n".join(blocks)


# --------------------------------------------------------------------------- real data


def _seconds(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    if abs(value) < 1.0:
        return f"{value * 1e3:+.1f} ms"
    return f"{value:+.3f} s"


def format_aligned(
    aligned: Mapping[str, Any], sync: Mapping[str, Any] | None, unit: str = "input units"
) -> str:
    """``axxb compare A B`` on pose streams: the time-aligned answer and each method's
    distance from it."""
    sync = sync or {}
    if sync.get("applied"):
        how = f"sync auto, angular-speed correlation {sync.get('correlation', float('nan')):.2f}"
    elif sync.get("mode") == "off":
        how = "sync off"
    else:
        how = f"sync auto, not applied: {sync.get('note', 'no estimate')}"
    lines = [
        f"clock offset added to B's stamps: {_seconds(aligned.get('offset_s'))} ({how})",
    ]
    if "error" in aligned:
        lines.append(f"time-aligned answer: failed: {aligned['error']}")
        return "\n".join(lines) + "\n"
    metrics = aligned.get("metrics", {})
    residual = metrics.get("rotation_residual_rad")
    lines.append(
        f"time-aligned answer: kronecker on {aligned.get('pairs')} pairs "
        f"({aligned.get('pairs_dropped')} stamps without a partner within "
        f"{aligned.get('max_dt_s', float('nan')):.3g} s), rotation residual "
        f"{'-' if residual is None else f'{math.degrees(residual):.2f} deg'}"
    )
    lines.extend("  " + "  ".join(f"{v: .9f}" for v in row) for row in aligned["X"])
    for warning in aligned.get("warnings", []):
        lines.append(f"  warning: {warning}")
    rows = [
        [method, f"{d['rotation_deg']:.3g}", f"{d['translation']:.3g}"]
        for method, d in aligned.get("differences", {}).items()
    ]
    text = "\n".join(lines) + "\n"
    if rows:
        text += "\n" + format_table(
            ["method", "rotation (deg)", "translation"],
            rows,
            f"each method against the time-aligned answer (translation in {unit})",
        )
    return text


def format_stability(stability: Mapping[str, Any], unit: str = "input units") -> str:
    """``axxb compare A B`` on pose streams: first half against second half."""
    if "error" in stability:
        return f"stability (first half vs second half): failed: {stability['error']}\n"
    rows = []
    for method, entry in stability.get("methods", {}).items():
        if "error" in entry:
            rows.append([method, "failed", "-", "-", "-"])
            continue
        first, second = entry["first"], entry["second"]
        rows.append(
            [
                method,
                f"{entry['rotation_deg']:.3g}",
                f"{entry['translation']:.3g}",
                f"{first['n_a']}/{first['n_b']}",
                f"{second['n_a']}/{second['n_b']}",
            ]
        )
    text = format_table(
        ["method", "rotation (deg)", "translation", "n_a/n_b first", "n_a/n_b second"],
        rows,
        f"stability: X of the first half against X of the second half (translation in {unit})",
    )
    for method, entry in stability.get("methods", {}).items():
        if "error" in entry:
            text += f"{method}: failed: {entry['error']}\n"
    return text


def format_side_by_side(
    results: Mapping[str, Mapping[str, Any]], choice: Mapping[str, Any] | None
) -> str:
    """``axxb compare A B``: every method's X, pose residuals and time, the automatic
    choice marked (``*``), correspondence-free and paired methods next to each other."""
    chosen = (choice or {}).get("method")
    rows = []
    for method, result in results.items():
        mark = "*" if method == chosen else ""
        if "error" in result:
            rows.append([f"{method}{mark}", "-", "-", "-", "-", "-", "-", "-", "-", "failed"])
            continue
        residuals = result.get("residuals") or {}
        rot = (residuals.get("rotation_deg") or {}).get("median")
        trans = (residuals.get("translation") or {}).get("median")
        refined = (result.get("refinement") or {}).get("applied")
        rotvec = np.degrees(np.linalg.norm(result["rotation_vector"]))
        t = result["translation"]
        spread = result.get("uncertainty") or {}
        std_rot = spread.get("rotation_std_deg")
        std_trans = spread.get("translation_std")
        rows.append(
            [
                f"{method}{mark}",
                str(result.get("family", "-")),
                "yes" if refined else "no",
                f"{rotvec:.4f}",
                " ".join(f"{v:.4f}" for v in t),
                "-" if rot is None else f"{rot:.3g}",
                "-" if trans is None else f"{trans:.3g}",
                "-" if std_rot is None else f"{std_rot:.3g}",
                "-" if std_trans is None else f"{std_trans:.3g}",
                f"{1e3 * float(result.get('time_s', float('nan'))):.1f}",
            ]
        )
    text = format_table(
        [
            "method",
            "family",
            "refined",
            "angle of X (deg)",
            "t of X",
            "resid. rot (deg)",
            "resid. trans",
            "std rot (deg)",
            "std trans",
            "time (ms)",
        ],
        rows,
        "every method side by side (residuals: median per-sample P_i X vs Y Q_i; std: "
        "bootstrap, of the pose pairs for paired answers, of the motions for batch methods; "
        "* = the automatic choice)",
        align="lllrrrrrrr",
    )
    if choice:
        text += f"auto: {choice.get('method')}, because {choice.get('reason')}\n"
    return text

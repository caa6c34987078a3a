"""``axxb inspect FILE`` (what a source holds) and ``axxb export FILE -o OUT.csv``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import click

from axxb_cli.cli.options import QUAT_ORDERS, TIME_SOURCES, FiniteFloat
from axxb_cli.errors import AxxbError


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.6f}"


def _rate(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g} Hz"


def topic_rate(topic: Mapping[str, Any]) -> float | None:
    """Messages per second over the topic's time range, None when undefined."""
    count, start, end = topic.get("count") or 0, topic.get("t_start"), topic.get("t_end")
    if count < 2 or start is None or end is None or end <= start:
        return None
    return (count - 1) / (end - start)


def tf_tree_lines(tf: Mapping[str, Any]) -> list[str]:
    """The TF tree as indented lines: parent -> child, static or dynamic, counts and rates."""
    edges = list(tf.get("edges") or [])
    children: dict[str, list[Mapping[str, Any]]] = {}
    child_names = set()
    for edge in edges:
        children.setdefault(edge["parent"], []).append(edge)
        child_names.add(edge["child"])
    frames = list(tf.get("frames") or [])
    for edge in edges:
        for name in (edge["parent"], edge["child"]):
            if name not in frames:
                frames.append(name)
    roots = [f for f in frames if f not in child_names] or frames[:1]
    lines: list[str] = []
    seen: set[str] = set()

    def walk(frame: str, prefix: str) -> None:
        for k, edge in enumerate(sorted(children.get(frame, []), key=lambda e: e["child"])):
            last = k == len(children[frame]) - 1
            branch = "`-- " if last else "|-- "
            if edge["static"]:
                detail = "static"
            else:
                detail = f"dynamic, {edge['count']} samples, {_rate(edge.get('rate_hz'))}"
            lines.append(f"{prefix}{branch}{edge['child']}  ({detail})")
            if edge["child"] in seen:
                continue
            seen.add(edge["child"])
            walk(edge["child"], prefix + ("    " if last else "|   "))

    for root in roots:
        lines.append(root)
        seen.add(root)
        walk(root, "  ")
    return lines


#: A pose topic (or /tf) with more messages than this is not read for its frame_id and
#: gaps (inspect stays quick on long logs; solve reads them whole anyway).
MAX_DETAIL_MESSAGES = 200_000
#: A sample interval longer than this many median periods is a gap (as the sync's).
GAP_FACTOR = 3.0
_TOOL_WORDS = ("tool", "tcp", "flange", "ee", "end_effector", "gripper", "hand", "wrist")
_EYE_WORDS = ("camera", "optical", "cam", "rgb", "depth")
_B_WORDS = ("target", "marker", "aruco", "april", "tag", "board", "checker", "camera", "pose")


def stamp_statistics(t: Any) -> dict[str, Any]:
    """Count, duration, median rate and gaps (intervals > GAP_FACTOR median periods)."""
    import numpy as np

    t = np.asarray(t, dtype=np.float64)
    out: dict[str, Any] = {"count": int(t.shape[0])}
    if t.shape[0] < 2:
        return {**out, "duration_s": 0.0, "median_rate_hz": None, "gaps": 0}
    dt = np.diff(t)
    median = float(np.median(dt))
    gaps = dt[dt > GAP_FACTOR * median] if median > 0 else dt[:0]
    out.update(
        duration_s=float(t[-1] - t[0]),
        median_rate_hz=(1.0 / median) if median > 0 else None,
        gaps=int(gaps.shape[0]),
        gap_total_s=float(gaps.sum()),
        longest_gap_s=float(gaps.max()) if gaps.size else 0.0,
    )
    return out


def _words(name: str | None, words: tuple[str, ...]) -> bool:
    low = (name or "").lower()
    return any(w in low for w in words)


def _tf_paths(tf: Mapping[str, Any]) -> list[list[Mapping[str, Any]]]:
    """Every root-to-frame path of the TF tree as lists of edges."""
    edges = list(tf.get("edges") or [])
    by_parent: dict[str, list[Mapping[str, Any]]] = {}
    children = set()
    for edge in edges:
        by_parent.setdefault(edge["parent"], []).append(edge)
        children.add(edge["child"])
    roots = sorted({e["parent"] for e in edges} - children)
    paths: list[list[Mapping[str, Any]]] = []

    def walk(frame: str, path: list[Mapping[str, Any]], seen: set[str]) -> None:
        for edge in by_parent.get(frame, []):
            if edge["child"] in seen:
                continue
            longer = [*path, edge]
            paths.append(longer)
            walk(edge["child"], longer, seen | {edge["child"]})

    for root in roots:
        walk(root, [], {root})
    return paths


def suggest_a_frames(tf: Mapping[str, Any] | None) -> str | None:
    """A base-to-tool chain ``PARENT:CHILD`` of the TF tree: from the parent of the first
    moving edge to a tool-like frame (else the child of the last moving edge) on the
    longest moving path; camera-like frames are not taken as the tool."""
    if not tf:
        return None
    best: tuple[tuple[int, int, int], str] | None = None
    for path in _tf_paths(tf):
        moving = [k for k, e in enumerate(path) if not e["static"]]
        if not moving:
            continue
        leaf = path[-1]["child"]
        if _words(leaf, _EYE_WORDS):
            continue
        if path[-1]["static"] and not _words(leaf, _TOOL_WORDS):
            continue  # a static frame after the arm: only when it looks like the tool
        base = path[moving[0]]["parent"]
        score = (int(_words(leaf, _TOOL_WORDS)), len(moving), len(path))
        if best is None or score > best[0]:
            best = (score, f"{base}:{leaf}")
    return None if best is None else best[1]


def calibration_details(path: str, description: Mapping[str, Any]) -> dict[str, Any]:
    """Per pose topic its frame_id, child frame, stamps' count, duration, median rate
    and gaps and the solve flags; the TF tree's suggested A chain; a suggested command.

    Reads each pose topic (and the suggested TF chain) with the readers that ``solve``
    uses (header stamps); a topic of more than MAX_DETAIL_MESSAGES messages is skipped.
    """
    from axxb_cli.io.reader import read_stream

    topics: list[dict[str, Any]] = []
    for topic in description.get("topics") or []:
        if topic.get("kind") != "pose":
            continue
        name = topic["name"]
        entry: dict[str, Any] = {"name": name, "msgtype": topic.get("msgtype")}
        if (topic.get("count") or 0) > MAX_DETAIL_MESSAGES:
            entry["skipped"] = f"more than {MAX_DETAIL_MESSAGES} messages"
        else:
            try:
                stream = read_stream(path, topic=name)
            except AxxbError as err:
                entry["error"] = " ".join(str(err).split())
            else:
                entry["frame_id"] = stream.frame_id
                entry["child_frame_id"] = stream.child_frame_id
                entry.update(stamp_statistics(stream.t))
        entry["as_a"] = f"--a-topic {name}"
        entry["as_b"] = f"--b-topic {name}"
        topics.append(entry)
    out: dict[str, Any] = {"pose_topics": topics}
    chain = suggest_a_frames(description.get("tf"))
    if chain:
        entry = {"frames": chain, "as_a": f"--a-frames {chain}"}
        tf_messages = sum(
            t.get("count") or 0 for t in description.get("topics") or [] if t.get("kind") == "tf"
        )
        if tf_messages > MAX_DETAIL_MESSAGES:
            entry["skipped"] = f"more than {MAX_DETAIL_MESSAGES} TF messages"
        else:
            try:
                entry.update(stamp_statistics(read_stream(path, frames=chain).t))
            except AxxbError as err:
                entry["error"] = " ".join(str(err).split())
        out["a_chain"] = entry
    candidates = [t for t in topics if "error" not in t and "skipped" not in t]
    candidates.sort(key=lambda t: (_b_like(t), t.get("count", 0)), reverse=True)
    cameras = [t for t in candidates if _b_like(t)]
    if chain and len(cameras) >= 2:
        # several cameras: which one is B (and on the hand or fixed) is the user's to say
        out["suggested"] = _camera_choices(path, chain, cameras)
    elif chain and candidates:
        b = candidates[0]
        target_in_camera = _words(b.get("frame_id"), _EYE_WORDS)
        measures = "target" if target_in_camera else "eye"
        out["suggested"] = {
            "a": f"--a-frames {chain}",
            "b": f"--b-topic {b['name']}",
            "b_measures": measures,
            "why_b_measures": (
                f"{b['name']} has frame_id {b.get('frame_id')}: the target in the camera"
                if target_in_camera
                else f"{b['name']} has frame_id {b.get('frame_id')}: the camera in that frame"
            ),
            "command": (
                f"axxb solve {path} --a-frames {chain} --b-topic {b['name']} "
                f"--setup eye-in-hand --b-measures {measures}"
            ),
        }
    elif len(candidates) >= 2:
        a, b = candidates[1], candidates[0]
        out["suggested"] = {
            "a": f"--a-topic {a['name']}",
            "b": f"--b-topic {b['name']}",
            "command": f"axxb solve {path} --a-topic {a['name']} --b-topic {b['name']}",
        }
    return out


def _b_like(topic: Mapping[str, Any]) -> bool:
    """A topic that looks like B: a detection by its name, or in a camera frame."""
    return _words(topic["name"], _B_WORDS) or _words(topic.get("frame_id"), _EYE_WORDS)


def _camera_choices(path: str, chain: str, cameras: list[dict[str, Any]]) -> dict[str, Any]:
    """The suggestion for a log with several camera topics: one command per camera and
    setup, and how to choose (nothing in the log says which camera is on the hand)."""
    choices = []
    for camera in cameras:
        measures = "target" if _words(camera.get("frame_id"), _EYE_WORDS) else "eye"
        base = f"axxb solve {path} --a-frames {chain} --b-topic {camera['name']}"
        choices.append(
            {
                "b": f"--b-topic {camera['name']}",
                "frame_id": camera.get("frame_id"),
                "b_measures": measures,
                "eye_in_hand": f"{base} --setup eye-in-hand --b-measures {measures}",
                "eye_to_hand": f"{base} --setup eye-to-hand --b-measures {measures}",
            }
        )
    names = ", ".join(c["name"] for c in cameras)
    return {
        "a": f"--a-frames {chain}",
        "choices": choices,
        "how_to_choose": (
            f"{len(cameras)} camera topics ({names}): the log does not say which one is B; "
            "choose it with --b-topic, and --setup eye-in-hand for the camera on the gripper "
            "or --setup eye-to-hand for a camera fixed in the cell"
        ),
    }


def _gaps(entry: Mapping[str, Any]) -> str:
    n = entry.get("gaps")
    if n is None:
        return "-"
    if not n:
        return "none"
    return f"{n} ({entry['gap_total_s']:.3g} s, longest {entry['longest_gap_s']:.3g} s)"


def format_calibration(details: Mapping[str, Any]) -> str:
    """The calibration part of ``axxb inspect``: pose topics, A chain, suggestion."""
    from axxb_cli.cli.tables import format_table

    text = ""
    rows = []
    for t in details.get("pose_topics") or []:
        rows.append(
            [
                t["name"],
                str(t.get("frame_id") or "-"),
                str(t.get("child_frame_id") or "-"),
                str(t.get("count", "-")),
                "-" if t.get("duration_s") is None else f"{t['duration_s']:.3g} s",
                _rate(t.get("median_rate_hz")),
                _gaps(t),
                f"{t['as_a']} | {t['as_b']}",
            ]
        )
        if "error" in t or "skipped" in t:
            rows[-1][1] = t.get("error") or t.get("skipped") or "-"
    if rows:
        text += "\n" + format_table(
            [
                "topic",
                "frame_id",
                "child",
                "count",
                "duration",
                "median rate",
                "gaps",
                "solve flags (A | B)",
            ],
            rows,
            "pose topics for calibration (header stamps; a gap is > 3 median periods):",
            align="lllrrrll",
        )
    chain = details.get("a_chain")
    if chain and ("skipped" in chain or "error" in chain):
        reason = chain.get("skipped") or chain.get("error")
        text += f"\nTF chain for A: {chain['frames']} ({reason}); {chain['as_a']}\n"
    elif chain:
        text += (
            f"\nTF chain for A: {chain['frames']}: {chain.get('count', '-')} poses, "
            f"{_rate(chain.get('median_rate_hz'))} median, gaps {_gaps(chain)}; "
            f"{chain['as_a']}\n"
        )
    suggested = details.get("suggested")
    if suggested and "choices" in suggested:
        text += f"\n{suggested['how_to_choose']}:\n"
        for choice in suggested["choices"]:
            text += (
                f"  {choice['b']} (frame_id {choice.get('frame_id') or '-'}):\n"
                f"    camera on the gripper: {choice['eye_in_hand']}\n"
                f"    camera fixed:          {choice['eye_to_hand']}\n"
            )
    elif suggested:
        text += f"\nsuggested: {suggested['command']}\n"
        if "why_b_measures" in suggested:
            text += (
                f"  ({suggested['why_b_measures']}; use --setup eye-to-hand if the camera "
                "is fixed and the target is on the hand)\n"
            )
    return text


def format_description(path: str, description: Mapping[str, Any]) -> str:
    """Human-readable text of :func:`axxb_cli.io.reader.describe_source`'s dict."""
    from axxb_cli.cli.tables import format_table

    lines = []
    if "topics" not in description:  # a CSV / text file
        lines.append(
            f"{path}: {description.get('format')} pose file, kind {description.get('kind')}"
        )
        lines.append(
            f"  {description.get('rows')} rows, t = {_seconds(description.get('t_start'))} .. "
            f"{_seconds(description.get('t_end'))} s, {_rate(description.get('rate_hz'))}"
        )
        for warning in description.get("warnings") or []:
            lines.append(f"  warning: {warning}")
        return "\n".join(lines) + "\n"
    name = description.get("format_name") or description.get("format")
    lines.append(
        f"{path}: {name}, {description.get('message_count')} messages, "
        f"t = {_seconds(description.get('t_start'))} .. {_seconds(description.get('t_end'))} s"
    )
    rows = []
    for topic in description.get("topics") or []:
        kind = topic.get("kind")
        rows.append(
            [
                topic["name"],
                topic.get("msgtype") or "-",
                str(topic.get("count")),
                _seconds(topic.get("t_start")),
                _seconds(topic.get("t_end")),
                _rate(topic_rate(topic)),
                {
                    "pose": f"--a-topic / --b-topic {topic['name']}",
                    "tf": "--a-frames / --b-frames PARENT:CHILD",
                }.get(kind or "", "unsupported"),
            ]
        )
    text = "\n".join(lines) + "\n\n"
    text += format_table(
        ["topic", "type", "count", "start (s)", "end (s)", "rate", "use with"],
        rows,
        "topics (log receive times):",
        align="llrrrrl",
    )
    tf = description.get("tf")
    if tf:
        text += "\nTF tree (parent -> child; header stamps):\n"
        text += "\n".join("  " + line for line in tf_tree_lines(tf)) + "\n"
    details = description.get("calibration")
    if details:
        text += format_calibration(details)
    return text


@click.command(short_help="Show the topics, counts, time ranges and TF tree of a file.")
@click.argument("file")
@click.option("--json", "as_json", is_flag=True, help="Print the description as JSON.")
@click.option("--columns", metavar="LIST", help="CSV column override, as for solve.")
@click.option("--quat-order", type=click.Choice(QUAT_ORDERS), help="CSV quaternion order.")
def inspect(file: str, as_json: bool, columns: str | None, quat_order: str | None) -> None:
    """Describe FILE: for logs its topics with message types, counts and time ranges and
    the TF tree (/tf and /tf_static: parent -> child, static or dynamic, rates), then for
    calibration each pose topic's frame_id, child frame, duration, median rate and gaps
    with the solve flags, and a suggested `axxb solve` command (A from a base-to-tool TF
    chain, B from a pose topic); for CSV files the layout, rows, time range and rate.

    \b
    Examples:
      axxb inspect run.bag
      axxb inspect rosbag2_2024_01_01/ --json
      axxb inspect tracker.csv
    """
    from axxb_cli.io.reader import describe_source
    from axxb_cli.io.writers import to_json

    description = describe_source(file, columns=columns, quat_order=quat_order)
    if "topics" in description:
        description = {**description, "calibration": calibration_details(file, description)}
    if as_json:
        click.echo(to_json(description), nl=False)
    else:
        click.echo(format_description(file, description), nl=False)


@click.command(short_help="Write one stream of a file as CSV (t,x,y,z,qx,qy,qz,qw).")
@click.argument("file")
@click.option("--topic", metavar="TOPIC", help="The pose topic to export.")
@click.option(
    "--frames", metavar="PARENT:CHILD", help="Compose the pose of CHILD in PARENT from TF."
)
@click.option(
    "-o", "--output", required=True, metavar="OUT.csv", help="CSV file to write ('-': stdout)."
)
@click.option(
    "--time",
    "time_source",
    type=click.Choice(TIME_SOURCES),
    default="header",
    show_default=True,
    help="header.stamp or the log's receive time.",
)
@click.option("--start", type=FiniteFloat(), metavar="SECONDS", help="Drop poses before this time.")
@click.option("--end", type=FiniteFloat(), metavar="SECONDS", help="Drop poses after this time.")
@click.option("--invert", is_flag=True, help="Invert every pose before writing.")
@click.option("--columns", metavar="LIST", help="CSV input: column override, as for solve.")
@click.option("--quat-order", type=click.Choice(QUAT_ORDERS), help="CSV input: quaternion order.")
def export(
    file: str,
    topic: str | None,
    frames: str | None,
    output: str,
    time_source: str,
    start: float | None,
    end: float | None,
    invert: bool,
    columns: str | None,
    quat_order: str | None,
) -> None:
    """Export one pose stream of FILE as CSV with the header t,x,y,z,qx,qy,qz,qw
    (seconds, quaternion x y z w, full float precision). The CSV solves exactly like
    the original: `axxb solve OUT_A.csv OUT_B.csv` equals `axxb solve FILE FILE ...`.

    \b
    Examples:
      axxb export run.bag --topic /camera/pose -o camera.csv
      axxb export run.bag --frames base_link:tool0 -o hand.csv
      axxb export run.mcap --topic /eye/pose --time log -o - | head
    """
    from axxb_cli.cli.console import emit, warn
    from axxb_cli.core.motions import invert_stream
    from axxb_cli.io.reader import read_stream
    from axxb_cli.io.writers import check_output_not_input, stream_csv_bytes

    if topic and frames:
        raise click.UsageError("give either --topic or --frames, not both")
    check_output_not_input(output, [("the input FILE", file)])
    stream = read_stream(
        file,
        topic=topic,
        frames=frames,
        time_source=time_source,
        columns=columns,
        quat_order=quat_order,
    )
    if invert:
        stream = invert_stream(stream)
    if start is not None or end is not None:
        stream = stream.window(start, end)
    if len(stream) == 0:
        raise AxxbError(f"{stream.name}: no poses to export between --start and --end")
    warn(stream.warnings)
    emit(stream_csv_bytes(stream), output)

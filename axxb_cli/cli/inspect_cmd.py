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
                {"pose": "--topic", "tf": "--frames"}.get(kind or "", "unsupported"),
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
    return text


@click.command(short_help="Show the topics, counts, time ranges and TF tree of a file.")
@click.argument("file")
@click.option("--json", "as_json", is_flag=True, help="Print the description as JSON.")
@click.option("--columns", metavar="LIST", help="CSV column override, as for solve.")
@click.option("--quat-order", type=click.Choice(QUAT_ORDERS), help="CSV quaternion order.")
def inspect(file: str, as_json: bool, columns: str | None, quat_order: str | None) -> None:
    """Describe FILE: for logs its topics with message types, counts and time ranges and
    the TF tree (/tf and /tf_static: parent -> child, static or dynamic, rates); for CSV
    files the layout, rows, time range and rate.

    \b
    Examples:
      axxb inspect run.bag
      axxb inspect rosbag2_2024_01_01/ --json
      axxb inspect tracker.csv
    """
    from axxb_cli.io.reader import describe_source
    from axxb_cli.io.writers import to_json

    description = describe_source(file, columns=columns, quat_order=quat_order)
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
    from axxb_cli.io.writers import check_output_not_input, stream_csv_text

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
    emit(stream_csv_text(stream), output)

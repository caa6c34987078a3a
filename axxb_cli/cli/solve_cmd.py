"""``axxb solve A B``: X from two streams, as YAML or JSON."""

from __future__ import annotations

from typing import Any

import click

from axxb_cli.cli.options import (
    LazyDefaultOption,
    MethodType,
    StreamOptions,
    bootstrap_options,
    default_method,
    stream_options,
)


@click.command(short_help="Solve AX = XB for X from two streams.")
@click.argument("a_file", metavar="A")
@click.argument("b_file", metavar="B")
@click.option(
    "--method",
    "-m",
    cls=LazyDefaultOption,
    type=MethodType(),
    default=default_method,
    show_default=True,
    help="Solver: batch (Eq. 14a mean), batch1 (Eqs. 31-34), batch2 (Eqs. 39-43) or "
    "kronecker (needs corresponding pairs).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["yaml", "json"]),
    default=None,
    help="Output format (default: from -o's extension, else yaml).",
)
@click.option(
    "-o",
    "--output",
    metavar="FILE",
    help="Write the result to FILE (atomically) instead of stdout.",
)
@click.option(
    "--truth",
    metavar="FILE",
    help="Ground-truth X (YAML/JSON with key X, e.g. truth.yaml from simulate): adds the "
    "errors of Eqs. (47)-(48).",
)
@click.option("--hand-frame", metavar="NAME", help="Name of X's parent frame (the hand).")
@click.option("--eye-frame", metavar="NAME", help="Name of X's child frame (the eye).")
@stream_options
@bootstrap_options
def solve(
    a_file: str,
    b_file: str,
    method: str,
    fmt: str | None,
    output: str | None,
    truth: str | None,
    hand_frame: str | None,
    eye_frame: str | None,
    bootstrap: int | None,
    bootstrap_scheme: str | None,
    seed: int,
    **stream_kwargs: Any,
) -> None:
    """Solve AX = XB for X, the pose of the eye (B's body) in the hand (A's body) frame.

    A and B are files holding the hand and the eye streams: CSV (t x y z qx qy qz qw and
    other layouts), ROS 1 .bag, ROS 2 bag directories or .mcap. The same log may be
    given twice with different topics or TF frames. Files written by `axxb simulate` hold
    motions already and say so in a header line.

    Pose streams (recordings) go through the real-data pipeline by default: isolated
    outlier poses are rejected (--robust), the clock offset between the streams is
    estimated and applied (--sync auto), both streams are resampled over the time both
    cover (--motions uniform), and the spread of X is estimated from 200 bootstrap
    resamples of time blocks (--bootstrap 200). See docs/real-data.md.

    Warnings are printed on stderr and listed in the output.

    \b
    Examples:
      axxb solve sim/A.csv sim/B.csv --truth sim/truth.yaml
      axxb solve hand.csv eye.csv --method batch2 -o X.yaml
      axxb solve hand.csv eye.csv --sync off --no-robust --bootstrap 0
      axxb solve hand.csv eye.csv --bootstrap 1000 --seed 3 -o X.json
      axxb solve run.bag run.bag --a-frames base_link:tool0 --b-topic /camera/pose
      axxb solve run.mcap run.mcap --a-topic /hand/pose --b-topic /eye/pose --format json
      axxb solve tum_hand.txt tracker.csv --invert-b --time-offset 0.12
      axxb solve hand.csv eye.csv --method kronecker --max-dt 0.02
    """
    from axxb_cli.cli import realdata
    from axxb_cli.cli.console import emit, note, result_format, warn
    from axxb_cli.cli.pipeline import (
        frame_names,
        input_summary,
        read_streams,
        solve_streams,
    )
    from axxb_cli.io.writers import dump, read_truth, result_to_dict

    if bootstrap == 1:
        raise click.BadParameter(
            "1 resample cannot give a spread; give 0 (off) or at least 2",
            param_hint="'--bootstrap'",
        )
    out_format = result_format(output, fmt)
    options = StreamOptions.from_kwargs(stream_kwargs)
    X_true = read_truth(truth) if truth else None
    streams = read_streams(a_file, b_file, options)
    realdata.check_bootstrap_scheme(streams, bootstrap_scheme, bootstrap or 0)
    streams = realdata.prepare(streams)
    n_resamples = realdata.bootstrap_count(bootstrap, streams)
    result, sets = solve_streams(streams, method)
    frames = frame_names(streams)
    if hand_frame:
        frames["hand"] = hand_frame
    if eye_frame:
        frames["eye"] = eye_frame
    sections = dict(streams.sections)
    if streams.trim_motions:
        sections["robust"] = realdata.motion_robust_section(sets)
    notes = list(streams.notes)
    warnings = [*streams.warnings, *sets.warnings]
    if n_resamples:
        uncertainty, more_warnings, summary = realdata.bootstrap_section(
            sets, result, n_resamples, seed, realdata.bootstrap_scheme(streams, bootstrap_scheme)
        )
        sections["uncertainty"] = uncertainty
        warnings += more_warnings
        notes += summary
    data = result_to_dict(
        result,
        truth=X_true,
        frames=frames,
        motions=sets.info,
        inputs=input_summary(streams),
        warnings=warnings,
        sections=sections,
    )
    text = dump(data, out_format)
    warn(data["warnings"])
    for line in notes:
        note(line)
    emit(text, output)

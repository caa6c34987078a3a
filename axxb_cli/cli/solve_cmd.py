"""``axxb solve A B``: X from two streams, as YAML or JSON."""

from __future__ import annotations

from typing import Any

import click

from axxb_cli.cli.options import (
    LazyDefaultOption,
    MethodType,
    bootstrap_options,
    default_method,
    stream_options,
)

#: --fail-on's choices: the verdict from which on the exit status is :data:`EXIT_VERDICT`.
FAIL_ON = ("unusable", "doubtful", "never")
#: Exit status of an answer whose verdict --fail-on refuses (the result is still written).
EXIT_VERDICT = 3


@click.command(short_help="Solve AX = XB for X from two streams.")
@click.argument("a_file", metavar="A")
@click.argument("b_file", metavar="[B]", required=False)
@click.option(
    "--method",
    "-m",
    cls=LazyDefaultOption,
    type=MethodType(),
    default=default_method,
    show_default=True,
    help="auto: the method the data support (batch for motion files and unpaired streams; "
    "the refined paired answer when the streams pair in time and it fits held-out pairs "
    "better; the output's choice section says why). Or force one: batch (Eq. 14a mean), "
    "batch1 (Eqs. 31-34), batch2 (Eqs. 39-43), kronecker, tsai, park, horaud, andreff, "
    "daniilidis (paired motions), shah, li (paired poses, give Y too).",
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
@click.option(
    "--plot",
    metavar="FILE",
    help="Write a figure of the calibration (.png, .pdf or .svg): angular speeds after the "
    "sync and the correlation curve, residuals over time with rejected poses, trajectories "
    "in the hand's base, the bootstrap spread.",
)
@click.option(
    "--save-trajectories",
    metavar="DIR",
    help="Write TUM files (for evo) into DIR: hand.tum (A), eye_as_hand.tum (Y Q X^-1: the "
    "eye stream mapped to hand poses) and eye.tum (Y Q), on A's clock after the offset.",
)
@click.option("--quiet", "-q", is_flag=True, help="No notes or progress on stderr (warnings stay).")
@click.option(
    "--fail-on",
    type=click.Choice(FAIL_ON),
    default="unusable",
    show_default=True,
    help="Exit with status 3 (after writing the full result) when the verdict is this bad: "
    "unusable, doubtful (doubtful or unusable) or never (always 0 for an answer).",
)
@stream_options
@bootstrap_options
def solve(
    a_file: str,
    b_file: str | None,
    method: str,
    fmt: str | None,
    output: str | None,
    truth: str | None,
    hand_frame: str | None,
    eye_frame: str | None,
    bootstrap: int | None,
    bootstrap_scheme: str | None,
    seed: int,
    plot: str | None,
    save_trajectories: str | None,
    quiet: bool,
    fail_on: str,
    **stream_kwargs: Any,
) -> int:
    """Solve AX = XB for X, the pose of the eye (B's body) in the hand (A's body) frame.

    A and B are files holding the hand and the eye streams: CSV (t x y z qx qy qz qw and
    other layouts), ROS 1 .bag, ROS 2 bag directories or .mcap. One log holding both
    streams is given once (B is read from A's file when --b-topic or --b-frames says
    which). Files written by `axxb simulate` hold motions already and say so in a header
    line. --setup and --b-measures describe the rig in words (docs/conventions.md).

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
      axxb solve run.bag --a-frames base_link:tool0 --b-topic /target_pose
          --setup eye-in-hand --b-measures target --plot run.png
      axxb solve run.mcap run.mcap --a-topic /hand/pose --b-topic /eye/pose --format json
      axxb solve tum_hand.txt tracker.csv --invert-b --time-offset 0.12
      axxb solve hand.csv eye.csv --method kronecker --max-dt 0.02
    """
    from axxb_cli.calibration import calibrate
    from axxb_cli.cli import progress
    from axxb_cli.cli.console import emit, note, result_format, warn
    from axxb_cli.cli.options import b_file_or_a, split_options
    from axxb_cli.cli.pipeline import read_streams
    from axxb_cli.io.writers import check_output_not_input, dump, read_truth, write_atomic

    if bootstrap == 1:
        raise click.BadParameter(
            "1 resample cannot give a spread; give 0 (off) or at least 2",
            param_hint="'--bootstrap'",
        )
    out_format = result_format(output, fmt)
    stream_kwargs.update(
        method=method,
        bootstrap=bootstrap,
        bootstrap_scheme=bootstrap_scheme,
        seed=seed,
        hand_frame=hand_frame,
        eye_frame=eye_frame,
    )
    read_options, options = split_options(stream_kwargs)
    b_file = b_file_or_a(a_file, b_file, read_options)
    check_output_not_input(output, [("A", a_file), ("B", b_file), ("--truth", truth)])
    plot_fmt = None
    if plot:
        from axxb_cli.figures import plot_format

        plot_fmt = plot_format(plot)
    X_true = read_truth(truth) if truth else None
    files = a_file if a_file == b_file else f"{a_file} and {b_file}"
    with progress.status(f"reading {files}", enabled=not quiet):
        a, b = read_streams(a_file, b_file, read_options)
    total = options.bootstrap if options.bootstrap is not None else None
    with progress.counter("bootstrap", total, enabled=not quiet) as sink:
        calibration = calibrate(a, b, options, progress=sink)
    data = calibration.to_dict(truth=X_true)
    text = dump(data, out_format)
    figure = None
    if plot and plot_fmt:
        from axxb_cli.figures import render, solve_figure

        figure = render(solve_figure(calibration), plot_fmt)
    warn(data["warnings"])
    if not quiet:
        for line in calibration.notes:
            note(line)
        if options.setup:
            note(f"X: {calibration.meaning['X']}; Y: {calibration.meaning['Y']}")
    if figure is not None and plot:
        write_atomic(plot, figure)
        if not quiet:
            note(f"wrote {plot}")
    if save_trajectories:
        from axxb_cli.io.tum import save_trajectories as save

        paths = save(
            save_trajectories,
            calibration,
            [("A", a_file), ("B", b_file), ("--truth", truth), ("-o", output)],
        )
        if not quiet:
            note(f"wrote {', '.join(str(p) for p in paths)}")
    if quiet and output and output != "-":
        write_atomic(output, text)  # as emit, without its note
    else:
        emit(text, output)
    return verdict_status(calibration.verdict, fail_on)


def verdict_status(verdict: str, fail_on: str) -> int:
    """The exit status for a written answer: :data:`EXIT_VERDICT` when ``verdict`` is at
    least as bad as ``fail_on`` (with a line on stderr saying so and how to get 0), else 0."""
    from axxb_cli.cli.console import note

    refused = {"unusable": ("unusable",), "doubtful": ("doubtful", "unusable"), "never": ()}
    if verdict not in refused[fail_on]:
        return 0
    note(
        f"verdict {verdict}: exit status {EXIT_VERDICT} (the result is written in full; "
        "--fail-on never exits 0)"
    )
    return EXIT_VERDICT

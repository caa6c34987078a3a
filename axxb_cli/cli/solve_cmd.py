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
    from axxb_cli.calibration import calibrate
    from axxb_cli.cli.console import emit, note, result_format, warn
    from axxb_cli.cli.options import split_options
    from axxb_cli.cli.pipeline import read_streams
    from axxb_cli.io.writers import dump, read_truth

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
    X_true = read_truth(truth) if truth else None
    a, b = read_streams(a_file, b_file, read_options)
    calibration = calibrate(a, b, options)
    data = calibration.to_dict(truth=X_true)
    text = dump(data, out_format)
    warn(data["warnings"])
    for line in calibration.notes:
        note(line)
    emit(text, output)

"""``axxb compare``: the paper's Sec. IV experiment, or all methods on the user's files."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from axxb_cli.cli.options import (
    GENERATORS,
    ChoiceListType,
    FloatListType,
    MethodListType,
    motions_per_set_option,
    sigma_option,
    solver_names,
    stream_options,
    trials_type,
)

#: The methods of the paper's Sec. IV experiment (the default there).
PAPER_METHODS = ("batch", "batch1", "batch2", "kronecker")
EXPERIMENT_OPTIONS = ("generators", "rates", "trials", "n", "sigma", "seed")


@click.command(short_help="Compare the methods: paper experiment or your files.")
@click.argument("files", nargs=-1, metavar="[A B]")
@click.option(
    "--methods",
    type=MethodListType(),
    default=None,
    help="Comma-separated solvers to compare. Default: the paper's batch, batch1, batch2, "
    "kronecker for the experiment; every registered method for files A B.",
)
@click.option(
    "--generators",
    type=ChoiceListType(GENERATORS),
    default="eq44,eq45",
    show_default=True,
    help="Experiment: data generators, Eqs. (44) and (45).",
)
@click.option(
    "--rates",
    type=FloatListType(),
    default="0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1",
    show_default=True,
    help="Experiment: scrambling rates (fractions of B that lose their partner).",
)
@click.option(
    "--trials",
    type=trials_type(),
    default=70,
    show_default=True,
    help="Experiment: trials per generator and rate.",
)
@motions_per_set_option("Experiment: motions per set.")
@sigma_option("Experiment: spread of Eqs. (44)/(45).")
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Experiment: random seed (results are deterministic for a seed).",
)
@click.option(
    "--out",
    "-o",
    "output",
    metavar="FILE",
    help="Experiment: raw per-trial results as .csv or .json. Files: all results "
    "as .yaml or .json.",
)
@click.option(
    "--plot",
    metavar="FILE",
    help="Experiment: figure of error vs. rate as in the paper's Figs. 2-7 (.png). Files: "
    "figure of the chosen method's calibration and every method's difference from it "
    "(.png, .pdf or .svg).",
)
@click.option("--quiet", "-q", is_flag=True, help="Files: no notes on stderr (warnings stay).")
@click.option("--truth", metavar="FILE", help="Files: ground-truth X, adds Eqs. (47)-(48).")
@stream_options
@click.pass_context
def compare(
    ctx: click.Context,
    files: tuple[str, ...],
    methods: list[str],
    generators: list[str],
    rates: list[float],
    trials: int,
    n: int,
    sigma: float,
    seed: int,
    output: str | None,
    plot: str | None,
    quiet: bool,
    truth: str | None,
    **stream_kwargs: Any,
) -> None:
    """Compare the solvers.

    Without files: the paper's Sec. IV experiment. For every generator, scrambling rate
    and trial, a random X and B0 are drawn, 50 pairs are generated (Eq. 44 or 45, sigma
    0.9), B is scrambled at the rate and every method solves the same data. Prints the
    mean and median errors of Eqs. (47)-(48) per method, generator and rate.

    With two files A B (options as for `axxb solve`): solves with every method and
    prints the results side by side, with the pairwise differences of the X's, so you
    can see whether the methods agree on your data. On pose streams it adds the
    time-aligned correspondence answer (clock offset found by --sync auto, pairs by time,
    kronecker) with each method's distance from it, and the stability of each method:
    the X of the first half of the recording against the X of the second half.

    \b
    Examples:
      axxb compare --trials 20
      axxb compare --methods batch,kronecker --rates 0,0.5,1 --out raw.csv --plot fig.png
      axxb compare sim/A.csv sim/B.csv --truth sim/truth.yaml
      axxb compare hand.csv eye.csv -o all.json
      axxb compare run.bag run.bag --a-frames base:tool0 --b-topic /camera/pose
      axxb compare run.bag --a-frames base_link:tool0 --b-topic /target_pose
          --setup eye-in-hand --b-measures target --plot methods.png
    """
    if len(files) == 1 and (stream_kwargs.get("b_topic") or stream_kwargs.get("b_frames")):
        files = (files[0], files[0])  # one log holds both streams
    if files and len(files) != 2:
        raise click.UsageError(
            "give no files (the paper's experiment), two (A B), or one log with --b-topic / "
            "--b-frames for B"
        )
    if files:
        given = [
            name
            for name in EXPERIMENT_OPTIONS
            if ctx.get_parameter_source(name) is click.core.ParameterSource.COMMANDLINE
        ]
        if given:
            raise click.UsageError(
                f"--{given[0]} applies to the simulated experiment, not to files A B"
            )
        _compare_files(
            files[0], files[1], methods or solver_names(), output, truth, stream_kwargs, plot, quiet
        )
        return
    fit = stream_kwargs.pop("fit")  # applies to both
    given = [
        key
        for key in (*stream_kwargs, "truth")
        if ctx.get_parameter_source(key) is click.core.ParameterSource.COMMANDLINE
    ]
    if given:
        raise click.UsageError(
            f"--{given[0].replace('_', '-')} applies to files A B, not to the experiment"
        )
    _compare_experiment(
        methods or list(PAPER_METHODS), generators, rates, trials, n, sigma, seed, output, plot, fit
    )


def _compare_experiment(
    methods: list[str],
    generators: list[str],
    rates: list[float],
    trials: int,
    n: int,
    sigma: float,
    seed: int,
    output: str | None,
    plot: str | None,
    fit: str,
) -> None:
    from axxb_cli.cli.console import note
    from axxb_cli.cli.tables import (
        experiment_csv,
        format_experiment_summary,
        summarize_experiment,
    )
    from axxb_cli.core import limits
    from axxb_cli.core.experiment import run_paper_experiment
    from axxb_cli.io.writers import to_json, write_atomic

    for rate in rates:
        if not 0.0 <= rate <= 1.0:
            raise click.BadParameter(f"{rate:g} is not in [0, 1]", param_hint="'--rates'")
    out_kind = None
    if output:
        out_kind = Path(output).suffix.lower()
        if out_kind not in (".csv", ".json"):
            raise click.BadParameter(
                f"{output!r}: the raw results are written as .csv or .json",
                param_hint="'--out'",
            )
    if plot and Path(plot).suffix.lower() != ".png":
        raise click.BadParameter(f"{plot!r}: the figure is written as .png", param_hint="'--plot'")

    total = len(generators) * len(rates) * trials
    kwargs: dict[str, Any] = dict(
        methods=methods,
        generators=generators,
        rates=rates,
        trials=trials,
        n=n,
        sigma=sigma,
        seed=seed,
        fit=fit,
    )
    limits.check_experiment(trials, n, len(methods), len(generators) * len(rates))
    if sys.stderr.isatty():
        with click.progressbar(length=total, label="trials", file=sys.stderr) as bar:
            records = run_paper_experiment(**kwargs, progress=bar.update)
    else:
        records = run_paper_experiment(**kwargs)
    summary = summarize_experiment(records)
    figure = None
    if plot:
        from axxb_cli.cli.plot import experiment_figure_png

        figure = experiment_figure_png(summary, trials)
    if output:
        if out_kind == ".csv":
            write_atomic(output, experiment_csv(records))
        else:
            parameters = {**kwargs, "rates": list(rates)}
            write_atomic(
                output,
                to_json({"parameters": parameters, "summary": summary, "records": records}),
            )
        note(f"wrote {len(records)} records to {output}")
    if figure is not None and plot:
        write_atomic(plot, figure)
        note(f"wrote {plot}")
    click.echo(format_experiment_summary(summary), nl=False)


def _compare_files(
    a_file: str,
    b_file: str,
    methods: list[str],
    output: str | None,
    truth: str | None,
    stream_kwargs: dict[str, Any],
    plot: str | None = None,
    quiet: bool = False,
) -> None:
    from axxb_cli.cli import progress
    from axxb_cli.cli.console import emit, note, result_format, warn
    from axxb_cli.cli.options import split_options
    from axxb_cli.cli.pipeline import read_streams
    from axxb_cli.cli.tables import (
        format_aligned,
        format_method_results,
        format_side_by_side,
        format_stability,
    )
    from axxb_cli.comparison import compare_recordings
    from axxb_cli.io.writers import check_output_not_input, dump, read_truth

    out_format = result_format(output, None) if output else None
    read_options, options = split_options(stream_kwargs)
    plot_fmt = None
    if plot:
        from axxb_cli.figures import plot_format

        plot_fmt = plot_format(plot)
    check_output_not_input(output, [("A", a_file), ("B", b_file), ("--truth", truth)])
    X_true = read_truth(truth) if truth else None
    files = a_file if a_file == b_file else f"{a_file} and {b_file}"
    with progress.status(f"reading {files}", enabled=not quiet):
        a, b = read_streams(a_file, b_file, read_options)
    comparison = compare_recordings(a, b, methods, options, truth=X_true)
    figure = None
    if plot and plot_fmt:
        figure = _comparison_figure(a, b, comparison, methods, options, plot_fmt)
    warn(comparison.warnings)
    for method, result in comparison.methods.items():
        warn(f"{method}: {w}" for w in result.get("warnings", []))
    aligned = comparison.aligned
    if aligned is not None:
        warn(f"time-aligned: {w}" for w in aligned.get("warnings", []))
    if not quiet:
        for line in comparison.notes:
            note(line)
    if figure is not None and plot:
        from axxb_cli.io.writers import write_atomic

        write_atomic(plot, figure)
        if not quiet:
            note(f"wrote {plot}")
    if output and out_format:
        if quiet and output != "-":
            from axxb_cli.io.writers import write_atomic

            write_atomic(output, dump(comparison.to_dict(), out_format))
        else:
            emit(dump(comparison.to_dict(), out_format), output)
    unit = options.unit or "input units"
    text = format_method_results(comparison.methods, unit)
    text += "\n" + format_side_by_side(comparison.methods, comparison.choice)
    if aligned is not None and comparison.stability is not None:
        text += "\n" + format_aligned(aligned, comparison.sections.get("sync"), unit)
        text += "\n" + format_stability(comparison.stability, unit)
    click.echo(text, nl=False)


def _comparison_figure(
    a: Any, b: Any, comparison: Any, methods: list[str], options: Any, fmt: str
) -> bytes:
    """The figure of ``compare A B --plot``: the chosen method (the ``--method`` of
    solve, batch by default, when it ran; else the first that succeeded) calibrated as
    ``solve`` does without the bootstrap (so that the title's verdict is the pipeline's
    own), and every method's difference from it."""
    from axxb_cli.calibration import calibrate
    from axxb_cli.figures import compare_figure, render

    chosen = getattr(comparison, "chosen", None) or options.method
    if chosen not in comparison.transforms:
        chosen = next(iter(comparison.transforms))
    calibration = calibrate(a, b, options.replace(method=chosen, bootstrap=0))
    return render(compare_figure(comparison, calibration), fmt)

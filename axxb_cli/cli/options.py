"""Option types and the option groups shared by several commands.

Everything here imports only click at module level: the solver registry (which pulls in
numpy) is consulted when a value is converted or a subcommand's help is shown, never
for ``axxb --help``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import click

from axxb_cli.errors import flag_option as flag
from axxb_cli.options import (
    BOOTSTRAP_SCHEMES,
    CONSTRUCTIONS,
    DEFAULT_BOOTSTRAP,
    DEFAULT_MAX_DT,
    DEFAULT_MAX_OFFSET,
    FITS,
    ORIENT_MODES,
    SYNC_MODES,
    UNITS,
    CalibrationOptions,
)
from axxb_cli.setup import B_MEASURES, SETUPS

F = TypeVar("F", bound=Callable[..., Any])

__all__ = [
    "BOOTSTRAP_SCHEMES",
    "CONSTRUCTIONS",
    "DEFAULT_BOOTSTRAP",
    "DEFAULT_MAX_DT",
    "FITS",
    "SYNC_MODES",
    "flag",
]

TIME_SOURCES = ("header", "log")
KINDS = ("poses", "motions")
QUAT_ORDERS = ("xyzw", "wxyz")
#: The paper's generators, as ``core.simulate.GENERATORS`` (repeated here so that
#: ``--help`` does not import numpy; checked by the tests).
GENERATORS = ("eq44", "eq45")
#: The default motion construction: both streams resampled on uniform grids over their
#: common support (docs/real-data.md).
DEFAULT_CONSTRUCTION = CalibrationOptions.default("motions")
DEFAULT_FIT = CalibrationOptions.default("fit")


def solver_names() -> list[str]:
    """Registered solver names (imports the core)."""
    from axxb_cli.core.solvers import SOLVERS

    return list(SOLVERS)


def default_method() -> str:
    """The default solver."""
    return str(CalibrationOptions.default("method"))


class LazyDefaultOption(click.Option):
    """An option whose callable default is evaluated for the help text too.

    Used for defaults that live in the core (e.g. the default method), so that they are
    stated once there and shown by ``axxb solve --help`` without slowing ``axxb --help``.
    """

    def get_default(self, ctx: click.Context, call: bool = True) -> Any:
        value = super().get_default(ctx, call=call)
        if not call and callable(value):
            return value()
        return value


class MethodType(click.ParamType):
    """A solver name from the registry; unknown names are usage errors (exit 2)."""

    name = "method"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "[" + "|".join(["auto", *solver_names()]) + "]"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        names = ["auto", *solver_names()]
        text = str(value).strip().lower()
        if text not in names:
            self.fail(f"unknown method {value!r}; choose one of {', '.join(names)}", param, ctx)
        return text


class MethodListType(click.ParamType):
    """A comma-separated list of solver names, e.g. ``batch,batch1,kronecker``."""

    name = "methods"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> list[str]:
        if isinstance(value, list):
            return value
        names = solver_names()
        chosen = [item.strip().lower() for item in str(value).split(",") if item.strip()]
        if not chosen:
            self.fail("give at least one method", param, ctx)
        unknown = [item for item in chosen if item not in names]
        if unknown:
            self.fail(f"unknown method {unknown[0]!r}; choose from {', '.join(names)}", param, ctx)
        return list(dict.fromkeys(chosen))


class ChoiceListType(click.ParamType):
    """A comma-separated list of values from a fixed set."""

    name = "list"

    def __init__(self, choices: tuple[str, ...]) -> None:
        self.choices = choices

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> list[str]:
        if isinstance(value, list):
            return value
        chosen = [item.strip().lower() for item in str(value).split(",") if item.strip()]
        unknown = [item for item in chosen if item not in self.choices]
        if not chosen or unknown:
            self.fail(
                f"{value!r}: give a comma-separated list from {', '.join(self.choices)}",
                param,
                ctx,
            )
        return list(dict.fromkeys(chosen))


class FloatListType(click.ParamType):
    """A comma-separated list of floats, e.g. ``0,0.5,1``."""

    name = "floats"

    def __init__(self, length: int | None = None) -> None:
        self.length = length

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> list[float]:
        if isinstance(value, list):
            return value
        try:
            numbers = [float(item) for item in str(value).replace(" ", "").split(",") if item]
        except ValueError:
            self.fail(f"{value!r} is not a comma-separated list of numbers", param, ctx)
        if not numbers:
            self.fail("give at least one number", param, ctx)
        if self.length is not None and len(numbers) != self.length:
            self.fail(f"{value!r}: expected {self.length} numbers, got {len(numbers)}", param, ctx)
        return numbers


#: The largest clock offset --time-offset accepts (seconds, about 317 years): more than
#: any two clocks differ (epoch time against time since boot is ~1.8e9 s), and stamps
#: shifted by it keep a float64 resolution of 4 microseconds (at 1e15 s it is 0.125 s).
MAX_TIME_OFFSET = 1e10
#: The largest --sigma / --noise-rot / --noise-trans of the generators: translations of
#: this size keep every product the solvers form (up to sixth powers) within float64.
MAX_SPREAD = 1e6
SPREAD_WHY = "larger spreads overflow float64 in the solvers"
TIME_OFFSET_WHY = "about 317 years; larger offsets leave the stamps too little precision"


class FiniteFloat(click.ParamType):
    """A finite float (no nan / inf), optionally bounded; anything else is a usage error.

    ``minimum``: lower bound (inclusive, or exclusive with ``min_open``); ``max_abs``: the
    largest magnitude, with ``why`` explaining it in the message.
    """

    name = "float"

    def __init__(
        self,
        minimum: float | None = None,
        min_open: bool = False,
        max_abs: float | None = None,
        why: str = "",
    ) -> None:
        self.minimum = minimum
        self.min_open = min_open
        self.max_abs = max_abs
        self.why = why

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "FLOAT"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        if isinstance(value, float) and math.isfinite(value) and self._in_range(value):
            return value
        text = str(value).strip()
        try:
            number = float(text)
        except (TypeError, ValueError):
            self.fail(f"{text!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{text} is not a finite number; give a finite value", param, ctx)
        if self.minimum is not None and (
            number < self.minimum or (self.min_open and number == self.minimum)
        ):
            relation = ">" if self.min_open else ">="
            self.fail(f"{text} must be {relation} {self.minimum:g}", param, ctx)
        if self.max_abs is not None and abs(number) > self.max_abs:
            reason = f" ({self.why})" if self.why else ""
            self.fail(
                f"{text} is beyond the largest accepted magnitude {self.max_abs:g}{reason}",
                param,
                ctx,
            )
        return number

    def _in_range(self, value: float) -> bool:
        if self.minimum is not None and (
            value < self.minimum or (self.min_open and value == self.minimum)
        ):
            return False
        return self.max_abs is None or abs(value) <= self.max_abs


class MemoryBoundedCount(click.IntRange):
    """A count whose memory estimate must fit (``axxb_cli.core.limits``): else exit 2.

    ``check(value)`` raises :class:`~axxb_cli.core.limits.LimitError` with the estimate;
    it is called after the range check, so also for 2**63 (before anything is allocated).
    """

    def __init__(self, check: Callable[[int], None], minimum: int = 0) -> None:
        super().__init__(min=minimum)
        self.check = check

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> int:
        number = super().convert(value, param, ctx)
        from axxb_cli.core.limits import LimitError

        try:
            self.check(int(number))
        except LimitError as err:
            message = str(err)
            prefix = f"{err.option} "
            self.fail(message[len(prefix) :] if message.startswith(prefix) else message, param, ctx)
        return int(number)


def _check_simulate_n(n: int) -> None:
    from axxb_cli.core import limits

    limits.check_simulate(n)


def _check_experiment_n(n: int) -> None:
    from axxb_cli.core import limits

    limits.check_experiment(1, n, option="--n")


def check_experiment_trials(trials: int) -> None:
    """``compare --trials`` at the smallest experiment (n = 3, one method, one cell)."""
    from axxb_cli.core import limits

    limits.check_experiment(trials, 3, option="--trials")


def _check_bootstrap(n_resamples: int) -> None:
    from axxb_cli.core import limits

    limits.check_bootstrap(n_resamples, 3, 3, sizes_known=False)


def trials_type() -> click.ParamType:
    """The type for ``compare --trials``: >= 1, refused (exit 2) when memory cannot hold it."""
    return MemoryBoundedCount(check_experiment_trials, minimum=1)


@dataclass(frozen=True)
class ReadOptions:
    """How to read the A and B streams from their files (solve, compare)."""

    a_topic: str | None = None
    b_topic: str | None = None
    a_frames: str | None = None
    b_frames: str | None = None
    time_source: str = "header"
    kind: str | None = None
    columns: str | None = None
    quat_order: str | None = None
    a_quat_order: str | None = None
    b_quat_order: str | None = None

    def quat_order_of(self, label: str) -> str | None:
        """Stream ``label``'s (``a`` / ``b``) quaternion order: its own, else --quat-order."""
        own = self.a_quat_order if label == "a" else self.b_quat_order
        return own or self.quat_order


READ_OPTION_NAMES = tuple(ReadOptions.__dataclass_fields__)


def split_options(kwargs: dict[str, Any]) -> tuple[ReadOptions, CalibrationOptions]:
    """The read options and the calibration options in a command's keyword arguments
    (every one of them is removed from ``kwargs``)."""
    read = {name: kwargs.pop(name) for name in READ_OPTION_NAMES if name in kwargs}
    calibration = {name: kwargs.pop(name) for name in CalibrationOptions.names() if name in kwargs}
    return ReadOptions(**read), CalibrationOptions(**calibration)


def b_file_or_a(a_file: str, b_file: str | None, read: ReadOptions) -> str:
    """B's file: as given, else A's when B is chosen by ``--b-topic`` or ``--b-frames``."""
    if b_file is not None:
        return b_file
    if read.b_topic or read.b_frames:
        return a_file
    raise click.UsageError(
        "Missing argument 'B': give B's file, or --b-topic / --b-frames to read B from A's file "
        f"(e.g. axxb solve {a_file} --a-frames base_link:tool0 --b-topic /target_pose)"
    )


def motions_per_set_option(help_text: str, command: str = "compare") -> Callable[[F], F]:
    """``--n``: motions per simulated set (simulate, the compare experiment).

    At least 3; the upper limit is what memory holds (``axxb_cli.core.limits``: simulate
    needs about 1.5 kB per motion, the experiment 1.5 kB per trial and motion), refused
    with the estimate as a usage error.
    """
    check = _check_simulate_n if command == "simulate" else _check_experiment_n
    return click.option(
        "--n",
        "n",
        type=MemoryBoundedCount(check, minimum=3),
        default=50,
        show_default=True,
        help=help_text + " At least 3; at most what memory holds (about 1.5 kB per motion).",
    )


def sigma_option(help_text: str) -> Callable[[F], F]:
    """``--sigma``: the spread of the paper's generators, Eqs. (44)/(45)."""
    return click.option(
        "--sigma",
        type=FiniteFloat(minimum=0.0, min_open=True, max_abs=MAX_SPREAD, why=SPREAD_WHY),
        default=0.9,
        show_default=True,
        help=help_text,
    )


def stream_options(func: F) -> F:
    """The options that select and prepare the A and B streams."""
    decorators = [
        click.option(
            "--a-topic",
            metavar="TOPIC",
            help="Topic of the A (hand) stream in a bag / MCAP file.",
        ),
        click.option(
            "--b-topic",
            metavar="TOPIC",
            help="Topic of the B (eye) stream in a bag / MCAP file.",
        ),
        click.option(
            "--a-frames",
            metavar="PARENT:CHILD",
            help="A stream from the TF tree (/tf + /tf_static): pose of CHILD in PARENT.",
        ),
        click.option(
            "--b-frames",
            metavar="PARENT:CHILD",
            help="B stream from the TF tree: pose of CHILD in PARENT.",
        ),
        click.option(
            "--kind",
            type=click.Choice(KINDS),
            default=None,
            help="Rows are absolute poses, or already motions A_i / B_j. "
            "Default: the file's '# axxb kind:' line, else poses.",
        ),
        click.option(
            "--time",
            "time_source",
            type=click.Choice(TIME_SOURCES),
            default="header",
            show_default=True,
            help="Timestamps of log messages: header.stamp or the log's receive time.",
        ),
        click.option(
            "--start", type=FiniteFloat(), metavar="SECONDS", help="Ignore poses before this time."
        ),
        click.option(
            "--end", type=FiniteFloat(), metavar="SECONDS", help="Ignore poses after this time."
        ),
        click.option(
            "--time-offset",
            type=FiniteFloat(max_abs=MAX_TIME_OFFSET, why=TIME_OFFSET_WHY),
            default=CalibrationOptions.default("time_offset"),
            show_default=True,
            metavar="SECONDS",
            help="Added to B's timestamps (clock offset between the recorders); finite, "
            f"at most {MAX_TIME_OFFSET:g} s in magnitude.",
        ),
        click.option(
            "--invert-a",
            is_flag=True,
            help="Invert every A pose (e.g. base-in-hand instead of hand-in-base).",
        ),
        click.option(
            "--invert-b",
            is_flag=True,
            help="Invert every B pose (e.g. target-in-camera instead of camera-in-target).",
        ),
        click.option(
            "--setup",
            type=click.Choice(SETUPS),
            default=None,
            help="The rig in words (with --b-measures), instead of --invert-a/--invert-b: "
            "eye-in-hand (camera on the gripper; X = camera in the hand) or eye-to-hand "
            "(camera fixed, target on the gripper; X = camera in the robot base). See "
            "docs/conventions.md.",
        ),
        click.option(
            "--b-measures",
            type=click.Choice(B_MEASURES),
            default=None,
            help="What B holds: eye (the camera's pose in the target / world frame: SLAM, a "
            "tracker) or target (the target's pose in the camera, as a marker detector "
            "reports it).",
        ),
        click.option(
            "--unit",
            type=click.Choice(UNITS),
            default=None,
            help="The input's length unit, named in the output (translations are never rescaled).",
        ),
        click.option(
            "--sync",
            type=click.Choice(SYNC_MODES),
            default=None,
            help="Clock offset between the streams. auto: estimated from the angular speed "
            "(cross-correlation, refined on the pairs' residual) and added to B's stamps "
            "after --time-offset; none is applied when it cannot be estimated, does not pair "
            "the streams better, or the poses are independent draws rather than a trajectory "
            "(the output's sync.note says why). Default: auto for pose streams; motion files "
            "have no time.",
        ),
        click.option(
            "--max-offset",
            type=FiniteFloat(minimum=0.0, min_open=True),
            default=None,
            metavar="SECONDS",
            help=f"--sync auto: the largest clock offset it may apply (default "
            f"{DEFAULT_MAX_OFFSET:g} s); a larger estimate is refused, as is one that removes "
            "more than half of the time both streams cover.",
        ),
        click.option(
            "--orient",
            type=click.Choice(ORIENT_MODES),
            default=CalibrationOptions.default("orient"),
            show_default=True,
            help="Pose streams: the four inversion choices (--invert-a, --invert-b) are tested "
            "on the time-aligned pairs. given: keep the flags as given and warn (verdict "
            "unusable) when another choice fits far better; auto: apply the choice that fits "
            "and report it.",
        ),
        click.option(
            "--robust/--no-robust",
            default=None,
            help="Reject gross outliers. Pose streams (default on): poses that no prediction "
            "from their neighbours explains (skipped for independent draws). Motion files "
            "(only with --robust): motions beyond 12 times the median robust Mahalanobis "
            "distance.",
        ),
        click.option(
            "--motions",
            type=click.Choice(CONSTRUCTIONS),
            default=CalibrationOptions.default("motions"),
            show_default=True,
            help="Motions from poses. uniform: both streams resampled on uniform grids over "
            "the time both cover, gaps excluded, relative to its start (real streams with gaps "
            "or dropped frames); reference: every sample relative to the pose at the start of "
            "the common time window (uniformly sampled streams without gaps); consecutive: "
            "between consecutive poses (synchronised, station-based data).",
        ),
        click.option(
            "--max-dt",
            type=FiniteFloat(minimum=0.0),
            default=None,
            metavar="SECONDS",
            help="Pairing tolerance: kronecker on pose streams pairs a pose with the other "
            f"stream's pose interpolated between samples at most this far away (default "
            f"{DEFAULT_MAX_DT:g}); --sync auto and compare's time-aligned answer use it too "
            "(default there: 3 sample periods of the denser stream).",
        ),
        click.option(
            "--columns",
            metavar="LIST",
            help="CSV: columns (0-based indices or header names) of t,x,y,z and the "
            "quaternion, e.g. 0,1,2,3,4,5,6,7.",
        ),
        click.option(
            "--quat-order",
            type=click.Choice(QUAT_ORDERS),
            default=None,
            help="CSV: quaternion component order (default xyzw; EuRoC files are detected).",
        ),
        click.option(
            "--a-quat-order",
            type=click.Choice(QUAT_ORDERS),
            default=None,
            help="CSV: A's quaternion order only (overrides --quat-order for A).",
        ),
        click.option(
            "--b-quat-order",
            type=click.Choice(QUAT_ORDERS),
            default=None,
            help="CSV: B's quaternion order only (overrides --quat-order for B).",
        ),
        click.option(
            "--refine/--no-refine",
            default=CalibrationOptions.default("refine"),
            show_default=True,
            help="Refine the paired methods' answers (tsai, park, horaud, andreff, "
            "daniilidis, shah, li) by robust least squares on the pose pairs: X, Y and, for "
            "sampled trajectories, the clock offset.",
        ),
        click.option(
            "--fit",
            type=click.Choice(FITS),
            default=CalibrationOptions.default("fit"),
            show_default=True,
            help="Batch methods: how X is fitted to the covariances (Eq. 18). windows: "
            "t_X by the Gaussian likelihood of all of Eq. (18); R_X by Eq. (21), or, where "
            "Eq. (21)'s angle about the distinct eigenvector fits Eq. (18) 1.2 times worse "
            "than the likelihood's (or the eigen-gap is below 1e-2), by the rotation "
            "covariances of 4 time windows; gated: that angle by the likelihood instead; "
            "halves: R_X from the two halves' rotation covariances everywhere; likelihood: "
            "the angle by the likelihood only below the 1e-2 eigen-gap; paper: Eqs. "
            "(19)-(21) and (20b) as printed. "
            "See docs/math.md.",
        ),
    ]
    for decorator in reversed(decorators):
        func = decorator(func)
    return func


def bootstrap_options(func: F) -> F:
    """The options of the bootstrap uncertainty (``axxb solve``)."""
    decorators = [
        click.option(
            "--bootstrap",
            "bootstrap",
            type=MemoryBoundedCount(_check_bootstrap),
            default=None,
            metavar="N",
            help=f"Bootstrap resamples for the uncertainty of X (0 = off). Default: "
            f"{DEFAULT_BOOTSTRAP} for recordings (pose streams sampled along a trajectory; "
            "about 1.3 s on a 40 s recording), 0 for motion files and independent draws. "
            "At most what memory holds: about 1 kB per resample plus 24 bytes per resample "
            "and motion (0.4 kB with batch2 / kronecker).",
        ),
        click.option(
            "--bootstrap-scheme",
            type=click.Choice(BOOTSTRAP_SCHEMES),
            default=None,
            help="blocks: resample blocks of time, shared by both streams (default for "
            "recordings); independent: resample A and B independently (default for motion "
            "files and independent draws).",
        ),
        click.option(
            "--seed",
            type=click.IntRange(min=0),
            default=CalibrationOptions.default("seed"),
            show_default=True,
            help="Random seed of the bootstrap (results are deterministic for a seed).",
        ),
    ]
    for decorator in reversed(decorators):
        func = decorator(func)
    return func

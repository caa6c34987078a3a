"""The options of the calibration pipeline, one frozen dataclass: the single source of
their names and defaults for :func:`axxb_cli.calibrate` and the CLI's ``--help``.

Imports nothing heavy (the CLI reads these defaults for ``axxb --help``); the core's
own lists of names (``core.motions.CONSTRUCTIONS``, ``core.likelihood.FITS``, ...) are
checked against the ones here by the tests.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from axxb_cli.errors import UsageError, option

#: Motion constructions (``core.motions.CONSTRUCTIONS``).
CONSTRUCTIONS = ("uniform", "reference", "consecutive")
#: How the batch methods fit Eq. (18) (``core.likelihood.FITS``).
FITS = ("windows", "gated", "halves", "likelihood", "paper")
SYNC_MODES = ("off", "auto")
#: The orientation check (``core.orientation``): ``given`` keeps the inversions as given
#: and warns about a wrong one; ``auto`` applies the choice that fits.
ORIENT_MODES = ("given", "auto")
#: Largest clock offset (seconds) ``sync='auto'`` applies without an explicit
#: ``max_offset``: recorders on one machine or NTP-synced machines differ by milliseconds,
#: drivers that stamp on arrival by tens to hundreds of milliseconds, and a larger estimate
#: is far more often a periodic motion's wrong peak than a real offset.
DEFAULT_MAX_OFFSET = 2.0
#: Bootstrap schemes (``core.uncertainty.SCHEMES``).
BOOTSTRAP_SCHEMES = ("blocks", "independent")
#: Resamples of the bootstrap for recordings when ``bootstrap`` is None
#: (``core.uncertainty.DEFAULT_RESAMPLES``); motion files and independent draws get none.
DEFAULT_BOOTSTRAP = 200
#: kronecker's pairing tolerance on pose streams when ``max_dt`` is None (seconds).
DEFAULT_MAX_DT = 0.05
#: The default method (``core.solvers.DEFAULT_METHOD``): the automatic choice
#: (:mod:`axxb_cli.choice`); any registered solver name forces that solver.
DEFAULT_METHOD = "auto"
#: Length units the output can name (``unit``).
UNITS = ("m", "mm")


def format_time(seconds: float) -> str:
    """Seconds for a message: short when small, to the millisecond when an epoch stamp."""
    return f"{seconds:.3f}" if abs(seconds) >= 1e5 else f"{seconds:g}"


@dataclass(frozen=True)
class CalibrationOptions:
    """How :func:`axxb_cli.calibrate` turns two streams into X (``axxb solve``'s flags).

    Each field is the flag of the same name (``time_offset`` is ``--time-offset``), with
    the same default.

    Attributes:
        method: ``auto`` (the method the data support, chosen by a held-out residual:
            docs/math.md) or a solver of the registry (``axxb_cli.SOLVERS``), forced.
        fit: how the batch methods fit Eq. (18): ``windows`` (default), ``gated``,
            ``halves``, ``likelihood`` or ``paper`` (docs/math.md).
        motions: motion construction from pose streams: ``uniform``, ``reference`` or
            ``consecutive`` (docs/real-data.md).
        sync: ``auto`` (estimate the clock offset), ``off``, or None: auto for pose
            streams, off for motion files.
        robust: reject gross outliers; None: on for pose streams, off for motion files.
        bootstrap: bootstrap resamples for the uncertainty of X (0 = off); None:
            :data:`DEFAULT_BOOTSTRAP` for recordings, 0 otherwise.
        bootstrap_scheme: ``blocks`` or ``independent``; None: blocks for recordings.
        seed: random seed of the bootstrap.
        max_dt: pairing tolerance in seconds (kronecker on pose streams, sync); None:
            :data:`DEFAULT_MAX_DT` for kronecker, three sample periods for the sync.
        time_offset: seconds added to B's stamps before anything else.
        invert_a, invert_b: invert every pose of A / B.
        start, end: keep only poses with start <= t <= end (seconds).
        hand_frame, eye_frame: names of X's parent and child frames in the output.
        setup: ``eye-in-hand`` or ``eye-to-hand`` (with ``b_measures``): sets
            ``invert_a`` / ``invert_b`` (:mod:`axxb_cli.setup`, docs/conventions.md).
        b_measures: ``eye`` (B: the camera in the target / world) or ``target`` (B: the
            target in the camera, as a marker detector reports it).
        unit: the input's length unit (``m`` or ``mm``), named in the output; None:
            unnamed ("input unit").
        orient: ``given`` (default): keep ``invert_a`` / ``invert_b`` and warn (verdict
            unusable) when the other parity fits the data far better; ``auto``: apply
            the choice that fits, and report it (docs/troubleshooting.md).
        max_offset: the largest clock offset (seconds) ``sync='auto'`` may apply; None:
            :data:`DEFAULT_MAX_OFFSET`. A larger estimate is refused (SyncError).
        refine: refine the paired methods' answers by robust least squares (X, Y and,
            for sampled trajectories, the clock offset); kronecker and the batch methods
            are not refined.
    """

    method: str = DEFAULT_METHOD
    fit: str = "windows"
    motions: str = "uniform"
    sync: str | None = None
    robust: bool | None = None
    bootstrap: int | None = None
    bootstrap_scheme: str | None = None
    seed: int = 0
    max_dt: float | None = None
    time_offset: float = 0.0
    invert_a: bool = False
    invert_b: bool = False
    start: float | None = None
    end: float | None = None
    hand_frame: str | None = None
    eye_frame: str | None = None
    setup: str | None = None
    b_measures: str | None = None
    unit: str | None = None
    orient: str = "given"
    max_offset: float | None = None
    refine: bool = True

    def __post_init__(self) -> None:
        self._check_types()
        self._resolve_setup()
        for name, allowed in (
            ("fit", FITS),
            ("motions", CONSTRUCTIONS),
            ("sync", (*SYNC_MODES, None)),
            ("bootstrap_scheme", (*BOOTSTRAP_SCHEMES, None)),
            ("orient", ORIENT_MODES),
        ):
            value = getattr(self, name)
            if value not in allowed:
                choices = ", ".join(str(v) for v in allowed if v is not None)
                raise UsageError(f"{name}={value!r}: choose one of {choices}")
        for name in ("time_offset", "max_dt", "start", "end", "max_offset"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(float(value)):
                raise UsageError(f"{name}={value!r}: give a finite number of seconds")
        if self.max_dt is not None and self.max_dt < 0:
            raise UsageError(f"max_dt={self.max_dt!r}: give a tolerance >= 0 seconds")
        if self.max_offset is not None and self.max_offset <= 0:
            raise UsageError(
                f"{option('max_offset', f'{self.max_offset:g}')}: give a bound > 0 seconds"
            )
        if self.bootstrap is not None and (self.bootstrap < 0 or self.bootstrap == 1):
            raise UsageError(
                f"bootstrap={self.bootstrap}: 1 resample cannot give a spread; give 0 (off) "
                "or at least 2"
            )
        if self.seed < 0:
            raise UsageError(f"seed={self.seed}: give a seed >= 0")
        if self.start is not None and self.end is not None and self.end < self.start:
            raise UsageError(
                f"{option('end', format_time(self.end))} is before "
                f"{option('start', format_time(self.start))}"
            )

    def _check_types(self) -> None:
        """Counts are integers and times numbers (a library caller may pass strings)."""
        for name in ("bootstrap", "seed"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)):
                raise UsageError(f"{name}={value!r}: give an integer")
        for name in ("time_offset", "max_dt", "start", "end", "max_offset"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int | float)
            ):
                raise UsageError(f"{name}={value!r}: give a number of seconds")
        for name in ("invert_a", "invert_b"):
            if not isinstance(getattr(self, name), bool):
                raise UsageError(f"{name}={getattr(self, name)!r}: give True or False")

    def _resolve_setup(self) -> None:
        """``setup`` + ``b_measures`` set the inversions (a raw inversion that disagrees
        is an error: the rig is described twice, differently)."""
        from axxb_cli.setup import B_MEASURES, SETUPS, inversions

        if self.unit not in (*UNITS, None):
            raise UsageError(f"unit={self.unit!r}: choose one of {', '.join(UNITS)}")
        if self.setup is None and self.b_measures is None:
            return
        if self.setup not in SETUPS:
            given = "no setup" if self.setup is None else f"setup={self.setup!r}"
            raise UsageError(
                f"{given}: {option('b_measures', str(self.b_measures))} needs "
                f"{option('setup', 'eye-in-hand')} or {option('setup', 'eye-to-hand')}"
            )
        if self.b_measures not in B_MEASURES:
            raise UsageError(
                f"{option('setup', self.setup)} needs {option('b_measures', 'eye')} (B holds "
                f"the camera in the target / world) or {option('b_measures', 'target')} (B "
                "holds the target in the camera, as a marker detector reports it)"
            )
        invert_a, invert_b = inversions(self.setup, self.b_measures)
        raw = (self.invert_a, self.invert_b)
        if raw != (False, False) and raw != (invert_a, invert_b):
            raise UsageError(
                f"{option('setup', self.setup)} {option('b_measures', self.b_measures)} sets "
                f"the inversions itself; leave out {option('invert_a')} / {option('invert_b')}"
            )
        object.__setattr__(self, "invert_a", invert_a)
        object.__setattr__(self, "invert_b", invert_b)

    @property
    def unit_label(self) -> str:
        """The input's length unit for the output's words (``mm``, ``m``, ``input unit``)."""
        return self.unit or "input unit"

    @property
    def sync_max_offset(self) -> float:
        """The largest offset ``sync='auto'`` applies: ``max_offset`` or the default."""
        return DEFAULT_MAX_OFFSET if self.max_offset is None else float(self.max_offset)

    @property
    def pairing_max_dt(self) -> float:
        """kronecker's pairing tolerance: ``max_dt``, else :data:`DEFAULT_MAX_DT`."""
        return DEFAULT_MAX_DT if self.max_dt is None else float(self.max_dt)

    def replace(self, **changes: Any) -> CalibrationOptions:
        """A copy with some options changed (checked again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The option names, in their order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def default(cls, name: str) -> Any:
        """The default of option ``name`` (for the CLI's ``--help``)."""
        for f in dataclasses.fields(cls):
            if f.name == name:
                return f.default
        raise KeyError(name)

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> CalibrationOptions:
        """Options from keyword arguments; an unknown name is a UsageError."""
        unknown = sorted(set(kwargs) - set(cls.names()))
        if unknown:
            raise UsageError(
                f"unknown option {unknown[0]!r}; the options are {', '.join(cls.names())}"
            )
        return cls(**kwargs)

"""Upper limits of the count options, derived from the memory a run would need.

A count that the machine cannot hold (``--bootstrap 10000000`` on a recording,
``simulate --n 100000000``, ``compare --trials 10**9``) used to run for seconds to minutes
and then die of a MemoryError or the kernel's OOM killer; ``--bootstrap 2**63`` was an
internal error. Each ``*_bytes`` function here estimates, before anything is allocated,
the peak memory of the step for the given sizes (measured on the implementation, with a
margin: see the constants), and :func:`check_memory` refuses a count whose estimate
exceeds the memory available to this process (:func:`available_memory`: the smallest of
the system's available memory, the cgroup's limit and the address-space limit) with a
:class:`LimitError` that states the estimate, the memory available and the largest count
that fits. The refusal costs microseconds.

Imports only the standard library (the option types in ``axxb_cli.cli.options`` use it
while the command line is parsed).
"""

from __future__ import annotations

import os

try:
    import resource
except ImportError:  # pragma: no cover - not POSIX
    resource = None  # type: ignore[assignment]

from axxb_cli.errors import AxxbError

#: Memory of the interpreter with numpy, scipy and pandas loaded, and a reserve.
BASE_BYTES = 150 * 2**20
#: ``axxb simulate``: bytes per simulated motion, both sets, up to the written files
#: (measured: 1.0 kB for CSV and MCAP at n = 2e5 and 8e5).
SIMULATE_BYTES_PER_MOTION = 1536
#: The compare experiment: bytes per (trial x motion) of the cell being solved (measured
#: 1.1 to 2.1 kB with the four methods), per (trial x method) of the cell's results, and
#: per record kept for the summary.
EXPERIMENT_BYTES_PER_MOTION = 1536
EXPERIMENT_BYTES_PER_RESULT = 5120
EXPERIMENT_BYTES_PER_RECORD = 1024
#: The bootstrap: bytes per replicate whatever the data (means, covariances, the
#: replicate's X), and per (replicate x motion): the multiplicity weights of both sets
#: (float64, with the int64 counts and the copy of the usable rows at the peak; measured
#: 29 kB per resample of 1453 + 437 motions with batch, estimated 46 kB), and for the
#: methods solved per replicate (batch2, kronecker) also the stacked resampled sets (128
#: bytes a motion) and the solver's work arrays of that size.
BOOTSTRAP_BYTES_PER_REPLICATE = 1024
BOOTSTRAP_BYTES_PER_WEIGHT = 24
BOOTSTRAP_BYTES_PER_RESAMPLED_MOTION = 24 + 3 * 128
#: Methods whose bootstrap replicates are solved from resampled motion sets.
RESAMPLING_METHODS = ("batch2", "kronecker")


class LimitError(AxxbError):
    """A count option beyond what memory allows: a usage error (exit 2 in the CLI).

    ``option`` is the option's name as typed (``--bootstrap``), for the usage message.
    """

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return None


def _read_int(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as handle:
            text = handle.read().strip()
    except OSError:
        return None
    try:
        return int(text)
    except ValueError:
        return None  # "max": no limit


def _cgroup_available() -> int | None:
    """Limit minus usage of this process's memory cgroup (v2, else v1), None if unlimited."""
    limit = _read_int("/sys/fs/cgroup/memory.max")
    if limit is not None:
        usage = _read_int("/sys/fs/cgroup/memory.current") or 0
        return max(limit - usage, 0)
    limit = _read_int("/sys/fs/cgroup/memory/memory.limit_in_bytes")
    if limit is not None and limit < 2**60:
        usage = _read_int("/sys/fs/cgroup/memory/memory.usage_in_bytes") or 0
        return max(limit - usage, 0)
    return None


def _address_space_available() -> int | None:
    """RLIMIT_AS / RLIMIT_DATA minus what the process already maps, None if unlimited."""
    if resource is None:  # pragma: no cover
        return None
    limits = []
    for name in ("RLIMIT_AS", "RLIMIT_DATA"):
        which = getattr(resource, name, None)
        if which is None:
            continue
        try:
            soft, _ = resource.getrlimit(which)
        except (OSError, ValueError):
            continue
        if soft != resource.RLIM_INFINITY and soft > 0:
            limits.append(soft)
    if not limits:
        return None
    used = 0
    try:
        with open("/proc/self/statm", encoding="ascii") as handle:
            used = int(handle.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        pass
    return max(min(limits) - used, 0)


def available_memory() -> int | None:
    """Bytes this process can still allocate (the smallest known bound), None if unknown."""
    bounds = [
        value
        for value in (_meminfo_available(), _cgroup_available(), _address_space_available())
        if value is not None
    ]
    return min(bounds) if bounds else None


def format_bytes(count: float) -> str:
    """1.5 GB style (powers of 1024, as free(1) shows them)."""
    for unit, scale in (("TB", 2**40), ("GB", 2**30), ("MB", 2**20), ("kB", 2**10)):
        if count >= scale:
            value = count / scale
            if value >= 1e6:
                return f"{value:.3g} {unit}"
            return f"{value:.3g} {unit}" if value < 100 else f"{value:.0f} {unit}"
    return f"{int(count)} B"


def check_memory(
    option: str,
    value: int,
    needed: float,
    per_unit: float,
    what: str,
    available: int | None = None,
    keyword: str | None = None,
) -> None:
    """Refuse ``option value`` when ``needed`` bytes exceed the memory available.

    ``per_unit``: bytes each unit of ``value`` adds (for the largest value that fits);
    ``what``: how the estimate was made, e.g. ``"1.5 kB per motion"``. ``available``
    overrides :func:`available_memory` (tests). ``keyword``: the same setting's name in
    the library call, given beside the option (``--bootstrap (bootstrap)``) where both
    reach this check.

    Raises:
        LimitError: ``<option> <value> would need about <estimate> of memory (<what>);
            <available> are available: give at most <max>``.
    """
    free = available_memory() if available is None else available
    if free is None or needed <= free:
        return
    fixed = needed - per_unit * value
    largest = max(int((free - fixed) // per_unit), 0) if per_unit > 0 else 0
    shown = f"{value:.3g}" if value >= 10**15 else f"{value}"
    named = f"{option} ({keyword})" if keyword else option
    raise LimitError(
        option,
        f"{named} {shown} would need about {format_bytes(needed)} of memory ({what}); "
        f"{format_bytes(free)} are available: give at most {largest}",
    )


# --------------------------------------------------------------------------- estimates


def simulate_bytes(n: int) -> float:
    """Peak bytes of ``axxb simulate --n n`` (both sets, any format)."""
    return BASE_BYTES + float(SIMULATE_BYTES_PER_MOTION) * n


def check_simulate(n: int, available: int | None = None) -> None:
    """:func:`check_memory` for ``simulate --n``."""
    check_memory(
        "--n",
        n,
        simulate_bytes(n),
        SIMULATE_BYTES_PER_MOTION,
        f"{format_bytes(SIMULATE_BYTES_PER_MOTION)} per motion",
        available,
    )


def experiment_bytes(trials: int, n: int, methods: int = 1, cells: int = 1) -> float:
    """Peak bytes of the compare experiment: ``cells`` (generator x rate) of ``trials``."""
    cell = trials * (float(n) * EXPERIMENT_BYTES_PER_MOTION + methods * EXPERIMENT_BYTES_PER_RESULT)
    records = float(cells) * trials * methods * EXPERIMENT_BYTES_PER_RECORD
    return BASE_BYTES + cell + records


def check_experiment(
    trials: int,
    n: int,
    methods: int = 1,
    cells: int = 1,
    option: str = "--trials",
    available: int | None = None,
) -> None:
    """:func:`check_memory` for ``compare --trials`` / ``--n`` (the option named)."""
    needed = experiment_bytes(trials, n, methods, cells)
    if option == "--n":
        value, per_unit = n, float(trials) * EXPERIMENT_BYTES_PER_MOTION
    else:
        value = trials
        per_unit = (
            float(n) * EXPERIMENT_BYTES_PER_MOTION
            + methods * EXPERIMENT_BYTES_PER_RESULT
            + cells * methods * EXPERIMENT_BYTES_PER_RECORD
        )
    what = (
        f"{trials} trials of {n} motions, {methods} method(s), {cells} generator x rate "
        f"cell(s): {format_bytes(EXPERIMENT_BYTES_PER_MOTION)} per trial and motion"
    )
    check_memory(option, value, needed, per_unit, what, available)


def bootstrap_bytes(n_resamples: int, n_a: int, n_b: int, method: str = "batch") -> float:
    """Peak bytes of ``n_resamples`` bootstrap replicates of sets of n_a and n_b motions."""
    per_motion = (
        BOOTSTRAP_BYTES_PER_RESAMPLED_MOTION
        if method in RESAMPLING_METHODS
        else BOOTSTRAP_BYTES_PER_WEIGHT
    )
    per_replicate = BOOTSTRAP_BYTES_PER_REPLICATE + per_motion * float(n_a + n_b)
    return BASE_BYTES + per_replicate * n_resamples


def check_bootstrap(
    n_resamples: int,
    n_a: int,
    n_b: int,
    method: str = "batch",
    available: int | None = None,
    sizes_known: bool = True,
    keyword: str | None = None,
) -> None:
    """:func:`check_memory` for ``--bootstrap`` on motion sets of n_a and n_b motions
    (``keyword``: the library's name for it, named beside the option).

    ``sizes_known`` False: n_a, n_b are lower bounds (the option type's check at parse
    time), said so in the message.

    Call it once the motion sets are built, before :func:`axxb_cli.core.uncertainty.
    bootstrap`. (The option type checks the same at the smallest sets, 3 + 3 motions,
    while the command line is parsed.)
    """
    per_motion = (
        BOOTSTRAP_BYTES_PER_RESAMPLED_MOTION
        if method in RESAMPLING_METHODS
        else BOOTSTRAP_BYTES_PER_WEIGHT
    )
    per_replicate = BOOTSTRAP_BYTES_PER_REPLICATE + per_motion * float(n_a + n_b)
    check_memory(
        "--bootstrap",
        n_resamples,
        bootstrap_bytes(n_resamples, n_a, n_b, method),
        per_replicate,
        f"{n_a} A and {n_b} B motions: {format_bytes(per_replicate)} per resample"
        if sizes_known
        else f"at least {format_bytes(per_replicate)} per resample, more with more motions",
        available,
        keyword,
    )

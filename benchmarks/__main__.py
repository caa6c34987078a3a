"""``python -m benchmarks [NAME ...] [--list] [-- ARGS]``: run ``bench_*.py`` ``main()``s.

Modules are discovered in this package (``bench_ingest``, ``bench_solvers``,
``bench_paired``, ...); NAME may be given with or without the ``bench_`` prefix (default:
all). Each ``main()`` is
called with no arguments while ``sys.argv`` is ``[module, *ARGS]`` (so a module's own
argument parser sees its defaults, or ARGS, e.g. ``-- --n 10000`` for a quick run) and
prints its own table; a ``str`` it returns is printed too. A failing benchmark is
reported and the others still run; the exit status is 1 if any failed.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time
import traceback
from pathlib import Path


def discover() -> list[str]:
    """Names of the ``bench_*`` modules of this package, sorted."""
    package_dir = Path(__file__).resolve().parent
    return sorted(
        info.name
        for info in pkgutil.iter_modules([str(package_dir)])
        if info.name.startswith("bench_")
    )


def run_one(name: str, passed: list[str]) -> bool:
    """Import ``benchmarks.<name>`` and call its ``main()``; True on success."""
    print(f"\n## {name}\n", flush=True)
    saved_argv = sys.argv
    started = time.perf_counter()
    try:
        module = importlib.import_module(f"benchmarks.{name}")
        main = getattr(module, "main", None)
        if main is None:
            print(f"(skipped: {name} has no main())")
            return True
        sys.argv = [f"benchmarks.{name}", *passed]
        result = main()
        if isinstance(result, str):
            print(result)
    except SystemExit as exit_:
        if exit_.code not in (None, 0):
            print(f"{name} exited with status {exit_.code}", file=sys.stderr)
            return False
    except Exception:
        traceback.print_exc()
        print(f"{name} FAILED", file=sys.stderr)
        return False
    finally:
        sys.argv = saved_argv
    print(f"\n({name}: {time.perf_counter() - started:.1f} s)", flush=True)
    return True


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    passed: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, passed = argv[:cut], argv[cut + 1 :]
    available = discover()
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all of {available})")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(available))
        return 0
    chosen = []
    for name in args.names or available:
        module = name if name.startswith("bench_") else f"bench_{name}"
        if module not in available:
            parser.error(f"no benchmark {name!r}; available: {', '.join(available)}")
        chosen.append(module)
    failed = [name for name in chosen if not run_one(name, passed)]
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

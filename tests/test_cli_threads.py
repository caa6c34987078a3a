"""The console script runs BLAS on one thread unless the user chose a count."""

from __future__ import annotations

import os
import subprocess
import sys

from axxb_cli.cli.main import BLAS_THREAD_VARIABLES

PROBE = (
    "import os, sys\n"
    "from axxb_cli.cli.main import single_threaded_blas\n"
    "assert 'numpy' not in sys.modules\n"
    "single_threaded_blas()\n"
    "import numpy\n"
    "print(' '.join(os.environ.get(n, '-') for n in {names!r}))\n"
)


def _probe(**env: str) -> list[str]:
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    clean.update(env)
    done = subprocess.run(
        [sys.executable, "-c", PROBE.format(names=BLAS_THREAD_VARIABLES)],
        env=clean,
        capture_output=True,
        text=True,
        check=True,
    )
    return done.stdout.split()


def test_one_thread_by_default() -> None:
    assert _probe() == ["1"] * len(BLAS_THREAD_VARIABLES)


def test_a_count_the_user_set_is_kept() -> None:
    values = _probe(OPENBLAS_NUM_THREADS="3")
    assert values[BLAS_THREAD_VARIABLES.index("OPENBLAS_NUM_THREADS")] == "3"


def test_nothing_changes_once_numpy_is_loaded() -> None:
    code = (
        "import os, numpy\n"
        "from axxb_cli.cli.main import single_threaded_blas\n"
        "single_threaded_blas()\n"
        "print(os.environ.get('OPENBLAS_NUM_THREADS', '-'))\n"
    )
    clean = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", code], env=clean, capture_output=True, text=True)
    assert out.stdout.strip() == "-", out.stderr

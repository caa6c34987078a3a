"""On-demand benchmarks (not part of the test run).

Every ``benchmarks/bench_*.py`` module with a ``main()`` function is one benchmark;
``python -m benchmarks`` runs them all (or ``python -m benchmarks NAME ...`` some of
them) and prints their tables. Each module also runs alone:
``python -m benchmarks.bench_NAME --help``.
"""

"""Numerical core: SE(3), means, solvers, metrics, simulation. No I/O here."""

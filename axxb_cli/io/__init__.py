"""I/O layer: one reader module per format behind :func:`read_stream`, and the writers."""

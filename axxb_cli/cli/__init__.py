"""The thin ``axxb`` command line: parses options and wires core and I/O together."""

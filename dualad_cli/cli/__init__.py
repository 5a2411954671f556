"""The ``dualad`` command line: thin commands that call library functions."""

"""The error type of the zoo's user-facing checks."""

from __future__ import annotations


class ZooError(Exception):
    """A mistake in the user's input (algorithm, dataset, YAML key, ``-params`` value, run directory, ...).

    The command line prints it as one line on stderr and exits with code 2, without a traceback.
    """

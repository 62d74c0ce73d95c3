"""Mean and standard error of per-episode or per-seed results: one definition for the callbacks, the zoo's tables and
the benchmark scripts, so that every ``mean ± s.e.`` in this project means the same thing (sample standard deviation,
``ddof=1``, over the square root of the count)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def standard_error(values: Sequence[float] | np.ndarray) -> float:
    """Standard error of the mean (0 for fewer than two values).

    :param values: samples
    """
    array = np.asarray(values, dtype=np.float64)
    return float(array.std(ddof=1) / np.sqrt(len(array))) if len(array) > 1 else 0.0


def mean_se(values: Sequence[float] | np.ndarray) -> tuple[float, float | None]:
    """Mean and standard error; the error is None for a single value (there is no spread to report).

    :param values: samples (at least one)
    """
    array = np.asarray(values, dtype=np.float64)
    if len(array) == 0:
        raise ValueError("expected at least one value for a mean, got none")
    return float(array.mean()), standard_error(array) if len(array) > 1 else None


def format_mean_se(values: Sequence[float] | np.ndarray, digits: int = 1) -> str:
    """``mean ± s.e.``, or the mean alone for a single value.

    :param values: samples (at least one)
    :param digits: decimals of both numbers
    """
    mean, se = mean_se(values)
    return f"{mean:.{digits}f}" if se is None else f"{mean:.{digits}f} ± {se:.{digits}f}"

"""Learning-rate schedules counted in gradient updates, for algorithms trained in stages (TAP's VQ-VAE, then prior).

SB3's schedules are functions of the progress remaining over a whole ``learn``: a stage that starts half-way would
only see the second half of such a schedule. Here each stage has its own warm-up and cosine decay.
"""

from __future__ import annotations

import math

import numpy as np

from sb3_tap.common.settings import is_integer, is_number

#: Learning-rate schedules of a training stage: "constant" (the learning rate, or SB3's schedule of it, as given) or
#: "cosine" (linear warm-up, then cosine decay to :data:`FINAL_RATE_FRACTION` of the rate at the stage's last update).
LR_SCHEDULES = ("constant", "cosine")
#: Where the cosine schedule ends, as a fraction of the peak rate (the reference implementation's floor).
FINAL_RATE_FRACTION = 0.1


def check_warmup(warmup: float | int) -> None:
    """A fraction in [0, 1) of each stage's length, or a number of updates >= 0 (an int: 1 and 1.0 differ)."""
    if not is_number(warmup):
        raise ValueError(f"warmup must be a fraction in [0, 1) of a stage or a number of updates >= 0, got {warmup!r}")
    if is_integer(warmup):
        if warmup < 0:
            raise ValueError(f"warmup as a number of updates must be >= 0, got {warmup}")
    elif not 0.0 <= warmup < 1.0:
        raise ValueError(f"warmup as a fraction of a stage must be in [0, 1), got {warmup}")


def warmup_updates(warmup: float | int, stage_length: int) -> int:
    """The warm-up of a stage of ``stage_length`` updates in updates (a float ``warmup`` is a fraction of it)."""
    return int(warmup) if is_integer(warmup) else round(float(warmup) * stage_length)


def stage_learning_rate(update: int, stage_start: int, stage_end: int, learning_rate: float, warmup: float | int = 0) -> float:
    """The rate of update ``update`` (0-based, counted over the whole run) in the stage of updates [start, end).

    With ``i = update - stage_start``, ``n = stage_end - stage_start`` and ``w`` warm-up updates: ``lr * (i + 1) / w``
    while ``i < w`` (the first update already moves, the ``w``-th reaches ``lr``), then a cosine from ``lr`` down to
    ``FINAL_RATE_FRACTION * lr`` at the stage's last update ``i = n - 1``. Updates past the end (a later ``learn`` that
    goes on) keep the final rate; ``update < stage_start`` gets the first update's rate.

    :param update: the update about to be taken
    :param stage_start: the stage's first update
    :param stage_end: one past the stage's last update
    :param learning_rate: the peak rate
    :param warmup: warm-up updates (int) or fraction of the stage's length (float)
    """
    length = max(stage_end - stage_start, 1)
    i = min(max(update - stage_start, 0), length - 1)
    n_warmup = min(warmup_updates(warmup, length), length)
    if i < n_warmup:
        return learning_rate * (i + 1) / n_warmup
    peak = max(n_warmup - 1, 0)  # the update at which the rate is ``learning_rate``
    progress = (i - peak) / max(length - 1 - peak, 1)
    final = FINAL_RATE_FRACTION * learning_rate
    return float(final + (learning_rate - final) * 0.5 * (1.0 + math.cos(math.pi * np.clip(progress, 0.0, 1.0))))

"""What machine a benchmark ran on, for the header of its committed output (imported by the scripts beside it)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model(fallback: str | None = None) -> str:
    """The CPU's model name (Linux), else ``fallback`` (default: the machine type).

    :param fallback: what a script's header has always said where ``/proc/cpuinfo`` names no model, so that moving
        it onto this function changes no header
    """
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine() if fallback is None else fallback


def load_average() -> float:
    """The 1-minute load average, NaN where the OS has none: timings on a shared machine depend on it."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")

"""Time loading + windowing of the shared D4RL-style datasets (``sb3_tap.data``).

Usage (from the project root)::

    MINARI_DATASETS_PATH=../shared/datasets python benchmarks/data_loading.py [--repeats 3] [--output FILE]

For each case it reports the best of ``--repeats`` runs (the machine is shared, so the minimum is the least noisy) of:
``load`` = :func:`load_episodes` (HDF5 read, flattening, validation), ``windows`` = :class:`TrajectoryWindows`
(values, normalisation, padded tokens; sequence_length 24, latent_step 3, discount 0.99, penalty -100) and
``transitions`` = :meth:`Transitions.from_episodes`. A last case tiles the halfcheetah medium + expert steps to
1M transitions (in memory) to time windowing at that scale.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import minari
import numpy as np
from machine import cpu_model, load_average  # benchmarks/machine.py: the script's folder is on sys.path

from sb3_tap.data import EpisodeData, TrajectoryWindows, Transitions, load_episodes

CASES = [
    ("hopper expert", ["sb3tap/hopper/expert-v0"]),
    ("halfcheetah expert", ["sb3tap/halfcheetah/expert-v0"]),
    ("ant expert (obs 105)", ["sb3tap/ant/expert-v0"]),
    ("hopper medium+expert", ["sb3tap/hopper/medium-v0", "sb3tap/hopper/expert-v0"]),
    ("halfcheetah medium+expert", ["sb3tap/halfcheetah/medium-v0", "sb3tap/halfcheetah/expert-v0"]),
]


def _best(function: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def _tile(episodes: EpisodeData, n_steps: int) -> EpisodeData:
    """Repeat whole episodes until at least ``n_steps`` steps."""
    copies = int(np.ceil(n_steps / episodes.n_steps))
    return episodes.select_episodes(np.tile(np.arange(episodes.n_episodes), copies))


def _windows(episodes: EpisodeData) -> TrajectoryWindows:
    return TrajectoryWindows(episodes, sequence_length=24, latent_step=3, discount=0.99, termination_penalty=-100.0)


def _machine() -> str:
    return (
        f"machine: {cpu_model(platform.processor() or platform.machine())}, {os.cpu_count()} cores (shared; load "
        f"average {load_average():.1f} at start), "
        f"Python {platform.python_version()}, numpy {np.__version__}, minari {minari.__version__}"
    )


def main() -> None:
    """Run the benchmark and print (and optionally save) the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--output", type=Path, default=None, help="also write the results to this file")
    args = parser.parse_args()

    lines = [
        f"sb3_tap.data loading + windowing benchmark (best of {args.repeats} runs, seconds)",
        _machine(),
        f"{'case':34s} {'episodes':>8s} {'steps':>9s} {'load':>7s} {'windows':>8s} {'transit.':>8s} {'total':>7s}"
        f" {'tokens MB':>9s}",
    ]
    print("\n".join(lines), flush=True)

    def report(name: str, episodes: EpisodeData, load_time: float | None) -> None:
        window_time, windows = _best(lambda: _windows(episodes), args.repeats)
        transition_time, _ = _best(lambda: Transitions.from_episodes(episodes), args.repeats)
        total = (load_time or 0.0) + window_time
        load_text = f"{load_time:7.2f}" if load_time is not None else f"{'-':>7s}"
        line = (
            f"{name:34s} {episodes.n_episodes:8d} {episodes.n_steps:9d} {load_text} {window_time:8.2f} "
            f"{transition_time:8.3f} {total:7.2f} {windows.tokens.nbytes / 1e6:9.1f}"
        )
        lines.append(line)
        print(line, flush=True)

    loaded: dict[str, EpisodeData] = {}
    for name, dataset_ids in CASES:
        load_time, episodes = _best(lambda ids=dataset_ids: load_episodes(ids), args.repeats)
        loaded[name] = episodes
        report(name, episodes, load_time)
    big = _tile(loaded["halfcheetah medium+expert"], 1_000_000)
    report(f"halfcheetah m+e tiled to {big.n_steps / 1e6:.1f}M (mem)", big, None)

    if args.output is not None:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

"""Markdown table of an interleaved old/new timing CSV (``benchmarks/planner_refactor_timing.sh``).

python benchmarks/planner_refactor_summary.py timing.csv
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np

MEASURES = {"median_ms": "wall", "median_cpu_ms": "CPU"}


def table_rows(cells: dict[tuple[str, str, str], dict[int, float]], measure: str) -> list[str]:
    """One row per precision: medians over rounds, the median of the per-round new / old ratios, rounds new was faster."""
    rows = []
    for precision in ("fp32", "bf16"):
        old, new = cells[measure, precision, "old"], cells[measure, precision, "new"]
        rounds = sorted(set(old) & set(new))
        if not rounds:
            continue
        ratios = [new[r] / old[r] for r in rounds]
        faster = sum(new[r] < old[r] for r in rounds)
        rows.append(
            f"| {precision} | {MEASURES[measure]} | {np.median([old[r] for r in rounds]):.1f} "
            f"| {np.median([new[r] for r in rounds]):.1f} | {np.median(ratios):.3f} | {faster} / {len(rounds)} |"
        )
    return rows


def summarize(path: Path) -> str:
    cells: dict[tuple[str, str, str], dict[int, float]] = defaultdict(dict)
    loads = []
    with path.open() as file:
        for row in csv.DictReader(file):
            for measure in MEASURES:
                if row.get(measure):
                    cells[measure, row["precision"], row["code"]][int(row["round"])] = float(row[measure])
            loads.append(float(row["load1"]))
    lines = [
        "| precision | time | old: median over rounds (ms) | new: median over rounds (ms) | new / old (median of per-round "
        "ratios) | rounds new faster |",
        "|---|---|---|---|---|---|",
    ]
    for measure in MEASURES:
        lines += table_rows(cells, measure)
    lines += ["", f"1-minute load average during the run: {min(loads):.2f} to {max(loads):.2f} (2 cores)."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("csv", type=Path)
    print(summarize(parser.parse_args().csv))


if __name__ == "__main__":
    main()

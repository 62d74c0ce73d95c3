"""Does TAP's advantage grow with the action dimension? TAP's score minus the best model-free baseline's, per dataset.

    export MINARI_DATASETS_PATH=$PWD/../shared/datasets
    python benchmarks/advantage_by_dimension.py          # the committed comparison sweeps (locomotion and Adroit)

For each dataset of the sweeps' ``results.csv`` files: TAP's mean final normalised score over its seeds minus the best
mean among the model-free baselines (IQL, CQL, TD3+BC, BC) on the same dataset, with the standard error of that
difference (the two means' standard errors over seeds, in quadrature; a one-seed mean's is its episodes' s.e., which
leaves out the spread between seeds, so such rows are marked). The action dimension is read from the dataset (its action
space). Writes
``benchmarks/results/advantage_by_dimension.md`` (the table) and ``advantage_by_dimension.png`` (the differences
against the action dimension, one point per dataset, +- one s.e.).

The paper's argument for TAP is that its latent action space keeps planning tractable as the dimension grows (Adroit, 24
action dimensions), where model-free actor-critics have no such structure to lean on; this figure checks it on this
package's data.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
from collections import defaultdict
from pathlib import Path

import minari
import numpy as np

from sb3_tap.common.statistics import standard_error
from sb3_tap.zoo.registry import display_name
from sb3_tap.zoo.tables import ResultRow, read_csv

ROOT = Path(__file__).resolve().parent
SWEEPS = [ROOT / "results" / "sweeps" / name / "results.csv" for name in ("cpu_hopper_halfcheetah_ant", "cpu_adroit")]
MODEL_FREE = ("iql", "cql", "td3bc", "bc")


def action_dimension(dataset_ids: str) -> int:
    """The action dimension of the (first) dataset of a ``+``-joined id list, from its stored action space."""
    space = minari.load_dataset(dataset_ids.split("+")[0]).action_space
    if space.shape is None or len(space.shape) != 1:
        raise ValueError(f"expected a 1-d Box action space for {dataset_ids}, got {space}")
    return int(space.shape[0])


def mean_and_se(runs: list[tuple[float, float]]) -> tuple[float, float]:
    """Mean over seeds of (score, s.e. over episodes) pairs and its standard error: over the seeds, or for a single seed
    its episodes' (on pen one seed's 10 episodes alone spread by +-40 to +-80 points: an s.e. of 0 would hide it)."""
    scores = [score for score, _ in runs]
    return float(np.mean(scores)), standard_error(scores) if len(scores) > 1 else runs[0][1]


def reevaluated(rows: list[ResultRow], folders: list[Path]) -> tuple[list[ResultRow], int, list[str]]:
    """The rows with the scores of a later evaluation on more episodes where one exists (``FOLDER/<algo>/<run
    name>.json``, an ``sb3-tap evaluate`` report, as ``studies/adroit/reevaluate.py`` writes them), how many were
    replaced, and the runs left out: in a cell (dataset, algorithm) some of whose runs were evaluated again, a run that
    was not (its model lost) is dropped rather than mixed in, so that every cell's seeds come from one kind of
    evaluation."""
    replaced, out, dropped = 0, [], []
    reports: dict[int, Path] = {}
    for index, row in enumerate(rows):
        candidates = (folder / row.algo / f"{Path(row.run_dir).name}.json" for folder in folders)
        report = next((path for path in candidates if path.is_file()), None)
        if report is not None:
            reports[index] = report
    evaluated_cells = {(rows[index].dataset, rows[index].environment, rows[index].algo) for index in reports}
    for index, row in enumerate(rows):
        if index not in reports:
            if (row.dataset, row.environment, row.algo) in evaluated_cells:
                dropped.append(f"{row.algo} {Path(row.run_dir).name}")
            else:
                out.append(row)
            continue
        score = json.loads(reports[index].read_text())["normalized_score"]
        out.append(dataclasses.replace(row, normalized_score=score["mean"], normalized_score_se=score["se"]))
        replaced += 1
    return out, replaced, dropped


def advantage_rows(rows: list[ResultRow]) -> list[dict[str, object]]:
    """One record per dataset that has TAP and at least one model-free baseline: the difference and what it is made of."""
    scores: dict[tuple[str, str, str], dict[str, list[tuple[float, float]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        if row.normalized_score is not None:
            run = (row.normalized_score, row.normalized_score_se or 0.0)
            scores[(row.environment, row.dataset, row.dataset_ids)][row.algo].append(run)
    records = []
    for (environment, dataset, dataset_ids), by_algo in scores.items():
        baselines = {algo: mean_and_se(by_algo[algo]) for algo in MODEL_FREE if by_algo.get(algo)}
        if "tap" not in by_algo or not baselines:
            continue
        tap_mean, tap_se = mean_and_se(by_algo["tap"])
        best = max(baselines, key=lambda algo: baselines[algo][0])
        best_mean, best_se = baselines[best]
        records.append(
            {
                "environment": environment,
                "dataset": dataset,
                "action_dim": action_dimension(dataset_ids),
                "tap": tap_mean,
                "tap_seeds": len(by_algo["tap"]),
                "best": best,
                "best_score": best_mean,
                "best_seeds": len(by_algo[best]),
                "difference": tap_mean - best_mean,
                "difference_se": math.hypot(tap_se, best_se),
            }
        )
    return sorted(records, key=lambda record: (record["action_dim"], record["environment"], record["dataset"]))


def markdown(records: list[dict[str, object]], sources: list[Path], command: str) -> str:
    lines = [
        "# TAP's score minus the best model-free baseline's, against the action dimension",
        "",
        "Final D4RL normalised scores (x100), mean over seeds; s.e. of the difference from the seeds of both "
        "(a one-seed mean's is its episodes' s.e., without the spread between seeds: such rows are marked *). "
        f"Made by `{command}` "
        "from " + ", ".join(f"`{path.relative_to(ROOT.parent)}`" for path in sources) + ".",
        "",
        "| action dim | environment | dataset | TAP (seeds) | best model-free (seeds) | TAP - best |",
        "|---|---|---|---|---|---|",
    ]
    for r in records:
        marked = "*" if min(int(r["tap_seeds"]), int(r["best_seeds"])) < 2 else ""
        lines.append(
            f"| {r['action_dim']} | {r['environment']} | {r['dataset']} | {r['tap']:.1f} ({r['tap_seeds']}) | "
            f"{display_name(str(r['best']))} {r['best_score']:.1f} ({r['best_seeds']}) | "
            f"{r['difference']:+.1f} ± {r['difference_se']:.1f}{marked} |"
        )
    by_dim: dict[int, list[float]] = defaultdict(list)
    for r in records:
        by_dim[int(r["action_dim"])].append(float(r["difference"]))
    lines += [
        "",
        "Mean difference per action dimension: "
        + ", ".join(f"{dim}: {np.mean(values):+.1f} ({len(values)} datasets)" for dim, values in sorted(by_dim.items()))
        + ".",
    ]
    return "\n".join(lines) + "\n"


def plot(records: list[dict[str, object]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.5, 4.0))
    for environment in dict.fromkeys(str(r["environment"]) for r in records):
        mine = [r for r in records if r["environment"] == environment]
        axes.errorbar(
            [r["action_dim"] for r in mine],
            [r["difference"] for r in mine],
            yerr=[r["difference_se"] for r in mine],
            fmt="o",
            capsize=3,
            label=environment,
        )
        for r in mine:
            axes.annotate(
                str(r["dataset"]), (r["action_dim"], r["difference"]), fontsize=7, xytext=(4, 2), textcoords="offset points"
            )
    axes.axhline(0.0, color="grey", linewidth=0.8)
    axes.set_xscale("log", base=2)
    dims = sorted({int(r["action_dim"]) for r in records})
    axes.set_xticks(dims, [str(d) for d in dims])
    axes.set_xlabel("action dimension")
    axes.set_ylabel("TAP - best model-free baseline (normalised score)")
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", nargs="+", type=Path, default=SWEEPS, help="results.csv files of comparison sweeps")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "advantage_by_dimension", help="output stem")
    parser.add_argument(
        "--reevaluated",
        nargs="*",
        type=Path,
        default=[],
        help="folders of later evaluations on more episodes (<algo>/<run name>.json) that replace those runs' scores",
    )
    args = parser.parse_args()
    sources = [path for path in args.results if path.exists()]
    missing = [path for path in args.results if not path.exists()]
    if missing:
        print("not found (skipped): " + ", ".join(map(str, missing)))
    if not sources:
        raise SystemExit(f"expected at least one results.csv, found none of {[str(p) for p in args.results]}")
    rows, replaced, dropped = reevaluated([row for path in sources for row in read_csv(path)], args.reevaluated)
    records = advantage_rows(rows)
    text = markdown(records, sources, shlex.join(["python", "benchmarks/advantage_by_dimension.py", *sys.argv[1:]]))
    if args.reevaluated:
        folders = ", ".join(f"`{folder}`" for folder in args.reevaluated)
        text += f"\n{replaced} runs scored by their later evaluation on more episodes instead (from {folders})"
        text += (
            f"; left out, as their cells' other runs were evaluated again and theirs was not: {', '.join(dropped)}.\n"
            if dropped
            else ".\n"
        )
    args.out.with_suffix(".md").write_text(text)
    plot(records, args.out.with_suffix(".png"))
    print(text)


if __name__ == "__main__":
    main()

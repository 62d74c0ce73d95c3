"""``sb3-tap plot``: learning curves from ``evaluations.npz`` and a bar chart of ``results.csv`` (PNG, matplotlib).

- ``learning_curves.png``: one panel per dataset, one line per algorithm: the mean over seeds of each evaluation's mean
  normalised score against gradient updates, shaded +- one standard error across seeds (updates evaluated by every
  seed of the algorithm only).
- ``learning_curves.md``: the same curves as markdown tables (one per dataset: a row per evaluated update count, a
  column per algorithm, mean +- s.e. over the seeds that evaluated it) with a last row averaging each seed's last
  ``LAST_EVALUATIONS`` evaluations: a steadier figure than the final evaluation alone when scores swing between
  evaluations.
- ``scores.png``: the final normalised scores of ``results.csv``, grouped by dataset, one bar per algorithm, error bars
  +- one standard error across seeds.

matplotlib is optional (``pip install sb3_tap[plots]``); without it the command stops with a one-line error.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.common.statistics import standard_error
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import display_name
from sb3_tap.zoo.runs import RunDir
from sb3_tap.zoo.tables import dataset_labels, read_csv, score_cell, score_cells

LAST_EVALUATIONS = 3


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError as error:
        raise ZooError("plotting needs matplotlib: pip install matplotlib (or sb3_tap[plots])") from error
    matplotlib.use("Agg")  # files only: no display needed
    import matplotlib.pyplot as plt

    return plt


def find_runs(folder: str | Path, finished_only: bool = False) -> list[RunDir]:
    """Run directories (those with an ``args.yml``) under ``folder``, at any depth, sorted by path.

    :param folder: root to search
    :param finished_only: keep only complete runs (with a ``result.json``), so that a figure made mid-sweep shows the
        same runs as the sweep's table
    """
    runs = [RunDir(path.parent) for path in sorted(Path(folder).rglob("args.yml"))]
    return [run for run in runs if run.is_run() and (run.is_complete() or not finished_only)]


Curves = dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]]  # dataset label -> algorithm -> per-seed curves


def _series_name(algo: str, n_seeds: int) -> str:
    return f"{display_name(algo)} ({n_seeds} seed{'s' if n_seeds > 1 else ''})"


def learning_curves(runs: Sequence[RunDir]) -> Curves:
    """Per dataset label and algorithm, the ``(timesteps, mean normalised score)`` curve of every seed.

    :param runs: run directories (those without ``normalized_scores`` in their ``evaluations.npz`` are skipped)
    """
    curves: Curves = {}
    for run in runs:
        if not run.evaluations_file.is_file():
            continue
        args = run.args()
        with np.load(run.evaluations_file) as data:
            if "normalized_scores" not in data or len(data["timesteps"]) == 0:
                continue
            timesteps, scores = np.asarray(data["timesteps"]), np.asarray(data["normalized_scores"]).mean(axis=1)
        label = " ".join(reversed(dataset_labels(args["datasets"])))
        curves.setdefault(label, {}).setdefault(str(args["algo"]), []).append((timesteps, scores))
    return curves


def _mean_band(seed_curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and standard error over seeds at the updates every seed evaluated."""
    common = seed_curves[0][0]
    for timesteps, _ in seed_curves[1:]:
        common = np.intersect1d(common, timesteps)
    stacked = np.stack([scores[np.searchsorted(timesteps, common)] for timesteps, scores in seed_curves])
    mean = stacked.mean(axis=0)
    se = stacked.std(axis=0, ddof=1) / np.sqrt(len(stacked)) if len(stacked) > 1 else np.zeros_like(mean)
    return common, mean, se


def plot_learning_curves(curves: Curves, path: str | Path) -> Path | None:
    """Write the learning-curve figure; returns its path (None when there are no curves).

    :param curves: from :func:`learning_curves`
    :param path: PNG file
    """
    if not curves:
        return None
    plt = _pyplot()
    n_panels = len(curves)
    columns = min(n_panels, 3)
    rows = (n_panels + columns - 1) // columns
    figure, axes = plt.subplots(rows, columns, figsize=(5 * columns, 3.6 * rows), squeeze=False)
    for axis, (label, by_algo) in zip(axes.flat, sorted(curves.items()), strict=False):
        for algo, seed_curves in by_algo.items():
            timesteps, mean, se = _mean_band(seed_curves)
            series = _series_name(algo, len(seed_curves))
            line = axis.plot(timesteps, mean, marker="o" if len(timesteps) < 3 else None, label=series)[0]
            axis.fill_between(timesteps, mean - se, mean + se, color=line.get_color(), alpha=0.2)
        axis.set_title(label)
        axis.set_xlabel("gradient updates")
        axis.set_ylabel("normalised score")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    for axis in list(axes.flat)[n_panels:]:
        axis.set_visible(False)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return Path(path)


def curves_markdown(curves: Curves, last: int = LAST_EVALUATIONS) -> str | None:
    """The learning curves as markdown tables (see the module docstring); None when there are no curves.

    :param curves: from :func:`learning_curves`
    :param last: how many final evaluations of each seed the last row averages
    """
    if last < 1:
        raise ValueError(f"last must be a positive number of evaluations, got {last}")
    if not curves:
        return None
    lines = ["# Learning curves", "", "D4RL normalised score (x100) of each evaluation; mean ± s.e. over seeds.", ""]
    for label, by_algo in sorted(curves.items()):
        algos = list(by_algo)
        names = [_series_name(algo, len(by_algo[algo])) for algo in algos]
        lines += [f"## {label}", "", "| updates | " + " | ".join(names) + " |", "|---|" + "---|" * len(algos)]
        for step in sorted({int(t) for seeds in by_algo.values() for timesteps, _ in seeds for t in timesteps}):
            cells = []
            for algo in algos:
                values = [float(scores[timesteps == step][0]) for timesteps, scores in by_algo[algo] if step in timesteps]
                cells.append(score_cell(values) if len(values) == len(by_algo[algo]) else "—")
            lines.append(f"| {step:,} | " + " | ".join(cells) + " |")
        tails = [score_cell([float(np.mean(s[-last:])) for _, s in by_algo[algo]]) for algo in algos]
        lines += [f"| mean of the last {last} | " + " | ".join(tails) + " |", ""]
    return "\n".join(lines)


def plot_scores(results_csv: str | Path, path: str | Path) -> Path | None:
    """Write the bar chart of a ``results.csv``; returns its path (None when it has no scores).

    :param results_csv: the sweep's results
    :param path: PNG file
    """
    rows = read_csv(results_csv)
    cells = score_cells(rows)
    if not cells:
        return None
    plt = _pyplot()
    datasets = list(dict.fromkeys((row.dataset, row.environment) for row in rows))
    algos = list(dict.fromkeys(row.algo for row in rows))
    width = 0.8 / len(algos)
    figure, axis = plt.subplots(figsize=(max(6.0, 1.2 * len(datasets) * max(1, len(algos)) / 2), 4.0))
    positions = np.arange(len(datasets))
    for index, algo in enumerate(algos):
        means, errors = [], []
        for key in datasets:
            values = np.asarray(cells.get((*key, algo), []), dtype=np.float64)
            means.append(values.mean() if len(values) else np.nan)
            errors.append(standard_error(values))
        offset = (index - (len(algos) - 1) / 2) * width
        axis.bar(positions + offset, means, width, yerr=errors, capsize=2, label=display_name(algo))
    axis.set_xticks(positions)
    axis.set_xticklabels([f"{environment}\n{dataset}" for dataset, environment in datasets], fontsize=8)
    axis.set_ylabel("normalised score")
    axis.grid(axis="y", alpha=0.3)
    axis.legend(fontsize=8, ncols=min(len(algos), 6))
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return Path(path)


def plot_folder(
    log_folder: str | None = None,
    sweep_file: str | None = None,
    output: str | None = None,
    finished_only: bool = False,
) -> list[Path]:
    """Write ``learning_curves.png`` and ``.md`` (and ``scores.png`` when there is a ``results.csv``); returns the files.

    :param log_folder: folder searched for run directories (and its ``results.csv``)
    :param sweep_file: a sweep file instead: its ``log_folder``
    :param output: folder of the PNG files (default: the log folder)
    :param finished_only: learning curves of complete runs only (``results.csv`` holds only those anyway)
    :raises ZooError: when there is nothing to plot or matplotlib is missing
    """
    if sweep_file is not None:
        from sb3_tap.zoo.sweep import load_sweep

        folder = load_sweep(sweep_file).log_folder
    elif log_folder is not None:
        folder = Path(log_folder)
    else:
        raise ZooError("give --log-folder or --sweep")
    if not folder.is_dir():
        raise ZooError(f"log folder not found: {folder}")
    _pyplot()  # fail early, with the install hint, before reading anything
    destination = Path(output) if output else folder
    destination.mkdir(parents=True, exist_ok=True)
    written = []
    curves = learning_curves(find_runs(folder, finished_only))
    figure = plot_learning_curves(curves, destination / "learning_curves.png")
    tables = curves_markdown(curves)
    if figure is not None and tables is not None:
        written.append(figure)
        (destination / "learning_curves.md").write_text(tables)
        written.append(destination / "learning_curves.md")
    if (folder / "results.csv").is_file():
        bars = plot_scores(folder / "results.csv", destination / "scores.png")
        if bars is not None:
            written.append(bars)
    if not written:
        raise ZooError(f"nothing to plot under {folder}: no evaluations.npz with normalised scores and no results.csv")
    return written

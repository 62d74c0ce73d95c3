"""Results of finished runs: ``results.csv`` (one row per run) and a markdown table in the layout of TAP's Table 1.

The table has one row per dataset (``Dataset`` and ``Environment`` columns, e.g. ``Medium-Expert | Hopper``), one column
per algorithm, cells ``mean ± s.e.`` over seeds of the final evaluation's D4RL normalised score (just the mean for a
single seed), the best mean of each row in bold, and a ``Mean`` row over datasets.

Where some run's env reports success (``success_rate`` in its ``result.json``: the fraction of the final evaluation's
episodes of which any step reported a true ``success`` or ``is_success``; see :mod:`sb3_tap.common.success`), a
second table in the same layout follows: the success rate (%), ``mean ± s.e.`` over seeds of each seed's rate, for the
datasets that have one; ``results.csv`` then has ``success_rate`` and ``success_rate_se`` columns. Without any, neither
the table nor the columns appear.

A TAP cell whose mean is not above the dataset's own score (``dataset_score`` in ``result.json``: the mean normalised
return of the dataset's episodes) by more than its standard error (over seeds; over the run's episodes for a single
seed), within it or below it, is marked :data:`NEAR_DATA_MARKER`, with a footnote: planning adds nothing over the data there
(:func:`adds_nothing_over_data`, the check ``sb3-tap evaluate`` flags such a run with). ``results.csv`` then has a
``dataset_score`` column; runs whose ``result.json`` lacks it (older runs) get no marker.

A cell some of whose runs took settings that the zoo's YAML chose by evaluating on that very dataset (a section with
``tuned_on_its_own_evaluation``: :func:`sb3_tap.zoo.config.tuned_evidence`) is marked :data:`TUNED_MARKER`, with a
footnote naming the evidence: its score is not what an untuned default gives a new dataset. ``results.csv`` then has a
``tuned`` column.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.common.files import atomic_path
from sb3_tap.common.statistics import format_mean_se, standard_error
from sb3_tap.zoo.registry import display_name

#: Environment names as the paper writes them (others are capitalised).
ENV_NAMES = {
    "halfcheetah": "HalfCheetah",
    "hopper": "Hopper",
    "walker2d": "Walker2d",
    "ant": "Ant",
    "antmaze": "AntMaze",
    "invertedpendulum": "InvertedPendulum",
    "pen": "Pen",
    "door": "Door",
    "hammer": "Hammer",
    "relocate": "Relocate",
}

CSV_FIELDS = [
    "algo",
    "dataset",
    "environment",
    "dataset_ids",
    "seed",
    "n_timesteps",
    "normalized_score",
    "normalized_score_se",
    "mean_return",
    "return_se",
    "episodes",
    "session_wall_s",
    "run_dir",
]
#: The columns ``results.csv`` adds when some run has a success rate.
SUCCESS_FIELDS = ["success_rate", "success_rate_se"]
#: The column ``results.csv`` adds when some run knows its dataset's own score.
DATASET_SCORE_FIELDS = ["dataset_score"]
#: The column ``results.csv`` adds when some run took settings chosen on its own dataset's evaluation.
TUNED_FIELDS = ["tuned"]
#: The mark of a cell whose settings were chosen by evaluating on its own dataset.
TUNED_MARKER = "†"
#: The algorithms whose cells are checked against the dataset's own score (planners: the data is what they improve on).
GUARDED_ALGOS = ("tap",)
#: The mark of a cell not above the dataset's own score by more than its standard error (within it, or below).
NEAR_DATA_MARKER = "≈data"


def position_to_data(score: float | None, se: float | None, dataset_score: float | None) -> str | None:
    """Where a score sits against the dataset's own score when it is not above it by more than its standard error:
    ``"within the s.e."`` (imitation) or ``"below it"`` (worse than the data); None when it is above by more, or when
    a figure is unknown (None or not finite).

    :param score: the mean normalised score (over episodes, or over seeds)
    :param se: its standard error (over the same); 0 (a single episode) asks for the very same score
    :param dataset_score: the mean normalised return of the dataset's episodes
    """
    if score is None or se is None or dataset_score is None:
        return None
    mean, error, data = float(score), float(se), float(dataset_score)
    if not all(np.isfinite((mean, error, data))) or mean - data > error:
        return None
    return "within the s.e." if abs(mean - data) <= error else "below it"


def adds_nothing_over_data(score: float | None, se: float | None, dataset_score: float | None) -> bool:
    """Whether a score is not above the dataset's own score by more than its standard error (:func:`position_to_data`):
    planning adds nothing over the data.

    ``sb3-tap evaluate`` flags a TAP run with it (its score and s.e. over episodes), the tables mark a TAP cell (the
    mean and s.e. over seeds).

    :param score: the mean normalised score (over episodes, or over seeds)
    :param se: its standard error (over the same)
    :param dataset_score: the mean normalised return of the dataset's episodes
    :return: False when any of them is unknown (None or not finite)
    """
    return position_to_data(score, se, dataset_score) is not None


def dataset_labels(dataset_ids: Sequence[str]) -> tuple[str, str]:
    """``(dataset, environment)`` labels of one or several ids: ``[.../hopper/medium-v0, .../hopper/expert-v0]`` ->
    ``("Medium-Expert", "Hopper")``.

    :param dataset_ids: Minari dataset ids (``namespace/env/name-vN``)
    """
    names, envs = [], []
    for dataset_id in dataset_ids:
        parts = dataset_id.split("/")
        name = parts[-1].rsplit("-v", 1)[0] if "-v" in parts[-1] else parts[-1]
        names.append("-".join(word.capitalize() for word in name.split("-")))
        env = parts[-2] if len(parts) >= 2 else ""
        envs.append(ENV_NAMES.get(env.lower(), env.capitalize()))
    environment = "+".join(dict.fromkeys(envs))
    return "-".join(names), environment


@dataclass
class ResultRow:
    """One finished run.

    :param algo: registry name
    :param dataset: dataset label (``Medium-Expert``)
    :param environment: environment label (``Hopper``)
    :param dataset_ids: the ids, ``+``-joined
    :param seed: seed
    :param n_timesteps: gradient updates
    :param normalized_score: final evaluation's mean normalised score (None without reference scores)
    :param normalized_score_se: its standard error over episodes
    :param mean_return: final evaluation's mean return
    :param return_se: its standard error over episodes
    :param episodes: evaluation episodes
    :param session_wall_s: training wall time of the last session
    :param run_dir: run directory
    :param success_rate: final evaluation's fraction of episodes that succeeded (None when the env reports no success)
    :param success_rate_se: its standard error over episodes
    :param dataset_score: the dataset's own score (mean normalised return of its episodes; None when unknown, e.g. in
        the ``result.json`` of an older run)
    :param tuned: what chose the run's settings by evaluating on its own dataset (None: nothing did)
    """

    algo: str
    dataset: str
    environment: str
    dataset_ids: str
    seed: int
    n_timesteps: int
    normalized_score: float | None
    normalized_score_se: float | None
    mean_return: float | None
    return_se: float | None
    episodes: int
    session_wall_s: float
    run_dir: str
    success_rate: float | None = None
    success_rate_se: float | None = None
    dataset_score: float | None = None
    tuned: str | None = None

    @classmethod
    def from_result(
        cls, result: dict[str, Any], run_dir: str, labels: tuple[str, str] | None = None, tuned: str | None = None
    ) -> ResultRow:
        """A row from a run's ``result.json``.

        :param result: the parsed ``result.json``
        :param run_dir: the run directory
        :param labels: ``(dataset, environment)`` labels (default: from the ids)
        :param tuned: what chose its settings on its own dataset's evaluation (:func:`sb3_tap.zoo.config.tuned_evidence`)
        """
        final = result.get("final", {})
        dataset, environment = labels or dataset_labels(result["datasets"])
        return cls(
            algo=result["algo"],
            dataset=dataset,
            environment=environment,
            dataset_ids="+".join(result["datasets"]),
            seed=int(result["seed"]),
            n_timesteps=int(result["n_timesteps"]),
            normalized_score=final.get("normalized_score"),
            normalized_score_se=final.get("normalized_score_se"),
            mean_return=final.get("mean_return"),
            return_se=final.get("return_se"),
            episodes=int(final.get("episodes", 0)),
            session_wall_s=float(result.get("session_wall_s", 0.0)),
            run_dir=run_dir,
            # absent from the result.json of an env without success reports (and of runs from before success rates)
            success_rate=final.get("success_rate"),
            success_rate_se=final.get("success_rate_se"),
            dataset_score=result.get("dataset_score"),  # absent from the result.json of runs before it was kept
            tuned=tuned,
        )


def write_csv(rows: Sequence[ResultRow], path: str | Path) -> None:
    """Write ``results.csv`` (through a temporary file, so an interruption never truncates it); its
    ``success_rate`` and ``success_rate_se`` columns only when some row has a success rate, its ``dataset_score``
    column only when some row has one.

    :param rows: the finished runs
    :param path: destination
    """
    fields = CSV_FIELDS + (SUCCESS_FIELDS if any(row.success_rate is not None for row in rows) else [])
    fields += DATASET_SCORE_FIELDS if any(row.dataset_score is not None for row in rows) else []
    fields += TUNED_FIELDS if any(row.tuned for row in rows) else []
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({field: getattr(row, field) for field in fields})


def read_csv(path: str | Path) -> list[ResultRow]:
    """Read a ``results.csv`` written by :func:`write_csv` (one without success columns gives rows without success
    rates).

    :param path: the file
    """

    def number(text: str) -> float | None:
        return float(text) if text not in ("", "None") else None

    rows = []
    with open(path, newline="") as handle:
        for record in csv.DictReader(handle):
            rows.append(
                ResultRow(
                    algo=record["algo"],
                    dataset=record["dataset"],
                    environment=record["environment"],
                    dataset_ids=record["dataset_ids"],
                    seed=int(record["seed"]),
                    n_timesteps=int(record["n_timesteps"]),
                    normalized_score=number(record["normalized_score"]),
                    normalized_score_se=number(record["normalized_score_se"]),
                    mean_return=number(record["mean_return"]),
                    return_se=number(record["return_se"]),
                    episodes=int(record["episodes"]),
                    session_wall_s=float(record["session_wall_s"]),
                    run_dir=record["run_dir"],
                    success_rate=number(record.get("success_rate", "")),
                    success_rate_se=number(record.get("success_rate_se", "")),
                    dataset_score=number(record.get("dataset_score", "")),
                    tuned=record.get("tuned") or None,
                )
            )
    return rows


def score_cells(rows: Sequence[ResultRow]) -> dict[tuple[str, str, str], list[float]]:
    """Final normalised scores grouped by ``(dataset, environment, algo)`` (one per seed).

    :param rows: the finished runs
    """
    cells: dict[tuple[str, str, str], list[float]] = {}
    for row in rows:
        if row.normalized_score is not None:
            cells.setdefault((row.dataset, row.environment, row.algo), []).append(float(row.normalized_score))
    return cells


def near_data_cells(rows: Sequence[ResultRow]) -> set[tuple[str, str, str]]:
    """The ``(dataset, environment, algo)`` cells of :data:`GUARDED_ALGOS` whose mean score over seeds is not above the
    dataset's own score by more than its standard error over seeds (for one seed: the run's s.e. over episodes)
    (:func:`adds_nothing_over_data`); a cell none of whose runs knows the dataset's score is never marked.

    :param rows: the finished runs
    """
    groups: dict[tuple[str, str, str], list[ResultRow]] = {}
    for row in rows:
        if row.algo in GUARDED_ALGOS and row.normalized_score is not None:
            groups.setdefault((row.dataset, row.environment, row.algo), []).append(row)
    marked = set()
    for key, group in groups.items():
        dataset_scores = [row.dataset_score for row in group if row.dataset_score is not None]
        if not dataset_scores:
            continue
        scores = [float(row.normalized_score) for row in group if row.normalized_score is not None]
        se = standard_error(scores) if len(scores) > 1 else group[0].normalized_score_se
        if adds_nothing_over_data(float(np.mean(scores)), se, float(np.mean(dataset_scores))):
            marked.add(key)
    return marked


def tuned_cells(rows: Sequence[ResultRow]) -> dict[tuple[str, str, str], str]:
    """The ``(dataset, environment, algo)`` cells some of whose runs took settings chosen on their own dataset's
    evaluation, with that evidence (the distinct texts of the cell's runs, joined).

    :param rows: the finished runs
    """
    evidence: dict[tuple[str, str, str], list[str]] = {}
    for row in rows:
        if row.tuned:
            texts = evidence.setdefault((row.dataset, row.environment, row.algo), [])
            if row.tuned not in texts:
                texts.append(row.tuned)
    return {key: " / ".join(texts) for key, texts in evidence.items()}


def success_cells(rows: Sequence[ResultRow]) -> dict[tuple[str, str, str], list[float]]:
    """Final success rates in percent grouped by ``(dataset, environment, algo)`` (one per seed; rows without a
    success rate left out, so the dict is empty when no env reports success).

    :param rows: the finished runs
    """
    cells: dict[tuple[str, str, str], list[float]] = {}
    for row in rows:
        if row.success_rate is not None:
            cells.setdefault((row.dataset, row.environment, row.algo), []).append(100.0 * float(row.success_rate))
    return cells


def score_cell(values: Sequence[float] | None, bold: bool = False) -> str:
    """``mean ± s.e.`` of per-seed scores (the mean alone for one seed, a dash for none), bold when asked."""
    if not values:
        return "—"
    text = format_mean_se(values)
    return f"**{text}**" if bold else text


def _column_seeds(cells: dict[tuple[str, str, str], list[float]], datasets: Sequence[tuple[str, str]], algo: str) -> list[int]:
    """How many seeds each of the algorithm's cells holds, row by row."""
    return [len(cells.get((dataset, environment, algo), [])) for dataset, environment in datasets]


def _seed_counts(cells: dict[tuple[str, str, str], list[float]], datasets: Sequence[tuple[str, str]], algo: str) -> str:
    """How many seeds the algorithm's cells hold: ``2``, or ``1 to 2`` when the datasets differ (a range of counts,
    not of seed numbers)."""
    counts = _column_seeds(cells, datasets, algo)
    low, high = min(counts, default=0), max(counts, default=0)
    return str(high) if low == high else f"{low} to {high}"


def _mean_cells(
    cells: dict[tuple[str, str, str], list[float]],
    datasets: Sequence[tuple[str, str]],
    algos: Sequence[str],
    bold: bool = False,
) -> list[str]:
    """Each algorithm's mean over ``datasets`` of its per-dataset means, with ``(k/n)`` when it has only k of them."""
    means: dict[str, tuple[float, int]] = {}
    for algo in algos:
        row_means = [float(np.mean(cells[(d, e, algo)])) for d, e in datasets if (d, e, algo) in cells]
        if row_means:
            means[algo] = (float(np.mean(row_means)), len(row_means))
    best = max((mean for mean, _ in means.values()), default=None)
    texts = []
    for algo in algos:
        if algo not in means:
            texts.append("—")
            continue
        mean, count = means[algo]
        text = f"**{mean:.1f}**" if bold and mean == best else f"{mean:.1f}"
        texts.append(text if count == len(datasets) else f"{text} ({count}/{len(datasets)})")
    return texts


def markdown_table(
    rows: Sequence[ResultRow],
    datasets: Sequence[tuple[str, str]] | None = None,
    algos: Sequence[str] | None = None,
    title: str | None = None,
    group_means: Mapping[str, Sequence[str]] | None = None,
) -> str:
    """The Table-1-style markdown table of ``rows``, followed by the same table of success rates (%) when some row
    has one (its datasets only; see the module docstring).

    :param rows: the finished runs
    :param datasets: ``(dataset, environment)`` rows in order (default: order of appearance)
    :param algos: algorithm columns in order (default: order of appearance)
    :param title: a heading line above the table
    :param group_means: extra mean rows below the overall one, label -> the environments whose rows it averages
        (e.g. ``{"Hopper + HalfCheetah": ["Hopper", "HalfCheetah"]}``); the highest mean of such a row is bold
    """
    cells = score_cells(rows)
    datasets = list(datasets or dict.fromkeys((row.dataset, row.environment) for row in rows))
    algos = list(algos or dict.fromkeys(row.algo for row in rows))
    lines = [f"## {title}", ""] if title else []
    near_data = near_data_cells(rows)
    tuned = tuned_cells(rows)
    lines += _table_lines(cells, datasets, algos, group_means or {}, near_data, set(tuned))
    lines.append("")
    lines.append(
        "D4RL normalised score (x100) of the final evaluation; mean ± standard error over seeds (mean only for one seed); "
        "finished seeds per dataset: "
        + ", ".join(f"{display_name(algo)} {_seed_counts(cells, datasets, algo)}" for algo in algos)
        + "."
    )
    if any((*key, algo) in near_data for key in datasets for algo in algos):
        lines.append("")
        lines.append(
            f"{NEAR_DATA_MARKER}: the mean is not above the dataset's own score (the mean normalised return of its"
            " episodes) by more than its standard error (over seeds; over the run's episodes for one seed), "
            "within it or below it: planning adds nothing over the data there. `sb3-tap evaluate --path RUN_DIR` "
            "flags such a run and prints its planning diagnostics (the prior's peakedness, how often the OOD "
            "penalty binds, the predicted return against the data's, the first actions' distance from the "
            "data's)."
        )
    shown = {key: evidence for key, evidence in tuned.items() if key[:2] in set(datasets) and key[2] in algos}
    if shown:
        lines.append("")
        lines.append(
            f"{TUNED_MARKER}: the profile's settings for this dataset were chosen by evaluating on it, so the cell is "
            "not what an untuned default scores on a new dataset: "
            + "; ".join(
                f"{display_name(algo)} on {environment} {dataset}: {evidence}"
                for (dataset, environment, algo), evidence in shown.items()
            )
            + "."
        )
    successes = success_cells(rows)
    # only the datasets whose env reports success: a locomotion row would be all dashes
    success_datasets = [key for key in datasets if any((*key, algo) in successes for algo in algos)]
    if success_datasets:
        groups = {
            label: environments
            for label, environments in (group_means or {}).items()
            if any(environment in environments for _, environment in success_datasets)
        }
        lines += ["", f"## {title}: success rate (%)" if title else "## Success rate (%)", ""]
        lines += _table_lines(successes, success_datasets, algos, groups)
        lines.append("")
        lines.append(
            "Success rate (%) of the final evaluation: the share of its episodes of which any step reported a true "
            "`success` or `is_success`; mean ± standard error over seeds of each seed's rate (mean only for one seed); "
            "seeds per dataset: "
            + ", ".join(f"{display_name(algo)} {_seed_counts(successes, success_datasets, algo)}" for algo in algos)
            + "."
        )
    return "\n".join(lines) + "\n"


def _table_lines(
    cells: dict[tuple[str, str, str], list[float]],
    datasets: Sequence[tuple[str, str]],
    algos: Sequence[str],
    group_means: Mapping[str, Sequence[str]],
    near_data: set[tuple[str, str, str]] | None = None,
    tuned: set[tuple[str, str, str]] | None = None,
) -> list[str]:
    """The lines of one table of per-seed values (scores or success rates): header, a row per dataset (best mean in
    bold, the ``near_data`` cells marked :data:`NEAR_DATA_MARKER`, the ``tuned`` ones :data:`TUNED_MARKER`), the
    ``Mean`` row and the group mean rows (see :func:`markdown_table`)."""
    lines = ["| Dataset | Environment | " + " | ".join(display_name(algo) for algo in algos) + " |"]
    lines.append("|---|---|" + "---|" * len(algos))
    # A column whose cells hold different numbers of seeds marks the cells below its most, so a one-seed figure is
    # not read as a mean over as many seeds as its neighbours.
    most_seeds = {algo: max(_column_seeds(cells, datasets, algo), default=0) for algo in algos}
    for dataset, environment in datasets:
        row = {algo: cells.get((dataset, environment, algo)) for algo in algos}
        means = {algo: float(np.mean(values)) for algo, values in row.items() if values}
        best = max(means.values()) if means else None
        row_cells = []
        for algo in algos:
            text = score_cell(row[algo], best is not None and means.get(algo) == best)
            seeds = len(row[algo] or [])
            if 0 < seeds < most_seeds[algo]:
                text += f" ({seeds} seed{'s' if seeds > 1 else ''})"
            if near_data and (dataset, environment, algo) in near_data:
                text += f" {NEAR_DATA_MARKER}"
            if tuned and (dataset, environment, algo) in tuned:
                text += f" {TUNED_MARKER}"
            row_cells.append(text)
        lines.append(f"| {dataset} | {environment} | " + " | ".join(row_cells) + " |")
    lines.append("| **Mean** | | " + " | ".join(_mean_cells(cells, datasets, algos)) + " |")
    for label, environments in group_means.items():
        group = [(dataset, environment) for dataset, environment in datasets if environment in environments]
        lines.append(f"| **Mean, {label}** | | " + " | ".join(_mean_cells(cells, group, algos, bold=True)) + " |")
    return lines

"""What ``sb3-tap optimize`` writes from a study: the trials table, the best hyper-parameters as a profile, plots.

In ``logs/optimize/<algo>/<dataset>/``:

- ``trials.csv`` and ``trials.md``: every trial (number, state, objective, parameters, updates reached, wall time, run
  directory); the markdown table best first.
- ``best_profile.yml``: the best trial's parameters as a profile (``extends`` the budget profile the trials used) to
  paste under ``profiles:`` of ``zoo_configs/<algo>.yml``; ``conf/<algo>.yml``: the algorithm's file with that profile
  added, so ``sb3-tap train --conf-dir .../conf --profile tuned`` trains it as it is.
- ``history.png`` (objective per trial, the best so far) and ``importances.png`` (PED-ANOVA parameter importances,
  Optuna's own evaluator, once there are enough finished trials); they need matplotlib (in the ``optuna`` extra).
"""

from __future__ import annotations

import csv
import datetime
import warnings
from pathlib import Path
from typing import Any

from sb3_tap.common.files import write_text_atomically
from sb3_tap.zoo.config import PROFILES_KEY, check_mapping, deep_merge, dump_yaml, load_yaml, yaml_plain
from sb3_tap.zoo.search_space import Dimension, decode_params, sampled_hyperparams


def _state(trial: Any) -> str:
    return str(trial.state.name).lower()


def _duration(trial: Any) -> float | None:
    if trial.datetime_start is None:
        return None
    end = trial.datetime_complete or datetime.datetime.now()
    return round((end - trial.datetime_start).total_seconds(), 1)


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def trial_rows(study: Any, dimensions: list[Dimension]) -> list[dict[str, Any]]:
    """One row per trial of the study, in trial order.

    :param study: an ``optuna.Study``
    :param dimensions: its search space
    """
    rows = []
    for trial in study.get_trials(deepcopy=False):
        params = decode_params(dimensions, trial.params)
        steps = sorted(trial.intermediate_values)
        row: dict[str, Any] = {
            "number": trial.number,
            "state": _state(trial),
            "value": trial.value if trial.value is not None else None,
            **{d.name: params.get(d.name) for d in dimensions},
            "evaluations": len(steps),
            "last_update": steps[-1] if steps else None,
            "last_evaluation": trial.intermediate_values[steps[-1]] if steps else None,
            "duration_s": _duration(trial),
            "run_dir": trial.user_attrs.get("run_dir", ""),
            "note": "; ".join(
                text
                for text in (
                    "base configuration" if trial.user_attrs.get("base") else "",
                    f"resumes trial {trial.user_attrs['resume_of']}" if "resume_of" in trial.user_attrs else "",
                    f"retries trial {trial.system_attrs['failed_trial']}" if "failed_trial" in trial.system_attrs else "",
                )
                if text
            ),
        }
        rows.append(row)
    return rows


def write_trials_csv(rows: list[dict[str, Any]], path: Path) -> None:
    """The trials as CSV.

    :param rows: :func:`trial_rows`
    :param path: destination
    """
    if not rows:
        write_text_atomically(path, "")
        return
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def trials_markdown(rows: list[dict[str, Any]], dimensions: list[Dimension], title: str, header: list[str]) -> str:
    """The trials as a markdown table, best objective first (then pruned trials by their last evaluation).

    :param rows: :func:`trial_rows`
    :param dimensions: the search space
    :param title: heading
    :param header: lines above the table (study, storage, budget, command)
    """

    def rank(row: dict[str, Any]) -> tuple[int, float]:
        if row["value"] is not None:
            return 0, -float(row["value"])
        if row["last_evaluation"] is not None:
            return 1, -float(row["last_evaluation"])
        return 2, float(row["number"])

    names = [d.name for d in dimensions]
    lines = [f"# {title}", "", *header, ""]
    lines.append("| trial | state | objective | " + " | ".join(names) + " | evaluations | last update | wall (s) | note |")
    lines.append("|" + "---|" * (len(names) + 7))
    for row in sorted(rows, key=rank):
        value = _short(row["value"]) if row["value"] is not None else "—"
        if row["value"] is None and row["last_evaluation"] is not None:
            value = f"— (last {row['last_evaluation']:.4g})"
        cells = [str(row["number"]), row["state"], value, *(_short(row[name]) for name in names)]
        cells += [str(row["evaluations"]), _short(row["last_update"] or "—"), _short(row["duration_s"] or "—"), row["note"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def best_profile(
    dimensions: list[Dimension], params: dict[str, Any], fixed: dict[str, Any], extends: str | None
) -> dict[str, Any]:
    """The profile of the best trial: its searched values and the ``-params`` the trials had, on top of ``extends``.

    The budget (``-n``, ``--eval-episodes``, ``--n-evaluations``) is left out: the profile trains with its parent's
    budget, or with ``train``'s own flags.

    :param dimensions: the search space
    :param params: the best trial's stored parameters
    :param fixed: the trials' ``-params`` overrides
    :param extends: the trials' profile (the tuned one extends it)
    """
    values = deep_merge(fixed, sampled_hyperparams(dimensions, decode_params(dimensions, params)))
    profile: dict[str, Any] = {}
    if extends:
        profile["extends"] = extends
    profile["default"] = yaml_plain(values)
    return profile


def write_profile_files(
    folder: Path, algo: str, algo_file: Path, name: str, profile: dict[str, Any], comment: str
) -> tuple[Path, Path]:
    """``best_profile.yml`` (the profile under its name) and ``conf/<algo>.yml`` (the algorithm's file with it added).

    :param folder: the optimisation's output folder
    :param algo: algorithm name
    :param algo_file: the algorithm's YAML file the trials used
    :param name: profile name
    :param profile: :func:`best_profile`
    :param comment: first lines of ``best_profile.yml`` (without ``#``)
    :return: the two paths
    """
    snippet = folder / "best_profile.yml"
    dump_yaml({name: profile}, snippet)
    text = "".join(f"# {line}\n" for line in comment.splitlines()) + snippet.read_text()
    write_text_atomically(snippet, text)
    content = check_mapping(load_yaml(algo_file), str(algo_file))
    profiles = dict(check_mapping(content.get(PROFILES_KEY), f"{algo_file}: {PROFILES_KEY!r}"))
    profiles[name] = profile
    content[PROFILES_KEY] = profiles
    conf = folder / "conf"
    conf.mkdir(parents=True, exist_ok=True)
    dump_yaml(yaml_plain(content), conf / f"{algo}.yml")
    return snippet, conf / f"{algo}.yml"


def write_plots(study: Any, dimensions: list[Dimension], folder: Path) -> list[str]:
    """``history.png`` and ``importances.png``; returns notes on what could not be drawn.

    :param study: an ``optuna.Study``
    :param dimensions: its search space
    :param folder: output folder
    """
    try:
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return ['no plots: matplotlib is not installed (pip install -e ".[optuna]")']
    notes: list[str] = []
    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.value is not None]
    figure, axis = plt.subplots(figsize=(7, 4))
    if complete:
        axis.scatter([t.number for t in complete], [t.value for t in complete], label="objective", color="C0", zorder=3)
        best, line = float("-inf"), []
        for trial in complete:
            best = max(best, float(trial.value))
            line.append((trial.number, best))
        axis.step([n for n, _ in line], [b for _, b in line], where="post", color="C1", label="best so far")
    pruned = [t for t in trials if t.value is None and t.intermediate_values]
    if pruned:
        last = [t.intermediate_values[max(t.intermediate_values)] for t in pruned]
        axis.scatter([t.number for t in pruned], last, marker="x", color="grey", label="pruned / unfinished (last evaluation)")
    axis.set_xlabel("trial")
    axis.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    axis.set_ylabel("objective (normalised score)")
    axis.set_title(f"optimisation history: {study.study_name}")
    axis.legend(loc="lower right", fontsize=8)
    figure.tight_layout()
    figure.savefig(folder / "history.png", dpi=110)
    plt.close(figure)

    import optuna

    importances: dict[str, float] = {}
    if len(complete) < 2 or len(dimensions) < 1:
        notes.append(f"no importances.png: {len(complete)} finished trial(s), at least 2 needed")
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                importances = optuna.importance.get_param_importances(
                    study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
                )
        except Exception as error:  # too few distinct values, a single point, ...
            notes.append(f"no importances.png: {type(error).__name__}: {' '.join(str(error).split())}")
    if importances:
        names = list(importances)[::-1]
        figure, axis = plt.subplots(figsize=(7, 0.5 * len(names) + 1.5))
        axis.barh(names, [importances[name] for name in names], color="C0")
        axis.set_xlabel("importance (PED-ANOVA, normalised)")
        axis.set_title(f"parameter importances: {study.study_name}")
        figure.tight_layout()
        figure.savefig(folder / "importances.png", dpi=110)
        plt.close(figure)
    return notes

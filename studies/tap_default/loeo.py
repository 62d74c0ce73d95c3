"""The issue-36 tables: every arm on every medium dataset, and the leave-one-environment-out choice of a default.

    MINARI_DATASETS_PATH=$PWD/../shared/datasets python studies/tap_default/loeo.py

Reads each arm's finished runs (``sweeps/<arm>.yml``'s ``log_folder``: ``tap/<dataset slug>_seed<S>/result.json``, the
final evaluation's normalised score and its s.e. over episodes) and writes ``results/table.md``:

1. per arm and dataset: the seeds' scores, their mean ± s.e. over seeds, the dataset's own score (the mean normalised
   return of its episodes, as ``sb3-tap evaluate`` prints it), and each seed's margin over it in its own s.e. over
   episodes; a seed not more than 2 of its s.e. above the data counts as "not above" (the target is none);
2. leave one environment out: for each of hopper / halfcheetah / ant, the arm with the best mean score over the other
   two environments' medium datasets (arms missing one of them are not candidates), its score on the left-out one,
   and the best arm there (what choosing on the left-out data itself would have picked), with the regret between them.

Runs that other tables trained with an arm's exact settings count as further seeds of it (:data:`REUSED`): each is
checked against what the arm's sweep file resolves to (any differing setting leaves it out, with the reason printed),
and labelled by its source, since those tables were trained on a CPU with native bfloat16 and this study's own runs on
a float32 one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_tap.common.statistics import format_mean_se, mean_se

ROOT = Path(__file__).resolve().parent
REPO = ROOT.parents[1]
ENVIRONMENTS = {"hopper": "Hopper", "halfcheetah": "HalfCheetah", "ant": "Ant"}
ARMS = ("cpu", "cpu_v1", "seq24", "dropout", "constant_lr", "u5000")
#: the 9-dataset locomotion table whose datasets the second leave-one-environment-out judges on (every one with runs)
ALL_DATASETS_SWEEP = REPO / "zoo_configs" / "sweeps" / "cpu_hopper_halfcheetah_ant.yml"
# arm -> (label prefix, log folder of a sweep that trained the arm's settings): b = bf16 CPU (mixed precision on).
REUSED: dict[str, tuple[tuple[str, str], ...]] = {
    "cpu": (("b", "benchmarks/results/sweeps/cpu_hopper_halfcheetah_ant"),),  # the 9-dataset table's TAP runs
    "cpu_v1": (
        ("b", "benchmarks/results/sweeps/cpu_hopper_halfcheetah"),  # the first cpu table's TAP runs (seeds 0, 1)
        ("b", "studies/tap_score/results/tap_ablations/training/base"),  # the score study's base arm (seed 2)
    ),
    # the score study's one-change arms on hopper medium (studies/tap_score/sweeps/tap_training_ab/cpu_hm_*.yml)
    **{arm: (("b", f"studies/tap_score/results/tap_ablations/training/cpu_hm_{arm}"),) for arm in ARMS[2:]},
}


def dataset_env(dataset: str) -> str:
    return dataset.split("/")[1]


def final_score(path: Path) -> dict[str, float] | None:
    """{score, se} of a run's final evaluation (None before it finished)."""
    final = json.loads(path.read_text()).get("final") or {}
    if final.get("normalized_score") is None:
        return None
    return {"score": float(final["normalized_score"]), "se": float(final.get("normalized_score_se") or 0.0)}


def reused_runs(arm: str, sweep_file: Path, datasets: list[Any] | None = None) -> dict[str, dict[str, dict[str, float]]]:
    """dataset id -> label -> {score, se} of the runs :data:`REUSED` lends the arm, each checked to have its settings.

    :param datasets: other datasets than the sweep file's (its ``datasets`` entries' syntax), with the arm's settings
    """
    from sb3_tap.zoo.settings_diff import setting_differences
    from sb3_tap.zoo.sweep import load_sweep, parse_sweep, resolve_run

    if datasets is None:
        sweep = load_sweep(sweep_file)
    else:  # the same arm on other datasets: its sweep file's mapping with another dataset list
        spec = yaml.safe_load(sweep_file.read_text())
        sweep = parse_sweep({**spec, "datasets": datasets}, str(sweep_file), default_name=sweep_file.stem)
    runs: dict[str, dict[str, dict[str, float]]] = {}
    for prefix, folder in REUSED.get(arm, ()):
        for run in {(tuple(r.dataset.ids), r.algo): r for r in sweep.runs}.values():
            dataset = "+".join(run.dataset.ids)
            slug = run.run_dir.name.rsplit("_seed", 1)[0]
            current = resolve_run(run, str(REPO / "zoo_configs"))[0]
            for path in sorted((REPO / folder / run.algo).glob(f"{slug}_seed*/result.json")):
                score = final_score(path)
                if score is None:
                    continue
                saved = yaml.safe_load((path.parent / "config.yml").read_text())
                differences = setting_differences(saved, current, run.algo)
                if differences:
                    print(f"[loeo] {arm}: {path.parent.relative_to(REPO)} left out (differs in {', '.join(differences)})")
                    continue
                runs.setdefault(dataset, {})[prefix + path.parent.name.rsplit("_seed", 1)[1]] = score
    return runs


def arm_runs(arm: str) -> dict[str, dict[str, dict[str, float]]]:
    """dataset id -> seed label -> {score, se} of the arm's finished runs: its own (label: the seed) and reused ones."""
    sweep_file = ROOT / "sweeps" / f"{arm}.yml"
    sweep = yaml.safe_load(sweep_file.read_text())
    folder = REPO / sweep["log_folder"] / "tap"
    runs: dict[str, dict[str, dict[str, float]]] = {}
    for dataset in sweep["datasets"]:
        slug = dataset.replace("/", "-")
        for path in sorted(folder.glob(f"{slug}_seed*/result.json")):
            score = final_score(path)
            if score is not None:
                runs.setdefault(dataset, {})[path.parent.name.rsplit("_seed", 1)[1]] = score
    for dataset, labelled in reused_runs(arm, sweep_file).items():
        runs.setdefault(dataset, {}).update(labelled)
    return runs


def dataset_scores(datasets: list[str]) -> dict[str, float | None]:
    """The datasets' own normalised scores (None where the dataset is not under MINARI_DATASETS_PATH)."""
    from sb3_tap.data import load_episodes, normalize_returns, reference_scores, resolve_datasets

    scores: dict[str, float | None] = {}
    for dataset in datasets:
        try:
            loaded = resolve_datasets(dataset)
            episodes = load_episodes(loaded)
            scores[dataset] = float(np.mean(normalize_returns(episodes.episode_returns(), reference_scores(loaded))))
        except Exception as error:  # a missing dataset leaves its column empty, with the reason
            print(f"[loeo] {dataset}: no dataset score ({type(error).__name__}: {error})")
            scores[dataset] = None
    return scores


def leave_one_environment_out(datasets: list[str], means: dict[str, dict[str, float]]) -> list[str]:
    """Table rows: for each environment left out, the arm chosen on the others' datasets against the best one there."""
    lines = []
    for left_out in ENVIRONMENTS:
        held = [d for d in datasets if dataset_env(d) == left_out]
        train = [d for d in datasets if dataset_env(d) != left_out]
        candidates = {arm: m for arm, m in means.items() if train and all(d in m for d in train)}
        judged = {arm: m for arm, m in means.items() if held and all(d in m for d in held)}
        if not candidates or not judged:
            lines.append(f"| {ENVIRONMENTS[left_out]} | (missing runs) | | | | |")
            continue
        chosen = max(candidates, key=lambda arm: float(np.mean([candidates[arm][d] for d in train])))
        best = max(judged, key=lambda arm: float(np.mean([judged[arm][d] for d in held])))
        best_score = float(np.mean([judged[best][d] for d in held]))
        if chosen in judged:
            chosen_score = float(np.mean([judged[chosen][d] for d in held]))
            lines.append(
                f"| {ENVIRONMENTS[left_out]} | {chosen} | {chosen_score:.1f} | {best} | {best_score:.1f} | "
                f"{best_score - chosen_score:.1f} |"
            )
        else:
            lines.append(f"| {ENVIRONMENTS[left_out]} | {chosen} | (not run there) | {best} | {best_score:.1f} | |")
    return lines


def every_dataset_section() -> list[str]:
    """The arms on every locomotion dataset of the 9-dataset table where runs with their settings exist (this study's
    and :data:`REUSED`'s), and leave one environment out on the datasets every compared arm has (common support)."""
    entries = yaml.safe_load(ALL_DATASETS_SWEEP.read_text())["datasets"]
    runs: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for arm in ARMS:
        own = arm_runs(arm)
        for dataset, labelled in reused_runs(arm, ROOT / "sweeps" / f"{arm}.yml", entries).items():
            own.setdefault(dataset, {}).update(labelled)
        runs[arm] = own
    datasets = list(dict.fromkeys(d for arm in runs.values() for d in arm))
    datasets.sort(key=lambda d: list(ENVIRONMENTS).index(dataset_env(d)))
    # an arm enters the comparison only with runs on at least one dataset of every environment
    arms = [arm for arm in ARMS if {dataset_env(d) for d in runs[arm]} == set(ENVIRONMENTS)]
    common = [d for d in datasets if all(d in runs[arm] for arm in arms)]
    means = {arm: {d: float(np.mean([r["score"] for r in runs[arm][d].values()])) for d in common} for arm in arms}
    lines = [
        "",
        "## Beyond the medium datasets",
        "",
        f"Every dataset of the 9-dataset locomotion table (`{ALL_DATASETS_SWEEP.relative_to(REPO)}`) on which an arm has "
        "runs with its exact settings (its own and loeo.REUSED's: mean over seeds ± s.e. over seeds, seeds in brackets; "
        "— none). Arms with runs in every environment: " + ", ".join(arms) + ". The leave-one-environment-out below "
        "chooses and judges on the datasets all of them have (marked *): an arm's mean there is over every such "
        "dataset of an environment, not only its medium one.",
        "",
        "| dataset | " + " | ".join(arms) + " |",
        "|---|" + "---|" * len(arms),
    ]
    for dataset in datasets:
        cells = []
        for arm in arms:
            seeds = runs[arm].get(dataset)
            cells.append(format_mean_se([r["score"] for r in seeds.values()]) + f" ({len(seeds)})" if seeds else "—")
        name = dataset.replace("sb3tap/", "") + (" *" if dataset in common else "")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    pooled = [f"{np.mean(list(means[arm].values())):.1f}" for arm in arms]
    lines += [
        "| **mean over the * datasets** | " + " | ".join(pooled) + " |",
        "",
        "| left out | chosen on the others | its score there | best arm there | its score | regret |",
        "|---|---|---|---|---|---|",
    ]
    return lines + leave_one_environment_out(common, means)


def main() -> None:
    runs = {arm: arm_runs(arm) for arm in ARMS}
    datasets = sorted({d for arm in runs.values() for d in arm}, key=lambda d: list(ENVIRONMENTS).index(dataset_env(d)))
    data = dataset_scores(datasets)
    lines = [
        "# Issue 36: the candidate defaults on the medium datasets (`python studies/tap_default/loeo.py`)",
        "",
        "Final evaluation of each run (10 episodes, env seeds from seed + 10000). Seeds: each seed's score ± its s.e. "
        "over episodes, and in brackets its margin over the dataset's own score in that s.e. A seed labelled bN is seed "
        "N of a run another table trained with the arm's exact settings on a CPU with native bfloat16 (loeo.REUSED); "
        "plain N: this study's run, on the float32 AMD EPYC. Mean: over seeds ± its s.e. over seeds, and in brackets "
        "its margin over the data in that s.e. (the issue's target: > 2 on every medium dataset, 3 seeds). At the data: "
        "seeds whose score is not above the data's by more than their own s.e. (`sb3-tap evaluate`'s flag; the "
        "target: none); not 2 s.e. above: the stricter count of seeds not above it by 2 of their s.e.",
        "",
        "| arm | dataset | data | seeds | mean (margin) | at the data | not 2 s.e. above |",
        "|---|---|---|---|---|---|---|",
    ]
    means: dict[str, dict[str, float]] = {}
    for arm in ARMS:
        for dataset in datasets:
            seeds = runs[arm].get(dataset, {})
            if not seeds:
                continue
            own = data.get(dataset)
            cells, at_data, below_two = [], 0, 0
            for seed, run in sorted(seeds.items()):
                margin = (run["score"] - own) / max(run["se"], 1e-9) if own is not None else float("nan")
                at_data += bool(margin <= 1.0)
                below_two += bool(margin <= 2.0)
                cells.append(f"{seed}: {run['score']:.1f} ± {run['se']:.1f} ({margin:+.1f})")
            scores = [run["score"] for run in seeds.values()]
            mean, se = mean_se(scores)
            means.setdefault(arm, {})[dataset] = mean
            own_text = f"{own:.1f}" if own is not None else "?"
            mean_text = format_mean_se(scores)
            if own is not None and se is not None:
                mean_text += f" ({(mean - own) / max(se, 1e-9):+.1f})"
            lines.append(f"| {arm} | {dataset} | {own_text} | {'; '.join(cells)} | {mean_text} | {at_data} | {below_two} |")
    lines += [
        "",
        "## Leave one environment out",
        "",
        "Chosen: the arm with the best mean over the other environments' medium datasets (mean over seeds per dataset, "
        "then over datasets); candidates: arms with a finished seed on each of them.",
        "",
        "| left out | chosen on the others | its score there | best arm there | its score | regret |",
        "|---|---|---|---|---|---|",
    ]
    lines += leave_one_environment_out(datasets, means)
    lines += every_dataset_section()
    text = "\n".join(lines) + "\n"
    out = ROOT / "results" / "table.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    if "MINARI_DATASETS_PATH" not in os.environ:
        print("[loeo] MINARI_DATASETS_PATH is not set: the datasets' own scores need it")


if __name__ == "__main__":
    main()

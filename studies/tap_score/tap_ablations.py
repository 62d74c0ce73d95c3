"""TAP's planning ablations on trained runs: every run under every setting, on the same episodes, one table per A/B.

    MINARI_DATASETS_PATH=../shared/datasets python studies/tap_score/tap_ablations.py \
        --name ood_threshold --runs studies/tap_score/results/tap_ablations/models/* \
        ood_threshold:cumulative ood_threshold:horizon ood_threshold:entropy

Each (run, setting) cell is ``--episodes`` episodes, episode i on its own env reset with seed ``--seed + i``, so every
setting and every run meets the same starts; the setting is applied with ``TAP.set_planning`` (``default``: the run's
own settings; the pseudo-setting ``checkpoint:N`` plans with the run's checkpoint at update N,
``rl_model_N_steps.zip``, instead of its final model, with the run's own planning settings). A cell is one call of
the package's evaluation (:func:`sb3_tap.zoo.evaluate.evaluate`, as ``sb3-tap evaluate``: one env per episode,
deterministic actions), so a cell here and an ``sb3-tap evaluate --seed S --episodes N`` of the same model and
settings see the same episodes.

Reports go to ``OUT/NAME/reports/<run>/<setting>.json`` (a cell whose report exists is skipped, so an interrupted
study resumes) and the table to ``OUT/NAME/table.md`` after each cell: per dataset, the mean +- s.e. over all
episodes of all runs of that dataset, and each run's mean.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.common.statistics import format_mean_se


def setting_name(setting: str) -> str:
    """File-name form of a setting: ``ood_threshold:horizon,beam_width:8`` -> ``ood_threshold-horizon_beam_width-8``."""
    return re.sub(r"[^A-Za-z0-9_.+-]", "-", setting.replace(":", "-").replace(",", "_"))


def run_cell(run_path: Path, planning: dict[str, Any], episodes: int, seed: int) -> dict[str, Any]:
    """Episodes of one run under one planning setting (see the module docstring), through the package's evaluation
    (:func:`sb3_tap.zoo.evaluate.evaluate`: one env per episode, env i reset with ``seed + i``, deterministic)."""
    import tempfile

    from sb3_tap.zoo.evaluate import evaluate
    from sb3_tap.zoo.runs import RunDir

    run = RunDir(run_path).require_run()
    planning = dict(planning)
    checkpoint = planning.pop("checkpoint", None)
    with tempfile.TemporaryDirectory() as folder:
        report = evaluate(
            str(run_path),
            episodes=episodes,
            n_envs=episodes,
            deterministic=True,
            which=f"checkpoint-{checkpoint}" if checkpoint is not None else "final",
            seed=seed,
            progress_bar=False,
            planning=planning,
            output=str(Path(folder) / "report.json"),
            allow_pickle=True,  # the study's own run directories, some saved before the JSON model format existed
        )
    return {
        "run": str(run_path),
        "datasets": report["datasets"],
        "seed": int(run.args().get("seed", -1)),
        "num_timesteps": report["num_timesteps"],
        "planning": planning,
        "env_seeds": [seed, seed + episodes - 1],
        "returns": report["returns"],
        "lengths": report["lengths"],
        "normalized_scores": report["normalized_scores"],
        "latency_ms_per_env_median": report["latency_ms"]["per_env_median"],
        "wall_s": report["wall_s"],
    }


def table(name: str, settings: list[str], reports: dict[tuple[str, str], dict[str, Any]], command: str) -> str:
    """The markdown table of the reports: settings x datasets, pooled over each dataset's runs."""
    by_dataset: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for (_, setting), report in sorted(reports.items()):
        by_dataset[" + ".join(report["datasets"])][setting].append(report)
    datasets = sorted(by_dataset)
    lines = [
        f"# TAP planning ablation: {name}",
        "",
        "Normalised score (D4RL x100), mean ± s.e. over all episodes of all trained runs of the dataset (runs x episodes",
        "in brackets); each run's own mean below. Same env seeds for every setting and run. Commands (their processes",
        "filled the table side by side; rerunning one skips the finished cells):",
        "",
        *(f"    {line}" for line in command.splitlines()),
        "",
        "| setting | " + " | ".join(datasets) + " | mean over datasets |",
        "|---|" + "---|" * (len(datasets) + 1),
    ]
    for setting in settings:
        cells, means = [], []
        for dataset in datasets:
            group = by_dataset[dataset].get(setting, [])
            scores = [s for report in group for s in report["normalized_scores"]]
            if scores:
                cells.append(f"{format_mean_se(scores)} ({len(group)}x{len(group[0]['normalized_scores'])})")
                means.append(float(np.mean(scores)))
            else:
                cells.append("—")
        complete = len(means) == len(datasets)
        overall = f"{np.mean(means):.1f}" if complete else "—"
        lines.append(f"| {setting} | " + " | ".join(cells) + f" | {overall} |")
    lines += [
        "",
        f"Paired differences to `{settings[0]}` (the same run and env seed in both arms), mean ± s.e. over the pairs:",
        "",
        "| setting | " + " | ".join(datasets) + " |",
        "|---|" + "---|" * len(datasets),
    ]
    for setting in settings[1:]:
        cells = []
        for dataset in datasets:
            base = {r["run"]: r["normalized_scores"] for r in by_dataset[dataset].get(settings[0], [])}
            pairs = [
                b - a
                for report in by_dataset[dataset].get(setting, [])
                if report["run"] in base
                for a, b in zip(base[report["run"]], report["normalized_scores"], strict=True)
            ]
            cells.append(f"{format_mean_se(pairs)} ({len(pairs)})" if pairs else "—")
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
    lines += ["", "Per run (seed: mean score; latency per env in ms; wall in s):", ""]
    lines += ["| setting | " + " | ".join(datasets) + " |", "|---|" + "---|" * len(datasets)]
    for setting in settings:
        cells = []
        for dataset in datasets:
            group = sorted(by_dataset[dataset].get(setting, []), key=lambda r: r["seed"])
            cells.append(
                "; ".join(
                    f"s{r['seed']}: {np.mean(r['normalized_scores']):.1f} "
                    f"({r['latency_ms_per_env_median']:.0f} ms, {r['wall_s']:.0f} s)"
                    for r in group
                )
                or "—"
            )
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table(out: Path, name: str, settings: list[str], command: str) -> None:
    """Rebuild ``OUT/table.md`` from every report on disk (several processes may fill one study side by side)."""
    reports = {}
    for path in sorted((out / "reports").glob("*/*.json")):
        report = json.loads(path.read_text())
        reports[(path.parent.name, report["setting"])] = report
    known = settings + sorted({setting for _, setting in reports} - set(settings))
    tmp = out / f"table.md.{os.getpid()}.tmp"
    tmp.write_text(table(name, known, reports, command))
    tmp.replace(out / "table.md")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("settings", nargs="+", help="'default' or key:value[,key:value...] per arm")
    parser.add_argument("--name", required=True, help="the A/B's name (its folder under --out)")
    parser.add_argument("--runs", nargs="+", required=True, help="trained TAP run directories")
    parser.add_argument("--out", default="studies/tap_score/results/tap_ablations")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="env seed of the first episode (episode i: seed + i)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--report-only", action="store_true", help="only rebuild table.md from the reports on disk")
    args = parser.parse_args()
    if not os.environ.get("MINARI_DATASETS_PATH"):
        parser.error("set MINARI_DATASETS_PATH (e.g. ../shared/datasets)")
    import torch

    from sb3_tap.zoo.config import parse_params

    torch.set_num_threads(args.threads)
    out = Path(args.out) / args.name
    command = " ".join(
        [
            "python studies/tap_score/tap_ablations.py",
            f"--name {args.name} --runs",
            *args.runs,
            f"--episodes {args.episodes} --seed {args.seed}",
            *args.settings,
        ]
    )
    out.mkdir(parents=True, exist_ok=True)
    commands_file = out / "commands.txt"
    known = commands_file.read_text().splitlines() if commands_file.is_file() else []
    if command not in known and not args.report_only:
        commands_file.write_text("\n".join([*known, command]) + "\n")
    command = commands_file.read_text().strip()
    if args.report_only:
        write_table(out, args.name, args.settings, command)
        print((out / "table.md").read_text())
        return
    runs = [Path(p) for p in args.runs]
    names = [run.name for run in runs]
    if len(set(names)) != len(names):  # reports are filed under the run directory's name
        parser.error(f"--runs: expected run directories with distinct names, got {names}")
    # settings in the outer loop: every arm gets all runs before the next arm starts (a partial study stays balanced)
    for setting in args.settings:
        planning = {} if setting == "default" else parse_params(setting.split(","), option="setting")
        for run in runs:
            path = out / "reports" / run.name / f"{setting_name(setting)}.json"
            if not path.is_file():
                print(f"{run.name}: {setting} ...", flush=True)
                report = run_cell(run, planning, args.episodes, args.seed)
                report["setting"] = setting
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps(report, indent=1))
                tmp.replace(path)
                print(f"  {np.mean(report['normalized_scores']):.1f} in {report['wall_s']:.0f} s", flush=True)
            write_table(out, args.name, args.settings, command)
    print((out / "table.md").read_text())


if __name__ == "__main__":
    main()

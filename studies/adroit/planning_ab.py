"""Planning A/B on trained TAP runs through ``sb3-tap evaluate``: every run under every setting on the same env seeds.

    MINARI_DATASETS_PATH=$PWD/../shared/datasets python studies/adroit/planning_ab.py --name pen_ood_strength \
        --runs benchmarks/results/sweeps/cpu_adroit/tap/sb3tap-pen-expert-v0_seed0 \
               benchmarks/results/sweeps/cpu_adroit/tap/sb3tap-pen-medium-replay-v0_seed0 \
        --episodes 15 --seed 0 default prob_threshold:0.1 prob_threshold:0.2

Each (run, setting) cell is one :func:`sb3_tap.zoo.evaluate.evaluate` call (the run's final model, deterministic,
env i reset with seed + i) whose report goes to ``results/<name>/<run name>/<setting>.json``; a cell whose report
exists is skipped, so the command resumes (``--out`` puts the A/B's folder elsewhere, e.g. beside another study).
``results/<name>/table.md`` then gives, per dataset, each setting's score and success rate pooled over its runs'
episodes, and the paired difference to ``default`` (the same run and env seed in both arms), mean ± s.e. over the
pairs. The env seeds from 0 are not the sweep's (seed + 10000): an A/B here does
not reuse the episodes that the sweep's table reports.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent


def parse_setting(text: str) -> dict[str, Any]:
    """'default' -> {}; 'key:value[,key:value]' -> planning settings (values parsed as YAML scalars)."""
    import yaml

    if text == "default":
        return {}
    setting = {}
    for item in text.split(","):
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise SystemExit(f"a setting is 'default' or key:value[,key:value...]; given {text!r}")
        setting[key] = yaml.safe_load(value)
    return setting


def table(name: str, settings: list[str], reports: dict[tuple[str, str], dict[str, Any]], command: str) -> str:
    """Settings x datasets: pooled score and success, and the paired difference to default."""
    from sb3_tap.common.statistics import format_mean_se, mean_se

    datasets = sorted({" + ".join(r["datasets"]) for r in reports.values()})
    runs = sorted({run for run, _ in reports})
    lines = [
        f"# Planning A/B: {name}",
        "",
        f"Command: `{command}`",
        "",
        "Normalised score (D4RL x100) and success rate (%), mean ± s.e. over all episodes of the dataset's runs (runs x "
        "episodes in brackets); paired difference: the same run and env seed under the setting and under default, mean "
        "± s.e. over the pairs. Final models, deterministic actions.",
        "",
        "| setting | " + " | ".join(datasets) + " |",
        "|---|" + "---|" * len(datasets),
    ]
    paired: list[str] = []
    for setting in settings:
        cells, diffs = [], []
        for dataset in datasets:
            chosen = [run for run in runs if (run, setting) in reports]
            chosen = [run for run in chosen if " + ".join(reports[(run, setting)]["datasets"]) == dataset]
            if not chosen:
                cells.append("")
                diffs.append("")
                continue
            scores = [s for run in chosen for s in reports[(run, setting)]["normalized_scores"]]
            cell = f"{format_mean_se(scores)} ({len(chosen)}x{len(scores) // len(chosen)})"
            successes = [float(s) for run in chosen for s in reports[(run, setting)].get("successes") or []]
            if successes:
                cell += f"; success {format_mean_se(100 * np.asarray(successes), digits=0)}%"
            cells.append(cell)
            pairs: list[float] = []
            for run in chosen:
                base = reports.get((run, "default"))
                if base is not None and setting != "default":
                    pairs += list(np.subtract(reports[(run, setting)]["normalized_scores"], base["normalized_scores"]))
            if pairs:
                d_mean, d_se = mean_se(pairs)
                diffs.append(f"{d_mean:+.1f}" + (f" ± {d_se:.1f}" if d_se is not None else "") + f" ({len(pairs)})")
            else:
                diffs.append("")
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
        if setting != "default":
            paired.append(f"| {setting} | " + " | ".join(diffs) + " |")
    if paired:
        lines += ["", "Paired difference to default:", "", "| setting | " + " | ".join(datasets) + " |"]
        lines += ["|---|" + "---|" * len(datasets), *paired]
    lines += ["", "Per run (mean score; median decision time per env, ms; wall s):", ""]
    for (run, setting), r in sorted(reports.items()):
        score = r["normalized_score"]["mean"]
        lines.append(f"- {run} / {setting}: {score:.1f} ({r['latency_ms']['per_env_median']:.0f} ms, {r['wall_s']:.0f} s)")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("settings", nargs="+", help="'default' or key:value[,key:value...] per arm")
    parser.add_argument("--name", required=True, help="the A/B's name (its folder under results/)")
    parser.add_argument("--runs", nargs="+", required=True, help="trained TAP run directories")
    parser.add_argument("--episodes", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0, help="env seed of the first episode (episode i: seed + i)")
    parser.add_argument("--n-envs", type=int, default=None, help="envs side by side (default: one per episode)")
    parser.add_argument("--out", type=Path, default=ROOT / "results", help="folder of the A/B folders")
    parser.add_argument("--report-only", action="store_true", help="only rebuild table.md from the reports on disk")
    args = parser.parse_args()
    if "default" not in args.settings:
        raise SystemExit(f"the settings must include 'default' (the paired differences' base); given {args.settings}")
    planned = {setting: parse_setting(setting) for setting in args.settings}
    out = args.out / args.name
    reports: dict[tuple[str, str], dict[str, Any]] = {}
    for run_path in map(Path, args.runs):
        for setting, planning in planned.items():
            report_file = out / run_path.name / f"{setting.replace(':', '=').replace(',', '+')}.json"
            if not report_file.is_file() and not args.report_only:
                from sb3_tap.zoo.evaluate import evaluate

                print(f"[planning_ab] {run_path.name} / {setting}", flush=True)
                report_file.parent.mkdir(parents=True, exist_ok=True)
                evaluate(
                    str(run_path),
                    episodes=args.episodes,
                    n_envs=args.n_envs or args.episodes,
                    deterministic=True,
                    seed=args.seed,
                    progress_bar=False,
                    planning=planning,
                    output=str(report_file),
                    allow_pickle=True,  # the project's own run directories
                )
            if report_file.is_file():
                reports[(run_path.name, setting)] = json.loads(report_file.read_text())
    command = "python studies/adroit/planning_ab.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    text = table(args.name, args.settings, reports, command)
    (out / "table.md").parent.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

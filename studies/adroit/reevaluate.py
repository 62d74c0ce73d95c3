"""Every finished run of a sweep evaluated again on more episodes, the same env seeds for every algorithm and seed.

    MINARI_DATASETS_PATH=$PWD/../shared/datasets python studies/adroit/reevaluate.py \
        zoo_configs/sweeps/cpu_adroit.yml --episodes 50 [-f LOG_FOLDER]

Why: a pen episode either succeeds (normalised score ~810) or not (~50), so a 10-episode mean is a coin count. The
sweep's own final evaluation (10 episodes) gives s.e. of 40-90 points on pen, and one TAP model scored 50.4 there (0
successes) and 244.9 on 15 other episodes (4 successes). This script keeps the sweep's table as it is and writes a
second one from ``--episodes`` episodes per final model on env seeds ``--seed`` .. ``--seed + episodes - 1`` (the
package's evaluation defaults, not the sweep's seed + 10000): each run's report goes to its run directory (``sb3-tap
evaluate``'s file name), a copy to ``<out>/<sweep name>_<N>ep/<algo>/<run name>.json``, and the table to
``<out>/<sweep name>_<N>ep/table.md`` (``--out``: this study's ``results/`` unless given). Runs whose report exists
are skipped: the command resumes.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent


def table(sweep_name: str, episodes: int, seed: int, reports: dict[tuple[str, str, int], dict[str, Any]], command: str) -> str:
    """Datasets x algorithms: the mean over seeds of each run's mean (s.e. over seeds; over episodes for one seed)."""
    from sb3_tap.common.statistics import mean_se
    from sb3_tap.zoo.registry import display_name

    algos = list(dict.fromkeys(algo for algo, _, _ in reports))
    datasets = list(dict.fromkeys(dataset for _, dataset, _ in reports))
    cells: dict[tuple[str, str], dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for (algo, dataset, _), report in reports.items():
        cells[(algo, dataset)]["scores"].append(report["normalized_score"]["mean"])
        cells[(algo, dataset)]["episode_se"].append(report["normalized_score"]["se"])
        if report.get("successes") is not None:
            cells[(algo, dataset)]["success"].append(float(np.mean(report["successes"])))
    lines = [
        f"# {sweep_name}: every final model on {episodes} episodes (`studies/adroit/reevaluate.py`)",
        "",
        f"Command: `{command}`",
        "",
        f"Normalised score (D4RL x100) of each run's final model on {episodes} episodes "
        f"(env seeds {seed}..{seed + episodes - 1}, "
        "the same for every algorithm and seed; deterministic actions), then the mean over seeds ± its s.e. over seeds "
        "(one seed: ± its s.e. over episodes, marked e); success rate (%) likewise; seeds in brackets.",
        "",
        "| Dataset | " + " | ".join(display_name(algo) for algo in algos) + " |",
        "|---|" + "---|" * len(algos),
    ]
    for dataset in datasets:
        row = []
        for algo in algos:
            cell = cells.get((algo, dataset))
            if not cell:
                row.append("—")
                continue
            mean, se = mean_se(cell["scores"])
            se_text = f"{se:.1f}" if se is not None else f"{cell['episode_se'][0]:.1f}e"
            text = f"{mean:.1f} ± {se_text} ({len(cell['scores'])})"
            if cell["success"]:
                rate, rate_se = mean_se(cell["success"])
                text += f"; {100 * rate:.0f}%" + (f" ± {100 * rate_se:.0f}" if rate_se is not None else "")
            row.append(text)
        lines.append(f"| {dataset} | " + " | ".join(row) + " |")
    means = []
    for algo in algos:
        per_dataset = [float(np.mean(cells[(algo, d)]["scores"])) for d in datasets if cells.get((algo, d))]
        complete = len(per_dataset) == len(datasets)
        means.append(f"{np.mean(per_dataset):.1f}" + ("" if complete else f" ({len(per_dataset)}/{len(datasets)})"))
    lines.append("| **Mean** | " + " | ".join(means) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweep", help="the sweep YAML file")
    parser.add_argument("-f", "--log-folder", default=None, help="the sweep's run folder (default: its log_folder)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0, help="env seed of the first episode (episode i: seed + i)")
    parser.add_argument("--n-envs", type=int, default=None, help="envs side by side (default: one per episode)")
    parser.add_argument("--report-only", action="store_true", help="only rebuild the table from the copies on disk")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results", help="folder of the <sweep name>_<N>ep folder (default: this study's)"
    )
    args = parser.parse_args()

    from sb3_tap.zoo.runs import RunDir
    from sb3_tap.zoo.sweep import load_sweep

    sweep = load_sweep(args.sweep, args.log_folder)
    out = args.out / f"{sweep.name}_{args.episodes}ep"
    n_envs = args.n_envs or args.episodes
    reports: dict[tuple[str, str, int], dict[str, Any]] = {}
    missing: list[str] = []
    for run in sweep.runs:
        dataset = "+".join(run.dataset.ids)
        copy = out / run.algo / f"{run.run_dir.name}.json"
        if not copy.is_file() and not args.report_only and RunDir(run.run_dir).is_complete():
            report_file = run.run_dir / f"evaluation_final_seed{args.seed}_{args.episodes}ep_{n_envs}envs.json"
            if not report_file.is_file() and not RunDir(run.run_dir).final_model().is_file():
                # Model files are not committed: a run finished on another machine has its result but no model here.
                missing.append(str(run.run_dir))
                continue
            if not report_file.is_file():
                from sb3_tap.zoo.evaluate import evaluate

                print(f"[reevaluate] {run.algo} {run.run_dir.name}", flush=True)
                evaluate(
                    str(run.run_dir),
                    episodes=args.episodes,
                    n_envs=n_envs,
                    seed=args.seed,
                    progress_bar=False,
                    output=str(report_file),
                    allow_pickle=True,  # the project's own run directories
                )
            copy.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(report_file, copy)
        if copy.is_file():
            reports[(run.algo, dataset, run.seed)] = json.loads(copy.read_text())
    for run_dir in missing:
        print(f"[reevaluate] skipped {run_dir}: finished, but its model file is not on this machine (rerun the run)")
    if not reports:
        raise SystemExit(f"no finished run of {args.sweep} under {sweep.log_folder} (nor copies under {out})")
    command = "python studies/adroit/reevaluate.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    text = table(sweep.name, args.episodes, args.seed, reports, command)
    (out / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()

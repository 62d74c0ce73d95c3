"""Benchmark of the offline baselines (BC, TD3+BC, IQL, CQL) on the shared D4RL-style Hopper datasets, on a CPU budget.

Every (dataset, algorithm) run trains for a fixed number of gradient steps, then evaluates the deterministic policy for
``--eval-episodes`` episodes on the environment recovered from the dataset, reporting the D4RL normalised score
(``sb3_tap.data.normalized_score``, mean +- standard error over episodes). Runs execute sequentially in one process; each
finished run is appended to ``baselines.csv`` (and its last training metrics to ``baselines.jsonl``), and runs already in
the CSV are skipped, so an interrupted benchmark resumes where it stopped. ``baselines.md`` is rewritten from the CSV
after every run.

Usage (from the project root, one thread: on a few shared cores OpenMP threads spinning against other processes make
training up to 100x slower)::

    MINARI_DATASETS_PATH=/work/shared/datasets nohup python benchmarks/baselines.py > benchmarks/results/baselines.log 2>&1 &
    python benchmarks/baselines.py --calibrate   # updates/s of each algorithm, to size the budget

The budget (``STEPS``) was sized from a calibration on the 2 shared cores so that all eight runs fit in about 20 minutes:
CQL evaluates its critics on 31 actions per state and runs about 6x slower than IQL even with bfloat16 autocast, so it
gets fewer steps. All budgets are far below the papers' 1M steps; the scores are those of short training runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from machine import cpu_model, load_average  # benchmarks/machine.py: the script's folder is on sys.path
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_tap.baselines import BC, CQL, IQL, TD3BC
from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.common.statistics import standard_error
from sb3_tap.data import normalized_score

RESULTS = Path(__file__).resolve().parent / "results"
DATASETS = ("sb3tap/hopper/medium-replay-v0", "sb3tap/hopper/medium-v0")
ALGORITHMS: dict[str, type[OfflineAlgorithm]] = {"BC": BC, "TD3BC": TD3BC, "IQL": IQL, "CQL": CQL}
# Gradient steps per run (batch 256): sized from --calibrate so that the 8 runs take ~20 minutes on 2 busy cores.
STEPS = {"BC": 10_000, "TD3BC": 10_000, "IQL": 10_000, "CQL": 4_000}
# Paper defaults; the only benchmark-specific choices are IQL's locomotion reward scaling (the paper's, for these
# datasets) and bfloat16 autocast for CQL (1.8x faster here; critic and actor output layers stay float32).
CONFIGS: dict[str, dict[str, Any]] = {
    "BC": {},
    "TD3BC": {},
    "IQL": {"reward_scaling": "locomotion"},
    "CQL": {"mixed_precision": True},
}
NOTES_MARKER = "<!-- notes: kept when the tables above are regenerated -->"
FIELDS = [
    "dataset",
    "algorithm",
    "gradient_steps",
    "batch_size",
    "train_wall_s",
    "updates_per_s",
    "eval_episodes",
    "return_mean",
    "return_se",
    "score_mean",
    "score_se",
    "eval_wall_s",
    "mixed_precision",
    "seed",
    "torch_threads",
    "finished_at",
]


def machine_line(threads: int) -> str:
    """CPU model, cores, load and library versions, for the results table."""
    return (
        f"{cpu_model(platform.processor() or 'unknown CPU')}, {os.cpu_count()} cores shared with other jobs (1-min load "
        f"{load_average():.1f} at write time), "
        f"torch {torch.__version__} with {threads} intra-op thread(s), Python {platform.python_version()}"
    )


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def append_row(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    with path.open("a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=FIELDS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def write_markdown(rows: list[dict[str, str]], path: Path, threads: int) -> None:
    """The results table, one line per run, plus the machine line."""
    lines = [
        "# Offline baselines on the shared Hopper datasets (CPU budget)",
        "",
        f"Machine: {machine_line(threads)}.",
        "",
        "Each run: the listed gradient steps at batch 256, then the deterministic policy on the recovered Hopper-v5 env; "
        "score = D4RL normalised score (100 x (return - random) / (expert - random)), mean +- standard error over episodes. "
        "Produced by `benchmarks/baselines.py` (one seed, short budgets: the papers train for 1M steps).",
        "",
        "| dataset | algorithm | gradient steps | batch | train wall (s) | updates/s | episodes | return | score |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['dataset']} | {row['algorithm']} | {int(row['gradient_steps']):,} | {row['batch_size']} | "
            f"{float(row['train_wall_s']):.0f} | {float(row['updates_per_s']):.1f} | {row['eval_episodes']} | "
            f"{float(row['return_mean']):.0f} +- {float(row['return_se']):.0f} | "
            f"{float(row['score_mean']):.1f} +- {float(row['score_se']):.1f} |"
        )
    total = sum(float(row["train_wall_s"]) + float(row["eval_wall_s"]) for row in rows)
    lines += ["", f"Total wall time of these runs (training + evaluation): {total / 60:.1f} min.", ""]
    curve = read_rows(path.parent / "baselines_curve.csv")
    if curve:
        lines += [
            "## Learning curve (`--curve`: one run, evaluated during training)",
            "",
            "| dataset | algorithm | gradient steps | wall (s) | return | score |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {row['dataset']} | {row['algorithm']} | {int(row['gradient_steps']):,} | {float(row['wall_s']):.0f} | "
            f"{float(row['return_mean']):.0f} | {float(row['score_mean']):.1f} +- {float(row['score_se']):.1f} |"
            for row in curve
        ]
        lines.append("")
    # Hand-written notes below the marker survive a regeneration of the tables.
    notes = path.read_text().split(NOTES_MARKER, 1)[1] if path.exists() and NOTES_MARKER in path.read_text() else "\n"
    path.write_text("\n".join(lines) + "\n" + NOTES_MARKER + notes)


def last_metrics(log_dir: Path) -> dict[str, float]:
    """The last dump of SB3's CSV logger output of a run."""
    progress = log_dir / "progress.csv"
    if not progress.exists():
        return {}
    with progress.open(newline="") as file:
        rows = list(csv.DictReader(file))
    return {key: float(value) for key, value in rows[-1].items() if value not in ("", None)} if rows else {}


def run(dataset: str, name: str, steps: int, args: argparse.Namespace) -> dict[str, Any]:
    """Train one algorithm on one dataset and evaluate it."""
    config = CONFIGS[name]
    model = ALGORITHMS[name]("MlpPolicy", dataset, seed=args.seed, verbose=0, **config)
    log_dir = Path(args.work_dir) / f"{dataset.replace('/', '_')}_{name}"
    model.set_logger(configure(str(log_dir), ["stdout", "csv"]))
    print(f"=== {name} on {dataset}: {steps} gradient steps, config {config}", flush=True)
    model.learn(1, log_interval=0)  # builds the sampler (dataset to tensors) outside the timed loop
    start = time.perf_counter()
    model.learn(steps - 1, log_interval=args.log_interval, reset_num_timesteps=False)
    train_wall = time.perf_counter() - start

    start = time.perf_counter()
    returns, scores = evaluate(model, dataset, args.eval_episodes, args.seed)
    eval_wall = time.perf_counter() - start
    n = len(returns)
    row = {
        "dataset": dataset,
        "algorithm": name,
        "gradient_steps": model.num_timesteps,
        "batch_size": model.batch_size,
        "train_wall_s": round(train_wall, 1),
        "updates_per_s": round((steps - 1) / train_wall, 2),
        "eval_episodes": n,
        "return_mean": round(float(returns.mean()), 1),
        "return_se": round(standard_error(returns), 1),
        "score_mean": round(float(scores.mean()), 2),
        "score_se": round(standard_error(scores), 2),
        "eval_wall_s": round(eval_wall, 1),
        "mixed_precision": model.mixed_precision,
        "seed": args.seed,
        "torch_threads": torch.get_num_threads(),
        "finished_at": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    print(f"=== result {json.dumps(row)}", flush=True)
    with (Path(args.results_dir) / "baselines.jsonl").open("a") as file:
        file.write(json.dumps({"dataset": dataset, "algorithm": name, "final_metrics": last_metrics(log_dir)}) + "\n")
    return row


def evaluate(model: OfflineAlgorithm, dataset: str, n_episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode returns of the deterministic policy on the recovered env, and their normalised scores."""
    eval_env = DummyVecEnv([lambda: Monitor(model.make_eval_env())])
    eval_env.seed(seed + 1000)
    returns, _ = evaluate_policy(model, eval_env, n_eval_episodes=n_episodes, return_episode_rewards=True)
    returns = np.asarray(returns, dtype=np.float64)
    return returns, normalized_score(dataset, returns)


class CurveCallback(BaseCallback):
    """Evaluate every ``eval_every`` updates and append (updates, score) rows to a CSV (the learning-curve mode)."""

    def __init__(self, dataset: str, eval_every: int, n_episodes: int, seed: int, path: Path, name: str) -> None:
        super().__init__()
        self.dataset, self.eval_every, self.n_episodes, self.seed = dataset, eval_every, n_episodes, seed
        self.path, self.name = path, name
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.model.num_timesteps % self.eval_every == 0:
            returns, scores = evaluate(self.model, self.dataset, self.n_episodes, self.seed)
            row = {
                "dataset": self.dataset,
                "algorithm": self.name,
                "gradient_steps": self.model.num_timesteps,
                "wall_s": round(time.perf_counter() - self.start, 1),
                "score_mean": round(float(scores.mean()), 2),
                "score_se": round(standard_error(scores), 2),
                "return_mean": round(float(returns.mean()), 1),
            }
            new = not self.path.exists()
            with self.path.open("a", newline="") as file:
                writer = csv.DictWriter(file, fieldnames=list(row))
                if new:
                    writer.writeheader()
                writer.writerow(row)
            print(f"=== curve {json.dumps(row)}", flush=True)
        return True


def learning_curve(args: argparse.Namespace, steps: dict[str, int]) -> None:
    """Train the first of ``--algorithms`` on the first of ``--datasets`` with periodic evaluation (diagnosis)."""
    name, dataset = args.algorithms[0], args.datasets[0]
    model = ALGORITHMS[name]("MlpPolicy", dataset, seed=args.seed, verbose=0, **CONFIGS[name])
    model.set_logger(configure(str(Path(args.work_dir) / f"curve_{dataset.replace('/', '_')}_{name}"), ["stdout", "csv"]))
    path = Path(args.results_dir) / "baselines_curve.csv"
    print(f"=== curve of {name} on {dataset}: {steps[name]} steps, evaluated every {args.curve}", flush=True)
    callback = CurveCallback(dataset, args.curve, args.eval_episodes, args.seed, path, name)
    model.learn(steps[name], callback=callback, log_interval=args.log_interval)
    write_markdown(read_rows(Path(args.results_dir) / "baselines.csv"), Path(args.results_dir) / "baselines.md", args.threads)


def calibrate(args: argparse.Namespace) -> None:
    """Print updates/s of each algorithm (on the first dataset) and the wall time the ``STEPS`` budget implies."""
    total = 0.0
    for name, algorithm in ALGORITHMS.items():
        model = algorithm("MlpPolicy", args.datasets[0], seed=args.seed, **CONFIGS[name])
        model.learn(3, log_interval=0)
        n = 20 if name == "CQL" else 150
        start = time.perf_counter()
        model.learn(n, log_interval=0, reset_num_timesteps=False)
        speed = n / (time.perf_counter() - start)
        seconds = len(args.datasets) * STEPS[name] / speed
        total += seconds
        print(f"{name}: {speed:.1f} updates/s -> {STEPS[name]} steps x {len(args.datasets)} datasets = {seconds:.0f} s")
    print(f"training total: {total / 60:.1f} min (+ evaluation and loading)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--datasets", nargs="+", default=list(DATASETS))
    parser.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=list(ALGORITHMS))
    parser.add_argument("--steps", nargs="*", default=[], help="overrides, e.g. CQL=2000 IQL=20000")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--log-interval", type=int, default=1000)
    parser.add_argument("--work-dir", default="/tmp/sb3_tap_baselines_bench", help="SB3 logger output of each run")
    parser.add_argument("--results-dir", default=str(RESULTS), help="where baselines.{csv,md,jsonl} are written")
    parser.add_argument("--calibrate", action="store_true", help="only measure updates/s")
    parser.add_argument(
        "--curve", type=int, default=0, help="learning-curve mode: evaluate every this many updates (first algorithm/dataset)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if "MINARI_DATASETS_PATH" not in os.environ:
        shared = Path(__file__).resolve().parents[2] / "shared" / "datasets"
        if shared.is_dir():
            os.environ["MINARI_DATASETS_PATH"] = str(shared)
    steps = dict(STEPS)
    for override in args.steps:
        name, value = override.split("=")
        steps[name] = int(value)
    if args.calibrate:
        calibrate(args)
        return
    if args.curve:
        learning_curve(args, steps)
        return

    results = Path(args.results_dir)
    results.mkdir(parents=True, exist_ok=True)
    csv_path = results / "baselines.csv"
    print(f"machine: {machine_line(args.threads)}", flush=True)
    for dataset in args.datasets:
        for name in args.algorithms:
            done = {(row["dataset"], row["algorithm"]) for row in read_rows(csv_path)}
            if (dataset, name) in done:
                print(f"=== {name} on {dataset}: already in {csv_path}, skipped", flush=True)
                continue
            append_row(csv_path, run(dataset, name, steps[name], args))
            write_markdown(read_rows(csv_path), results / "baselines.md", args.threads)
    print("=== all runs done", flush=True)
    sys.stdout.flush()


if __name__ == "__main__":
    main()

"""Train TAP on sb3tap/hopper/medium-v0 with a CPU-sized configuration, evaluate it, and time its decisions.

Resumable: checkpoints go to ``--work-dir``; running the script again continues from the latest one.

    MINARI_DATASETS_PATH=../shared/datasets python benchmarks/tap_hopper.py [--updates 5000] [--threads 1]

Writes ``benchmarks/results/tap_hopper.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from pathlib import Path

import numpy as np
import torch
from machine import cpu_model, load_average  # benchmarks/machine.py: the script's folder is on sys.path
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_tap.common.statistics import standard_error
from sb3_tap.data import normalized_score
from sb3_tap.tap import TAP

DATASET = "sb3tap/hopper/medium-v0"
# The CPU-sized configuration (the paper's: width 512, 4 layers, batch 512, hours on a GPU).
CONFIG = dict(
    policy_kwargs=dict(n_layer=3, n_head=4, n_embd=128, code_dim=128, dropout=0.1, horizon=15, beam_width=64, expansion=4),
    batch_size=128,
    learning_rate=2e-4,
    termination_penalty=-100.0,
    mixed_precision=True,
)
RESULTS = Path(__file__).parent / "results"


def machine_description() -> str:
    """CPU model, cores, load average, torch threads and version: timings here depend on all of them."""
    cpu = cpu_model(platform.processor() or platform.machine())
    load = load_average()
    threads = torch.get_num_threads()
    return f"{cpu}, {os.cpu_count()} cores, 1-min load {load:.1f}, {threads} torch thread(s), torch {torch.__version__}"


def decision_latency(model: TAP, observations: np.ndarray, n_decisions: int) -> dict[str, float]:
    """Median and interquartile range (ms) of ``predict`` on single observations, after a warm-up."""
    for obs in observations[:3]:
        model.predict(obs, deterministic=True)
    times = []
    for obs in observations[np.arange(n_decisions) % len(observations)]:
        start = time.perf_counter()
        model.predict(obs, deterministic=True)
        times.append(1000 * (time.perf_counter() - start))
    q25, q50, q75 = np.percentile(times, [25, 50, 75])
    return {"median_ms": float(q50), "q25_ms": float(q25), "q75_ms": float(q75), "n_decisions": n_decisions}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--updates", type=int, default=5000, help="gradient updates in all (VQ-VAE + prior)")
    parser.add_argument("--prior-start", type=float, default=0.6, help="fraction of the updates spent on the VQ-VAE")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work-dir", default="logs/benchmark_tap_hopper")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    work = Path(args.work_dir)
    checkpoints = sorted(work.glob("tap_*_steps.zip"), key=lambda p: int(re.findall(r"(\d+)_steps", p.name)[0]))
    if checkpoints:
        model = TAP.load(checkpoints[-1], dataset=DATASET, tensorboard_log=str(work / "tb"))
        print(f"resuming from {checkpoints[-1]} at update {model.num_timesteps}")
    else:
        model = TAP(
            "MlpPolicy",
            dataset=DATASET,
            prior_start=round(args.prior_start * args.updates),
            seed=args.seed,
            tensorboard_log=str(work / "tb"),
            verbose=1,
            **CONFIG,
        )
    remaining = args.updates - model.num_timesteps
    start = time.perf_counter()
    if remaining > 0:
        model.learn(
            remaining,
            callback=CheckpointCallback(500, str(work), name_prefix="tap"),
            log_interval=250,
            reset_num_timesteps=model.num_timesteps == 0,
            progress_bar=True,
        )
        model.save(work / "final_model.zip")
    train_time = time.perf_counter() - start
    timing_file = work / "train_time.json"
    timings = json.loads(timing_file.read_text()) if timing_file.exists() else {"seconds": 0.0}
    timings["seconds"] += train_time
    timing_file.write_text(json.dumps(timings))

    env = model.make_eval_env()
    start = time.perf_counter()
    returns, lengths = evaluate_policy(
        model, env, n_eval_episodes=args.episodes, deterministic=True, return_episode_rewards=True
    )
    eval_time = time.perf_counter() - start
    scores = normalized_score(DATASET, np.asarray(returns))

    observations = model._training_sampler().arrays["tokens"][:200, : model.policy.obs_dim]
    raw_obs = model.policy.normalization().unnormalize_observation(observations.cpu().numpy()).astype(np.float32)
    latency = {"width_128_trained": decision_latency(model, raw_obs, 60)}
    big = TAP(
        "MlpPolicy",
        dataset=DATASET,
        **{**CONFIG, "policy_kwargs": dict(CONFIG["policy_kwargs"], n_layer=4, n_head=4, n_embd=512, code_dim=512)},
    )
    big.policy.set_normalization(model.policy.normalization())
    latency["width_512_random_weights"] = decision_latency(big, raw_obs, 60)
    result = {
        "dataset": DATASET,
        "config": {**CONFIG, "updates": args.updates, "prior_start": model.prior_start_update, "seed": args.seed},
        "threads": args.threads,
        "train_seconds": timings["seconds"],
        "eval_seconds": eval_time,
        "episodes": args.episodes,
        "returns": [float(r) for r in returns],
        "lengths": [int(n) for n in lengths],
        "normalized_score_mean": float(scores.mean()),
        "normalized_score_se": standard_error(scores),
        "latency": latency,
        "machine": machine_description(),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "tap_hopper.json").write_text(json.dumps(result, indent=2))
    lines = [
        f"# TAP on {DATASET} (CPU-sized)",
        "",
        f"Command: `python benchmarks/tap_hopper.py --updates {args.updates} --threads {args.threads}`; "
        f"machine: {result['machine']}.",
        "",
        f"| updates | batch | width x layers | train time | normalised score (n={args.episodes}) | mean return "
        "| latency w128 (median) | latency w512 (median) |",
        "|---|---|---|---|---|---|---|---|",
        f"| {args.updates} | {CONFIG['batch_size']} | 128 x 3 | {timings['seconds'] / 60:.1f} min | "
        f"{result['normalized_score_mean']:.1f} +- {result['normalized_score_se']:.1f} | {np.mean(returns):.0f} | "
        f"{latency['width_128_trained']['median_ms']:.1f} ms | {latency['width_512_random_weights']['median_ms']:.1f} ms |",
    ]
    (RESULTS / "tap_hopper.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

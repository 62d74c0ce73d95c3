"""``sb3-tap evaluate``: episodes of a trained run, with normalised scores and the latency of each decision.

With ``n_envs > 1`` the envs step side by side in a ``DummyVecEnv`` and the model gets one batched ``predict`` call per
step (TAP and TT plan for all envs at once). Each env runs its share of the episodes, as in SB3's ``evaluate_policy``,
so that short episodes do not crowd out long ones.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import get_algo_class
from sb3_tap.zoo.runs import RunDir, dataset_slug


def _model_path(run: RunDir, slug: str, which: str) -> str:
    final, best = run.final_model(slug), run.best_model
    if which == "best" or (which == "auto" and best.is_file()):
        if not best.is_file():
            raise ZooError(f"{run.path} has no best_model.zip (was it evaluated during training?)")
        return str(best)
    if final.is_file():
        return str(final)
    checkpoints = run.checkpoints()
    if which == "auto" and checkpoints:
        return checkpoints[-1][1]
    raise ZooError(f"{run.path} has no final model {final.name} (is the run finished? resume it with train --resume)")


def run_episodes(
    model: Any, vec_env: Any, n_episodes: int, deterministic: bool, progress_bar: bool = True
) -> tuple[list[float], list[int], list[float]]:
    """Run ``n_episodes`` over the envs of ``vec_env`` (each env its share), timing every ``predict`` call.

    :param model: the agent
    :param vec_env: VecEnv whose envs are ``Monitor``-wrapped (returns come from ``info["episode"]``)
    :param n_episodes: episodes in all
    :param deterministic: deterministic actions
    :param progress_bar: show a progress bar over episodes
    :return: episode returns, episode lengths, seconds of each predict call
    """
    from tqdm.auto import tqdm

    n_envs = vec_env.num_envs
    targets = np.array([(n_episodes + i) // n_envs for i in range(n_envs)])
    counts = np.zeros(n_envs, dtype=int)
    returns: list[float] = []
    lengths: list[int] = []
    latencies: list[float] = []
    observations = vec_env.reset()
    states = None
    episode_starts = np.ones(n_envs, dtype=bool)
    with tqdm(total=n_episodes, desc="episodes", unit="ep", disable=not progress_bar) as bar:
        while (counts < targets).any():
            start = time.perf_counter()
            actions, states = model.predict(
                observations, state=states, episode_start=episode_starts, deterministic=deterministic
            )
            latencies.append(time.perf_counter() - start)
            observations, _, dones, infos = vec_env.step(actions)
            episode_starts = dones
            for i in np.flatnonzero(dones):
                if counts[i] < targets[i] and "episode" in infos[i]:
                    returns.append(float(infos[i]["episode"]["r"]))
                    lengths.append(int(infos[i]["episode"]["l"]))
                    counts[i] += 1
                    bar.update(1)
    return returns, lengths, latencies


def _summary(values: list[float]) -> dict[str, float]:
    from sb3_tap.common.callbacks import standard_error

    return {"mean": float(np.mean(values)), "se": standard_error(values), "std": float(np.std(values))}


def evaluate(
    path: str,
    episodes: int | None = None,
    n_envs: int | None = None,
    deterministic: bool | None = None,
    which: str = "auto",
    seed: int = 0,
    device: str = "auto",
    threads: int = 1,
    progress_bar: bool = True,
    planning: Mapping[str, Any] | None = None,
    output: str | None = None,
    allow_pickle: bool = False,
) -> dict[str, Any]:
    """Evaluate the model of a run directory and write ``RUN_DIR/evaluation.json`` (or ``output``).

    :param path: run directory
    :param episodes: episodes (default: the run's ``eval_episodes``)
    :param n_envs: envs side by side (default: the run's ``n_envs``)
    :param deterministic: deterministic actions (default: the run's ``eval_deterministic``)
    :param which: ``"best"``, ``"final"`` or ``"auto"`` (best if saved, else final, else the newest checkpoint)
    :param seed: seed of the env resets (env i: ``seed + i``)
    :param device: torch device
    :param threads: torch intra-op threads (0: torch's default)
    :param progress_bar: progress bar over episodes
    :param planning: planning settings to change before the episodes (planners only: TAP, TT; see their
        ``set_planning``), e.g. ``{"beam_width": 128}``; recorded in the report
    :param output: the report's file (default: ``RUN_DIR/evaluation.json``)
    :param allow_pickle: load a model file in SB3's pickling format (saved before the JSON format): this runs code
        stored in the file, only for files you trust
    :return: the report (also written to the file)
    """
    import torch

    from sb3_tap.data.scores import normalize_returns, reference_scores
    from sb3_tap.zoo.envs import make_eval_vec_env
    from sb3_tap.zoo.train import check_datasets

    if threads > 0:
        torch.set_num_threads(threads)
    run = RunDir(Path(path)).require_run()
    args, config = run.args(), run.config()
    datasets = list(args["datasets"])
    slug = dataset_slug(datasets)
    episodes = int(episodes if episodes is not None else config.get("eval_episodes") or 10)
    n_envs = int(n_envs if n_envs is not None else config.get("n_envs") or 1)
    deterministic = bool(config.get("eval_deterministic", True) if deterministic is None else deterministic)
    if episodes < 1 or n_envs < 1:
        raise ZooError(f"--episodes and --n-envs must be >= 1, got {episodes} and {n_envs}")
    check_datasets(datasets)  # the env is recovered from the dataset's metadata
    model_file = _model_path(run, slug, which)
    from sb3_tap.common.model_files import UnsafeModelFileError

    try:
        model = get_algo_class(str(args["algo"])).load(model_file, device=device, allow_pickle=allow_pickle)
    except UnsafeModelFileError as error:
        raise ZooError(f"{error}; from the command line: --allow-pickle (only for files you trust)") from error
    if planning:
        try:
            model.set_planning(**planning)
        except ValueError as error:
            raise ZooError(f"--planning: {error}") from error
    n_envs = min(n_envs, episodes)  # more envs than episodes would step envs whose episodes are never counted
    vec_env = make_eval_vec_env(datasets, n_envs, config.get("env_wrapper"), seed=seed)
    start = time.perf_counter()
    returns, lengths, latencies = run_episodes(model, vec_env, episodes, deterministic, progress_bar)
    wall = time.perf_counter() - start
    vec_env.close()
    report: dict[str, Any] = {
        "run_dir": str(run.path),
        "algo": args["algo"],
        "datasets": datasets,
        "model": model_file,
        "num_timesteps": int(model.num_timesteps),
        "episodes": len(returns),
        "n_envs": n_envs,
        "deterministic": deterministic,
        "seed": seed,
        "planning": dict(planning or {}),
        "returns": returns,
        "lengths": lengths,
        "return": _summary(returns),
        "length": _summary([float(n) for n in lengths]),
        "latency_ms": {
            "per_call_median": 1000.0 * float(np.median(latencies)),
            "per_env_median": 1000.0 * float(np.median(latencies)) / n_envs,
            "per_call_mean": 1000.0 * float(np.mean(latencies)),
            "calls": len(latencies),
        },
        "wall_s": round(wall, 3),
    }
    try:
        scores = normalize_returns(returns, reference_scores(datasets)).tolist()
        report["normalized_scores"] = scores
        report["normalized_score"] = _summary(scores)
    except ValueError:
        report["normalized_score"] = None  # no reference scores in the dataset: returns only
    report_file = Path(output) if output else run.path / "evaluation.json"
    report_file.parent.mkdir(parents=True, exist_ok=True)
    report["report_file"] = str(report_file)
    with open(report_file, "w") as handle:
        json.dump(report, handle, indent=2)
    return report


def format_report(report: dict[str, Any]) -> str:
    """The human-readable lines ``sb3-tap evaluate`` prints.

    :param report: what :func:`evaluate` returned
    """
    lines = [f"{report['algo']} on {'+'.join(report['datasets'])}: {report['model']} (update {report['num_timesteps']})"]
    score = report.get("normalized_score")
    if score is not None:
        episodes = report["episodes"]
        lines.append(f"normalized score: {score['mean']:.1f} +- {score['se']:.1f} (s.e., D4RL x100, {episodes} episodes)")
    ret, length, latency = report["return"], report["length"], report["latency_ms"]
    lines.append(f"return: {ret['mean']:.1f} +- {ret['se']:.1f} (s.e.; std {ret['std']:.1f})")
    lines.append(f"episode length: {length['mean']:.1f} +- {length['se']:.1f}")
    lines.append(
        f"decision latency: {latency['per_call_median']:.2f} ms per predict call (median, {report['n_envs']} envs), "
        f"{latency['per_env_median']:.2f} ms per env"
    )
    lines.append(f"wrote {report['report_file']}")
    return "\n".join(lines)

"""What planning only for the envs still running saves in an evaluation (issue 34, step 3).

SB3's ``evaluate_policy`` calls ``predict`` on every env of the VecEnv at every step until each env has run its share
of the episodes, so a finished env is planned for and ignored; the package's evaluation path
(``sb3_tap.common.callbacks.evaluate_episodes``, through ``sb3_tap.common.active_envs.ActiveEnvsPredictor``) plans
for the running envs only. This script evaluates the committed benchmark model
(``benchmarks/models/tap_hopper_medium_cpu.zip``; its own evaluation env, no dataset needed) on the same episodes
both ways, one after the other in one process: plain ``evaluate_policy`` first, then the package's path. It checks
that they give identical returns and lengths, and writes the wall times and the observations planned in each arm.

    python benchmarks/evaluation_active_envs.py [--episodes 10] [--n-envs 10] [--threads 1]

Writes ``benchmarks/results/evaluation_active_envs.md`` (and exits with 1 when the arms' episodes differ).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from machine import cpu_model  # benchmarks/machine.py: the script's folder is on sys.path
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_tap.common.callbacks import evaluate_episodes
from sb3_tap.tap import TAP

MODEL = Path(__file__).parent / "models" / "tap_hopper_medium_cpu.zip"
OUTPUT = Path(__file__).parent / "results" / "evaluation_active_envs.md"


class CountingPredictor:
    """Forwards ``predict`` to the model, counting the calls and the observations (rows) it is given.

    :param model: the agent
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.rows: list[int] = []

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> Any:
        self.rows.append(len(observation))
        return self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)


def load_line() -> str:
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def make_env(model: TAP, n_envs: int, seed: int) -> DummyVecEnv:
    """The model's evaluation env (``Monitor``-wrapped) ``n_envs`` times, env i reset with seed ``seed + i``."""
    env = DummyVecEnv([model.make_eval_env] * n_envs)
    env.seed(seed)
    return env


def run_arm(name: str, model: TAP, args: argparse.Namespace) -> dict[str, Any]:
    counter = CountingPredictor(model)
    env = make_env(model, args.n_envs, args.seed)
    load_before = load_line()
    start = time.perf_counter()
    if name == "plain":
        returns, lengths = evaluate_policy(
            counter,
            env,
            n_eval_episodes=args.episodes,
            deterministic=True,
            return_episode_rewards=True,  # type: ignore[arg-type]
        )
    else:
        returns, lengths, _, _ = evaluate_episodes(counter, env, args.episodes, True, None)  # type: ignore[arg-type]
    wall = time.perf_counter() - start
    env.close()
    arm = {
        "wall_s": wall,
        "returns": [float(r) for r in returns],
        "lengths": [int(n) for n in lengths],
        "calls": len(counter.rows),
        "rows": int(sum(counter.rows)),
        "load_before": load_before,
        "load_after": load_line(),
    }
    print(f"{name}: {wall:.1f} s, {arm['calls']} predict calls, {arm['rows']} observations planned, load {arm['load_after']}",
          flush=True)  # fmt: skip
    return arm


def batch_probe(model: TAP, args: argparse.Namespace) -> dict[str, Any]:
    """How much an observation's plan depends on its batch's size here: the first observations planned all together
    and each alone (the same codes are expected; the float rounding of batched matmuls may differ)."""
    env = make_env(model, args.n_envs, args.seed)
    observations = env.reset()
    env.close()
    together, _ = model.predict(observations, deterministic=True)
    codes = model.policy.last_plan.codes
    gaps, same_codes = [], True
    for i in range(len(observations)):
        alone, _ = model.predict(observations[i : i + 1], deterministic=True)
        gaps.append(float(np.abs(alone[0] - together[i]).max()))
        same_codes = same_codes and bool(torch.equal(model.policy.last_plan.codes[0], codes[i]))
    return {"max_action_gap": max(gaps), "same_codes": same_codes}


def report(
    args: argparse.Namespace, plain: dict[str, Any], active: dict[str, Any], probe: dict[str, Any], command: str, machine: str
) -> str:
    same = plain["returns"] == active["returns"] and plain["lengths"] == active["lengths"]
    steps = sum(plain["lengths"])
    lines = [
        "# Evaluation planning only for the running envs (issue 34, step 3)",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {machine}. Both cores were busy with other jobs (background trainings) during the run: the wall "
        "times are of a loaded machine, measured one arm after the other in one process (plain first), so they "
        "compare with each other only.",
        "",
        f"Model: `benchmarks/models/tap_hopper_medium_cpu.zip` (TAP, its saved planning settings), its own evaluation env "
        f"(Hopper, `Monitor`), {args.episodes} episodes over {args.n_envs} envs (`DummyVecEnv`, env i reset with seed "
        f"{args.seed} + i), deterministic.",
        "",
        "| arm | wall time | predict calls | observations planned | counted steps | planned for finished envs "
        "| 1/5/15-min load before -> after |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, arm in (("plain `evaluate_policy`", plain), ("`evaluate_episodes` (running envs only)", active)):
        lines.append(
            f"| {name} | {arm['wall_s']:.1f} s | {arm['calls']} | {arm['rows']} | {steps} | {arm['rows'] - steps} | "
            f"{arm['load_before']} -> {arm['load_after']} |"
        )
    lines += [
        "",
        f"Speed-up: {plain['wall_s'] / active['wall_s']:.2f}x in wall time ({plain['wall_s'] - active['wall_s']:.1f} s "
        f"saved); {plain['rows'] / active['rows']:.2f}x fewer observations planned.",
        "",
        f"Identical episodes in both arms: **{'yes' if same else 'NO'}** (returns and lengths compared exactly, in "
        "`evaluate_policy`'s order).",
        "",
        f"Batch dependence of this model's plans on this machine (the {args.n_envs} first observations planned together "
        f"and each alone): same latent codes: {'yes' if probe['same_codes'] else 'NO'}; largest action difference "
        f"{probe['max_action_gap']:.3g} (float rounding of batched matmuls of other sizes). Where it is not 0, an "
        "episode of the running-envs arm can drift from plain `evaluate_policy`'s once a batch has shrunk.",
        "",
        "| episode | return (plain) | return (running envs only) | length |",
        "|---|---|---|---|",
    ]
    for i, (a, b, n) in enumerate(zip(plain["returns"], active["returns"], plain["lengths"], strict=True)):
        lines.append(f"| {i} | {a:.6f} | {b:.6f} | {n} |")
    if not same:
        gaps = [abs(a - b) for a, b in zip(plain["returns"], active["returns"], strict=True)]
        lines += ["", f"Largest return difference: {max(gaps):.6g}; lengths identical: "
                  f"{'yes' if plain['lengths'] == active['lengths'] else 'no'}."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--n-envs", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="seed of env 0's reset (env i: seed + i)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--output", type=Path, default=OUTPUT)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    command = shlex.join(["python", "benchmarks/evaluation_active_envs.py", *sys.argv[1:]])
    model = TAP.load(MODEL, device="cpu")
    probe = batch_probe(model, args)
    print(f"batch probe: {probe}", flush=True)
    plain = run_arm("plain", model, args)
    active = run_arm("active", model, args)
    machine = (
        f"{cpu_model(platform.processor() or platform.machine())}, {os.cpu_count()} cores, torch {torch.__version__}, "
        f"{args.threads} torch thread(s), Python {platform.python_version()}, 1/5/15-min load average {load_line()} at "
        "write time"
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(report(args, plain, active, probe, command, machine))
    print(f"wrote {args.output}")
    same = plain["returns"] == active["returns"] and plain["lengths"] == active["lengths"]
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())

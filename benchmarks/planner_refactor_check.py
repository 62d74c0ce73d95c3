"""Behaviour check of a planner refactoring: plans of the committed benchmark model, written to a file.

Run it with the code before and after a change and compare the two files (``--compare``): the codes must be equal and
the actions equal to float tolerance. It only uses the public API that both versions share (``TAP.load``,
``model.predict``, ``policy.last_plan``, ``policy.mixed_precision``), so the same script runs on either code.

Cases: observations of the dataset ``sb3tap/hopper/medium-v0`` (fixed indices) planned for 1 env and for 4 envs in one
batch, fp32 and bf16, deterministic, ``replan_every`` 1 and 3 over 6 successive steps of one episode per env.

Timing (``--time``): the median ms per decision of one env (60 decisions after 5 warm-up ones), in fp32 and bf16; run
old and new code in alternating processes (see ``benchmarks/results/architecture/README.md`` for the command).

    PYTHONPATH=OLD_TREE python benchmarks/planner_refactor_check.py --out old.npz
    PYTHONPATH=NEW_TREE python benchmarks/planner_refactor_check.py --out new.npz
    python benchmarks/planner_refactor_check.py --compare old.npz new.npz
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

MODEL = Path(__file__).resolve().parent / "models" / "tap_hopper_medium_cpu.zip"
DATASET = "sb3tap/hopper/medium-v0"
STEPS = 6  # decisions per replan case: two plans of three actions each with replan_every=3


def dataset_episodes(n_envs: int) -> np.ndarray:
    """(n_envs, STEPS, S) successive observations of n_envs episodes of the dataset (fixed choice)."""
    from sb3_tap.data import load_episodes

    episodes = load_episodes(DATASET)
    starts = episodes.episode_starts
    chosen = [0, 7, 42, 100][:n_envs]
    rows = []
    for episode in chosen:
        first = starts[episode] + episode  # observations hold one extra row per episode (the final observation)
        rows.append(episodes.observations[first + 20 : first + 20 + STEPS])
    return np.stack(rows).astype(np.float32)


def load_model(precision: str) -> Any:  # either version's TAP
    from sb3_tap.tap import TAP

    model = TAP.load(MODEL, device="cpu")
    model.policy.mixed_precision = precision == "bf16"
    return model


def run_case(episodes: np.ndarray, precision: str, replan_every: int) -> dict[str, np.ndarray]:
    """Actions of every step, and the codes of every plan made, for the envs of ``episodes`` planned in one batch."""
    model = load_model(precision)
    if replan_every != 1:
        model.set_planning(replan_every=replan_every)
    n_envs = len(episodes)
    actions, codes, state = [], [], None
    for step in range(STEPS):
        obs = episodes[:, step]
        start = np.full(n_envs, step == 0)
        before = model.policy.last_plan
        # the state goes back in as evaluate_policy passes it (code that keeps the plans in the algorithm ignores it)
        action, state = model.predict(obs if n_envs > 1 else obs[0], state, episode_start=start, deterministic=True)
        actions.append(np.asarray(action).reshape(n_envs, -1))
        plan = model.policy.last_plan
        planned = plan is not None and plan is not before
        codes.append(plan.codes.cpu().numpy() if planned else np.full((0, 0), -1))
    return {"actions": np.stack(actions), "codes": np.concatenate([c.reshape(-1) for c in codes])}


def write(out: Path) -> None:
    torch.manual_seed(0)
    results = {}
    for n_envs in (1, 4):
        episodes = dataset_episodes(n_envs)
        for precision in ("fp32", "bf16"):
            for replan_every in (1, 3):
                case = f"envs{n_envs}_{precision}_replan{replan_every}"
                for name, value in run_case(episodes, precision, replan_every).items():
                    results[f"{case}/{name}"] = value
                print(case, "codes", results[f"{case}/codes"][:10].tolist())
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **results)


def compare(old: Path, new: Path, atol: float) -> bool:
    a, b = np.load(old), np.load(new)
    same = sorted(a.files) == sorted(b.files)
    print("| case | codes equal | max abs action difference | ok |\n|---|---|---|---|")
    for name in sorted(a.files):
        if not name.endswith("/codes"):
            continue
        case = name[: -len("/codes")]
        codes_equal = a[name].shape == b[name].shape and bool(np.array_equal(a[name], b[name]))
        diff = float(np.abs(a[f"{case}/actions"] - b[f"{case}/actions"]).max())
        ok = codes_equal and diff <= atol
        same &= ok
        print(f"| {case} | {codes_equal} | {diff:.3g} | {'yes' if ok else 'NO'} |")
    return same


def time_decisions(precision: str, n_decisions: int, warmup: int, planning: dict[str, int]) -> dict[str, float]:
    """Median wall-clock and CPU ms per decision of one env (``policy.predict`` on dataset observations).

    The CPU time (``time.process_time``) counts only this process's work, so it is less sensitive than the wall clock
    to the other jobs of a shared machine.
    """
    model = load_model(precision)
    if planning:  # e.g. a small search, where the planner's own Python work is a larger share of a decision
        model.set_planning(**planning)
    policy = model.policy
    observations = dataset_episodes(4).reshape(-1, 11)
    wall, cpu = [], []
    for i in range(warmup + n_decisions):
        obs = observations[i % len(observations)]
        start, start_cpu = time.perf_counter(), time.process_time()
        policy.predict(obs, deterministic=True)
        if i >= warmup:
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
    return {"median_ms": 1000.0 * float(np.median(wall)), "median_cpu_ms": 1000.0 * float(np.median(cpu))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, help="write the plans of every case to this .npz")
    parser.add_argument("--compare", type=Path, nargs=2, metavar=("OLD", "NEW"), help="compare two .npz files")
    parser.add_argument("--atol", type=float, default=1e-6, help="tolerance on actions")
    parser.add_argument("--time", choices=("fp32", "bf16"), help="print the median ms per decision (JSON)")
    parser.add_argument("--decisions", type=int, default=60)
    parser.add_argument("--planning", nargs="*", default=[], metavar="KEY:VALUE", help="integer planning settings to time")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.compare:
        raise SystemExit(0 if compare(*args.compare, args.atol) else 1)
    if args.time:
        planning = {key: int(value) for key, value in (item.split(":") for item in args.planning)}
        print(json.dumps({"precision": args.time, **time_decisions(args.time, args.decisions, 5, planning)}))
        return
    write(args.out)


if __name__ == "__main__":
    main()

"""Give trained TAP runs an expectile value critic, trained on their own dataset, for a planning A/B on the same model.

    MINARI_DATASETS_PATH=$PWD/../shared/datasets python studies/tap_score/tap_add_critic.py \
        --runs studies/tap_score/results/tap_ablations/training/cpu_he_float32/tap/sb3tap-hopper-expert-v0_seed0 \
        --out studies/tap_score/results/tap_ablations/critic_models --updates 10000

For every run: load its final model with its dataset, ``TAP.add_value_critic()``, ``train_value_critic(--updates)``
(``--expectile``: IQL's 0.7 by default, its AntMaze 0.9 for the mazes; each step of ``value_critic.updates`` = 2
minibatches of 256 transitions: 20000 critic updates for 10000, as a run of the `cpu` profile with
``value_critic: true`` trains it), and write a copy of the run directory to ``OUT/<algo>/<run name>``:
its args, config and command, and the final model with the critic (not its result, planned without the critic; no
checkpoints). The critic does not touch the VQ-VAE or the prior, so the copy plans exactly as the original under
``bootstrap="decoded"``; planning it with ``bootstrap:critic`` in ``studies/tap_score/tap_ablations.py`` is the paired A/B.
``critic.json`` in each copy records the updates, the wall time and the last losses.
A copy whose ``critic.json`` exists is skipped (the command resumes).
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import torch


def add_critic(run_path: Path, out: Path, updates: int, seed: int, expectile: float) -> dict[str, object]:
    """Copy ``run_path`` to ``out`` with a trained value critic in its final model (see the module docstring)."""
    from sb3_tap.tap import TAP
    from sb3_tap.zoo.runs import RunDir, dataset_slug

    run = RunDir(run_path).require_run()
    datasets = list(run.args()["datasets"])
    slug = dataset_slug(datasets)
    model = TAP.load(run.final_model(slug), dataset=datasets, device="cpu")
    torch.manual_seed(seed)
    model.add_value_critic(options={"expectile": expectile})
    start = time.perf_counter()
    losses = model.train_value_critic(updates)
    wall = time.perf_counter() - start
    out.mkdir(parents=True, exist_ok=True)
    for name in ("args.yml", "config.yml", "command.txt"):  # not its result: that was planned without the critic
        if (run_path / name).is_file():
            shutil.copy2(run_path / name, out / name)
    model.save(out / f"{slug}.zip")
    record = {
        "source": str(run_path),
        "updates": updates,
        "critic_updates": model.value_critic.updates,
        "expectile": expectile,
        "wall_s": round(wall, 1),
    }
    record["last_losses"] = losses
    (out / "critic.json").write_text(json.dumps(record, indent=2) + "\n")
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", type=Path, required=True, help="zoo run directories of TAP runs")
    parser.add_argument("--out", type=Path, required=True, help="folder of the copies (OUT/<algo>/<run name>)")
    parser.add_argument("--updates", type=int, default=10000, help="critic steps (each of value_critic.updates minibatches)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the critic's initial weights and minibatches")
    parser.add_argument(
        "--expectile", type=float, default=0.7, help="of the value regression: IQL's 0.7 for locomotion, 0.9 for mazes"
    )
    args = parser.parse_args()
    # One thread, as every training of this project: beside other jobs on the 2 cores, torch's default of one per core
    # made the PointMaze critic's 10000 steps take over 28 minutes instead of 317 s.
    torch.set_num_threads(1)
    for run_path in args.runs:
        out = args.out / run_path.parent.name / run_path.name
        if (out / "critic.json").is_file():
            print(f"{out}: done, skipped")
            continue
        print(f"{out}: {json.dumps(add_critic(run_path, out, args.updates, args.seed, args.expectile))}", flush=True)


if __name__ == "__main__":
    main()

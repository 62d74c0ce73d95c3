"""The named updates and the one gradient-step helper train exactly as the code before them: same seed, same weights.

    python benchmarks/update_refactor_check.py --old /tmp/exp_tree [--updates 40]

``--old`` is a checkout of the code before the refactoring (commit 3f3d76e), ``--new`` the one to check (default: this
repository). Every configuration below trains a tiny model with ``learn`` for ``--updates`` gradient updates on the
same tiny dataset (Pendulum-v1, random actions, written into a temporary ``MINARI_DATASETS_PATH``), once in a fresh
process importing ``sb3_tap`` from ``--old`` and once from ``--new``, on CPU with one thread and the same seed. It
compares, bit for bit (``torch.equal``): every tensor of the policy's ``state_dict`` (weights, normalisation, the
entropy coefficient and Lagrange multiplier) and of every optimizer's ``state_dict`` (Adam's moments and step counts),
the metrics ``train_step`` returned at every update (names in order, and values), and the policy's constructor
arguments as ``policy.save`` writes them (``constructor_attributes`` replaced the policies' overrides). Writes
``benchmarks/results/architecture/update_refactor_check.md``; exits 1 when anything differs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "architecture"
DATASET_ID = "check/pendulum/random-v0"
SMALL = {"policy_kwargs": {"net_arch": [16, 16]}, "batch_size": 32}

#: name -> (module, class, constructor settings, learn settings): every branch of every train_step at least once
CONFIGS: dict[str, tuple[str, str, dict[str, Any], dict[str, Any]]] = {
    "bc": ("sb3_tap.baselines", "BC", SMALL, {}),
    "bc_gaussian": ("sb3_tap.baselines", "BC", {**SMALL, "policy_kwargs": {"net_arch": [16, 16], "gaussian": True}}, {}),
    "iql": ("sb3_tap.baselines", "IQL", SMALL, {}),
    "iql_deterministic": (
        "sb3_tap.baselines",
        "IQL",
        {**SMALL, "policy_kwargs": {"net_arch": [16, 16], "deterministic_actor": True}, "actor_lr_schedule": "constant"},
        {},
    ),
    "cql": ("sb3_tap.baselines", "CQL", SMALL, {}),
    "cql_lagrange_bc_backup": (
        "sb3_tap.baselines",
        "CQL",
        {**SMALL, "lagrange": True, "policy_bc_steps": 10, "backup_entropy": True, "importance_sampling": False},
        {},
    ),
    "cql_fixed_ent_coef_bf16": ("sb3_tap.baselines", "CQL", {**SMALL, "ent_coef": 0.2, "mixed_precision": True}, {}),
    "td3bc": ("sb3_tap.baselines", "TD3BC", SMALL, {}),
    "td3bc_delay3": ("sb3_tap.baselines", "TD3BC", {**SMALL, "policy_delay": 3}, {}),
    "tt": (
        "sb3_tap.baselines.tt",
        "TT",
        {
            "policy_kwargs": {
                "n_embd": 8,
                "n_layer": 1,
                "n_head": 1,
                "n_bins": 8,
                "sequence_length": 3,
                "max_context_transitions": 2,
                "horizon": 2,
            },
            "batch_size": 16,
        },
        {},
    ),
    "tap": (
        "sb3_tap.tap",
        "TAP",
        {
            "policy_kwargs": {"n_layer": 1, "n_head": 2, "n_embd": 16, "code_dim": 8, "n_codes": 8, "dropout": 0.0},
            "batch_size": 16,
            "sequence_length": 6,
            "horizon": 6,
            "beam_width": 2,
            "expansion": 2,
            "prior_start": 0.5,  # half the updates train the VQ-VAE, half the prior
        },
        {},
    ),
}


def write_tiny_dataset(root: Path) -> None:
    """Five episodes of 200 random-action steps of Pendulum-v1 as a Minari dataset under ``root`` (new code)."""
    import gymnasium as gym

    from sb3_tap.collect import collect_episodes, write_dataset

    os.environ["MINARI_DATASETS_PATH"] = str(root)
    env = gym.make("Pendulum-v1")
    env.action_space.seed(0)
    episodes = collect_episodes(env, lambda _: env.action_space.sample(), n_episodes=5, seed=0)
    write_dataset(DATASET_ID, episodes, "Pendulum-v1")


def train_worker(name: str, updates: int, seed: int, output: Path) -> None:
    """Train configuration ``name`` with the ``sb3_tap`` on ``sys.path`` and save its tensors and metrics."""
    import importlib

    torch.set_num_threads(1)
    module, class_name, settings, learn_settings = CONFIGS[name]
    algorithm = getattr(importlib.import_module(module), class_name)
    model = algorithm("MlpPolicy", DATASET_ID, seed=seed, device="cpu", **settings)
    metrics: list[list[tuple[str, float]]] = []
    train_step = model.train_step

    def recording_train_step(batch: dict[str, torch.Tensor]) -> dict[str, Any]:
        result = train_step(batch)
        metrics.append([(key, float(value)) for key, value in result.items()])
        return result

    model.train_step = recording_train_step
    model.learn(updates, **learn_settings)
    tensors = {f"policy.{key}": value for key, value in model.policy.state_dict().items()}
    for optimizer_name in model._optimizer_names():
        optimizer = model.policy
        for part in optimizer_name.split(".")[1:]:
            optimizer = getattr(optimizer, part)
        for index, state in optimizer.state_dict()["state"].items():
            for key, value in state.items():
                tensors[f"{optimizer_name}.state.{index}.{key}"] = torch.as_tensor(value)
    from sb3_tap.common.model_files import data_to_safe_json

    # what policy.save writes besides the weights (the policies' constructor arguments), as its JSON text
    constructor = json.dumps(data_to_safe_json(model.policy._get_constructor_parameters()))
    imported = importlib.import_module("sb3_tap").__file__
    torch.save({"tensors": tensors, "metrics": metrics, "constructor": constructor, "sb3_tap": imported}, output)


def run_worker(tree: Path, name: str, updates: int, seed: int, work: Path, label: str) -> dict[str, Any]:
    """Run :func:`train_worker` in a fresh process importing ``sb3_tap`` from ``tree``."""
    output = work / f"{name}_{label}.pt"
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MINARI_DATASETS_PATH": str(work / "datasets")}
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", name, "--updates", str(updates), "--seed", str(seed)]
    subprocess.run([*command, "--output", str(output)], check=True, env=env, cwd=work)
    return torch.load(output, weights_only=True)


def compare(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """Tensor by tensor and metric by metric: which differ, and by how much at most."""
    old_tensors, new_tensors = old["tensors"], new["tensors"]
    different = [key for key in old_tensors if key in new_tensors and not torch.equal(old_tensors[key], new_tensors[key])]
    max_abs = max(
        ((old_tensors[key].double() - new_tensors[key].double()).abs().max().item() for key in different), default=0.0
    )
    old_names = [[key for key, _ in step] for step in old["metrics"]]
    new_names = [[key for key, _ in step] for step in new["metrics"]]
    metric_values_equal = [[value for _, value in step] for step in old["metrics"]] == [
        [value for _, value in step] for step in new["metrics"]
    ]
    return {
        "tensors": len(old_tensors),
        "missing_or_extra": sorted(set(old_tensors) ^ set(new_tensors)),
        "different": different,
        "max_abs_difference": max_abs,
        "updates": len(old["metrics"]),
        "metric_names_equal": old_names == new_names,
        "metric_values_equal": metric_values_equal,
        "constructor_equal": old["constructor"] == new["constructor"],
        "old_import": old["sb3_tap"],
        "new_import": new["sb3_tap"],
    }


def identical(result: dict[str, Any]) -> bool:
    """Whether one configuration trained bit for bit the same."""
    return (
        not result["missing_or_extra"]
        and not result["different"]
        and result["metric_names_equal"]
        and result["metric_values_equal"]
        and result["constructor_equal"]
    )


def report(results: dict[str, dict[str, Any]], args: argparse.Namespace, old_commit: str, new_commit: str) -> str:
    """The results as Markdown."""
    lines = [
        "# Named updates and `gradient_step`: training unchanged",
        "",
        f"`python benchmarks/update_refactor_check.py --old {args.old} --updates {args.updates} --seed {args.seed}`",
        f"(old: `{old_commit}`, new: `{new_commit}`; CPU, one thread, torch {torch.__version__}).",
        "",
        f"Each configuration: {args.updates} updates of `learn` on the same tiny dataset (Pendulum-v1, 5 random episodes),",
        "in a fresh process for each tree. Compared bit for bit (`torch.equal`): the policy's `state_dict` and every",
        "optimizer's state (Adam moments, steps), the metrics `train_step` returned at every update, and the policy's",
        "constructor arguments as `policy.save` writes them (JSON text, in order).",
        "",
        "| configuration | tensors | differing tensors | max abs difference | metrics (names, order, values) "
        "| constructor arguments | identical |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, result in results.items():
        metrics = "same" if result["metric_names_equal"] and result["metric_values_equal"] else "differ"
        lines.append(
            f"| {name} | {result['tensors']} | {len(result['different']) + len(result['missing_or_extra'])} | "
            f"{result['max_abs_difference']:.3g} | {metrics} | {'same' if result['constructor_equal'] else 'differ'} | "
            f"{'yes' if identical(result) else '**no**'} |"
        )
    verdict = "all bit-identical" if all(identical(r) for r in results.values()) else "SOME DIFFER"
    imports = {(r["old_import"], r["new_import"]) for r in results.values()}
    lines += ["", f"Result: {verdict}.", "", "Imported from (old, new): " + "; ".join(f"`{o}`, `{n}`" for o, n in imports), ""]
    return "\n".join(lines)


def git_commit(tree: Path) -> str:
    """The short commit of ``tree`` (with ``+changes`` when its working tree differs from it)."""
    commit = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "sb3_tap"], capture_output=True, text=True)
    return commit.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", type=Path, help="checkout of the code before the refactoring")
    parser.add_argument("--new", type=Path, default=REPO, help="checkout to check (default: this repository)")
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", nargs="+", choices=list(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--output", type=Path, default=RESULTS / "update_refactor_check.md")
    parser.add_argument("--worker", choices=list(CONFIGS), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        train_worker(args.worker, args.updates, args.seed, args.output)
        return 0
    if args.old is None:
        parser.error("--old is required: a checkout of the code before the refactoring")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        write_tiny_dataset(work / "datasets")
        results = {}
        for name in args.only:
            old = run_worker(args.old.resolve(), name, args.updates, args.seed, work, "old")
            new = run_worker(args.new.resolve(), name, args.updates, args.seed, work, "new")
            results[name] = compare(old, new)
            print(f"{name}: {'identical' if identical(results[name]) else 'DIFFERENT'} {json.dumps(results[name])}")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(report(results, args, git_commit(args.old), git_commit(args.new)))
    print(f"wrote {args.output}")
    return 0 if all(identical(result) for result in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

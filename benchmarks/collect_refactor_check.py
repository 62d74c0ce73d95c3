"""``sb3-tap collect`` writes the same datasets after dataset generation moved from ``sb3_tap/data/`` to
``sb3_tap/collect/``: the same tiny SAC run through the old and the new command line, compared episode by episode.

    python benchmarks/collect_refactor_check.py --old /tmp/exp_tree

``--old`` is a checkout of the code before the move (commit 3f3d76e: ``python -m sb3_tap.data.collect``), ``--new``
the one to check (default: this repository: ``python -m sb3_tap.collect``). Each runs in a fresh process with its own
temporary ``MINARI_DATASETS_PATH``, one torch thread, the same arguments (Pendulum-v1, 300 SAC steps, all three
datasets, the random-policy baseline for the medium checkpoint). Compared exactly: every episode's observations,
actions, rewards, terminations and truncations, each dataset's metadata (reference scores, description, spaces, env
spec, sizes) and the run's ``summary.json`` (checkpoint steps and returns; paths differ by folder only). Writes
``benchmarks/results/architecture/collect_refactor_check.md``; exits 1 when anything differs.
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

import numpy as np

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "architecture"
NAMESPACE = "check"
ARGS = [
    "--env", "Pendulum-v1", "--namespace", NAMESPACE, "--sac-steps", "300", "--learning-starts", "100",
    "--checkpoint-freq", "100", "--eval-episodes", "2", "--dataset-steps", "400", "--random-episodes", "3",
    "--medium-baseline", "random", "--no-progress",
]  # fmt: skip
MODULES = {"old": "sb3_tap.data.collect", "new": "sb3_tap.collect"}
METADATA = ("ref_min_score", "ref_max_score", "description", "algorithm_name", "total_episodes", "total_steps")


def run_collect(tree: Path, label: str, work: Path) -> Path:
    """``python -m MODULE ARGS`` with ``sb3_tap`` from ``tree``; returns the datasets root."""
    root, run_dir = work / label / "datasets", work / label / "run"
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MINARI_DATASETS_PATH": str(root)}
    # One torch thread, as the tests run SAC (a busy 2-core machine makes more threads slower, not faster).
    code = (
        "import runpy, sys, torch; torch.set_num_threads(1); sys.argv = ['collect', *sys.argv[1:]]; "
        f"runpy.run_module({MODULES[label]!r}, run_name='__main__')"
    )
    subprocess.run([sys.executable, "-c", code, *ARGS, "--work-dir", str(run_dir)], check=True, env=env, cwd=work)
    return work / label


def read_datasets(folder: Path) -> dict[str, Any]:
    """Every dataset of the run: its episodes' arrays and metadata; and the summary without folder names."""
    import minari

    os.environ["MINARI_DATASETS_PATH"] = str(folder / "datasets")
    datasets = {}
    for dataset_id in sorted(minari.list_local_datasets()):
        dataset = minari.load_dataset(dataset_id)
        metadata = {key: dataset.storage.metadata.get(key) for key in METADATA}
        metadata["spaces"] = repr((dataset.observation_space, dataset.action_space))
        metadata["env_spec"] = dataset.spec.env_spec.to_json() if dataset.spec.env_spec else None
        episodes = [
            {
                "observations": episode.observations,
                "actions": episode.actions,
                "rewards": episode.rewards,
                "terminations": episode.terminations,
                "truncations": episode.truncations,
            }
            for episode in dataset.iterate_episodes()
        ]
        datasets[dataset_id] = {"metadata": metadata, "episodes": episodes}
    summary = json.loads((folder / "run" / "summary.json").read_text())
    for checkpoint in summary["checkpoints"]:
        checkpoint["path"] = Path(checkpoint["path"]).name
    return {"datasets": datasets, "summary": summary}


def compare(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """Dataset by dataset: same ids, metadata, and episodes array for array."""
    rows = {}
    for dataset_id in sorted(set(old["datasets"]) | set(new["datasets"])):
        if dataset_id not in old["datasets"] or dataset_id not in new["datasets"]:
            rows[dataset_id] = {"present_in_both": False}
            continue
        a, b = old["datasets"][dataset_id], new["datasets"][dataset_id]
        same_episodes = len(a["episodes"]) == len(b["episodes"]) and all(
            np.array_equal(x[key], y[key]) for x, y in zip(a["episodes"], b["episodes"], strict=True) for key in x
        )
        rows[dataset_id] = {
            "present_in_both": True,
            "episodes": len(a["episodes"]),
            "steps": a["metadata"]["total_steps"],
            "metadata_equal": a["metadata"] == b["metadata"],
            "episodes_equal": same_episodes,
        }
    return {"datasets": rows, "summary_equal": old["summary"] == new["summary"]}


def identical(result: dict[str, Any]) -> bool:
    """Whether both runs wrote the same datasets and summary."""
    rows = result["datasets"].values()
    return bool(rows) and result["summary_equal"] and all(
        row["present_in_both"] and row["metadata_equal"] and row["episodes_equal"] for row in rows
    )


def report(result: dict[str, Any], old_tree: Path) -> str:
    """The result as Markdown."""
    lines = [
        "# `sb3-tap collect` after the move to `sb3_tap/collect/`: the same datasets",
        "",
        f"`python benchmarks/collect_refactor_check.py --old {old_tree}`: `python -m sb3_tap.data.collect` (old) and",
        "`python -m sb3_tap.collect` (new, what `sb3-tap collect` runs) with the same arguments, one torch thread, CPU:",
        "",
        f"    {' '.join(ARGS)}",
        "",
        "| dataset | episodes | steps | metadata | episodes (every array) |",
        "|---|---|---|---|---|",
    ]
    for dataset_id, row in result["datasets"].items():
        if not row["present_in_both"]:
            lines.append(f"| {dataset_id} | - | - | **only in one run** | - |")
            continue
        metadata = "same" if row["metadata_equal"] else "**differ**"
        episodes = "same" if row["episodes_equal"] else "**differ**"
        lines.append(f"| {dataset_id} | {row['episodes']} | {row['steps']} | {metadata} | {episodes} |")
    summary = "same" if result["summary_equal"] else "**differs**"
    verdict = "identical" if identical(result) else "DIFFERENT"
    lines += ["", f"`summary.json` (checkpoints, chosen steps, reference scores): {summary}. Result: {verdict}.", ""]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", type=Path, required=True, help="checkout of the code before the move")
    parser.add_argument("--new", type=Path, default=REPO, help="checkout to check (default: this repository)")
    parser.add_argument("--output", type=Path, default=RESULTS / "collect_refactor_check.md")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        old = read_datasets(run_collect(args.old.resolve(), "old", work))
        new = read_datasets(run_collect(args.new.resolve(), "new", work))
    result = compare(old, new)
    print(json.dumps(result, indent=1))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(report(result, args.old))
    print(f"wrote {args.output}")
    return 0 if identical(result) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Turn a trained zoo run into the committed benchmark model: weights only, with a README saying where it came from.

    python benchmarks/export_model.py logs/benchmark_models/tap_hopper_medium_cpu
    # -> benchmarks/models/tap_hopper_medium_cpu.zip (save(..., include_optimizer=False)) and benchmarks/models/README.md

The run's final model (``<dataset-slug>.zip``; ``--model`` picks another file of the run, e.g. ``best_model.zip``) is
loaded, saved without optimizer state and loaded back, and the reloaded file must plan exactly as the run's model on
``--check-observations`` observations (deterministic planning, fp32 and bf16) before anything is kept. The README
records the command that trained the run (``command.txt``), its score (``result.json``), the architecture and planning
settings, and the file's size and SHA-256. The file must be at most ``--max-mb`` MB and, unless ``--dataset any``,
the run must have been trained on ``--dataset`` (default ``sb3tap/hopper/medium-v0``): a model of another dataset is
not written under the benchmark's name by mistake.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sb3_tap.common.model_files import UnsafeModelFileError
from sb3_tap.tap import TAP
from sb3_tap.zoo.runs import RunDir

MODELS = Path(__file__).parent / "models"
DEFAULT_OUT = MODELS / "tap_hopper_medium_cpu.zip"
DEFAULT_DATASET = "sb3tap/hopper/medium-v0"


def display_path(path: Path) -> str:
    """``path`` relative to the repository when it lies inside it (the README must not name this machine's folders)."""
    try:
        return str(path.resolve().relative_to(Path(__file__).resolve().parent.parent))
    except ValueError:
        return str(path)


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def git_commit() -> str:
    """The short commit of the working tree (``unknown`` outside a git checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def check_same_plans(source: TAP, exported: TAP, n_observations: int) -> None:
    """Raise a ValueError unless ``exported`` picks the same actions as ``source`` (fp32 and bf16, deterministic).

    :param source: the run's model
    :param exported: the weights-only file, loaded back
    :param n_observations: observations (around the observation mean) planned in one batch
    """
    rng = np.random.default_rng(0)
    mean, std = source.policy.obs_mean.cpu().numpy(), source.policy.obs_std.cpu().numpy()
    observations = (mean + 0.5 * std * rng.normal(size=(n_observations, len(mean)))).astype(np.float32)
    saved_precision = source.policy.mixed_precision
    for bf16 in (False, True):
        source.policy.mixed_precision = exported.policy.mixed_precision = bf16
        expected, _ = source.predict(observations, deterministic=True)
        given, _ = exported.predict(observations, deterministic=True)
        if not np.array_equal(expected, given):
            raise ValueError(
                f"the exported file plans differently from the run's model ({'bf16' if bf16 else 'fp32'}): expected "
                f"actions {expected[:2].tolist()}, given {given[:2].tolist()} (max abs difference "
                f"{float(np.abs(expected - given).max()):.3g})"
            )
    source.policy.mixed_precision = exported.policy.mixed_precision = saved_precision


def score_line(result: dict[str, Any] | None) -> str:
    """The run's score as the README states it, from its ``result.json``."""
    if result is None:
        return "no result.json: the run is not complete"
    final = result.get("final")
    if not final or "normalized_score" not in final:
        return f"not evaluated (result.json has no final evaluation; {result.get('n_timesteps')} updates)"
    text = (
        f"D4RL normalised score **{final['normalized_score']:.1f} +- {final['normalized_score_se']:.1f}** (s.e.) over "
        f"{final['episodes']} episodes of the final model at update {final['timesteps']} (mean return "
        f"{final['mean_return']:.0f}, mean episode length {final['mean_ep_length']:.0f})"
    )
    best = result.get("best")
    if best:
        text += f"; best evaluation {best['normalized_score']:.1f} at update {best['timesteps']}"
    return text


def write_readme(
    path: Path, out: Path, model_path: Path, run: RunDir | None, result: dict[str, Any] | None, model: TAP, argv: list[str]
) -> None:
    """The README of the exported model: where it came from, what it is, how it was exported."""
    policy = model.policy
    arch, config = policy.architecture, policy.planning
    command = "(not a zoo run: no command.txt)"
    if run is not None and (run.path / "command.txt").is_file():
        # a resumed run appends a line per session
        command = "`; `".join(line.strip() for line in (run.path / "command.txt").read_text().splitlines() if line.strip())
    prior_layers = arch.get("prior_n_layer") or arch["n_layer"]
    size = out.stat().st_size
    lines = [
        "# Benchmark models",
        "",
        f"`{out.name}`: a trained TAP model of `{', '.join(model.dataset_ids) or 'unknown dataset'}`, saved without "
        "optimizer state (`model.save(path, include_optimizer=False)`): it plans exactly as the run's model; training it "
        "further restarts the optimizers (`learn` warns). Used by `benchmarks/latency.py` (its trained-weights rows, "
        "the headline of the latency figures) and by `tests/test_tap_trained_planning.py`.",
        "",
        "| | |",
        "|---|---|",
        f"| file | `{out.name}`, {size / 1e6:.1f} MB ({size} bytes), SHA-256 `{sha256(out)}` |",
        f"| trained by | `{command}` |",
        f"| source | `{display_path(model_path)}` ({model_path.stat().st_size / 1e6:.1f} MB with optimizer state) |",
        f"| score | {score_line(result)} |",
        f"| updates | {model.num_timesteps} (seed {model.seed}) |",
        f"| architecture | VQ-VAE {arch['n_layer']} layers, prior {prior_layers} layers, {arch['n_head']} heads, width "
        f"{arch['n_embd']}, K = {arch['n_codes']} codes of width {arch['code_dim']}, L = {arch['latent_step']}, "
        f"T = {arch['sequence_length']} |",
        f"| planning settings saved | H = {config.horizon}, B = {config.beam_width}, E = {config.expansion}, alpha = "
        f"{config.ood_weight:g}, beta = {config.prob_threshold:g}, ood_threshold {config.ood_threshold}, deduplicate "
        f"{config.deduplicate}, bf16 planning {policy.mixed_precision} |",
        f"| exported by | `python {' '.join(argv)}` on {datetime.date.today().isoformat()}, sb3_tap commit "
        f"{git_commit()}, torch {torch.__version__} |",
        "",
        f'Load it with `TAP.load("{display_path(out)}")` (no dataset needed to plan).',
        "",
    ]
    path.write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="zoo run directory (logs/<algo>/<dataset>_<N> or a --run-dir)")
    parser.add_argument("--model", type=Path, default=None, help="model file of the run (default: its final model)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"the weights-only file (default: {DEFAULT_OUT})")
    parser.add_argument("--readme", type=Path, default=None, help="README to write (default: README.md beside --out)")
    parser.add_argument("--dataset", default=DEFAULT_DATASET, help="dataset the run must be trained on ('any': no check)")
    parser.add_argument("--max-mb", type=float, default=20.0, help="largest file accepted, in MB")
    parser.add_argument("--check-observations", type=int, default=8)
    parser.add_argument("--allow-pickle", action="store_true", help="read a model saved in SB3's pickling format")
    args = parser.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))

    run = RunDir(args.run)
    model_path = args.model if args.model is not None else run.final_model()
    if not model_path.is_file():
        raise SystemExit(f"no model file {model_path}: expected the run's final model (is the run complete?)")
    try:
        model = TAP.load(model_path, device="cpu", allow_pickle=args.allow_pickle)
    except UnsafeModelFileError as error:
        raise SystemExit(f"{error}\n(here: pass --allow-pickle, for a run of your own)") from error
    datasets = list(model.dataset_ids) or list(run.args().get("datasets", []))
    if args.dataset != "any" and datasets != [args.dataset]:
        raise SystemExit(
            f"{model_path} was trained on {datasets}, expected [{args.dataset!r}] (pass --dataset any to export it anyway, "
            "to another --out)"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    # written beside the destination first: a failed check or size leaves no file under the benchmark's name
    with tempfile.TemporaryDirectory(dir=args.out.parent) as scratch:
        candidate = Path(scratch) / args.out.name
        model.save(candidate, include_optimizer=False)
        size_mb = candidate.stat().st_size / 1e6
        if size_mb > args.max_mb:
            raise SystemExit(f"the weights-only file is {size_mb:.1f} MB, expected at most --max-mb {args.max_mb:g} MB")
        check_same_plans(model, TAP.load(candidate, device="cpu"), args.check_observations)
        os.replace(candidate, args.out)
    readme = args.readme if args.readme is not None else args.out.parent / "README.md"
    shown = ["benchmarks/export_model.py", *(sys.argv[1:] if argv is None else argv)]
    write_readme(readme, args.out, model_path, run if run.is_run() else None, run.result(), model, shown)
    print(f"{args.out}: {args.out.stat().st_size / 1e6:.1f} MB (from {model_path.stat().st_size / 1e6:.1f} MB); {readme}")
    print(f"score: {score_line(run.result())}")


if __name__ == "__main__":
    main()

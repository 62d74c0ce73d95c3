"""What bf16 autocast does to TAP's training losses and speed: the same run in float32 and in bfloat16.

    MINARI_DATASETS_PATH=../shared/datasets python benchmarks/mixed_precision.py [--updates 1000] [--threads 1] \
        [--out-name mixed_precision]

Both runs use the CPU-sized TAP configuration of ``benchmarks/tap_hopper.py`` on sb3tap/hopper/medium-v0, the same
seed (same initial weights and the same batches), ``--updates`` gradient updates of which the first 60% train the
VQ-VAE and the rest the prior. The losses are SB3's logged means over each ``--log-interval`` updates; the table
compares them at every logged point and the relative difference of the last VQ-VAE-stage and last prior-stage values.
Writes ``benchmarks/results/<--out-name>.{csv,md}``. On a CPU without native bfloat16, ``mixed_precision=True`` trains in
float32 (``sb3_tap.common.precision``); the bf16 run here forces bfloat16 anyway, to measure what the emulation costs.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from pathlib import Path

import torch
from stable_baselines3.common.logger import configure
from tap_hopper import CONFIG as HOPPER_CONFIG  # the script's folder is on sys.path
from tap_hopper import DATASET

from sb3_tap.common import precision as precision_module
from sb3_tap.tap import TAP

# the CPU-sized configuration of benchmarks/tap_hopper.py; precision is what this script varies
CONFIG = {key: value for key, value in HOPPER_CONFIG.items() if key != "mixed_precision"}
LOSSES = ("train/reconstruction_loss", "train/commitment_loss", "train/codebook_perplexity", "train/prior_loss")
RESULTS = Path(__file__).parent / "results"


def train(precision: str, updates: int, log_interval: int, seed: int, work_dir: Path) -> tuple[list[dict], float]:
    """Train one run; return its logged rows (update, losses) and its updates per second."""
    folder = work_dir / precision
    model = TAP("MlpPolicy", DATASET, seed=seed, prior_start=0.6, mixed_precision=precision == "bf16", verbose=0, **CONFIG)
    assert model.uses_bfloat16 == (precision == "bf16")
    model.set_logger(configure(str(folder), ["csv"]))
    start = time.perf_counter()
    model.learn(updates, log_interval=log_interval)
    rate = updates / (time.perf_counter() - start)
    with open(folder / "progress.csv", newline="") as handle:
        rows = [
            {"update": int(float(row["train/n_updates"]))} | {key: float(row[key]) for key in LOSSES if row.get(key)}
            for row in csv.DictReader(handle)
        ]
    return rows, rate


def matmul_ms(dtype: torch.dtype, repeats: int = 20) -> float:
    """Milliseconds of one (1920 x 512) @ (512 x 2048) matmul: a batch of 128 windows of 15 steps through a 4x MLP of
    width 512, the size sb3_tap/common/precision.py quotes."""
    x, w = torch.randn(1920, 512, dtype=dtype), torch.randn(2048, 512, dtype=dtype)
    for _ in range(3):
        x @ w.t()
    start = time.perf_counter()
    for _ in range(repeats):
        x @ w.t()
    return 1000 * (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=1000)
    parser.add_argument("--log-interval", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work-dir", type=Path, default=Path("logs/benchmark_mixed_precision"))
    parser.add_argument("--out-name", default="mixed_precision", help="file name (no suffix) under benchmarks/results/")
    parser.add_argument("--matmul-only", action="store_true", help="only time the matmul, in both precisions")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    native = precision_module.native_bfloat16("cpu")
    matmuls = {name: matmul_ms(dtype) for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16))}
    matmul_line = (
        f"One (1920 x 512) @ (512 x 2048) matmul: fp32 {matmuls['fp32']:.1f} ms, bf16 {matmuls['bf16']:.1f} ms"
        f" ({matmuls['bf16'] / matmuls['fp32']:.2f}x the time)."
    )
    native_line = f"This CPU has native bfloat16 (oneDNN): {'yes' if native else 'no: bf16 is emulated'}."
    if args.matmul_only:
        RESULTS.mkdir(exist_ok=True)
        lines = [
            "# bfloat16 against float32: one matmul",
            "",
            f"`python benchmarks/mixed_precision.py --matmul-only --out-name {args.out_name}`: {args.threads} torch"
            f" thread(s), torch {torch.__version__}, 1-min load {os.getloadavg()[0]:.1f} at write time (2 shared cores).",
            "",
            native_line,
            matmul_line,
        ]
        (RESULTS / f"{args.out_name}.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
        return
    if not native:  # measure the emulated bfloat16 the package would otherwise avoid
        precision_module.native_bfloat16 = lambda device: True
    runs = {}
    for precision in ("fp32", "bf16"):
        runs[precision] = train(precision, args.updates, args.log_interval, args.seed, args.work_dir)
        print(f"{precision}: {runs[precision][1]:.2f} updates/s", flush=True)
    (fp32_rows, fp32_rate), (bf16_rows, bf16_rate) = runs["fp32"], runs["bf16"]
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / f"{args.out_name}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["update", "loss", "fp32", "bf16"])
        for a, b in zip(fp32_rows, bf16_rows, strict=True):
            for key in LOSSES:
                if key in a and key in b:
                    writer.writerow([a["update"], key, a[key], b[key]])
    lines = [
        "# TAP training in float32 and in bfloat16 autocast",
        "",
        f"`python benchmarks/mixed_precision.py --updates {args.updates} --out-name {args.out_name}`: {DATASET}, width"
        " 128 x 3 layers, batch 128, "
        f"same seed, the first 60% of the updates on the VQ-VAE, then the prior; {args.threads} torch thread(s), "
        f"torch {torch.__version__}, 1-min load {os.getloadavg()[0]:.1f} at write time (2 shared cores).",
        "",
        native_line + ("" if native else " The bf16 run forces it."),
        matmul_line,
        "",
        f"Speed: fp32 {fp32_rate:.2f} updates/s, bf16 {bf16_rate:.2f} updates/s ({bf16_rate / fp32_rate:.2f}x).",
        "",
        "| update | " + " | ".join(f"{key.split('/')[1]} fp32 / bf16" for key in LOSSES) + " |",
        "|---|" + "---|" * len(LOSSES),
    ]
    for a, b in zip(fp32_rows, bf16_rows, strict=True):
        cells = [f"{a[key]:.4g} / {b[key]:.4g}" if key in a and key in b else "-" for key in LOSSES]
        lines.append(f"| {a['update']} | " + " | ".join(cells) + " |")
    last_vq = [(a, b) for a, b in zip(fp32_rows, bf16_rows, strict=True) if "train/reconstruction_loss" in a]
    last_prior = [(a, b) for a, b in zip(fp32_rows, bf16_rows, strict=True) if "train/prior_loss" in a]
    lines.append("")
    for name, pairs, key in (("reconstruction", last_vq, LOSSES[0]), ("prior", last_prior, LOSSES[3])):
        if pairs:
            a, b = pairs[-1]
            lines.append(f"Last {name} loss: fp32 {a[key]:.4g}, bf16 {b[key]:.4g} (bf16 {100 * (b[key] / a[key] - 1):+.1f}%).")
    (RESULTS / f"{args.out_name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

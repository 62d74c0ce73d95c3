"""Decision latency of TAP and of the Trajectory-Transformer baseline on this CPU (Figure 1b / Section 4.4 of the paper).

    python benchmarks/latency.py                       # every sweep (about 30 min on one thread, most of it TT)
    python benchmarks/latency.py --only tap            # the TAP sweeps only; --only tt / accuracy / compile likewise
    python benchmarks/latency.py --report              # rebuild latency.md / latency.png from latency.csv

Writes ``benchmarks/results/latency.csv`` (one row per setting; a partial run replaces only the rows it measured),
``latency.png`` (decision time against the state-action dimension D, log scale, both planners) and ``latency.md`` (the
tables, with a machine line: CPU, cores, torch, threads, load average).

Every model has random weights, is in ``eval()`` mode and plans under ``torch.inference_mode`` with a fixed number of
torch threads (default 1: on a shared 2-core machine a second thread mostly waits for the other jobs). A TAP decision
is one ``policy.predict`` (normalisation, planning, action extraction) after warm-up decisions; a TT decision is one
``TTPolicy.plan``. Planning cost does not depend on the weights for either planner (no branch depends on the values),
so random weights time a decision like trained ones. The medians and interquartile ranges are over ``--tap-decisions``
decisions for TAP and a few for TT (how many is in each row), and every row records the 1-minute load average before
and after it. The accuracy check (bf16 planning against fp32 planning) uses the trained hopper model when
``logs/benchmark_tap_hopper/final_model.zip`` exists, else random weights.

Sweeps (width 128, 4 layers, 4 heads, B=64, E=4, H=15 unless varied):

* ``dim``: D = S + A in {14, 23, 37, 71, 150, 300} (hopper 11+3, halfcheetah 17+6, ant 29+8, pen 45+24 — whose S+A is
  69; the paper's 71 counts TT's reward and value tokens — then synthetic 120+30 and 240+60), TAP in fp32 and bf16, TT
  in fp32 (TT with the same B and E, TT's 5-transition context window). A TT setting whose decision is predicted
  (from the smaller D) to take longer than ``--tt-max-seconds`` is not run; its row is the extrapolation, marked so.
* ``horizon``: TAP on hopper, H in {3, 9, 15, 21, 33} (training sequence_length max(24, H)).
* ``envs``: TAP on hopper, 1, 4 and 16 observations planned in one call (time per call and per env).
* ``width``: TAP on hopper at width 128 and 512 (the paper's size).
* ``compile``: TAP bf16 on hopper with ``torch.compile`` applied to every transformer block's forward (unpacked
  bf16 copies), against eager.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import math
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from sb3_tap.baselines.tt import random_tt_policy, time_tt_decisions
from sb3_tap.common import transformer as transformer_module
from sb3_tap.common.transformer import FUSED_MIN_KEYS
from sb3_tap.tap import TAP, TAPPolicy
from sb3_tap.tap.planning import PlannerConfig

RESULTS = Path(__file__).parent / "results"
TRAINED_MODEL = Path(__file__).parent.parent / "logs" / "benchmark_tap_hopper" / "final_model.zip"
DIMS = {14: (11, 3), 23: (17, 6), 37: (29, 8), 71: (45, 24), 150: (120, 30), 300: (240, 60)}
HORIZONS = (3, 9, 15, 21, 33)
N_ENVS = (1, 4, 16)
WIDTHS = (128, 512)
PRECISIONS = ("fp32", "bf16")
BASE = dict(width=128, layers=4, heads=4, beam=64, expansion=4, horizon=15)
FIELDS = [
    "planner",
    "sweep",
    "D",
    "obs_dim",
    "act_dim",
    "width",
    "layers",
    "beam",
    "expansion",
    "horizon",
    "n_envs",
    "precision",
    "variant",
    "n_decisions",
    "median_ms",
    "q25_ms",
    "q75_ms",
    "per_env_ms",
    "median_cpu_ms",
    "load_before",
    "load_after",
    "status",
]
KEY = ("planner", "sweep", "D", "width", "horizon", "n_envs", "precision", "variant")


def load_average() -> float:
    return os.getloadavg()[0]


def machine_line(threads: int) -> str:
    model = "unknown CPU"
    with open("/proc/cpuinfo") as cpuinfo:
        for line in cpuinfo:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return (
        f"{model}, {os.cpu_count()} cores (shared with other jobs), torch {torch.__version__}, {threads} torch thread(s), "
        f"Python {platform.python_version()}, 1/5/15-min load average {' / '.join(f'{x:.2f}' for x in os.getloadavg())} "
        f"at write time"
    )


# -- TAP ---------------------------------------------------------------------------------------------------------------


def random_tap_policy(
    obs_dim: int, act_dim: int, width: int, layers: int, heads: int, beam: int, expansion: int, horizon: int, bf16: bool
) -> TAPPolicy:
    """A TAP policy with random (GPT-initialised) weights, in eval mode; code width = model width, K = 512 codes."""
    torch.manual_seed(0)
    policy = TAPPolicy(
        spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        lambda _: 1e-3,
        n_layer=layers,
        n_head=heads,
        n_embd=width,
        code_dim=width,
        sequence_length=max(24, horizon),
        planner=PlannerConfig(horizon=horizon, beam_width=beam, expansion=expansion),
        mixed_precision=bf16,
    )
    return policy.eval()


def time_decisions(
    decide: Callable[[np.ndarray], Any], observations: np.ndarray, n_decisions: int, n_warmup: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and process-CPU milliseconds of ``decide`` on ``n_decisions`` batches of observations, after
    ``n_warmup`` more (CPU time: less sensitive to the other jobs of a shared machine)."""
    for index in range(n_warmup):
        decide(observations[index % len(observations)])
    times, cpu_times = [], []
    for index in range(n_decisions):
        start, cpu_start = time.perf_counter(), time.process_time()
        decide(observations[index % len(observations)])
        times.append(1000 * (time.perf_counter() - start))
        cpu_times.append(1000 * (time.process_time() - cpu_start))
    return np.asarray(times), np.asarray(cpu_times)


def tap_row(sweep: str, D: int, n_envs: int, precision: str, n_decisions: int, variant: str = "", **sizes: Any) -> dict:
    settings = {**BASE, **sizes}
    obs_dim, act_dim = DIMS[D]
    policy = random_tap_policy(obs_dim, act_dim, bf16=precision == "bf16", **settings)
    observations = np.random.default_rng(0).normal(size=(8, n_envs, obs_dim)).astype(np.float32)
    status = "measured"
    if variant in DESIGN_VARIANTS["fp32"] + DESIGN_VARIANTS["bf16"]:
        design_variant(policy, variant)
    elif variant == "compile":
        compile_blocks(policy)
        start = time.perf_counter()
        for obs in observations[:3]:  # compilation happens here, not in the timed decisions
            policy.predict(obs, deterministic=True)
        status = f"measured (compilation and first plans: {time.perf_counter() - start:.0f} s)"
    load_before = load_average()
    times, cpu_times = time_decisions(lambda obs: policy.predict(obs, deterministic=True), observations, n_decisions)
    return summary_row("TAP", sweep, D, settings, n_envs, precision, variant, times, cpu_times, load_before, status)


def summary_row(
    planner, sweep, D, settings, n_envs, precision, variant, times, cpu_times, load_before, status="measured"
) -> dict:
    obs_dim, act_dim = DIMS[D]
    q25, q50, q75 = np.percentile(times, [25, 50, 75])
    return dict(
        planner=planner,
        sweep=sweep,
        D=D,
        obs_dim=obs_dim,
        act_dim=act_dim,
        width=settings["width"],
        layers=settings["layers"],
        beam=settings["beam"],
        expansion=settings["expansion"],
        horizon=settings["horizon"],
        n_envs=n_envs,
        precision=precision,
        variant=variant,
        n_decisions=len(times),
        median_ms=round(float(q50), 2),
        q25_ms=round(float(q25), 2),
        q75_ms=round(float(q75), 2),
        per_env_ms=round(float(q50) / n_envs, 2),
        median_cpu_ms=round(float(np.median(cpu_times)), 2),
        load_before=round(load_before, 2),
        load_after=round(load_average(), 2),
        status=status,
    )


def use_unpacked_bf16_copies(policy: TAPPolicy) -> tuple[Any, Any]:
    """Make the policy plan with plain bfloat16 copies of its VQ-VAE and prior (no oneDNN packing); returns them."""
    policy._bf16_modules = (
        copy.deepcopy(policy.vqvae).to(torch.bfloat16).eval(),
        copy.deepcopy(policy.prior).to(torch.bfloat16).eval(),
    )
    return policy._bf16_modules


def compile_blocks(policy: TAPPolicy) -> None:
    """Plan with plain bfloat16 copies whose transformer blocks' forwards go through ``torch.compile``.

    The copies are not packed (inductor generates its own matmul calls and fuses the elementwise work around them);
    ``dynamic=True`` because the first step decodes a varying number of distinct codes and the caches grow per step.
    """
    vqvae, prior = use_unpacked_bf16_copies(policy)
    for transformer in (vqvae.decoder, prior.transformer):
        for block in transformer.blocks:
            block.forward = torch.compile(block.forward, dynamic=True)


def tap_sweeps(n_decisions: int, rows: list[dict]) -> None:
    for precision in PRECISIONS:
        for D in DIMS:
            rows.append(tap_row("dim", D, 1, precision, n_decisions))
            report_row(rows[-1])
        for horizon in HORIZONS:
            rows.append(tap_row("horizon", 14, 1, precision, n_decisions, horizon=horizon))
            report_row(rows[-1])
        for n_envs in N_ENVS:
            rows.append(tap_row("envs", 14, n_envs, precision, n_decisions))
            report_row(rows[-1])
        for width in WIDTHS:
            rows.append(tap_row("width", 14, 1, precision, n_decisions, width=width))
            report_row(rows[-1])


# Each variant switches one optimisation off (or a second thread on); benchmarks/NOTES.md cites these rows.
DESIGN_VARIANTS = {
    "fp32": ("", "no-cache", "plain-attention", "sdpa-attention", "2-threads"),
    "bf16": ("", "no-cache", "unpacked", "autocast", "2-threads"),
}


def design_variant(policy: TAPPolicy, variant: str) -> None:
    """Apply a :data:`DESIGN_VARIANTS` change to a freshly built policy (undone by :func:`undo_design_variant`)."""
    if variant == "no-cache":
        policy.planner_config = dataclasses.replace(policy.planner_config, use_cache=False)
    elif variant in ("plain-attention", "sdpa-attention"):
        # fp32 CPU inference takes the fused kernel from FUSED_MIN_KEYS keys on: force one path for every call
        transformer_module.FUSED_MIN_KEYS = 10**9 if variant == "plain-attention" else 0
    elif variant == "unpacked":
        use_unpacked_bf16_copies(policy)
    elif variant == "autocast":
        # fp32 weights with bf16 autocast around the whole decision, instead of bf16 weight copies
        policy.mixed_precision = False
        predict = policy.predict

        def autocast_predict(*args: Any, **kwargs: Any) -> Any:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return predict(*args, **kwargs)

        policy.predict = autocast_predict  # type: ignore[method-assign]
    elif variant == "2-threads":
        torch.set_num_threads(2)
    elif variant:
        raise ValueError(f"unknown design variant {variant!r}")


def undo_design_variant(variant: str, threads: int) -> None:
    transformer_module.FUSED_MIN_KEYS = FUSED_MIN_KEYS
    torch.set_num_threads(threads)


def design_sweep(n_decisions: int, threads: int, rows: list[dict]) -> None:
    for precision, variants in DESIGN_VARIANTS.items():
        for variant in variants:
            try:
                rows.append(tap_row("design", 14, 1, precision, n_decisions, variant=variant))
            finally:
                undo_design_variant(variant, threads)
            report_row(rows[-1])


def compile_sweep(n_decisions: int, rows: list[dict]) -> None:
    for variant in ("", "compile"):
        rows.append(tap_row("compile", 14, 1, "bf16", n_decisions, variant=variant))
        report_row(rows[-1])


# -- TT ----------------------------------------------------------------------------------------------------------------


def tt_sweep(max_seconds: float, rows: list[dict]) -> None:
    measured: list[tuple[int, float]] = []
    settings = dict(BASE)
    for D, (obs_dim, act_dim) in DIMS.items():
        predicted = extrapolate(measured, D)
        if predicted is not None and predicted > max_seconds:
            times = np.asarray([1000 * predicted])
            rows.append(summary_row("TT", "dim", D, settings, 1, "fp32", "", times, times, load_average(), "extrapolated"))
            rows[-1]["n_decisions"] = 0
            report_row(rows[-1])
            continue
        policy = random_tt_policy(
            obs_dim,
            act_dim,
            n_embd=settings["width"],
            n_layer=settings["layers"],
            n_head=settings["heads"],
            beam_width=settings["beam"],
            n_expand=settings["expansion"],
            horizon=settings["horizon"],
        )
        # a few decisions: they take seconds to minutes; one untimed warm-up where that is cheap
        expected = predicted if predicted is not None else 5.0
        n_decisions = 5 if expected < 20 else 3 if expected < 60 else 1
        load_before = load_average()
        timing = time_tt_decisions(policy, n_decisions=n_decisions, n_warmup=1 if expected < 20 else 0)
        times, cpu_times = 1000 * np.asarray(timing["times_s"]), 1000 * np.asarray(timing["cpu_times_s"])
        rows.append(summary_row("TT", "dim", D, settings, 1, "fp32", "", times, cpu_times, load_before))
        # extrapolate from CPU time: wall time on a shared machine mostly measures the other jobs
        measured.append((D, float(np.median(cpu_times)) / 1000))
        report_row(rows[-1])


def extrapolate(measured: list[tuple[int, float]], D: int) -> float | None:
    """Seconds per decision at ``D`` from a power law through the last two measured points (None before two)."""
    if len(measured) < 2:
        return None
    (d0, t0), (d1, t1) = measured[-2:]
    exponent = math.log(t1 / t0) / math.log(d1 / d0)
    return t1 * (D / d1) ** exponent


# -- bf16 against fp32 plans -------------------------------------------------------------------------------------------


def accuracy_check(n_observations: int, model_path: Path) -> dict[str, Any]:
    """How often bf16 planning picks the fp32 plan, and how far the bf16 decoded returns are from fp32's.

    Uses the trained hopper model when there is one (observations from its dataset if it loads, else around the
    observation mean), else a random-weight policy with random observations.
    """
    rng = np.random.default_rng(0)
    if model_path.exists():
        policy = TAP.load(model_path, device="cpu").policy
        source = f"trained model {model_path}"
        observations = dataset_observations(n_observations, rng)
        if observations is None:
            mean, std = policy.obs_mean.cpu().numpy(), policy.obs_std.cpu().numpy()
            observations = (mean + std * rng.normal(size=(n_observations, len(mean)))).astype(np.float32)
            source += ", observations mean + std * N(0, 1)"
        else:
            source += ", observations from sb3tap/hopper/medium-v0"
    else:
        policy = random_tap_policy(*DIMS[14], bf16=False, **BASE)
        observations = rng.normal(size=(n_observations, DIMS[14][0])).astype(np.float32)
        source = "random weights (no trained model), observations N(0, 1)"
    policy.eval()
    obs_dim, act_dim = policy.obs_dim, policy.action_dim
    first_code = all_codes = 0
    action_errors, return_errors, objective_gaps = [], [], []
    for observation in observations:
        batch = torch.as_tensor(observation)[None]
        policy.mixed_precision = False
        reference = policy.plan(batch, deterministic=True)
        policy.mixed_precision = True
        candidate = policy.plan(batch, deterministic=True)
        first_code += int(candidate.codes[0, 0] == reference.codes[0, 0])
        all_codes += int(torch.equal(candidate.codes, reference.codes))
        action = slice(obs_dim, obs_dim + act_dim)
        action_errors.append(float((candidate.trajectory[0, 0, action] - reference.trajectory[0, 0, action]).abs().max()))
        # the bf16 plan's codes re-scored in fp32: decoding error of the return, and how much worse the choice is
        rescored = fp32_objective(policy, batch, candidate.codes)
        return_errors.append(abs(float(candidate.predicted_return[0]) - rescored[0]))
        objective_gaps.append(float(reference.objective[0]) - rescored[1])
    policy.mixed_precision = False
    n = len(observations)
    return dict(
        source=source,
        n_observations=n,
        first_code_match=first_code / n,
        all_codes_match=all_codes / n,
        first_action_max_abs_error_median=float(np.median(action_errors)),
        first_action_max_abs_error_max=float(np.max(action_errors)),
        predicted_return_abs_error_median=float(np.median(return_errors)),
        predicted_return_abs_error_max=float(np.max(return_errors)),
        fp32_objective_gap_median=float(np.median(objective_gaps)),
        fp32_objective_gap_max=float(np.max(objective_gaps)),
    )


def fp32_objective(policy: TAPPolicy, observation: torch.Tensor, codes: torch.Tensor) -> tuple[float, float]:
    """(predicted return, Eq. 4 objective) of ``codes`` under the fp32 model, computed from one full decode."""
    config = policy.planner_config
    with torch.inference_mode():
        normalized = policy.normalize_observation(observation.float())
        decoded = policy.vqvae.decode(policy.vqvae.quantizer.lookup(codes), normalized)
        logits = policy.prior.logits(normalized, codes[:, :-1])
    steps = torch.cat([decoded[..., :-1], torch.sigmoid(decoded[..., -1:])], -1) * policy.token_std + policy.token_mean
    rewards, values, flags = steps[0, :, -3], steps[0, :, -2], steps[0, :, -1]
    alive = torch.cumprod((flags < 0.5).float(), 0)
    discounts = config.discount ** torch.arange(len(rewards), dtype=torch.float32)
    predicted = float((discounts * rewards * alive).sum() + config.discount ** len(rewards) * values[-1] * alive[-1])
    log_prob = float(torch.log_softmax(logits.float(), -1).gather(-1, codes[..., None]).sum())
    penalty = config.ood_weight * min(log_prob, codes.shape[1] * math.log(config.prob_threshold))
    return predicted, predicted + penalty


def dataset_observations(n: int, rng: np.random.Generator) -> np.ndarray | None:
    """``n`` observations of the hopper medium dataset, or None when it cannot be loaded here."""
    try:
        import minari

        dataset = minari.load_dataset("sb3tap/hopper/medium-v0")
        episodes = list(dataset.iterate_episodes())
    except Exception:  # no dataset here: the caller falls back to synthetic observations
        return None
    observations = np.concatenate([np.asarray(e.observations[:-1]) for e in episodes])
    return observations[rng.choice(len(observations), n, replace=False)].astype(np.float32)


# -- output ------------------------------------------------------------------------------------------------------------


def report_row(row: dict) -> None:
    print(
        f"{row['planner']:>3} {row['sweep']:>7} D={row['D']:<3} w={row['width']:<3} H={row['horizon']:<2} "
        f"envs={row['n_envs']:<2} {row['precision']} {row['variant'] or '-':>7}: median {row['median_ms']:.1f} ms "
        f"(IQR {row['q25_ms']:.1f}-{row['q75_ms']:.1f}, cpu {row['median_cpu_ms']:.1f}, n={row['n_decisions']}, "
        f"load {row['load_before']:.2f}"
        f"->{row['load_after']:.2f}) {row['status']}",
        flush=True,
    )


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as handle:
        return list(csv.DictReader(handle))


def merge_rows(old: list[dict], new: list[dict]) -> list[dict]:
    """``old`` with the rows of ``new`` replacing those of the same setting (and the others appended)."""
    merged = {tuple(str(row[k]) for k in KEY): row for row in old}
    for row in new:
        merged[tuple(str(row[k]) for k in KEY)] = row
    return list(merged.values())


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def select(rows: list[dict], **where: Any) -> list[dict]:
    return [row for row in rows if all(str(row[k]) == str(v) for k, v in where.items())]


def fmt(row: dict | None, per_env: bool = False) -> str:
    if row is None:
        return "-"
    if row["status"] == "extrapolated":
        return f"~{float(row['median_ms']) / 1000:.0f} s (extrapolated, not run)"
    median, cpu = float(row["median_ms"]), float(row["median_cpu_ms"])
    text = f"{median:.1f} ({float(row['q25_ms']):.1f}-{float(row['q75_ms']):.1f}), cpu {cpu:.1f}"
    if median >= 1000:
        quartiles = f"{float(row['q25_ms']) / 1000:.1f}-{float(row['q75_ms']) / 1000:.1f}"
        text = f"{median / 1000:.1f} s ({quartiles}), cpu {cpu / 1000:.1f} s"
    text += f"; n={row['n_decisions']}, load {float(row['load_before']):.1f}"
    if per_env:
        text += f"; {float(row['per_env_ms']):.1f} per env"
    return text


def first(rows: list[dict]) -> dict | None:
    return rows[0] if rows else None


def write_markdown(rows: list[dict], accuracy: dict | None, threads: int, path: Path) -> None:
    lines = [
        "# Decision latency: TAP and TT on CPU",
        "",
        f"Machine: {machine_line(threads)}.",
        "",
        "Produced by `benchmarks/latency.py` (random weights, eval mode, inference mode). Cells: median wall-clock decision "
        "time in ms (interquartile range), median process CPU time per decision, number of timed decisions, 1-min load "
        "average when the setting started (the machine is shared: wall time above CPU time is time spent waiting for "
        "the other jobs). Unless varied: "
        "width 128, 4 layers, 4 heads, B=64, E=4, H=15, one env, K=512 codes, L=3.",
        "",
        "## Decision time against D = S + A (Figure 1b)",
        "",
        "| D | S+A | TAP fp32 | TAP bf16 | TT fp32 | TT fp32 / TAP fp32 (CPU time) |",
        "|---|---|---|---|---|---|",
    ]
    for D, (s, a) in DIMS.items():
        tap32 = first(select(rows, planner="TAP", sweep="dim", D=D, precision="fp32"))
        tap16 = first(select(rows, planner="TAP", sweep="dim", D=D, precision="bf16"))
        tt = first(select(rows, planner="TT", sweep="dim", D=D))
        # CPU time: both run on one thread, and TT's long decisions share the cores with other jobs more often
        ratio = f"{float(tt['median_cpu_ms']) / float(tap32['median_cpu_ms']):.0f}x" if tt and tap32 else "-"
        lines.append(f"| {D} | {s}+{a} | {fmt(tap32)} | {fmt(tap16)} | {fmt(tt)} | {ratio} |")
    lines += ["", "## TAP: planning horizon (hopper)", "", "| H | fp32 | bf16 |", "|---|---|---|"]
    for horizon in HORIZONS:
        cells = [fmt(first(select(rows, planner="TAP", sweep="horizon", horizon=horizon, precision=p))) for p in PRECISIONS]
        lines.append(f"| {horizon} | {' | '.join(cells)} |")
    lines += ["", "## TAP: observations planned in one call (hopper)", "", "| envs | fp32 | bf16 |", "|---|---|---|"]
    for n_envs in N_ENVS:
        cells = [fmt(first(select(rows, sweep="envs", n_envs=n_envs, precision=p)), per_env=True) for p in PRECISIONS]
        lines.append(f"| {n_envs} | {' | '.join(cells)} |")
    lines += ["", "## TAP: model width (hopper, 4 layers)", "", "| width | fp32 | bf16 |", "|---|---|---|"]
    for width in WIDTHS:
        cells = [fmt(first(select(rows, sweep="width", width=width, precision=p))) for p in PRECISIONS]
        lines.append(f"| {width} | {' | '.join(cells)} |")
    design = select(rows, sweep="design")
    if design:
        lines += [
            "",
            "## TAP: one optimisation off at a time (hopper, width 128)",
            "",
            "no-cache: full prefixes re-run at every step; plain/sdpa-attention: one attention path for every call; "
            "unpacked: bf16 copies without oneDNN weight packing; autocast: fp32 weights under bf16 autocast instead "
            "of bf16 copies; 2-threads: a second torch thread (the machine has 2 cores, shared).",
            "",
            "| variant | fp32 | bf16 |",
            "|---|---|---|",
        ]
        for variant in dict.fromkeys(DESIGN_VARIANTS["fp32"] + DESIGN_VARIANTS["bf16"]):
            cells = [fmt(first(select(rows, sweep="design", variant=variant, precision=p))) for p in PRECISIONS]
            lines.append(f"| {variant or 'as shipped'} | {' | '.join(cells)} |")
    compiled = select(rows, sweep="compile")
    if compiled:
        lines += ["", "## TAP bf16: torch.compile of the transformer blocks (hopper)", "", "| variant | bf16 |", "|---|---|"]
        for row in compiled:
            lines.append(f"| {row['variant'] or 'eager'} ({row['status']}) | {fmt(row)} |")
    if accuracy is not None:
        lines += [
            "",
            "## bf16 planning against fp32 planning",
            "",
            f"{accuracy['source']}; {int(accuracy['n_observations'])} observations, deterministic planning (same seed).",
            "",
            "| quantity | value |",
            "|---|---|",
            f"| first code equal to fp32's | {100 * accuracy['first_code_match']:.0f}% |",
            f"| whole code sequence equal | {100 * accuracy['all_codes_match']:.0f}% |",
            f"| first action, max abs difference (median / max over observations) | "
            f"{accuracy['first_action_max_abs_error_median']:.3g} / {accuracy['first_action_max_abs_error_max']:.3g} |",
            f"| predicted return of the bf16 plan, bf16 vs fp32 decode (median / max abs) | "
            f"{accuracy['predicted_return_abs_error_median']:.3g} / {accuracy['predicted_return_abs_error_max']:.3g} |",
            f"| fp32 objective of fp32's plan minus that of bf16's plan (median / max) | "
            f"{accuracy['fp32_objective_gap_median']:.3g} / {accuracy['fp32_objective_gap_max']:.3g} |",
        ]
    path.write_text("\n".join(lines) + "\n")


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for planner, precision, style in (("TT", "fp32", "o-"), ("TAP", "fp32", "s-"), ("TAP", "bf16", "^-")):
        series = sorted(select(rows, planner=planner, sweep="dim", precision=precision), key=lambda r: int(r["D"]))
        if not series:
            continue
        measured = [r for r in series if r["status"] == "measured"]
        d = [int(r["D"]) for r in measured]
        # process CPU time: one thread each, so it is the decision's compute; TT's minutes-long decisions shared the
        # two cores with other jobs, which inflates their wall time (both are in latency.md)
        median = np.array([float(r["median_cpu_ms"]) for r in measured]) / 1000
        line = axis.plot(d, median, style, label=f"{planner} {precision}")
        guessed = [r for r in series if r["status"] == "extrapolated"]
        if guessed and measured:
            axis.plot(
                [d[-1]] + [int(r["D"]) for r in guessed],
                [median[-1]] + [float(r["median_cpu_ms"]) / 1000 for r in guessed],
                linestyle=":",
                marker="o",
                markerfacecolor="none",
                color=line[0].get_color(),
                label=f"{planner} {precision} (extrapolated)",
            )
    axis.set_xscale("log")
    axis.set_yscale("log")
    axis.set_xticks(list(DIMS))
    axis.set_xticklabels([str(d) for d in DIMS])
    axis.minorticks_off()
    axis.set_xlabel("state + action dimension D")
    axis.set_ylabel("CPU time per decision (s)")
    axis.set_title("Decision latency, CPU, 1 thread (B=64, E=4, H=15, width 128)", fontsize=9)
    axis.grid(True, which="major", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--only", default="tap,design,compile,tt,accuracy", help="comma-separated: tap, design, compile, tt, accuracy"
    )
    parser.add_argument("--model", type=Path, default=TRAINED_MODEL, help="trained TAP model for the accuracy check")
    parser.add_argument("--tap-decisions", type=int, default=60)
    parser.add_argument("--tt-max-seconds", type=float, default=300.0, help="skip (extrapolate) TT slower than this")
    parser.add_argument("--accuracy-observations", type=int, default=50)
    parser.add_argument("--report", action="store_true", help="only rebuild the markdown and the plot from the CSV")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    RESULTS.mkdir(exist_ok=True)
    csv_path, accuracy_path = RESULTS / "latency.csv", RESULTS / "latency_accuracy.csv"
    parts = set(args.only.split(",")) if not args.report else set()
    new_rows: list[dict] = []
    accuracy = None
    if "tap" in parts:
        tap_sweeps(args.tap_decisions, new_rows)
    if "design" in parts:
        design_sweep(args.tap_decisions, args.threads, new_rows)
    if "compile" in parts:
        compile_sweep(args.tap_decisions, new_rows)
    if "tt" in parts:
        tt_sweep(args.tt_max_seconds, new_rows)
    if "accuracy" in parts:
        accuracy = accuracy_check(args.accuracy_observations, args.model)
        print(accuracy)
        with open(accuracy_path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, list(accuracy))
            writer.writeheader()
            writer.writerow(accuracy)
    elif accuracy_path.exists():
        accuracy = read_rows(accuracy_path)[0]
        accuracy = {k: (v if k == "source" else float(v)) for k, v in accuracy.items()}
    rows = merge_rows(read_rows(csv_path), new_rows)
    write_csv(rows, csv_path)
    write_markdown(rows, accuracy, args.threads, RESULTS / "latency.md")
    plot(rows, RESULTS / "latency.png")


if __name__ == "__main__":
    main()

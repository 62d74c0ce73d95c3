"""Decision latency of TAP and of the Trajectory-Transformer baseline on this CPU (Figure 1b / Section 4.4 of the paper).

    python benchmarks/latency.py --only tap,design,threads,accuracy   # the TAP figures (about 20 min on one thread)
    python benchmarks/latency.py                       # every sweep (about 50 min, most of it TT)
    python benchmarks/latency.py --only trained        # the trained model's rows and repeated candidates only
    python benchmarks/latency.py --report              # rebuild latency.md / latency.png from the CSV files

Writes ``benchmarks/results/latency.csv`` (one row per setting; a partial run replaces only the rows it measured),
``latency_duplicates.csv`` (repeated candidates per beam step), ``latency.png`` (decision time against the
state-action dimension D, both planners; trained against random weights on hopper, with the targets) and
``latency.md`` (the tables, the targets, and a machine line: CPU, cores, torch, threads, load average; every CSV row
also names its machine and threads).

**Weights.** The headline rows time the trained hopper-medium model committed under ``benchmarks/models/`` (``--model``;
made by ``benchmarks/export_model.py``; the cpu profile: width 128, 3 layers). When it is absent the script says so and
times random weights only. A trained prior is peaked, so its search draws the same (parent, code) pair many times and
the de-duplicated planner computes each once: a trained model's decision is cheaper than a random one's (near-uniform
prior, few repeats) of the same size. Every trained row therefore has a random-weight twin of the same architecture,
and the sweeps of the figure use random weights at width 128 and 4 layers (each row states its layers). Trained rows
plan on states of ``sb3tap/hopper/medium-v0`` (a different state per decision) when the dataset loads, else on states
drawn around the model's observation mean; random rows on N(0, 1) observations.

Every model is in ``eval()`` mode and plans under ``torch.inference_mode`` with a fixed number of torch threads
(``--threads``, default 1: on a machine shared with other jobs a second thread mostly waits for them; the ``threads``
sweep times 1 and 2 threads, which only means something on an otherwise idle machine). A TAP decision is one
``policy.predict`` (normalisation, planning, action extraction) after 5 warm-up decisions; a TT decision is one
``TTPolicy.plan``. The medians and interquartile ranges are over ``--tap-decisions`` decisions for TAP (60: the
targets ask for a median of at least 60) and a few for TT (how many is in each row), and every row records the 1-minute
load average before and after it and the fraction of candidates that repeated one computed once.

Sweeps (width 128, 4 layers, 4 heads, B=64, E=4, H=15, random weights unless varied); ``--only`` parts:

* ``tap``: the random-weight sweeps below, and ``trained``.
* ``trained``: the trained model at 1, 4 and 16 envs, fp32 and bf16, each with its random twin; the repeated candidates
  per beam step (trained and random, ``--duplicate-observations`` states).
* ``dim``: D = S + A in {14, 23, 37, 71, 150, 300} (hopper 11+3, halfcheetah 17+6, ant 29+8, pen 45+24 — whose S+A is
  69; the paper's 71 counts TT's reward and value tokens — then synthetic 120+30 and 240+60), TAP in fp32 and bf16, TT
  in fp32 (``tt``: TT with the same B and E, TT's 5-transition context window). A TT setting whose decision is
  predicted (from the smaller D) to take longer than ``--tt-max-seconds`` is not run; its row is the extrapolation.
* ``horizon``: TAP on hopper, H in {3, 9, 15, 21, 33} (training sequence_length max(24, H)).
* ``envs``: TAP on hopper, 1, 4 and 16 observations planned in one call (time per call and per env).
* ``width``: TAP on hopper at width 128 and 512 (the paper's size).
* ``design``: one optimisation off at a time (no-cache, no-dedup, attention paths, bf16 packing, autocast, 2 threads),
  random weights and the trained model.
* ``threads``: the base setting at 1 and 2 torch threads, random and trained weights.
* ``compile``: TAP bf16 on hopper with ``torch.compile`` applied to every transformer block's forward (unpacked
  bf16 copies), against eager.
* ``accuracy``: bf16 planning against fp32 planning on the trained model (random weights without it).
* ``trained_dims``: trained TAP models of several tasks (``--dim-models``: model files, e.g. a hopper, a pen and an ant
  run's final model) at one planning setting and model size (B 64, E 4, H 15; each model's own width and depth, which
  the table states), fp32, on states of each model's own dataset; beside them TT on the pen model's D (``--tt-model``:
  a trained TT file of the same data; without one, TT with random weights of the same shapes: its beam search decodes
  every token of every candidate whatever the weights, so its decision time does not depend on them).

    python benchmarks/latency.py --only trained_dims --dim-models benchmarks/models/tap_hopper_medium_cpu.zip \
        PEN_RUN/sb3tap-pen-expert-v0.zip ANT_RUN/sb3tap-ant-medium-v0.zip
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import functools
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from machine import cpu_model, load_average  # benchmarks/machine.py: the script's folder is on sys.path

from sb3_tap.baselines.tt import random_tt_policy, time_tt_decisions
from sb3_tap.common import transformer as transformer_module
from sb3_tap.common.transformer import FUSED_MIN_KEYS
from sb3_tap.tap import TAP, TAPPolicy
from sb3_tap.tap.planning import DISTINCT_BUCKET

RESULTS = Path(__file__).parent / "results"
TRAINED_MODEL = Path(__file__).parent / "models" / "tap_hopper_medium_cpu.zip"
TRAINED_DATASET = "sb3tap/hopper/medium-v0"
DIMS = {14: (11, 3), 23: (17, 6), 37: (29, 8), 71: (45, 24), 150: (120, 30), 300: (240, 60)}
HORIZONS = (3, 9, 15, 21, 33)
N_ENVS = (1, 4, 16)
WIDTHS = (128, 512)
PRECISIONS = ("fp32", "bf16")
THREADS = (1, 2)
N_WARMUP = 5
BASE = dict(width=128, layers=4, heads=4, beam=64, expansion=4, horizon=15)
FIELDS = [
    "planner",
    "sweep",
    "weights",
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
    "threads",
    "n_decisions",
    "median_ms",
    "q25_ms",
    "q75_ms",
    "per_env_ms",
    "median_cpu_ms",
    "repeated_pct",
    "load_before",
    "load_after",
    "status",
    "machine",
]
KEY = ("planner", "sweep", "weights", "D", "width", "layers", "horizon", "n_envs", "precision", "variant")
DUPLICATE_FIELDS = ["weights", "precision", "layers", "width", "n_observations", "step", "distinct", "total"]
DUPLICATE_FIELDS += ["repeated_pct", "computed_rows", "machine"]
#: The issue's targets (trained hopper model, B 64, E 4, H 15, one thread, median of >= 60 decisions): text, the rows
#: they read (sweep, weights, width, n_envs, precision), the row field, and the bound in ms.
TARGETS = (
    ("one env, bf16: <= 25 ms", dict(n_envs=1, precision="bf16"), "median_ms", 25.0),
    ("one env, fp32: <= 60 ms", dict(n_envs=1, precision="fp32"), "median_ms", 60.0),
    ("16 envs in one call, bf16: <= 25 ms per env", dict(n_envs=16, precision="bf16"), "per_env_ms", 25.0),
)
WIDTH_TARGET = ("width 512, random weights, bf16: <= 150 ms", "median_ms", 150.0)
MIN_TARGET_DECISIONS = 60


def machine_id() -> str:
    """The machine a row was measured on (the CSV's ``machine`` column): CPU, cores, torch, Python."""
    return f"{cpu_model('unknown CPU')}, {os.cpu_count()} cores, torch {torch.__version__}, Python {platform.python_version()}"


def machine_line(threads: int) -> str:
    return (
        f"{cpu_model('unknown CPU')}, {os.cpu_count()} cores (shared with other jobs unless the load average says otherwise), "
        f"torch {torch.__version__}, {threads} torch thread(s), Python {platform.python_version()}, 1/5/15-min load "
        f"average {' / '.join(f'{x:.2f}' for x in os.getloadavg())} at write time"
    )


# -- TAP ---------------------------------------------------------------------------------------------------------------


def random_tap_policy(
    obs_dim: int,
    act_dim: int,
    width: int,
    layers: int,
    heads: int,
    beam: int,
    expansion: int,
    horizon: int,
    bf16: bool,
    n_codes: int = 512,
    code_dim: int | None = None,
) -> TAPPolicy:
    """A TAP policy with random (GPT-initialised) weights, in eval mode; code width = model width unless given."""
    torch.manual_seed(0)
    policy = TAPPolicy(
        spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
        spaces.Box(-1.0, 1.0, (act_dim,), np.float32),
        lambda _: 1e-3,
        n_layer=layers,
        n_head=heads,
        n_embd=width,
        n_codes=n_codes,
        code_dim=code_dim or width,
        sequence_length=max(24, horizon),
        horizon=horizon,
        beam_width=beam,
        expansion=expansion,
        mixed_precision=bf16,
    )
    return policy.eval()


@dataclasses.dataclass
class TrainedModel:
    """The trained benchmark model: its file and the settings needed to load it.

    :param path: the model zip
    :param allow_pickle: read a file in SB3's pickling format (only for files you trust: older runs of your own)
    """

    path: Path
    allow_pickle: bool = False

    def load(self, precision: str) -> TAPPolicy:
        """A fresh copy of the trained policy planning with B, E, H of :data:`BASE` in ``precision`` (eval mode).

        The model's other planning settings (alpha, beta, the threshold rule) are its own.
        """
        policy = TAP.load(self.path, device="cpu", allow_pickle=self.allow_pickle).policy
        policy.planning = dataclasses.replace(
            policy.planning, horizon=BASE["horizon"], beam_width=BASE["beam"], expansion=BASE["expansion"]
        )
        policy.mixed_precision = precision == "bf16"
        return policy.eval()

    @functools.cached_property
    def dataset_id(self) -> str | None:
        """The (first) dataset the model was trained on, from its file (None when the file does not say)."""
        info = TAP.load(self.path, device="cpu", allow_pickle=self.allow_pickle).evaluation_info
        return info.dataset_ids[0] if info is not None and info.dataset_ids else None

    @functools.cached_property
    def architecture(self) -> dict[str, Any]:
        """The sizes of the trained model as row settings (and for its random twin)."""
        arch = self.load("fp32").architecture
        return dict(
            width=arch["n_embd"],
            layers=arch["n_layer"],
            heads=arch["n_head"],
            n_codes=arch["n_codes"],
            code_dim=arch["code_dim"],
            prior_layers=arch["prior_n_layer"] or arch["n_layer"],
        )


@functools.lru_cache(maxsize=1)
def dataset_observations_all(dataset_id: str = TRAINED_DATASET) -> np.ndarray | None:
    """Every observation of ``dataset_id`` (float32), or None when it cannot be loaded here."""
    try:
        import minari

        episodes = list(minari.load_dataset(dataset_id).iterate_episodes())
    except Exception:  # no dataset here: the callers fall back to synthetic observations
        return None
    return np.concatenate([np.asarray(e.observations[:-1]) for e in episodes]).astype(np.float32)


def trained_observations(
    policy: TAPPolicy, n: int, rng: np.random.Generator, dataset_id: str = TRAINED_DATASET
) -> tuple[np.ndarray, str]:
    """``n`` observations for a trained model (distinct states of ``dataset_id`` when it loads) and where from."""
    observations = dataset_observations_all(dataset_id)
    if observations is not None and observations.shape[1] == policy.obs_dim:
        return observations[rng.choice(len(observations), n, replace=False)], f"states of {dataset_id}"
    mean, std = policy.obs_mean.cpu().numpy(), policy.obs_std.cpu().numpy()
    return (mean + std * rng.normal(size=(n, len(mean)))).astype(np.float32), "observation mean + std * N(0, 1)"


def time_decisions(
    decide: Callable[[np.ndarray], Any],
    observations: np.ndarray,
    n_decisions: int,
    n_warmup: int = N_WARMUP,
    after: Callable[[], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and process-CPU milliseconds of ``decide`` on ``n_decisions`` batches of observations, after
    ``n_warmup`` more (CPU time: less sensitive to the other jobs of a shared machine).

    :param decide: one decision on a batch of observations
    :param observations: batches, used in turn (warm-up first, then the timed ones; cycled when fewer)
    :param n_decisions: timed decisions
    :param n_warmup: untimed decisions before them
    :param after: called after each timed decision, outside the timed span (e.g. to record the plan's statistics)
    """
    for index in range(n_warmup):
        decide(observations[index % len(observations)])
    times, cpu_times = [], []
    for index in range(n_decisions):
        batch = observations[(n_warmup + index) % len(observations)]
        start, cpu_start = time.perf_counter(), time.process_time()
        decide(batch)
        times.append(1000 * (time.perf_counter() - start))
        cpu_times.append(1000 * (time.process_time() - cpu_start))
        if after is not None:
            after()
    return np.asarray(times), np.asarray(cpu_times)


def tap_row(
    sweep: str,
    D: int,
    n_envs: int,
    precision: str,
    n_decisions: int,
    variant: str = "",
    trained: TrainedModel | None = None,
    **sizes: Any,
) -> dict:
    """Time one TAP setting: random weights of ``BASE`` updated by ``sizes``, or the ``trained`` model.

    :param sweep: the sweep the row belongs to
    :param D: state + action dimension (a key of :data:`DIMS`)
    :param n_envs: observations planned in one call
    :param precision: "fp32" or "bf16"
    :param n_decisions: timed decisions
    :param variant: a :data:`DESIGN_VARIANTS` change, ``"compile"`` or ``""``
    :param trained: time this trained model (its architecture; D must be its S + A) instead of random weights
    :param sizes: changes of :data:`BASE` (and ``n_codes`` / ``code_dim``) for random weights
    """
    rng = np.random.default_rng(0)
    n_batches = N_WARMUP + n_decisions
    if trained is not None:
        policy = trained.load(precision)
        obs_dim, act_dim = DIMS.get(D, (policy.obs_dim, policy.action_dim))
        if (policy.obs_dim, policy.action_dim) != (obs_dim, act_dim):
            raise ValueError(
                f"the trained model has S + A = {policy.obs_dim} + {policy.action_dim}, expected D = {D} ({obs_dim} + "
                f"{act_dim})"
            )
        arch = trained.architecture
        settings = {**BASE, "width": arch["width"], "layers": arch["layers"], "heads": arch["heads"]}
        flat, where = trained_observations(policy, n_batches * n_envs, rng, trained.dataset_id or TRAINED_DATASET)
        observations = flat.reshape(n_batches, n_envs, obs_dim)
        status = f"measured on {where}"
    else:
        obs_dim, act_dim = DIMS[D]
        settings = {**BASE, **sizes}
        policy = random_tap_policy(obs_dim, act_dim, bf16=precision == "bf16", **settings)
        settings = {key: settings[key] for key in BASE}
        observations = rng.normal(size=(8, n_envs, obs_dim)).astype(np.float32)
        status = "measured"
    if variant in DESIGN_VARIANTS["fp32"] + DESIGN_VARIANTS["bf16"]:
        design_variant(policy, variant)
    elif variant == "compile":
        compile_blocks(policy)
        start = time.perf_counter()
        for obs in observations[:3]:  # compilation happens here, not in the timed decisions
            policy.predict(obs, deterministic=True)
        status = f"measured (compilation and first plans: {time.perf_counter() - start:.0f} s)"
    elif variant.endswith(("-thread", "-threads")):
        torch.set_num_threads(int(variant.split("-")[0]))
    elif variant:
        raise ValueError(f"unknown variant {variant!r}")
    counts: list[tuple[int, int]] = []

    def record() -> None:
        if policy.last_plan is not None:
            counts.extend(policy.last_plan.candidates)

    load_before = load_average()
    times, cpu_times = time_decisions(
        lambda obs: policy.predict(obs, deterministic=True), observations, n_decisions, after=record
    )
    weights = "trained" if trained is not None else "random"
    row = summary_row(
        "TAP", sweep, D, settings, n_envs, precision, variant, times, cpu_times, load_before, status, (obs_dim, act_dim)
    )
    distinct, total = sum(c[0] for c in counts), sum(c[1] for c in counts)
    row.update(weights=weights, repeated_pct=round(100 * (1 - distinct / total), 1) if total else "")
    return row


def summary_row(
    planner, sweep, D, settings, n_envs, precision, variant, times, cpu_times, load_before, status="measured", dims=None
) -> dict:
    obs_dim, act_dim = dims if dims is not None else DIMS[D]
    q25, q50, q75 = np.percentile(times, [25, 50, 75])
    return dict(
        planner=planner,
        sweep=sweep,
        weights="random",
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
        threads=torch.get_num_threads(),
        n_decisions=len(times),
        median_ms=round(float(q50), 2),
        q25_ms=round(float(q25), 2),
        q75_ms=round(float(q75), 2),
        per_env_ms=round(float(q50) / n_envs, 2),
        median_cpu_ms=round(float(np.median(cpu_times)), 2),
        repeated_pct="",
        load_before=round(load_before, 2),
        load_after=round(load_average(), 2),
        status=status,
        machine=machine_id(),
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
    """The random-weight sweeps of the figure (dim, horizon, envs, width)."""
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


def twin_sizes(trained: TrainedModel) -> dict[str, Any]:
    """Sizes of a random-weight policy with the trained model's architecture."""
    arch = trained.architecture  # (a prior deeper than the VQ-VAE is not mirrored: the cpu profile's is not)
    return dict(
        width=arch["width"], layers=arch["layers"], heads=arch["heads"], n_codes=arch["n_codes"], code_dim=arch["code_dim"]
    )


def trained_sweep(trained: TrainedModel, n_decisions: int, rows: list[dict]) -> None:
    """The trained model at 1, 4 and 16 envs in fp32 and bf16, each setting also with random weights of its size."""
    for precision in PRECISIONS:
        for n_envs in N_ENVS:
            rows.append(tap_row("trained", 14, n_envs, precision, n_decisions, trained=trained))
            report_row(rows[-1])
            rows.append(tap_row("trained", 14, n_envs, precision, n_decisions, **twin_sizes(trained)))
            report_row(rows[-1])


def duplicate_rates(trained: TrainedModel | None, n_observations: int) -> list[dict]:
    """Repeated candidates per beam step (one env, deterministic planning): the trained model and random weights.

    ``distinct`` and ``total`` are means over ``n_observations`` decisions; ``computed_rows`` is what the decoder runs
    on after padding the distinct candidates to a multiple of ``DISTINCT_BUCKET``.
    """
    settings: list[tuple[str, TrainedModel | None, dict[str, Any]]] = [("random", None, {})]
    if trained is not None:
        settings = [("trained", trained, {}), ("random", None, twin_sizes(trained)), *settings]
    out = []
    rng = np.random.default_rng(1)
    for weights, model, sizes in settings:
        for precision in PRECISIONS:
            if model is not None:
                policy = model.load(precision)
                observations, _ = trained_observations(policy, n_observations, rng)
                layers, width = model.architecture["layers"], model.architecture["width"]
            else:
                full = {**BASE, **sizes}
                policy = random_tap_policy(*DIMS[14], bf16=precision == "bf16", **full)
                observations = rng.normal(size=(n_observations, DIMS[14][0])).astype(np.float32)
                layers, width = full["layers"], full["width"]
            per_step: list[list[tuple[int, int]]] = []
            for observation in observations:
                policy.predict(observation[None], deterministic=True)
                assert policy.last_plan is not None
                per_step.append(policy.last_plan.candidates)
            counts = np.asarray(per_step, dtype=np.float64)  # (decisions, steps, 2)
            for step in range(counts.shape[1]):
                distinct, total = counts[:, step, 0], counts[:, step, 1]
                computed = np.ceil(distinct / DISTINCT_BUCKET) * DISTINCT_BUCKET
                out.append(
                    dict(
                        weights=weights,
                        precision=precision,
                        layers=layers,
                        width=width,
                        n_observations=len(observations),
                        step=step + 1,
                        distinct=round(float(distinct.mean()), 1),
                        total=int(total[0]),
                        repeated_pct=round(100 * float(1 - distinct.sum() / total.sum()), 1),
                        computed_rows=round(float(computed.mean()), 1),
                        machine=machine_id(),
                    )
                )
            print(
                f"repeated candidates, {weights} weights ({layers} layers), {precision}: "
                + ", ".join(f"{r['repeated_pct']:.0f}%" for r in out[-counts.shape[1] :]),
                flush=True,
            )
    return out


# Each variant switches one optimisation off (or a second thread on); benchmarks/NOTES.md cites these rows.
DESIGN_VARIANTS = {
    "fp32": ("", "no-cache", "no-dedup", "plain-attention", "sdpa-attention", "2-threads"),
    "bf16": ("", "no-cache", "no-dedup", "unpacked", "autocast", "2-threads"),
}


def design_variant(policy: TAPPolicy, variant: str) -> None:
    """Apply a :data:`DESIGN_VARIANTS` change to a freshly built policy (undone by :func:`undo_design_variant`)."""
    if variant == "no-cache":
        policy.planning = dataclasses.replace(policy.planning, use_cache=False)
    elif variant == "no-dedup":
        policy.planning = dataclasses.replace(policy.planning, deduplicate=False)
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


def design_sweep(n_decisions: int, threads: int, trained: TrainedModel | None, rows: list[dict]) -> None:
    for model in (None, trained) if trained is not None else (None,):
        for precision, variants in DESIGN_VARIANTS.items():
            for variant in variants:
                try:
                    rows.append(tap_row("design", 14, 1, precision, n_decisions, variant=variant, trained=model))
                finally:
                    undo_design_variant(variant, threads)
                report_row(rows[-1])


def threads_sweep(n_decisions: int, threads: int, trained: TrainedModel | None, rows: list[dict]) -> None:
    """The base setting (one env) at 1 and 2 torch threads: meaningful only when nothing else runs on the cores."""
    if load_average() > threads + 0.5:  # beyond this script's own threads
        print(f"note: load average {load_average():.2f}: the threads sweep measures the other jobs as much as TAP")
    for model in (None, trained) if trained is not None else (None,):
        for precision in PRECISIONS:
            for count in THREADS:
                variant = f"{count}-thread" + ("s" if count > 1 else "")
                try:
                    rows.append(tap_row("threads", 14, 1, precision, n_decisions, variant=variant, trained=model))
                finally:
                    torch.set_num_threads(threads)
                report_row(rows[-1])


def compile_sweep(n_decisions: int, rows: list[dict]) -> None:
    for variant in ("", "compile"):
        rows.append(tap_row("compile", 14, 1, "bf16", n_decisions, variant=variant))
        report_row(rows[-1])


# -- TT ----------------------------------------------------------------------------------------------------------------


def random_tt(obs_dim: int, act_dim: int, settings: dict[str, Any]) -> Any:
    """A TT policy with random weights at a row's sizes and planning settings (:data:`BASE`'s keys)."""
    return random_tt_policy(
        obs_dim,
        act_dim,
        n_embd=settings["width"],
        n_layer=settings["layers"],
        n_head=settings["heads"],
        beam_width=settings["beam"],
        expansion=settings["expansion"],
        horizon=settings["horizon"],
    )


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
        policy = random_tt(obs_dim, act_dim, settings)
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


def trained_dims_sweep(
    models: list[TrainedModel], tt_model: Path | None, n_decisions: int, tt_decisions: int, rows: list[dict]
) -> None:
    """Each trained TAP model at B, E, H of :data:`BASE` (fp32, one env), then TT at the D of the model with the most
    action dimensions (a trained TT file, or random weights of the same shapes)."""
    widest: TAPPolicy | None = None
    for trained in models:
        policy = trained.load("fp32")
        dims = (policy.obs_dim, policy.action_dim)
        # the figure's D of these dimensions where it has one (pen: 71, the paper's count), else S + A
        D = next((key for key, value in DIMS.items() if value == dims), sum(dims))
        rows.append(tap_row("trained_dims", D, 1, "fp32", n_decisions, trained=trained))
        rows[-1].update(status=f"{rows[-1]['status']}; model {trained.path.name}")
        report_row(rows[-1])
        if widest is None or policy.action_dim > widest.action_dim:
            widest = policy
    if widest is None:
        return
    obs_dim, act_dim = widest.obs_dim, widest.action_dim
    D = next((key for key, value in DIMS.items() if value == (obs_dim, act_dim)), obs_dim + act_dim)
    settings = dict(BASE)
    if tt_model is not None:
        from sb3_tap.baselines.tt import TT

        tt = TT.load(tt_model, device="cpu")
        tt.set_planning(beam_width=settings["beam"], expansion=settings["expansion"], horizon=settings["horizon"])
        tt_policy, weights = tt.policy.eval(), "trained"
        if (tt_policy.obs_dim, tt_policy.action_dim) != (obs_dim, act_dim):
            raise ValueError(
                f"--tt-model has S + A = {tt_policy.obs_dim} + {tt_policy.action_dim}; expected the TAP model's "
                f"{obs_dim} + {act_dim}"
            )
        settings.update(width=tt_policy.architecture["n_embd"], layers=tt_policy.architecture["n_layer"])
    else:
        tt_policy, weights = random_tt(obs_dim, act_dim, settings), "random"
    load_before = load_average()
    timing = time_tt_decisions(tt_policy, n_decisions=tt_decisions, n_warmup=0)
    times, cpu_times = 1000 * np.asarray(timing["times_s"]), 1000 * np.asarray(timing["cpu_times_s"])
    rows.append(
        summary_row("TT", "trained_dims", D, settings, 1, "fp32", "", times, cpu_times, load_before, dims=(obs_dim, act_dim))
    )
    rows[-1].update(weights=weights)
    report_row(rows[-1])


def trained_dims_section(rows: list[dict]) -> list[str]:
    """The trained models across D, and TT beside the one with the most action dimensions."""
    taps = sorted(select(rows, planner="TAP", sweep="trained_dims"), key=lambda row: int(row["D"]))
    if not taps:
        return []
    lines = [
        "",
        "## Trained models across D (B 64, E 4, H 15, fp32, one env)",
        "",
        "Each trained TAP model plans states of its own dataset; TT, beside the model with the most action dimensions, "
        "plans at the same B, E, H (its decision time does not depend on its weights: the search decodes every token of "
        "every candidate).",
        "",
        "| planner | D | S+A | weights (model) | width x layers | decision time | vs the smallest-D TAP model |",
        "|---|---|---|---|---|---|---|",
    ]
    base = taps[0]
    for row in [*taps, *sorted(select(rows, planner="TT", sweep="trained_dims"), key=lambda r: int(r["D"]))]:
        ratio = float(row["median_ms"]) / float(base["median_ms"])
        model = str(row["status"]).split("model ")[-1] if "model " in str(row["status"]) else "-"
        lines.append(
            f"| {row['planner']} | {row['D']} | {row['obs_dim']}+{row['act_dim']} | {row['weights']} ({model}) | "
            f"{row['width']} x {row['layers']} | {fmt(row)} | {ratio:.2f}x |"
        )
    return lines


def extrapolate(measured: list[tuple[int, float]], D: int) -> float | None:
    """Seconds per decision at ``D`` from a power law through the last two measured points (None before two)."""
    if len(measured) < 2:
        return None
    (d0, t0), (d1, t1) = measured[-2:]
    exponent = math.log(t1 / t0) / math.log(d1 / d0)
    return t1 * (D / d1) ** exponent


# -- bf16 against fp32 plans -------------------------------------------------------------------------------------------


def accuracy_check(n_observations: int, trained: TrainedModel | None) -> dict[str, Any]:
    """How often bf16 planning picks the fp32 plan, and how far the bf16 decoded returns are from fp32's.

    Uses the trained hopper model when there is one (observations from its dataset if it loads, else around the
    observation mean), else a random-weight policy with random observations.
    """
    rng = np.random.default_rng(0)
    if trained is not None:
        policy = trained.load("fp32")
        observations, where = trained_observations(policy, n_observations, rng)
        source = f"trained model {trained.path} ({trained.architecture['layers']} layers), observations: {where}"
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
    config = policy.planning
    with torch.inference_mode():
        normalized = policy.normalize_observation(observation.float())
        decoded = policy.vqvae.decode(policy.vqvae.quantizer.lookup(codes), normalized)
        logits = policy.prior.logits(normalized, codes[:, :-1])
    steps = torch.cat([decoded[..., :-1], torch.sigmoid(decoded[..., -1:])], -1) * policy.token_std + policy.token_mean
    rewards, values, flags = steps[0, :, -3], steps[0, :, -2], steps[0, :, -1]
    alive = torch.cumprod((flags < 0.5).float(), 0)
    discounts = config.gamma ** torch.arange(len(rewards), dtype=torch.float32)
    predicted = float((discounts * rewards * alive).sum() + config.gamma ** len(rewards) * values[-1] * alive[-1])
    log_prob = float(torch.log_softmax(logits.float(), -1).gather(-1, codes[..., None]).sum())
    penalty = config.ood_weight * min(log_prob, codes.shape[1] * math.log(config.prob_threshold))
    return predicted, predicted + penalty


# -- output ------------------------------------------------------------------------------------------------------------


def report_row(row: dict) -> None:
    repeated = f", {row['repeated_pct']}% repeated" if row.get("repeated_pct", "") != "" else ""
    print(
        f"{row['planner']:>3} {row['sweep']:>7} {row.get('weights', 'random'):>7} D={row['D']:<3} w={row['width']:<3} "
        f"L={row['layers']} H={row['horizon']:<2} envs={row['n_envs']:<2} {row['precision']} {row['variant'] or '-':>9}: "
        f"median {row['median_ms']:.1f} ms (IQR {row['q25_ms']:.1f}-{row['q75_ms']:.1f}, cpu {row['median_cpu_ms']:.1f}, "
        f"n={row['n_decisions']}, {row.get('threads', 1)} thread(s), load {row['load_before']:.2f}"
        f"->{row['load_after']:.2f}{repeated}) {row['status']}",
        flush=True,
    )


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as handle:
        return list(csv.DictReader(handle))


def read_rows(path: Path) -> list[dict]:
    """The rows of ``latency.csv``; rows of earlier versions of the script get the columns they lacked."""
    rows = read_csv(path)
    for row in rows:
        # before the trained rows every row had random weights and one thread but the design sweep's 2-threads one
        if not row.get("weights"):
            row["weights"] = "random"
        if not row.get("threads"):
            row["threads"] = "2" if row.get("variant") == "2-threads" else "1"
        for name in ("repeated_pct", "machine"):
            row.setdefault(name, "")
    return rows


def merge_rows(old: list[dict], new: list[dict], key: tuple[str, ...] = KEY) -> list[dict]:
    """``old`` with the rows of ``new`` replacing those of the same setting (and the others appended)."""
    merged = {tuple(str(row.get(k, "")) for k in key): row for row in old}
    for row in new:
        merged[tuple(str(row.get(k, "")) for k in key)] = row
    return list(merged.values())


def write_csv(rows: list[dict], path: Path, fields: list[str] = FIELDS) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fields, restval="")
        writer.writeheader()
        writer.writerows(rows)


def select(rows: list[dict], **where: Any) -> list[dict]:
    return [row for row in rows if all(str(row.get(k, "")) == str(v) for k, v in where.items())]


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
    if str(row.get("threads", "1")) != "1" and "thread" not in row.get("variant", ""):
        text += f", {row['threads']} threads"
    if row.get("repeated_pct", "") != "":
        text += f", {float(row['repeated_pct']):.0f}% repeated"
    if per_env:
        text += f"; {float(row['per_env_ms']):.1f} per env"
    return text


def first(rows: list[dict]) -> dict | None:
    return rows[0] if rows else None


def trained_rows(rows: list[dict], **where: Any) -> tuple[dict | None, dict | None, dict | None]:
    """(trained, random twin of the same architecture, random at the figure's 4 layers) rows of one setting."""
    trained = first(select(rows, planner="TAP", sweep="trained", weights="trained", **where))
    twin = None
    if trained is not None:
        twin = first(select(rows, planner="TAP", sweep="trained", weights="random", layers=trained["layers"], **where))
    base = first(select(rows, planner="TAP", sweep="envs", weights="random", **where))
    return trained, twin, base


def milliseconds(row: dict | None, field: str) -> str:
    """A target's measured value with the row's layers (the trained model and the figure's base differ in depth)."""
    if row is None:
        return "-"
    load = float(row["load_before"])
    # the benchmark's own threads make up the load of an otherwise idle machine
    busy = f", load {load:.1f}: not idle" if load > int(row.get("threads") or 1) + 0.5 else ""
    return f"{float(row[field]):.1f} ms ({row['layers']} layers, width {row['width']}, n={row['n_decisions']}{busy})"


def verdict(row: dict | None, field: str, bound: float, what: str) -> str:
    if row is None:
        return f"- ({what} not measured)"
    value = float(row[field])
    if int(row["n_decisions"]) < MIN_TARGET_DECISIONS:
        return f"not judged: n={row['n_decisions']} < {MIN_TARGET_DECISIONS} decisions"
    met = "**yes**" if value <= bound else "**no**"
    return f"{met} ({what}: {value:.1f} {'<=' if value <= bound else '>'} {bound:g})"


def targets_table(rows: list[dict]) -> list[str]:
    lines = [
        "| target | measured, trained | measured, random weights | met? |",
        "|---|---|---|---|",
    ]
    for text, where, field, bound in TARGETS:
        trained, twin, base = trained_rows(rows, **where)
        random_cells = [milliseconds(row, field) for row in (base, twin) if row is not None] or ["-"]
        judged, what = (trained, "trained") if trained is not None else (None, "trained model")
        lines.append(
            f"| {text} | {milliseconds(trained, field)} | {'; '.join(random_cells)} | {verdict(judged, field, bound, what)} |"
        )
    text, field, bound = WIDTH_TARGET
    wide = first(select(rows, planner="TAP", sweep="width", width=512, precision="bf16", weights="random"))
    lines.append(
        f"| {text} | - (no trained width-512 model) | {milliseconds(wide, field)} | {verdict(wide, field, bound, 'random')} |"
    )
    return lines


def shown(path: Path) -> str:
    """``path`` relative to the repository when it lies in it (the markdown is committed)."""
    try:
        return str(path.resolve().relative_to(Path(__file__).resolve().parent.parent))
    except ValueError:
        return str(path)


def headline_section(rows: list[dict], trained_path: Path | None) -> list[str]:
    """The markdown of the trained model's rows beside their random twins (or why there are none)."""
    lines: list[str] = []
    trained_path = trained_path or TRAINED_MODEL
    trained_any = select(rows, sweep="trained", weights="trained")
    if trained_any:
        layers = trained_any[0]["layers"]
        lines += [
            f"The trained hopper-medium model (`{shown(trained_path)}`, cpu profile: width "
            f"{trained_any[0]['width']}, {layers} layers), {trained_any[0]['status']}; beside it the same "
            f"architecture with random weights ({layers} layers) and the figure's random-weight base setting (4 layers). "
            "The trained prior is peaked: more candidates repeat, and the de-duplicated search computes each once.",
            "",
            f"| envs | precision | trained ({layers} layers) | random, same architecture ({layers} layers) | "
            "random, 4 layers |",
            "|---|---|---|---|---|",
        ]
        for precision in PRECISIONS:
            for n_envs in N_ENVS:
                cells = [fmt(row, per_env=n_envs > 1) for row in trained_rows(rows, n_envs=n_envs, precision=precision)]
                lines.append(f"| {n_envs} | {precision} | {' | '.join(cells)} |")
    else:
        lines.append(
            f"No trained model was measured (none at `{shown(trained_path)}`; `python "
            "benchmarks/export_model.py RUN_DIR` makes it from a trained run): every row below has random weights."
        )
    return lines


def duplicates_section(duplicates: list[dict]) -> list[str]:
    """The markdown of the repeated candidates per beam step (none without rows)."""
    lines: list[str] = []
    if not duplicates:
        return lines
    steps = sorted({int(row["step"]) for row in duplicates})
    lines += [
        "",
        "## Repeated candidates per beam step",
        "",
        f"One env, deterministic planning, {duplicates[0]['n_observations']} observations (trained: dataset states; "
        "random: N(0, 1)). Cell: share of the B * E = 256 candidates that repeat a (parent sequence, code) pair "
        f"already in the step (distinct candidates of the 256; rows the decoder computes after padding to multiples "
        f"of {DISTINCT_BUCKET}).",
        "",
        f"| weights | precision | {' | '.join(f'step {step}' for step in steps)} |",
        f"|---|---|{'---|' * len(steps)}",
    ]
    settings = dict.fromkeys((row["weights"], row["layers"], row["width"], row["precision"]) for row in duplicates)
    for weights, layers, width, precision in settings:
        cells = []
        for step in steps:
            row = first(select(duplicates, weights=weights, layers=layers, width=width, precision=precision, step=step))
            cells.append(
                "-"
                if row is None
                else f"{float(row['repeated_pct']):.0f}% ({float(row['distinct']):.0f} / {row['total']}; "
                f"{float(row['computed_rows']):.0f} computed)"
            )
        lines.append(f"| {weights} ({layers} layers, width {width}) | {precision} | {' | '.join(cells)} |")
    return lines


def threads_section(rows: list[dict]) -> list[str]:
    """The markdown of the threads sweep (none without its rows)."""
    lines: list[str] = []
    thread_rows = select(rows, sweep="threads")
    if not thread_rows:
        return lines
    lines += [
        "",
        "## Threads (`--threads`; the `threads` sweep)",
        "",
        "One env, the base setting, 1 and 2 torch threads. Only an otherwise idle machine says what a second thread "
        "buys (load average in each cell): with another job on the second core the threads wait for each other "
        "(measured earlier: 109 -> 741 ms with one other job), hence the default of one thread.",
        "",
        "| weights | precision | 1 thread | 2 threads | 1 thread / 2 threads (wall) |",
        "|---|---|---|---|---|",
    ]
    settings = dict.fromkeys((row["weights"], row["layers"], row["precision"]) for row in thread_rows)
    for weights, layers, precision in settings:
        one = first(select(thread_rows, weights=weights, layers=layers, precision=precision, variant="1-thread"))
        two = first(select(thread_rows, weights=weights, layers=layers, precision=precision, variant="2-threads"))
        speedup = f"{float(one['median_ms']) / float(two['median_ms']):.2f}x" if one and two else "-"
        lines.append(f"| {weights} ({layers} layers) | {precision} | {fmt(one)} | {fmt(two)} | {speedup} |")
    return lines


def design_section(rows: list[dict]) -> list[str]:
    """The markdown of the design sweep: one optimisation off at a time (none without its rows)."""
    lines: list[str] = []
    design = select(rows, sweep="design")
    if not design:
        return lines
    kinds = list(dict.fromkeys((row["weights"], row["layers"]) for row in design))
    header = " | ".join(f"{weights} ({layers} layers) {p}" for weights, layers in kinds for p in PRECISIONS)
    lines += [
        "",
        "## TAP: one optimisation off at a time (hopper)",
        "",
        "no-cache: full prefixes re-run at every step; no-dedup: every copy of a repeated candidate computed; "
        "plain/sdpa-attention: one attention path for every call; unpacked: bf16 copies without oneDNN weight "
        "packing; autocast: fp32 weights under bf16 autocast instead of bf16 copies; 2-threads: a second torch "
        "thread (see the threads section).",
        "",
        f"| variant | {header} |",
        f"|---|{'---|' * (len(kinds) * len(PRECISIONS))}",
    ]
    for variant in dict.fromkeys(DESIGN_VARIANTS["fp32"] + DESIGN_VARIANTS["bf16"]):
        cells = [
            fmt(first(select(design, variant=variant, precision=p, weights=weights, layers=layers)))
            for weights, layers in kinds
            for p in PRECISIONS
        ]
        lines.append(f"| {variant or 'as shipped'} | {' | '.join(cells)} |")
    return lines


def write_markdown(
    rows: list[dict], duplicates: list[dict], accuracy: dict | None, threads: int, path: Path, trained_path: Path | None
) -> None:
    command = " ".join(shlex.quote(arg) for arg in ["python", "benchmarks/latency.py", *sys.argv[1:]])
    lines = [
        "# Decision latency: TAP and TT on CPU",
        "",
        f"Machine: {machine_line(threads)}.",
        "",
        f"Last command: `{command}`; rows it did not measure are kept from earlier runs (each row of `latency.csv` "
        "names its machine, threads and load).",
        "",
        "Produced by `benchmarks/latency.py` (eval mode, inference mode). Cells: median wall-clock decision time in ms "
        "(interquartile range), median process CPU time per decision, number of timed decisions, 1-min load average "
        "when the setting started (wall time above CPU time is time spent waiting for other jobs), and the share of "
        "the search's candidates that repeated one computed once (de-duplication). Unless varied: B=64, E=4, H=15, "
        "one env, K=512 codes, L=3, one torch thread; random weights at width 128, 4 layers, 4 heads.",
        "",
        "## The trained model (headline)",
        "",
        *headline_section(rows, trained_path),
    ]
    lines += [
        "",
        "## Targets",
        "",
        f"Trained hopper model, B 64, E 4, H 15, one thread, median of >= {MIN_TARGET_DECISIONS} decisions (wall "
        "clock); met? judges the trained model (the width-512 target: random weights). Random weights are given at "
        "the figure's 4 layers and, where measured, at the trained model's depth.",
        "",
        *targets_table(rows),
    ]
    lines += duplicates_section(duplicates)
    lines += threads_section(rows)
    lines += [
        "",
        "## Decision time against D = S + A (Figure 1b; random weights, 4 layers)",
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
    lines += ["", "## TAP: planning horizon (hopper, random weights)", "", "| H | fp32 | bf16 |", "|---|---|---|"]
    for horizon in HORIZONS:
        cells = [fmt(first(select(rows, planner="TAP", sweep="horizon", horizon=horizon, precision=p))) for p in PRECISIONS]
        lines.append(f"| {horizon} | {' | '.join(cells)} |")
    lines += [
        "",
        "## TAP: observations planned in one call (hopper, random weights)",
        "",
        "| envs | fp32 | bf16 |",
        "|---|---|---|",
    ]
    for n_envs in N_ENVS:
        cells = [fmt(first(select(rows, sweep="envs", n_envs=n_envs, precision=p)), per_env=True) for p in PRECISIONS]
        lines.append(f"| {n_envs} | {' | '.join(cells)} |")
    lines += ["", "## TAP: model width (hopper, 4 layers, random weights)", "", "| width | fp32 | bf16 |", "|---|---|---|"]
    for width in WIDTHS:
        cells = [fmt(first(select(rows, sweep="width", width=width, precision=p))) for p in PRECISIONS]
        lines.append(f"| {width} | {' | '.join(cells)} |")
    lines += design_section(rows)
    lines += trained_dims_section(rows)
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
    """Left: decision time against D (random weights; the trained model at D = 14). Right: trained against random
    weights on hopper, with the targets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (axis, bars) = plt.subplots(1, 2, figsize=(11, 4.3), gridspec_kw={"width_ratios": [1.1, 1]})
    for planner, precision, style in (("TT", "fp32", "o-"), ("TAP", "fp32", "s-"), ("TAP", "bf16", "^-")):
        series = sorted(select(rows, planner=planner, sweep="dim", precision=precision), key=lambda r: int(r["D"]))
        if not series:
            continue
        measured = [r for r in series if r["status"] == "measured"]
        d = [int(r["D"]) for r in measured]
        # process CPU time: one thread each, so it is the decision's compute; TT's minutes-long decisions shared the
        # two cores with other jobs, which inflates their wall time (both are in latency.md)
        median = np.array([float(r["median_cpu_ms"]) for r in measured]) / 1000
        line = axis.plot(d, median, style, label=f"{planner} {precision} (random, {measured[0]['layers']} layers)")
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
    for precision, marker in (("fp32", "P"), ("bf16", "*")):
        trained = first(select(rows, sweep="trained", weights="trained", n_envs=1, precision=precision))
        if trained is not None:
            axis.plot(
                [int(trained["D"])],
                [float(trained["median_cpu_ms"]) / 1000],
                marker,
                markersize=11,
                label=f"TAP {precision}, trained hopper ({trained['layers']} layers)",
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
    axis.legend(fontsize=7)

    # right: the targets' settings, trained against random weights (wall-clock medians, per env for 16 envs)
    groups = [(f"1 env {p}", dict(n_envs=1, precision=p), "median_ms", bound) for p, bound in (("bf16", 25), ("fp32", 60))]
    groups.append(("16 envs bf16\n(per env)", dict(n_envs=16, precision="bf16"), "per_env_ms", 25))
    width = 0.27
    labels: dict[str, str] = {}
    for index, (_, where, field, bound) in enumerate(groups):
        trained, twin, base = trained_rows(rows, **where)
        for offset, (row, kind, color) in enumerate(
            ((trained, "trained", "tab:green"), (twin, "random, same size", "tab:gray"), (base, "random", "tab:blue"))
        ):
            if row is None:
                continue
            label = f"{kind} ({row['layers']} layers)"
            bars.bar(
                index + (offset - 1) * width,
                float(row[field]),
                width,
                color=color,
                label=label if label not in labels else None,
            )
            labels[label] = kind
        bars.hlines(
            bound,
            index - 1.6 * width,
            index + 1.6 * width,
            colors="red",
            linestyles="--",
            label="target" if index == 0 else None,
        )
    bars.set_xticks(range(len(groups)))
    bars.set_xticklabels([name for name, *_ in groups], fontsize=8)
    bars.set_ylabel("wall-clock ms per decision (median)")
    bars.set_title("hopper, B=64, E=4, H=15, width 128: trained vs random weights", fontsize=9)
    bars.grid(True, axis="y", alpha=0.3)
    bars.legend(fontsize=7)
    machines = sorted({row.get("machine") or "unrecorded (earlier runs)" for row in rows if row["planner"] == "TAP"})
    figure.text(0.01, 0.01, "measured on: " + "; ".join(machines), fontsize=6, color="0.3")
    figure.tight_layout(rect=(0, 0.03, 1, 1))
    figure.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch threads of every row (the threads sweep varies it)")
    parser.add_argument(
        "--only",
        default="tap,design,threads,compile,tt,accuracy",
        help="comma-separated: tap (includes trained), trained, design, threads, compile, tt, accuracy",
    )
    parser.add_argument("--model", type=Path, default=TRAINED_MODEL, help="the trained TAP model (hopper)")
    parser.add_argument("--allow-pickle", action="store_true", help="read --model in SB3's pickling format (trusted)")
    parser.add_argument(
        "--dim-models", type=Path, nargs="+", default=[TRAINED_MODEL], help="trained TAP model files (trained_dims)"
    )
    parser.add_argument("--tt-model", type=Path, help="a trained TT model file on the widest --dim-models data")
    parser.add_argument("--tt-decisions", type=int, default=3, help="timed TT decisions (trained_dims)")
    parser.add_argument("--tap-decisions", type=int, default=60)
    parser.add_argument("--duplicate-observations", type=int, default=100)
    parser.add_argument("--tt-max-seconds", type=float, default=300.0, help="skip (extrapolate) TT slower than this")
    parser.add_argument("--accuracy-observations", type=int, default=50)
    parser.add_argument("--report", action="store_true", help="only rebuild the markdown and the plot from the CSVs")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the CSV, markdown and figure")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    args.results.mkdir(parents=True, exist_ok=True)
    csv_path, accuracy_path = args.results / "latency.csv", args.results / "latency_accuracy.csv"
    duplicates_path = args.results / "latency_duplicates.csv"
    parts = set(args.only.split(",")) if not args.report else set()
    unknown = parts - {"tap", "trained", "design", "threads", "compile", "tt", "accuracy", "trained_dims"}
    if unknown:
        parser.error(
            f"unknown --only part(s) {sorted(unknown)}: expected tap, trained, design, threads, compile, tt, accuracy, "
            "trained_dims"
        )
    missing = [str(path) for path in args.dim_models if not path.is_file()] if "trained_dims" in parts else []
    if missing:
        parser.error(f"--dim-models: expected model files, not found: {', '.join(missing)}")
    trained = TrainedModel(args.model, args.allow_pickle) if args.model.is_file() else None
    if parts and trained is None:
        print(f"no trained model at {args.model}: timing random weights only (benchmarks/export_model.py makes it)")
    elif parts and trained is not None:
        print(f"trained model: {args.model} ({trained.architecture['layers']} layers, width {trained.architecture['width']})")
    new_rows: list[dict] = []
    accuracy = None
    if "tap" in parts:
        tap_sweeps(args.tap_decisions, new_rows)
    duplicates = read_csv(duplicates_path)
    if parts & {"tap", "trained"}:
        if trained is not None:
            trained_sweep(trained, args.tap_decisions, new_rows)
        duplicates = duplicate_rates(trained, args.duplicate_observations)
        write_csv(duplicates, duplicates_path, DUPLICATE_FIELDS)
    if "design" in parts:
        design_sweep(args.tap_decisions, args.threads, trained, new_rows)
    if "threads" in parts:
        threads_sweep(args.tap_decisions, args.threads, trained, new_rows)
    if "compile" in parts:
        compile_sweep(args.tap_decisions, new_rows)
    if "tt" in parts:
        tt_sweep(args.tt_max_seconds, new_rows)
    if "trained_dims" in parts:
        models = [TrainedModel(path, args.allow_pickle) for path in args.dim_models]
        trained_dims_sweep(models, args.tt_model, args.tap_decisions, args.tt_decisions, new_rows)
    if "accuracy" in parts:
        accuracy = accuracy_check(args.accuracy_observations, trained)
        print(accuracy)
        with open(accuracy_path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, list(accuracy))
            writer.writeheader()
            writer.writerow(accuracy)
    elif accuracy_path.exists():
        accuracy = read_csv(accuracy_path)[0]
        accuracy = {k: (v if k == "source" else float(v)) for k, v in accuracy.items()}
    rows = merge_rows(read_rows(csv_path), new_rows)
    write_csv(rows, csv_path)
    write_markdown(rows, duplicates, accuracy, args.threads, args.results / "latency.md", args.model)
    plot(rows, args.results / "latency.png")


if __name__ == "__main__":
    main()

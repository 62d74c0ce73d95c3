"""Planning diagnostics of finished TAP runs (issue 36, point 1): why one run plans above its data and another imitates it.

    python benchmarks/tap_planning_diagnostics.py RUN_DIR_OR_MODEL [...] --episodes N --output TABLE.md

Each path is a run directory of ``sb3-tap train`` / a sweep (its ``--model``, ``final`` by default) or a model file.
Every model is evaluated through ``sb3-tap evaluate``'s own path (:mod:`sb3_tap.zoo.evaluate`: the model file's env,
env seeds ``--seed``, ``--seed`` + 1, ..., deterministic actions unless the run says otherwise, the run's planning
settings), keeping the observations it acted on; up to ``--max-states`` of them (evenly spaced over the steps) are
planned again with the model's planner and measured by :func:`sb3_tap.tap.diagnostics.planning_diagnostics`, against
the dataset's transitions where the dataset is here. Deterministic planning seeds every decision by ``planning_seed``
alone, so those plans are the ones the evaluation executed.

The markdown table (one row per run) has the evaluation's normalised score (mean ± s.e. over episodes), the dataset's
own score, ``≈data`` where the score is not above it by more than its s.e. (``sb3-tap evaluate``'s flag), and the
diagnostics:

* entropy: of the prior's first code p(z_1 | s), nats and % of ln K; top p: the most likely first code's probability;
* binds: share of decisions whose executed plan has ln p below ``(H / L) ln(beta)`` (the OOD penalty lowers it);
  penalised: mean share of the last beam step's candidates below it;
* predicted: the executed plan's predicted return (objective without penalty, dataset reward units); data: the
  dataset's discounted return-to-go ``r_t + gamma V_t`` at the dataset state nearest to each visited state; gap:
  predicted - data;
* action dist.: L2 distance, in normalised action units, from the executed first action to the dataset's action at
  that nearest state; state dist.: the visited state's L2 distance (normalised observation units) to it.

A JSON file beside the table (same name, ``.json``) keeps every figure of every row.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.tap.diagnostics import planning_diagnostics
from sb3_tap.zoo.evaluate import (
    GUARD_STATES,
    build_report,
    dataset_episodes,
    episode_settings,
    guard_states,
    load_model,
    make_episode_envs,
    open_model,
    reference_scores_of,
    run_timed_episodes,
)
from sb3_tap.zoo.tables import adds_nothing_over_data

COLUMNS = (
    "| Dataset | Seed | Model | Score | Dataset score | Entropy (nats, % ln K) | Top p | Binds | Penalised | Predicted "
    "| Data | Gap | Action dist. | State dist. | States |"
)


def diagnose(path: str, which: str | None, episodes: int, seed: int, max_states: int, threads: int) -> dict[str, Any]:
    """Evaluate one TAP model the way ``sb3-tap evaluate`` does and measure its planning at the visited states.

    :param path: a run directory or a model file
    :param which: a run directory's model (None: ``final``); None for a model file
    :param episodes: evaluation episodes
    :param seed: seed of the first env reset
    :param max_states: visited states planned again at most
    :param threads: torch intra-op threads
    :return: the row's figures
    """
    source = open_model(path, which if Path(path).is_dir() else None, threads)
    if source.algo != "tap":
        raise SystemExit(f"{path}: expected a TAP run or model file, got algorithm {source.algo!r}")
    settings = episode_settings(source.config, episodes, 1, None)
    model = load_model(source, "cpu")
    datasets = source.datasets or list(model.dataset_ids)
    references = reference_scores_of(model, datasets)
    vec_env = make_episode_envs(model, datasets, source.config.get("env_wrapper"), settings.n_envs, seed, references)
    start = time.perf_counter()
    results = run_timed_episodes(model, vec_env, settings, progress_bar=False, keep_observations=True)
    args = {"algo": source.algo, "datasets": datasets}
    report = build_report(source.folder, args, model, str(source.file), source.label, seed, settings, {}, results, references)
    evaluated = time.perf_counter() - start
    assert results.observations is not None
    data, without = dataset_episodes(datasets)
    states = guard_states(results.observations, max_states)
    diagnostics = planning_diagnostics(model, states, data, deterministic=settings.deterministic)
    score = report["normalized_score"]
    run_seed = source.run.args().get("seed") if source.run is not None else getattr(model, "seed", None)
    return {
        "path": str(path),
        "model": str(source.file),
        "datasets": datasets,
        "seed": run_seed,
        "episodes": settings.episodes,
        "env_seeds": f"{seed}..{seed + settings.episodes - 1}",
        "deterministic": settings.deterministic,
        "planning": dataclasses.asdict(model.policy.planning),
        "normalized_score": score,
        "returns": report["returns"],
        "lengths": report["lengths"],
        "dataset_score": report["dataset_score"],
        "planning_adds_nothing": (
            adds_nothing_over_data(score["mean"], score["se"], report["dataset_score"]) if score is not None else None
        ),
        "diagnostics": diagnostics.to_dict(),
        "without_dataset": without,
        "evaluation_s": round(evaluated, 1),
        "diagnostics_s": round(time.perf_counter() - start - evaluated, 1),
    }


def _number(value: float | None, digits: int = 2, sign: bool = False) -> str:
    if value is None:
        return "—"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def table_row(row: dict[str, Any]) -> str:
    """One markdown row of :func:`diagnose`'s figures."""
    d, score = row["diagnostics"], row["normalized_score"]
    score_text = "—" if score is None else f"{score['mean']:.1f} ± {score['se']:.1f}"
    if row["planning_adds_nothing"]:
        score_text += " ≈data"
    cells = [
        "+".join(row["datasets"]),
        str(row["seed"]),
        Path(row["model"]).name,
        score_text,
        _number(row["dataset_score"], 1),
        f"{d['first_code_entropy']:.2f} ({100 * d['first_code_entropy_fraction']:.0f}%)",
        _number(d["top_code_probability"]),
        f"{100 * d['ood_binding_rate']:.0f}%",
        f"{100 * d['ood_penalised_candidates']:.0f}%",
        _number(d["predicted_return"], 1),
        _number(d["data_return"], 1),
        _number(d["return_gap"], 1, sign=True),
        _number(d["first_action_distance"]),
        _number(d["nearest_state_distance"]),
        str(d["n_observations"]),
    ]
    return "| " + " | ".join(cells) + " |"


def markdown(rows: list[dict[str, Any]], command: str) -> str:
    """The table file: the command, the table, and what each column measures."""
    lines = [
        "# TAP planning diagnostics",
        "",
        f"Command: `{command}`",
        "",
        COLUMNS,
        "|" + "---|" * COLUMNS.count(" | ") + "---|",
        *[table_row(row) for row in rows],
        "",
    ]
    for row in rows:
        d = row["diagnostics"]
        lines.append(
            f"- {row['path']}: {row['episodes']} episode(s) on env seeds {row['env_seeds']} (returns "
            f"{', '.join(f'{r:.0f}' for r in row['returns'])}; lengths {', '.join(map(str, row['lengths']))}), "
            f"{'deterministic' if row['deterministic'] else 'stochastic'} actions; the diagnostics on {d['n_observations']} "
            f"visited states, threshold (H / L) ln(beta) = {d['ood_threshold']:.2f}, executed plans' mean ln p "
            f"{d['plan_log_prob']:.2f}, mean penalty {d['ood_penalty']:.1f}; the dataset's mean return-to-go over all "
            f"its steps {_number(d['dataset_return'], 1)}; nearest states among {d['dataset_states']} dataset states"
            + (f"; {row['without_dataset']}" if row["without_dataset"] else "")
            + f" (evaluation {row['evaluation_s']:.0f} s, diagnostics {row['diagnostics_s']:.0f} s)."
        )
    lines += [
        "",
        "Score: normalised score of the evaluation, mean ± s.e. over episodes; ≈data: not above the dataset's own score by "
        "more than its s.e. (the dataset's score: the mean normalised return of its episodes), `sb3-tap evaluate`'s flag. "
        "Entropy: of the prior's first "
        "code p(z_1 | s) at the visited states, nats (% of ln K). Top p: the most likely first code's probability. "
        "Binds: share of decisions whose executed plan's ln p is below (H / L) ln(beta), where the OOD penalty lowers "
        "its objective. Penalised: mean share of the last beam step's candidates below it. Predicted: the executed "
        "plan's predicted return (the objective without the penalty, dataset reward units, the termination penalty "
        "included). Data: the dataset's discounted return-to-go r_t + gamma V_t (the model's discount, the values TAP "
        "trains on) at the dataset state nearest to each visited state. Gap: Predicted - Data. Action dist.: L2 "
        "distance in normalised action units ((a - mean) / std of the dataset's actions) from the executed first action "
        "to the dataset's action at that nearest state (two independent dataset actions are about sqrt(2 A) apart). "
        "State dist.: L2 distance in normalised observation units from the visited state to that nearest state. "
        "States: visited states planned again (evenly spaced over the evaluation's steps).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="+", help="run directories of sb3-tap train / sweeps, or TAP model files")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per model (env seeds from --seed)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first env reset")
    parser.add_argument("--model", default=None, help="a run directory's model: final (default), best, checkpoint-N")
    parser.add_argument("--max-states", type=int, default=GUARD_STATES, help="visited states planned again at most")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument(
        "--output",
        default="benchmarks/results/tap_planning_diagnostics/table.md",
        help="the markdown table (a JSON file of every figure goes beside it)",
    )
    args = parser.parse_args(argv)
    command = shlex.join(["python", "benchmarks/tap_planning_diagnostics.py", *(argv if argv is not None else sys.argv[1:])])
    rows = []
    for path in args.paths:
        print(f"{path}: {args.episodes} episodes, then the diagnostics", flush=True)
        rows.append(diagnose(path, args.model, args.episodes, args.seed, args.max_states, args.threads))
        print(table_row(rows[-1]), flush=True)
    output = Path(args.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(markdown(rows, command))
    output.with_suffix(".json").write_text(json.dumps({"command": command, "rows": rows}, indent=1, default=_json) + "\n")
    print(f"wrote {output} and {output.with_suffix('.json')}")
    return 0


def _json(value: Any) -> Any:
    """numpy scalars in the planning settings as Python numbers."""
    return value.item() if isinstance(value, np.generic) else str(value)


if __name__ == "__main__":
    raise SystemExit(main())

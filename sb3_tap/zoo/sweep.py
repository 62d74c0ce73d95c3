"""``sb3-tap sweep FILE.yml``: algorithms x datasets x seeds, resumable, with ``results.csv`` and a Table-1 markdown table.

Sweep file::

    name: cpu_hopper_halfcheetah          # title of the table
    log_folder: logs/sweeps/cpu_hopper    # run directories: <log_folder>/<algo>/<dataset-slug>_seed<seed>
    profile: cpu                          # hyper-parameter profile of every run (optional)
    seeds: [0]                            # default seeds
    params: {eval_episodes: 10}           # hyper-parameter overrides of every run (optional)
    datasets:                             # table rows, in order
      - sb3tap/hopper/medium-v0
      - [sb3tap/hopper/medium-v0, sb3tap/hopper/expert-v0]     # combined: Medium-Expert
      - {ids: [sb3tap/hopper/expert-v0], label: Expert, environment: Hopper}   # explicit labels
      - {ids: [sb3tap/hopper/medium-replay-v0], seeds: [0, 1, 2]}   # this row's seeds (algorithms without seeds:)
    algos:                                # table columns, in order
      bc: {}
      tap: {seeds: [0, 1], params: {beam_width: 16}, profile: cpu}
    means: {Hopper only: [Hopper]}        # extra mean rows: label -> the environments they average (optional)

A run's seeds are its algorithm's ``seeds:`` when given, else its dataset entry's ``seeds:``, else the file's: so a
table can give some rows more seeds for every algorithm that does not set its own (``markdown_table`` marks cells with
fewer seeds than their column's most).

Everything is checked before the first run starts (algorithms, datasets, every run's hyper-parameters). Runs whose
``result.json`` exists are skipped; unfinished ones resume from their checkpoints (see :mod:`sb3_tap.zoo.train`), so an
interrupted sweep is continued by running the same command again. ``results.csv`` and ``table.md`` are rebuilt from the
run directories after every finished run, so no result is lost to an interruption. With ``--jobs N`` the runs execute
in N separate processes (one torch thread each, output in ``<log_folder>/logs/``). With ``--backend ray`` every run is
a Ray task writing the same run directories (:mod:`sb3_tap.zoo.ray_sweep`). What both backends share (the parsed
sweep, a run's command, the report) is in :mod:`sb3_tap.zoo.sweep_runs`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import traceback
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_tap.common.settings import is_integer
from sb3_tap.zoo.config import (
    check_hyperparams,
    check_mapping,
    deep_merge,
    load_yaml,
    parse_params,
    resolve_hyperparams,
)
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.extras import require
from sb3_tap.zoo.ray_sweep import run_on_ray
from sb3_tap.zoo.registry import canonical_algo, get_algo_class, suggestion
from sb3_tap.zoo.replan import planning_only_changes, replan_run
from sb3_tap.zoo.runs import RunDir, dataset_slug
from sb3_tap.zoo.settings_diff import setting_differences
from sb3_tap.zoo.sweep_runs import Sweep, SweepDataset, SweepRun, flatten_params, train_command, write_report
from sb3_tap.zoo.tables import dataset_labels
from sb3_tap.zoo.train import TrainOptions, check_datasets

SWEEP_KEYS = {"name", "log_folder", "profile", "seeds", "params", "datasets", "algos", "means"}
ALGO_KEYS = {"seeds", "params", "profile"}


def _unknown_keys(data: dict[str, Any], allowed: set[str], where: str) -> None:
    for key in data:
        if key not in allowed:
            hint = suggestion(str(key), sorted(allowed))
            raise ZooError(f"unknown key {key!r} in {where}{hint}; allowed: {', '.join(sorted(allowed))}")


def _seeds(value: Any, where: str) -> list[int]:
    seeds = value if isinstance(value, list) else [value]
    if not seeds or not all(is_integer(seed) for seed in seeds):
        raise ZooError(f"seeds of {where} must be an integer or a list of integers, got {value!r}")
    return seeds


def _dataset(entry: Any, where: str) -> SweepDataset:
    seeds = None
    if isinstance(entry, str):
        ids = [entry]
        labels = dataset_labels(ids)
    elif isinstance(entry, list) and entry and all(isinstance(item, str) for item in entry):
        ids = list(entry)
        labels = dataset_labels(ids)
    elif isinstance(entry, dict) and "ids" in entry:
        _unknown_keys(entry, {"ids", "label", "environment", "seeds"}, where)
        ids = [entry["ids"]] if isinstance(entry["ids"], str) else entry["ids"]
        if not isinstance(ids, list) or not ids or not all(isinstance(item, str) for item in ids):
            raise ZooError(f"{where}: ids must be a dataset id or a non-empty list of ids, got {entry['ids']!r}")
        default = dataset_labels(ids)
        labels = (str(entry.get("label", default[0])), str(entry.get("environment", default[1])))
        if "seeds" in entry:
            seeds = _seeds(entry["seeds"], f"{where} ({'+'.join(ids)})")
    else:
        raise ZooError(
            f"{where}: a dataset entry is an id, a list of ids or {{ids: [...], label: ..., seeds: [...]}}, got {entry!r}"
        )
    return SweepDataset(ids, *labels, seeds=seeds)


def _means(value: Any, datasets: list[SweepDataset], where: str) -> dict[str, list[str]]:
    """``means:``: label -> a list of the table's environments (each mean row averages their rows)."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ZooError(f"means of {where} must map a label to a list of environments, got {value!r}")
    known = list(dict.fromkeys(dataset.environment for dataset in datasets))
    means = {}
    for label, environments in value.items():
        if not isinstance(environments, list) or not environments or not all(isinstance(e, str) for e in environments):
            raise ZooError(f"means.{label} of {where}: expected a non-empty list of environments, got {environments!r}")
        unknown = [environment for environment in environments if environment not in known]
        if unknown:
            raise ZooError(
                f"means.{label} of {where}: {', '.join(unknown)} is not an environment of the table's rows "
                f"(expected some of {', '.join(known)}){suggestion(unknown[0], known)}"
            )
        means[str(label)] = list(environments)
    return means


def _algo_specs(field: Any, where: str) -> dict[str, Any]:
    """``{name: spec}`` from ``algos:`` written as a mapping, or as a list of names and one-key mappings."""
    if isinstance(field, dict):
        return dict(field)
    if isinstance(field, list):
        specs: dict[str, Any] = {}
        for item in field:
            if isinstance(item, str):
                specs[item] = {}
            elif isinstance(item, dict) and len(item) == 1:
                specs.update(item)
            else:
                raise ZooError(
                    f"algos of {where}: expected an algorithm name or {{name: {{seeds, params, profile}}}}, got {item!r}"
                )
        return specs
    raise ZooError(f"algos of {where} must be a mapping or a list of algorithm names, got {field!r}")


def load_sweep(path: str | Path, log_folder: str | None = None) -> Sweep:
    """Parse and check a sweep file (not the runs' hyper-parameters: see :func:`check_sweep`).

    :param path: the sweep YAML file
    :param log_folder: override of its ``log_folder``
    :raises ZooError: for a malformed file
    """
    path = Path(path)
    return parse_sweep(load_yaml(path), str(path), log_folder=log_folder, default_name=path.stem)


def parse_sweep(data: Any, source: str, log_folder: str | None = None, default_name: str = "sweep") -> Sweep:
    """A sweep from its mapping (a sweep file's content, or one built in code, e.g. a file's with other datasets).

    :param data: the mapping with ``datasets`` and ``algos`` (and optionally name, log_folder, profile, seeds, ...)
    :param source: where it came from, for the errors (a file name)
    :param log_folder: override of its ``log_folder``
    :param default_name: the sweep's name where the mapping has none
    :raises ZooError: for a malformed mapping
    """
    if not isinstance(data, dict):
        raise ZooError(f"{source} must be a mapping with datasets and algos")
    _unknown_keys(data, SWEEP_KEYS, source)
    for key in ("datasets", "algos"):
        if not data.get(key):
            raise ZooError(f"{source} has no {key}")
    name = str(data.get("name", default_name))
    folder = Path(log_folder or data.get("log_folder") or Path("logs") / "sweeps" / name)
    default_seeds = _seeds(data.get("seeds", [0]), source)
    params = check_mapping(data.get("params"), f"params of {source}")
    if not isinstance(data["datasets"], list):
        raise ZooError(f"datasets of {source} must be a list")
    datasets = [_dataset(entry, f"datasets of {source}") for entry in data["datasets"]]
    # The table's rows are (label, environment): two datasets with one label would pool their seeds in one cell.
    rows: dict[tuple[str, str], list[str]] = {}
    for dataset in datasets:
        rows.setdefault((dataset.label, dataset.environment), []).append("+".join(dataset.ids))
    for (label, environment), ids in rows.items():
        if len(ids) > 1:
            raise ZooError(
                f"datasets of {source}: {' and '.join(ids)} would share the table row {label} / {environment}; "
                "give them distinct labels ({ids: [...], label: ...})"
            )
    algo_specs = _algo_specs(data["algos"], source)
    sweep = Sweep(name, folder, datasets, [], means=_means(data.get("means"), datasets, source))
    order: list[tuple[int, int, int]] = []  # (seed rank, dataset, algorithm) of each run
    for algo_index, (raw_name, spec) in enumerate(algo_specs.items()):
        algo = canonical_algo(str(raw_name))
        if algo in sweep.algos:
            raise ZooError(f"algos of {source}: {raw_name!r} is {algo!r} again (each algorithm once; seeds go in seeds:)")
        spec = spec or {}
        if not isinstance(spec, dict):
            raise ZooError(f"algos.{raw_name} of {source} must be a mapping (seeds, params, profile)")
        _unknown_keys(spec, ALGO_KEYS, f"algos.{raw_name} of {source}")
        sweep.algos.append(algo)
        algo_params = deep_merge(params, check_mapping(spec.get("params"), f"algos.{raw_name}.params of {source}"))
        algo_seeds = _seeds(spec["seeds"], f"algos.{raw_name} of {source}") if "seeds" in spec else None
        profile = spec.get("profile", data.get("profile"))
        for dataset_index, dataset in enumerate(datasets):
            seeds = algo_seeds or dataset.seeds or default_seeds
            for seed_rank, seed in enumerate(seeds):
                run_dir = folder / algo / f"{dataset_slug(dataset.ids)}_seed{seed}"
                sweep.runs.append(SweepRun(algo, dataset, seed, profile, algo_params, run_dir))
                order.append((seed_rank, dataset_index, algo_index))
    # Run order: every algorithm's first seed on the first dataset, then on the next dataset, ...; further seeds last.
    # A sweep stopped part-way then leaves complete table rows (one seed each) rather than one complete column.
    sweep.runs = [run for _, run in sorted(zip(order, sweep.runs, strict=True), key=lambda pair: pair[0])]
    return sweep


def check_sweep(sweep: Sweep, config_dir: str | None = None) -> None:
    """Check every run's datasets and hyper-parameters before anything trains.

    :param sweep: the parsed sweep
    :param config_dir: folder of the algorithms' YAML files
    :raises ZooError: naming the first bad run
    """
    checked: set[tuple[str, str, str | None, str]] = set()
    for dataset in sweep.datasets:
        check_datasets(dataset.ids)
    for run in sweep.runs:
        key = (run.algo, "+".join(run.dataset.ids), run.profile, repr(run.params))
        if key in checked:
            continue
        checked.add(key)
        hyperparams, sources = resolve_run(run, config_dir)
        try:
            check_hyperparams(get_algo_class(run.algo), hyperparams, sources)
        except ZooError as error:
            raise ZooError(f"sweep run {run.title}: {error}") from error


def resolve_run(run: SweepRun, config_dir: str | None = None) -> tuple[dict[str, Any], list[str]]:
    """The hyper-parameters (and their sources) the sweep file and the YAML files now give one run.

    :param run: a run of the sweep
    :param config_dir: folder of the algorithms' YAML files
    """
    overrides = parse_params(flatten_params(run.params))
    return resolve_hyperparams(run.algo, run.dataset.ids, run.profile, overrides, config_dir)


@dataclass(frozen=True)
class ChangedRun:
    """A finished run whose saved ``config.yml`` differs from what the files now give it.

    :param run: the run
    :param settings: the keys that differ
    :param current: what the files now resolve its hyper-parameters to
    :param planning_only: every difference is a planning setting (``--replan`` applies)
    """

    run: SweepRun
    settings: list[str]
    current: dict[str, Any]
    planning_only: bool


def changed_runs(sweep: Sweep, config_dir: str | None = None) -> list[ChangedRun]:
    """The sweep's finished runs whose saved ``config.yml`` differs from what the files now give them.

    :param sweep: the parsed sweep
    :param config_dir: folder of the algorithms' YAML files
    """
    changed = []
    for run in sweep.runs:
        directory = RunDir(run.run_dir)
        if not directory.is_complete() or not directory.config_file.is_file():
            continue
        saved, current = directory.config(), resolve_run(run, config_dir)[0]
        differences = setting_differences(saved, current, run.algo)  # once: both the list and the replan test
        if differences:
            planning_only = bool(planning_only_changes(run.algo, differences))
            changed.append(ChangedRun(run, list(differences), current, planning_only))
    return changed


def warn_changed_runs(sweep: Sweep, config_dir: str | None = None, changed: Sequence[ChangedRun] | None = None) -> list[str]:
    """Warn (on stderr) about finished runs whose saved config.yml differs from what the files now give them.

    Their results stay in the table as they are (a sweep never retrains a finished run): the warning says which
    settings a table mixing them would not share. Returns the warnings.

    :param sweep: the parsed sweep
    :param config_dir: folder of the algorithms' YAML files
    :param changed: the changed runs when already known (:func:`changed_runs`)
    """
    warnings = []
    for entry in changed_runs(sweep, config_dir) if changed is None else changed:
        remedy = (
            "--replan re-evaluates it with the new planning settings, no retraining"
            if entry.planning_only
            else f"delete {entry.run.run_dir} to train it again"
        )
        warnings.append(
            f"warning: finished run {entry.run.title} was trained with other values of {', '.join(entry.settings)} "
            f"than the files now give (its result is kept; {remedy})"
        )
    for line in warnings:
        print(line, file=sys.stderr)
    return warnings


def replan_runs(
    sweep: Sweep, config_dir: str | None = None, device: str = "auto", changed: Sequence[ChangedRun] | None = None
) -> tuple[list[str], list[str]]:
    """Re-evaluate, without retraining, the finished runs whose only changes are planning settings (one after the
    other, on this machine; see :mod:`sb3_tap.zoo.replan`); returns the titles of the runs replanned and the errors
    of those that could not be (the others go on).

    :param sweep: the parsed sweep
    :param config_dir: folder of the algorithms' YAML files
    :param device: torch device of the evaluations
    :param changed: the changed runs when already known (:func:`changed_runs`)
    """
    replanned, errors = [], []
    for entry in changed_runs(sweep, config_dir) if changed is None else changed:
        if not entry.planning_only:
            continue
        try:
            replan_run(entry.run.run_dir, entry.current, device=device)
        except ZooError as error:
            errors.append(f"{entry.run.title}: cannot replan: {error}")
            continue
        replanned.append(entry.run.title)
    return replanned, errors


def _train_options(run: SweepRun, config_dir: str | None, device: str, progress_bar: bool) -> Any:
    return TrainOptions(
        algo=run.algo,
        datasets=run.dataset.ids,
        profile=run.profile,
        seed=run.seed,
        params=flatten_params(run.params),
        run_dir=str(run.run_dir),
        config_dir=config_dir,
        device=device,
        threads=1,
        verbose=1,
        progress_bar=progress_bar,
    )


def _run_in_process(sweep: Sweep, pending: list[SweepRun], config_dir: str | None, device: str) -> list[str]:
    from sb3_tap.zoo.train import train  # looked up at each sweep: a test interrupts one by patching it

    failures = []
    for index, run in enumerate(pending, 1):
        print(f"[sweep {sweep.name}] run {index}/{len(pending)}: {run.title}", flush=True)
        try:
            train(_train_options(run, config_dir, device, progress_bar=True))
        except Exception as error:  # one failed run must not stop the sweep; it is reported at the end
            traceback.print_exc()
            failures.append(f"{run.title}: {' '.join(str(error).split())}")
        write_report(sweep, config_dir)
    return failures


def _run_parallel(sweep: Sweep, pending: list[SweepRun], jobs: int, config_dir: str | None, device: str) -> list[str]:
    from tqdm.auto import tqdm

    logs = sweep.log_folder / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    lock = threading.Lock()
    failures: list[str] = []

    def execute(run: SweepRun) -> tuple[SweepRun, int, Path]:
        log_file = logs / f"{run.algo}_{run.run_dir.name}.log"
        with open(log_file, "a") as handle:
            process = subprocess.run(train_command(run, config_dir, device), stdout=handle, stderr=subprocess.STDOUT, env=env)
        return run, process.returncode, log_file

    with ThreadPoolExecutor(max_workers=jobs) as pool, tqdm(total=len(pending), desc=f"sweep {sweep.name}", unit="run") as bar:
        futures = [pool.submit(execute, run) for run in pending]
        for future in as_completed(futures):
            run, code, log_file = future.result()
            with lock:
                if code != 0:
                    failures.append(f"{run.title}: exit code {code} (see {log_file})")
                write_report(sweep, config_dir)
            bar.update(1)
            bar.set_postfix_str(run.title)
    return failures


BACKENDS = ("local", "ray")


def _check_options(jobs: int | None, backend: str, address: str | None, copy_back: bool, replan: bool, no_runs: bool) -> None:
    """Refuse options that do not go together (before anything is read or run)."""
    if backend not in BACKENDS:
        raise ZooError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if jobs is not None and jobs < 1:
        raise ZooError(f"--jobs must be >= 1, got {jobs}")
    if backend == "local" and (address is not None or copy_back):
        raise ZooError("--address and --copy-back are options of --backend ray")
    if replan and no_runs:
        raise ZooError("--replan re-evaluates runs: expected it without --report-only and --dry-run")
    if backend == "ray" and not no_runs:
        require("ray")  # before the sweep file's checks: a missing extra is the first thing to say


def run_sweep(
    path: str | Path,
    jobs: int | None = None,
    log_folder: str | None = None,
    report_only: bool = False,
    dry_run: bool = False,
    config_dir: str | None = None,
    device: str = "auto",
    backend: str = "local",
    address: str | None = None,
    copy_back: bool = False,
    replan: bool = False,
) -> list[str]:
    """Run (or resume) a sweep and write its report; returns the failed runs (an empty list when all finished).

    :param path: sweep YAML file
    :param jobs: local backend: runs in parallel (separate processes when > 1; default 1); Ray backend: at most this
        many runs submitted at once (default: as many as the cluster's resources hold)
    :param log_folder: override of the file's ``log_folder``
    :param report_only: only rebuild ``results.csv`` and ``table.md``
    :param dry_run: check everything and list the runs, train nothing
    :param config_dir: folder of the algorithms' YAML files
    :param device: torch device of the runs
    :param backend: ``local`` (this machine's processes) or ``ray`` (one Ray task per run, see
        :mod:`sb3_tap.zoo.ray_sweep`); both write the same run directories
    :param address: Ray backend: the cluster (None: start a local instance; ``auto``; ``ray://HOST:PORT``)
    :param copy_back: Ray backend: train in a temporary folder on the worker and copy the run directory back (for a
        log folder that is not on a shared filesystem)
    :param replan: first re-evaluate (on this machine, no retraining) the finished runs whose only changes are
        planning settings (:func:`replan_runs`)
    """
    _check_options(jobs, backend, address, copy_back, replan, report_only or dry_run)
    sweep = load_sweep(path, log_folder)
    if not report_only:
        check_sweep(sweep, config_dir)
    changed = changed_runs(sweep, config_dir)
    replan_errors: list[str] = []
    if replan:
        replanned, replan_errors = replan_runs(sweep, config_dir, device, changed)
        print(f"sweep {sweep.name}: {len(replanned)} finished runs replanned")
        changed = [entry for entry in changed if entry.run.title not in replanned]
    warn_changed_runs(sweep, config_dir, changed)
    failures: list[str] = []
    pending = [run for run in sweep.runs if not RunDir(run.run_dir).is_complete()]
    if dry_run or report_only:
        for run in sweep.runs:
            state = "pending" if run in pending else "done"
            print(f"{state:8s} {run.title} -> {run.run_dir}")
        if dry_run:
            return []
    print(f"sweep {sweep.name}: {len(sweep.runs)} runs, {len(sweep.runs) - len(pending)} already finished")
    if pending and not report_only:
        if backend == "ray":
            failures += run_on_ray(sweep, pending, config_dir, device, address, copy_back, max_in_flight=jobs)
        elif jobs is None or jobs == 1:
            failures += _run_in_process(sweep, pending, config_dir, device)
        else:
            failures += _run_parallel(sweep, pending, jobs, config_dir, device)
    table = write_report(sweep, config_dir)
    print(table)
    print(f"wrote {sweep.results_csv} and {sweep.table_md}")
    for failure in replan_errors + failures:
        print(f"FAILED: {failure}", file=sys.stderr)
    if replan_errors:
        print(f"sweep {sweep.name}: {len(replan_errors)} finished runs could not be replanned", file=sys.stderr)
    if failures:
        print(f"sweep {sweep.name}: {len(failures)} of {len(pending)} runs failed", file=sys.stderr)
    return replan_errors + failures


def sweep_log_folder(path: str | Path) -> Path:
    """The log folder a sweep file writes to.

    :param path: sweep YAML file
    """
    return load_sweep(path).log_folder


__all__: Sequence[str] = [
    "ChangedRun",
    "Sweep",
    "SweepDataset",
    "SweepRun",
    "changed_runs",
    "check_sweep",
    "flatten_params",
    "load_sweep",
    "replan_runs",
    "run_sweep",
    "write_report",
]

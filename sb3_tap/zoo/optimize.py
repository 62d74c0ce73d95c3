"""``sb3-tap optimize``: hyper-parameter search with Optuna, after rl-zoo3's ``--optimize-hyperparameters``.

Each trial samples the algorithm's ``search_space:`` (:mod:`sb3_tap.zoo.search_space`) on top of the trials' budget
(``--profile``, ``-n``, ``--eval-episodes``, ``--n-evaluations``, ``-params``) and trains an ordinary run directory
(:mod:`sb3_tap.zoo.trials`) whose evaluations are reported to the pruner as they happen. The objective is the normalised
score of the final evaluation, or the mean of the last ``--objective-last K``. A new study's first trial is the base
configuration itself (the profile's own values, when they lie in the space), so the search is measured against it.

The study lives in Optuna's storage (default ``sqlite:///<out>/study.db``; any RDB URL works), with heartbeats: an
interrupted search resumes when the same command runs again (the trial that was interrupted is run again with its
parameters and resumes from its run directory's checkpoint), and several workers (``--n-jobs``, other machines with
the same ``--storage`` and ``--study-name``) share one study. ``--n-trials`` is the study's target of finished
(complete or pruned) trials, whoever runs them.

Outputs in ``<log_folder>/optimize/<algo>/<dataset-slug>/``: see :mod:`sb3_tap.zoo.optimize_report`.
"""

from __future__ import annotations

import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sb3_tap.zoo.config import check_hyperparams, parse_params, resolve_hyperparams
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.extras import require
from sb3_tap.zoo.registry import canonical_algo, get_algo_class
from sb3_tap.zoo.runs import dataset_slug
from sb3_tap.zoo.search_space import Dimension, load_search_space, sampled_hyperparams, search_space_file, value_at

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
BACKENDS = ("local", "ray")
#: seconds between a running trial's heartbeats, and after which a silent one counts as dead (then retried once)
HEARTBEAT_S, GRACE_S = 60, 180


@dataclass
class OptimizeOptions:
    """What ``sb3-tap optimize`` was asked to do.

    :param algo: algorithm name
    :param datasets: dataset id(s)
    :param n_trials: the study's target of finished (complete or pruned) trials
    :param storage: Optuna storage URL (default ``sqlite:///<out>/study.db``)
    :param study_name: study name (default ``<algo>-<dataset-slug>``)
    :param sampler: ``tpe`` or ``random``
    :param pruner: ``median``, ``halving`` or ``none``
    :param n_startup_trials: trials sampled at random before TPE, and finished before the median pruner prunes
    :param n_evaluations: evaluations per trial (default: the configuration's ``eval_freq``)
    :param n_jobs: trials at once (local: worker processes; ray: worker tasks)
    :param backend: ``local`` or ``ray``
    :param address: Ray address (``--backend ray``)
    :param profile: budget profile of the trials (e.g. ``cpu``)
    :param n_timesteps: gradient updates of every trial
    :param eval_episodes: episodes per evaluation
    :param params: fixed ``-params key:value`` overrides of every trial
    :param objective_last: objective = mean of the last this many evaluations
    :param seed: seed of every trial's training (the sampler's: seed + worker index)
    :param log_folder: root of the outputs
    :param config_dir: folder of the YAML files
    :param device: torch device of the trials
    :param threads: torch threads per trial
    :param base_trial: enqueue the base configuration as a new study's first trial
    :param profile_name: name of the written best profile
    :param worker: index of a worker process (internal: ``--n-jobs`` starts them)
    """

    algo: str
    datasets: list[str]
    n_trials: int = 20
    storage: str | None = None
    study_name: str | None = None
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 10
    n_evaluations: int | None = None
    n_jobs: int = 1
    backend: str = "local"
    address: str | None = None
    profile: str | None = None
    n_timesteps: int | None = None
    eval_episodes: int | None = None
    params: list[str] = field(default_factory=list)
    objective_last: int = 1
    seed: int = 0
    log_folder: str = "logs"
    config_dir: str | None = None
    device: str = "auto"
    threads: int = 1
    base_trial: bool = True
    profile_name: str = "tuned"
    worker: int | None = None


@dataclass
class Setup:
    """Everything a search resolves and checks before its first trial."""

    options: OptimizeOptions
    algo: str
    datasets: list[str]
    folder: Path
    storage_url: str
    study_name: str
    base: dict[str, Any]
    fixed: dict[str, Any]
    dimensions: list[Dimension]

    @property
    def trials_folder(self) -> Path:
        return self.folder / "trials" / self.study_name

    def signature(self) -> dict[str, Any]:
        """What a study is about (stored in it; a later command must ask for the same)."""
        budget = {key: self.base.get(key) for key in ("n_timesteps", "eval_freq", "eval_episodes")}
        space = {d.name: [d.kind, d.low, d.high, d.step, [repr(c) for c in d.choices]] for d in self.dimensions}
        return {
            "algo": self.algo,
            "datasets": self.datasets,
            "profile": self.options.profile,
            "budget": budget,
            "params": sorted(self.options.params),
            "space": space,
            "objective_last": self.options.objective_last,
            "seed": self.options.seed,
        }


def _check_options(options: OptimizeOptions) -> None:
    checks = [
        (options.n_trials >= 1, f"--n-trials must be >= 1, got {options.n_trials}"),
        (options.n_jobs >= 1, f"--n-jobs must be >= 1, got {options.n_jobs}"),
        (options.n_startup_trials >= 0, f"--n-startup-trials must be >= 0, got {options.n_startup_trials}"),
        (
            options.n_evaluations is None or options.n_evaluations >= 1,
            f"--n-evaluations must be >= 1, got {options.n_evaluations}",
        ),
        (options.objective_last >= 1, f"--objective-last must be >= 1, got {options.objective_last}"),
        (options.sampler in SAMPLERS, f"--sampler must be one of {', '.join(SAMPLERS)}, got {options.sampler!r}"),
        (options.pruner in PRUNERS, f"--pruner must be one of {', '.join(PRUNERS)}, got {options.pruner!r}"),
        (options.backend in BACKENDS, f"--backend must be one of {', '.join(BACKENDS)}, got {options.backend!r}"),
        (options.backend == "ray" or options.address is None, "--address is an option of --backend ray"),
    ]
    for ok, message in checks:
        if not ok:
            raise ZooError(message)


def sqlite_path(url: str) -> Path | None:
    """The database file of a ``sqlite:///`` URL (None for other storages).

    :param url: a storage URL
    """
    prefix = "sqlite:///"
    return Path(url[len(prefix) :]) if url.startswith(prefix) else None


def prepare(options: OptimizeOptions) -> Setup:
    """Resolve and check everything (options, datasets, budget, search space) before any trial runs.

    :param options: the command-line options
    :raises ZooError: for bad input, as one line
    """
    from sb3_tap.zoo.train import check_datasets

    require("optuna")
    _check_options(options)
    if options.backend == "ray":
        require("ray")
    algo = canonical_algo(options.algo)
    datasets = list(options.datasets)
    check_datasets(datasets)
    fixed = parse_params(options.params)
    overrides = dict(fixed)
    for key in ("n_timesteps", "eval_episodes"):
        if getattr(options, key) is not None:
            overrides[key] = getattr(options, key)
    base, sources = resolve_hyperparams(algo, datasets, options.profile, overrides, options.config_dir)
    if options.n_evaluations is not None:
        base["eval_freq"] = max(1, int(base["n_timesteps"]) // options.n_evaluations)
    check_hyperparams(get_algo_class(algo), base, sources)
    if not base.get("eval_episodes"):
        raise ZooError(f"optimize needs evaluations: eval_episodes must be > 0, got {base.get('eval_episodes')!r}")
    dimensions = load_search_space(algo, base, options.config_dir)
    for dimension in dimensions:
        if value_at(fixed, dimension.name) is not None:
            raise ZooError(
                f"-params sets {dimension.name}, which search_space of {search_space_file(algo, options.config_dir)} "
                "searches: drop one of them"
            )
    slug = dataset_slug(datasets)
    folder = Path(options.log_folder) / "optimize" / algo / slug
    storage_url = options.storage or f"sqlite:///{folder / 'study.db'}"
    if "://" not in storage_url:
        raise ZooError(
            f"--storage must be a database URL such as sqlite:///study.db or postgresql://HOST/DB, got {storage_url!r}"
        )
    study_name = options.study_name or f"{algo}-{slug}"
    return Setup(options, algo, datasets, folder, storage_url, study_name, base, fixed, dimensions)


def _quiet_optuna_warnings() -> None:
    import optuna

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def _serialise_sqlite(engine: Any) -> None:
    """Make every transaction on a SQLite engine take the write lock at its start (``BEGIN IMMEDIATE``).

    pysqlite starts transactions lazily, so two worker processes could both read an enqueued trial as waiting and
    both run it; with the lock taken first, the second one sees it running and asks for another.
    """
    from sqlalchemy import event

    def on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # no implicit BEGIN: the begin event below starts each transaction

    def on_begin(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    event.listen(engine, "connect", on_connect)
    event.listen(engine, "begin", on_begin)
    engine.dispose()  # pooled connections were opened before the listeners


def make_storage(url: str) -> Any:
    """An Optuna RDB storage with heartbeats (a trial whose worker died is failed and retried once).

    :param url: SQLAlchemy URL (``sqlite:///path.db``, ``postgresql://...``, ...)
    :raises ZooError: when the storage cannot be opened
    """
    optuna = require("optuna")
    _quiet_optuna_warnings()
    engine_kwargs: dict[str, Any] = {}
    path = sqlite_path(url)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        engine_kwargs["connect_args"] = {"timeout": 60}  # several worker processes write one file
    if hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback"):  # Optuna >= 4.9
        retry = {"heartbeat_stale_trial_callback": optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1)}
    else:
        retry = {"failed_trial_callback": optuna.storages.RetryFailedTrialCallback(max_retry=1)}
    try:
        storage = optuna.storages.RDBStorage(
            url, engine_kwargs=engine_kwargs, heartbeat_interval=HEARTBEAT_S, grace_period=GRACE_S, **retry
        )
    except Exception as error:  # a bad URL, a missing database driver, an unreachable server
        message = " ".join(str(error).split())
        raise ZooError(f"cannot open the Optuna storage {url!r}: {type(error).__name__}: {message}") from error
    if path is not None:
        _serialise_sqlite(storage.engine)
    return storage


def make_sampler(options: OptimizeOptions, worker: int, n_existing: int = 0) -> Any:
    """The sampler (``tpe``: TPE after ``n_startup_trials`` random ones; ``random``), seeded per worker and session.

    The seed mixes ``--seed``, the worker index and the study's number of trials so far: every worker, and a resumed
    search, draws its own points instead of repeating another's.

    :param options: the options
    :param worker: worker index (0 for a single process)
    :param n_existing: trials the study already holds
    """
    import numpy as np

    optuna = require("optuna")
    seed = int(np.random.SeedSequence([options.seed, worker, n_existing]).generate_state(1)[0])
    if options.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(n_startup_trials=options.n_startup_trials, seed=seed, multivariate=True)


def make_pruner(options: OptimizeOptions, base: dict[str, Any]) -> Any:
    """The pruner: ``median`` (after ``n_startup_trials`` trials, not in the first third of the budget), ``halving``
    (successive halving from the first evaluation) or ``none``.

    :param options: the options
    :param base: the trials' resolved hyper-parameters (budget, evaluation frequency)
    """
    optuna = require("optuna")
    if options.pruner == "none":
        return optuna.pruners.NopPruner()
    if options.pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=max(1, int(base["eval_freq"] or base["n_timesteps"])))
    return optuna.pruners.MedianPruner(n_startup_trials=options.n_startup_trials, n_warmup_steps=int(base["n_timesteps"]) // 3)


def open_study(setup: Setup, worker: int = 0) -> Any:
    """Create or load the study, checking that a loaded one was made for the same search.

    :param setup: the prepared search
    :param worker: worker index (seeds the sampler)
    :raises ZooError: when the storage holds a study of that name made for another search
    """
    optuna = require("optuna")
    study = optuna.create_study(
        storage=make_storage(setup.storage_url),
        study_name=setup.study_name,
        sampler=optuna.samplers.RandomSampler(),  # replaced below, once the study's size is known
        pruner=make_pruner(setup.options, setup.base),
        direction="maximize",
        load_if_exists=True,
    )
    study.sampler = make_sampler(setup.options, worker, len(study.get_trials(deepcopy=False)))
    signature = _json_plain(setup.signature())
    stored = study.user_attrs.get("sb3_tap")
    if stored is None:
        study.set_user_attr("sb3_tap", signature)
    elif stored != signature:
        changed = sorted(key for key in {*stored, *signature} if stored.get(key) != signature.get(key))
        raise ZooError(
            f"study {setup.study_name!r} in {setup.storage_url} was made for another search (its {', '.join(changed)} "
            f"differ: {', '.join(f'{k}={stored.get(k)!r}' for k in changed)}); give another --study-name or the same options"
        )
    return study


def _json_plain(value: Any) -> Any:
    import json

    return json.loads(json.dumps(value))


def enqueue_base_trial(setup: Setup, study: Any) -> str:
    """Enqueue the base configuration's values as a new study's first trial; returns what was done, in words.

    :param setup: the prepared search
    :param study: the study
    """
    if study.get_trials(deepcopy=False):
        return ""
    values = {d.name: value_at(setup.base, d.name) for d in setup.dimensions}
    outside = [f"{name} = {value!r}" for name, value in values.items() if not _dimension(setup, name).contains(value)]
    if outside:
        return f"base configuration not enqueued: outside the search space: {', '.join(outside)}"
    params = {name: _dimension(setup, name).encode(value) for name, value in values.items()}
    study.enqueue_trial(params, user_attrs={"base": True}, skip_if_exists=True)
    return f"trial 0 is the base configuration: {', '.join(f'{k} = {v!r}' for k, v in values.items())}"


def _dimension(setup: Setup, name: str) -> Dimension:
    return next(d for d in setup.dimensions if d.name == name)


def _finished(study: Any) -> int:
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def _origin_run_dir(study: Any, trial: Any) -> str | None:
    """The run directory a trial continues: an interrupted trial's (``resume_of``) or a dead worker's (retry)."""
    frozen = {t.number: t for t in study.get_trials(deepcopy=False)}
    current = frozen.get(trial.number)
    origin = trial.user_attrs.get("resume_of")
    if origin is None and current is not None:
        origin = current.system_attrs.get("failed_trial")
    if origin is None or origin not in frozen:
        return None
    return frozen[origin].user_attrs.get("run_dir")


class Objective:
    """The objective of a study: sample, train the trial's run directory with reported evaluations, score it.

    :param setup: the prepared search
    :param study: the study the trials belong to (for re-enqueueing an interrupted trial)
    """

    def __init__(self, setup: Setup, study: Any) -> None:
        self.setup = setup
        self.study = study
        self.worker = f"{socket.gethostname()}:{os.getpid()}"

    def train_options(self, trial_number: int, values: dict[str, Any], run_dir: str) -> Any:
        """The trial's :class:`~sb3_tap.zoo.train.TrainOptions`.

        :param trial_number: the trial
        :param values: its sampled values (dotted names)
        :param run_dir: its run directory
        """
        from sb3_tap.zoo.sweep import flatten_params
        from sb3_tap.zoo.train import TrainOptions

        setup, options = self.setup, self.setup.options
        params = [*options.params, *flatten_params(sampled_hyperparams(setup.dimensions, values))]
        command = ["sb3-tap", "train", "--algo", setup.algo, "--dataset", *setup.datasets, "--seed", str(options.seed)]
        command += ["--run-dir", run_dir, "-n", str(setup.base["n_timesteps"]), "--eval-freq", str(setup.base["eval_freq"])]
        command += ["--eval-episodes", str(setup.base["eval_episodes"])]
        command += ["--profile", options.profile] if options.profile else []
        command += ["-params", *params] if params else []
        return TrainOptions(
            algo=setup.algo,
            datasets=setup.datasets,
            profile=options.profile,
            seed=options.seed,
            n_timesteps=int(setup.base["n_timesteps"]),
            eval_freq=int(setup.base["eval_freq"] or 0),
            eval_episodes=int(setup.base["eval_episodes"]),
            params=params,
            run_dir=run_dir,
            config_dir=options.config_dir,
            device=options.device,
            threads=options.threads,
            verbose=0,
            progress_bar=False,
            command=shlex.join(command) + f"  # optimize {setup.study_name}, trial {trial_number}",
        )

    def __call__(self, trial: Any) -> float:
        optuna = require("optuna")
        from sb3_tap.zoo.trials import run_trial

        values = {d.name: d.suggest(trial) for d in self.setup.dimensions}
        run_dir = _origin_run_dir(self.study, trial) or str(self.setup.trials_folder / f"trial_{trial.number:04d}")
        trial.set_user_attr("run_dir", run_dir)
        trial.set_user_attr("worker", self.worker)

        def report(update: int, value: float) -> bool:
            trial.report(value, update)
            return bool(trial.should_prune())

        try:
            outcome = run_trial(self.train_options(trial.number, values, run_dir), report, self.setup.options.objective_last)
        except KeyboardInterrupt:
            # Run it again, with the same parameters and run directory, when the search resumes.
            self.study.enqueue_trial(trial.params, user_attrs={"resume_of": trial.number})
            raise
        trial.set_user_attr("updates", outcome.updates)
        trial.set_user_attr("train_wall_s", round(outcome.wall_s, 1))
        if outcome.pruned:
            raise optuna.TrialPruned(f"at update {outcome.updates}")
        assert outcome.value is not None
        return outcome.value


def run_worker(setup: Setup, worker: int = 0) -> None:
    """Run trials until the study has ``n_trials`` finished ones (or this worker failed ``n_trials`` times).

    :param setup: the prepared search
    :param worker: worker index (seeds the sampler)
    """
    require("optuna")
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    study = open_study(setup, worker)
    target = setup.options.n_trials
    if _finished(study) >= target:
        return
    failures = [0]

    def stop_on_failures(study: Any, trial: Any) -> None:
        if trial.state == TrialState.FAIL:
            failures[0] += 1
            if failures[0] >= target:
                study.stop()

    study.optimize(
        Objective(setup, study),
        callbacks=[MaxTrialsCallback(target, states=(TrialState.COMPLETE, TrialState.PRUNED)), stop_on_failures],
        catch=(Exception,),
    )


def worker_command(options: OptimizeOptions, worker: int) -> list[str]:
    """The command line of worker process ``worker`` of a local ``--n-jobs`` search.

    :param options: the search's options
    :param worker: worker index
    """
    command = [sys.executable, "-m", "sb3_tap.zoo", "optimize", "--algo", options.algo, "--dataset", *options.datasets]
    pairs = {
        "--n-trials": options.n_trials,
        "--storage": options.storage,
        "--study-name": options.study_name,
        "--sampler": options.sampler,
        "--pruner": options.pruner,
        "--n-startup-trials": options.n_startup_trials,
        "--n-evaluations": options.n_evaluations,
        "--profile": options.profile,
        "-n": options.n_timesteps,
        "--eval-episodes": options.eval_episodes,
        "--objective-last": options.objective_last,
        "--seed": options.seed,
        "--log-folder": options.log_folder,
        "--conf-dir": options.config_dir,
        "--device": options.device,
        "--threads": options.threads,
        "--profile-name": options.profile_name,
    }
    for flag, value in pairs.items():
        if value is not None:
            command += [flag, str(value)]
    if options.params:
        command += ["-params", *options.params]
    if not options.base_trial:
        command.append("--no-base-trial")
    return [*command, "--worker", str(worker)]


def _run_local_workers(setup: Setup) -> None:
    logs = setup.folder / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(setup.options.threads), "MKL_NUM_THREADS": str(setup.options.threads)}
    processes = []
    for worker in range(setup.options.n_jobs):
        handle = open(logs / f"worker_{worker}.log", "a")
        processes.append(
            (
                worker,
                subprocess.Popen(worker_command(setup.options, worker), stdout=handle, stderr=subprocess.STDOUT, env=env),
                handle,
            )
        )
    try:
        for worker, process, handle in processes:
            code = process.wait()
            handle.close()
            if code != 0:
                print(f"optimize: worker {worker} exited with {code} (see {logs / f'worker_{worker}.log'})", file=sys.stderr)
    except KeyboardInterrupt:
        for _, process, _ in processes:
            process.wait()
        raise


def ray_worker(spec: dict[str, Any]) -> str:
    """On a Ray worker: one worker of the search (the driver's YAML files and options); returns its host.

    :param spec: ``options`` (as a mapping), ``config_files``, ``worker``
    """
    conf = Path(tempfile.mkdtemp(prefix="sb3tap-optimize-"))
    try:
        for name, text in spec["config_files"].items():
            (conf / name).write_text(text)
        options = OptimizeOptions(**{**spec["options"], "config_dir": str(conf), "backend": "local", "n_jobs": 1})
        run_worker(prepare(options), spec["worker"])
    finally:
        shutil.rmtree(conf, ignore_errors=True)
    return socket.gethostname()


def _run_ray_workers(setup: Setup) -> None:
    from sb3_tap.zoo.config import default_config_dir
    from sb3_tap.zoo.ray_cluster import connect, nodes_not_seeing, shutdown, unfit_requests
    from sb3_tap.zoo.resources import run_resources, torch_threads

    ray = require("ray")
    started = connect(setup.options.address)
    refs: list[Any] = []
    try:
        request = run_resources(setup.algo, setup.options.profile, setup.options.device, setup.options.config_dir)
        unfit = unfit_requests({f"a trial of {setup.algo}": request})
        if unfit:
            raise ZooError(f"no node of the Ray cluster can hold {unfit[0]}; change resources: in the algorithm's YAML file")
        database = sqlite_path(setup.storage_url)
        if database is not None:
            missing = nodes_not_seeing(database.resolve())
            if missing:
                raise ZooError(
                    f"the study's SQLite file {database.resolve()} is not visible from Ray node(s) {', '.join(missing)}: "
                    "give --storage a database server URL (postgresql://...) or keep the file on a shared filesystem"
                )
        threads = torch_threads(request)
        options = asdict(setup.options)
        options.update(
            log_folder=str(Path(setup.options.log_folder).resolve()),
            storage=f"sqlite:///{database.resolve()}" if database is not None else setup.storage_url,
            threads=threads,
        )
        folder = Path(setup.options.config_dir or default_config_dir())
        spec = {"options": options, "config_files": {f"{setup.algo}.yml": (folder / f"{setup.algo}.yml").read_text()}}
        env_vars = {name: os.environ[name] for name in ("MINARI_DATASETS_PATH",) if name in os.environ}
        remote = ray.remote(max_retries=1)(ray_worker)
        refs += [
            remote.options(
                name=f"sb3tap-optimize:{setup.study_name}:{worker}",
                num_cpus=request.get("num_cpus", 1),
                num_gpus=request.get("num_gpus", 0),
                memory=request.get("memory") or None,
                runtime_env={"env_vars": {**env_vars, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}},
            ).remote({**spec, "worker": worker})
            for worker in range(setup.options.n_jobs)
        ]
        for worker, ref in enumerate(refs):
            try:
                ray.get(ref)
            except ray.exceptions.RayError as error:
                print(f"optimize: Ray worker {worker} failed: {' '.join(str(error).split())[:500]}", file=sys.stderr)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            shutdown()


def write_outputs(setup: Setup, study: Any) -> list[Path]:
    """The trials table, the best profile and the plots; returns the files written.

    :param setup: the prepared search
    :param study: the study
    """
    from sb3_tap.zoo.optimize_report import (
        best_profile,
        trial_rows,
        trials_markdown,
        write_plots,
        write_profile_files,
        write_trials_csv,
    )

    folder = setup.folder
    folder.mkdir(parents=True, exist_ok=True)
    rows = trial_rows(study, setup.dimensions)
    write_trials_csv(rows, folder / "trials.csv")
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["state"]] = counts.get(row["state"], 0) + 1
    budget = ", ".join(f"{key} {setup.base[key]}" for key in ("n_timesteps", "eval_freq", "eval_episodes"))
    last = setup.options.objective_last
    objective = f"mean normalised score of the last {last} evaluations" if last > 1 else "final normalised score"
    header = [
        f"Study `{setup.study_name}` in `{setup.storage_url}`: {len(rows)} trials "
        f"({', '.join(f'{n} {state}' for state, n in sorted(counts.items()))}).",
        f"{setup.algo} on {' + '.join(setup.datasets)}, profile {setup.options.profile or '(base)'}, {budget}, seed "
        f"{setup.options.seed}; objective: {objective}; "
        f"sampler {setup.options.sampler}, pruner {setup.options.pruner}.",
    ]
    written = [folder / "trials.csv", folder / "trials.md"]
    complete = [t for t in study.get_trials(deepcopy=False) if t.value is not None]
    if complete:
        best = max(complete, key=lambda t: t.value)
        comment = (
            f"sb3-tap optimize, study {setup.study_name}: best of {len(complete)} finished trials is trial {best.number} "
            f"(objective {best.value:.2f}; {budget}).\n"
            f"Paste under profiles: of zoo_configs/{setup.algo}.yml, or train it with\n"
            f"  sb3-tap train --algo {setup.algo} --dataset {' '.join(setup.datasets)} --conf-dir {folder / 'conf'} "
            f"--profile {setup.options.profile_name}"
        )
        profile = best_profile(setup.dimensions, best.params, setup.fixed, setup.options.profile)
        written += write_profile_files(
            folder,
            setup.algo,
            search_space_file(setup.algo, setup.options.config_dir),
            setup.options.profile_name,
            profile,
            comment,
        )
        header.append(
            f"Best: trial {best.number}, objective {best.value:.2f}; profile `{setup.options.profile_name}` in "
            f"`best_profile.yml` (`conf/{setup.algo}.yml` has it added)."
        )
    notes = write_plots(study, setup.dimensions, folder)
    written += [folder / name for name in ("history.png", "importances.png") if (folder / name).is_file()]
    header += notes
    title = f"optimize {setup.algo} on {' + '.join(setup.datasets)}"
    from sb3_tap.common.files import write_text_atomically

    write_text_atomically(folder / "trials.md", trials_markdown(rows, setup.dimensions, title, header))
    return written


def optimize(options: OptimizeOptions) -> Setup:
    """Run (or resume, or join) a search and write its outputs; returns the prepared search.

    :param options: the command-line options
    :raises ZooError: for bad input (before any trial)
    """
    setup = prepare(options)
    if options.worker is not None:  # a worker process of a local --n-jobs search: trials only
        run_worker(setup, options.worker)
        return setup
    study = open_study(setup)
    if options.base_trial:
        note = enqueue_base_trial(setup, study)
        if note:
            print(f"optimize: {note}")
    print(
        f"optimize {setup.algo} on {'+'.join(setup.datasets)}: study {setup.study_name!r} in {setup.storage_url}, "
        f"{_finished(study)} of {options.n_trials} trials finished; trial run directories in {setup.trials_folder}"
    )
    if options.backend == "ray":
        _run_ray_workers(setup)
    elif options.n_jobs > 1:
        _run_local_workers(setup)
    else:
        run_worker(setup, 0)
    study = open_study(setup)
    for path in write_outputs(setup, study):
        print(f"wrote {path}")
    complete = [trial for trial in study.get_trials(deepcopy=False) if trial.value is not None]
    if complete:
        best = max(complete, key=lambda trial: trial.value)
        print(
            f"best: trial {best.number}, objective {best.value:.2f}, {best.params}; train it with: sb3-tap train --algo "
            f"{setup.algo} --dataset {' '.join(setup.datasets)} --conf-dir {setup.folder / 'conf'} "
            f"--profile {options.profile_name}"
        )
    return setup


__all__ = ["OptimizeOptions", "optimize", "prepare", "run_worker"]

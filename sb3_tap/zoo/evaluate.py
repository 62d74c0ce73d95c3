"""``sb3-tap evaluate``: episodes of a trained run, with normalised scores, success rates (where the env reports
success) and the latency of each decision.

The convention for a run's score: its **final** model (``--model final``, the default), on the run's
``eval_episodes`` episodes whose env resets are seeded ``0, 1, ...`` (``--seed 0``, the default), deterministic
actions. The evaluations during training are a learning curve on other episodes (env seeds from ``seed + 10000`` on,
continuing from one evaluation to the next), so their last figure differs from this one by the episodes' spread. The
model file alone is enough: it rebuilds its env and normalises its returns without the dataset
(:meth:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm.make_eval_env`), so ``--path`` takes a model file as well
as a run directory (the algorithm is read from the file, see :func:`open_model`).

``--model`` picks a run directory's model: ``final``, ``best``, ``auto`` (best if saved, else final, else the newest
checkpoint), ``checkpoint`` (the newest checkpoint) or ``checkpoint-N`` (the checkpoint at update N, the file
``rl_model_N_steps.zip``; its stem ``rl_model_N_steps``, the label of its reports, is accepted too).

Each evaluation writes its own report, ``RUN_DIR/evaluation_<model>_seed<S>_<N>ep_<E>envs[...].json`` (the name
holds what changes the figure: model, seeds, episodes, envs, stochastic actions, planning changes), and never
replaces an existing report unless asked (``overwrite=True``, ``--overwrite``).

A TAP evaluation also says whether planning adds anything over the data: when its normalised score is not above the
dataset's own score by more than its standard error (over episodes), within it or below it, the report flags it
(``planning_adds_nothing``; the sweep tables mark such cells alike) and holds the planning diagnostics of up to
:data:`GUARD_STATES` of the states it visited (``planning_diagnostics``: the prior's peakedness, how often the OOD
penalty binds, the predicted return against the data's, the first actions' distance from the data's;
:mod:`sb3_tap.tap.diagnostics`), and the printed lines show them (:func:`check_planning_adds_something`).

With ``n_envs > 1`` the envs step side by side in a ``DummyVecEnv`` and the model gets one batched ``predict`` call per
step (TAP and TT plan for all envs at once). Each env runs its share of the episodes, as in SB3's ``evaluate_policy``,
so that short episodes do not crowd out long ones; the episodes go through the package's one evaluation path,
:func:`~sb3_tap.common.callbacks.evaluate_episodes`, which plans only for the envs still running their share.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import get_algo_class, model_file_algo
from sb3_tap.zoo.runs import CHECKPOINT_PREFIX, RunDir, dataset_slug

#: Which model of a run ``evaluate`` takes by default (the documented convention; ``best`` is chosen by evaluations).
DEFAULT_MODEL = "final"
#: Seed of the first env reset by default (env i of the episodes' envs resets with ``seed + i``).
DEFAULT_SEED = 0
#: The names ``--model`` takes besides ``checkpoint-N`` / ``rl_model_N_steps``.
MODEL_CHOICES = ("final", "best", "auto", "checkpoint")
#: ``--model``'s spellings of one checkpoint: ``checkpoint-N`` or the checkpoint file's stem.
_CHECKPOINT_CHOICE = re.compile(rf"^(?:checkpoint-(\d+)|{CHECKPOINT_PREFIX}_(\d+)_steps)$")


def parse_model_choice(value: str) -> str:
    """``--model``'s value, checked: one of :data:`MODEL_CHOICES`, or ``checkpoint-N`` for the checkpoint at update N
    (``rl_model_N_steps``, the checkpoint file's stem, is the same).

    :param value: what was given
    :return: ``final``, ``best``, ``auto``, ``checkpoint`` or ``checkpoint-N``
    :raises ValueError: for anything else
    """
    if value in MODEL_CHOICES:
        return value
    match = _CHECKPOINT_CHOICE.match(value)
    if match is None:
        raise ValueError(
            f"expected final, best, auto, checkpoint (the newest) or checkpoint-N (the checkpoint at update N, "
            f"{CHECKPOINT_PREFIX}_N_steps.zip), got {value!r}"
        )
    return f"checkpoint-{int(match.group(1) or match.group(2))}"


def _checkpoint_path(run: RunDir, which: str) -> tuple[str, str]:
    """The checkpoint ``which`` (``checkpoint``: the newest; ``checkpoint-N``: at update N) and its label."""
    checkpoints = run.checkpoints()
    if not checkpoints:
        raise ZooError(
            f"{run.path} has no checkpoints ({CHECKPOINT_PREFIX}_<N>_steps.zip; checkpoint_freq: 0 saves none); "
            "expected --model final, best or auto"
        )
    if which == "checkpoint":
        path = checkpoints[-1][1]
    else:
        wanted = int(which.split("-", 1)[1])
        found = [(update, path) for update, path in checkpoints if update == wanted]
        if not found:
            kept = ", ".join(str(update) for update, _ in checkpoints)
            raise ZooError(
                f"{run.path} has no checkpoint at update {wanted} ({CHECKPOINT_PREFIX}_{wanted}_steps.zip); its "
                f"checkpoints are at updates {kept} (a run keeps its last keep_last checkpoints): expected --model "
                f"checkpoint-N with one of them"
            )
        path = found[0][1]
    return path, Path(path).stem


def model_path(run: RunDir, slug: str, which: str) -> tuple[str, str]:
    """The model file of a run and its label (``final``, ``best`` or the checkpoint's name).

    :param run: the run directory
    :param slug: the run's dataset slug (names the final model)
    :param which: ``"final"``, ``"best"``, ``"auto"`` (best if saved, else final, else the newest checkpoint),
        ``"checkpoint"`` (the newest checkpoint) or ``"checkpoint-N"`` (see :func:`parse_model_choice`)
    :raises ZooError: when the run has no such model
    """
    try:
        which = parse_model_choice(which)
    except ValueError as error:
        raise ZooError(f"--model: {error}") from error
    if which.startswith("checkpoint"):
        return _checkpoint_path(run, which)
    final, best = run.final_model(slug), run.best_model
    if which == "best" or (which == "auto" and best.is_file()):
        if not best.is_file():
            raise ZooError(f"{run.path} has no best_model.zip (was it evaluated during training?)")
        return str(best), "best"
    if final.is_file():
        return str(final), "final"
    checkpoints = run.checkpoints()
    if which == "auto" and checkpoints:
        return checkpoints[-1][1], Path(checkpoints[-1][1]).stem
    raise ZooError(f"{run.path} has no final model {final.name} (is the run finished? resume it with train --resume)")


def load_run_model(run: RunDir, which: str, device: str = "auto", allow_pickle: bool = False) -> tuple[Any, str, str]:
    """Load a run's model (no dataset needed); returns the model, its file and its label (see :func:`model_path`).

    :param run: the run directory
    :param which: ``"final"``, ``"best"``, ``"auto"``, ``"checkpoint"`` or ``"checkpoint-N"`` (see :func:`model_path`)
    :param device: torch device
    :param allow_pickle: load a model file in SB3's pickling format (runs code from the file)
    """
    args = run.args()
    path, label = model_path(run, dataset_slug(list(args["datasets"])), which)
    return _load(str(args["algo"]), path, device, allow_pickle), path, label


def _load(algo: str, path: str | Path, device: str, allow_pickle: bool) -> Any:
    """``algo``'s model loaded from ``path``, with the loader's errors about the file as ZooErrors."""
    from sb3_tap.common.model_files import ModelFileError, UnsafeModelFileError

    try:
        return get_algo_class(algo).load(path, device=device, allow_pickle=allow_pickle)
    except UnsafeModelFileError as error:
        raise ZooError(f"{error}; from the command line: --allow-pickle (only for files you trust)") from error
    except ModelFileError as error:
        raise ZooError(str(error)) from error


@dataclass(frozen=True)
class ModelSource:
    """The model ``--path`` names: a run directory's model (picked by ``--model``), or a model file given by its path,
    inside a run directory or not."""

    #: the model file
    file: Path
    #: its label in report and video names: ``final``, ``best``, a checkpoint's stem, or a lone file's stem
    label: str
    #: the algorithm's registry name (from the run's ``args.yml``, or read from a lone file)
    algo: str
    #: the run directory the file belongs to (None: a model file outside any run)
    run: RunDir | None = None
    #: the run's datasets (empty for a lone file: its own ``dataset_ids`` apply once loaded)
    datasets: list[str] = field(default_factory=list)
    #: the run's config (``eval_episodes``, ``n_envs``, ...; empty for a lone file: the defaults apply)
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def folder(self) -> RunDir:
        """Where reports and videos go by default: the run directory, or the folder of a lone model file."""
        return self.run if self.run is not None else RunDir(self.file.parent)


def _label_in_run(run: RunDir, file: Path) -> str:
    """The label of a run's model file given by its path: ``final``, ``best`` or the file's stem (a checkpoint)."""
    if file.resolve() == run.final_model().resolve():
        return "final"
    if file.resolve() == run.best_model.resolve():
        return "best"
    return file.stem


def open_model(path: str | Path, which: str | None = None, threads: int = 1) -> ModelSource:
    """The model ``path`` names, with torch's threads set for the episodes to come (``evaluate`` and ``record``).

    :param path: a run directory (``which`` picks its model), or a model file (``.zip`` tried when missing): a file
        of a run directory takes the run's settings, a lone file's algorithm is read from the file
    :param which: a run directory's model (see :func:`model_path`; None: ``final``); must be None for a model file
    :param threads: torch intra-op threads (0: torch's default)
    :raises ZooError: for a path that is neither, a model file given with ``which``, or a run without that model
    """
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    path = Path(path)
    if path.is_dir():
        run = RunDir(path).require_run()
        args = run.args()
        file, label = model_path(run, dataset_slug(list(args["datasets"])), which or DEFAULT_MODEL)
        datasets = list(args["datasets"])
        return ModelSource(Path(file), label, str(args["algo"]), run, datasets, run.config())
    if not path.is_file() and path.suffix != ".zip" and path.with_name(path.name + ".zip").is_file():
        path = path.with_name(path.name + ".zip")
    if not path.is_file():
        raise ZooError(
            f"run directory not found: {path} (nor a model file of that name); --path expected a run directory "
            "(<log-folder>/<algo>/<dataset>_<N>) or a model file (e.g. benchmarks/models/tap_hopper_medium_cpu.zip)"
        )
    if which is not None:
        raise ZooError(
            f"--model {which} picks a model of a run directory, but --path {path} is a model file already: leave "
            "--model out, or pass the run directory"
        )
    run = RunDir(path.parent)
    if run.is_run():  # a model of a run: the run's algorithm, datasets and settings
        args = run.args()
        return ModelSource(path, _label_in_run(run, path), str(args["algo"]), run, list(args["datasets"]), run.config())
    return ModelSource(path, path.stem, model_file_algo(path))


def load_model(source: ModelSource, device: str = "auto", allow_pickle: bool = False) -> Any:
    """Load the model of ``source`` (no dataset needed).

    :param source: what :func:`open_model` found
    :param device: torch device
    :param allow_pickle: load a model file in SB3's pickling format (runs code from the file)
    """
    return _load(source.algo, source.file, device, allow_pickle)


def report_name(label: str, seed: int, episodes: int, n_envs: int, deterministic: bool, planning: Mapping[str, Any]) -> str:
    """The default report file name of an evaluation: one per model, seeds, episodes, envs, action mode and planning.

    :param label: the model's label (``final``, ``best``, a checkpoint name)
    :param seed: seed of the first env reset
    :param episodes: episodes
    :param n_envs: envs side by side
    :param deterministic: deterministic actions
    :param planning: planning settings changed for this evaluation
    """
    parts = [f"evaluation_{label}_seed{seed}_{episodes}ep_{n_envs}envs"]
    if not deterministic:
        parts.append("stochastic")
    parts += [f"{key}-{value}" for key, value in sorted(planning.items())]
    return re.sub(r"[^A-Za-z0-9_.+-]+", "-", "_".join(parts)) + ".json"


def evaluate_command(
    run_path: str | Path,
    label: str | None,
    seed: int,
    episodes: int,
    n_envs: int,
    deterministic: bool = True,
    planning: Mapping[str, Any] | None = None,
) -> str:
    """The ``sb3-tap evaluate`` command that evaluates a run's model as given (to print beside a figure).

    :param run_path: the run directory, or a model file
    :param label: ``final``, ``best`` or a checkpoint's stem (``--model``); None for a model file
    :param seed: seed of the first env reset
    :param episodes: episodes
    :param n_envs: envs side by side
    :param deterministic: deterministic actions (False adds ``--stochastic``)
    :param planning: planning settings changed for this evaluation (``--planning``; values written as YAML reads them)
    """
    import json
    import shlex

    model = ["--model", label] if label is not None else []
    mode = [] if deterministic else ["--stochastic"]
    changed = [
        f"{key}:{value if isinstance(value, str) else json.dumps(value)}" for key, value in sorted((planning or {}).items())
    ]
    return shlex.join(
        ["sb3-tap", "evaluate", "--path", str(run_path), *model, "--seed", str(seed), "--episodes", str(episodes),
         "--n-envs", str(n_envs), *mode, *(["--planning", *changed] if changed else [])]
    )  # fmt: skip


class _TimedPredictor:
    """Forwards ``predict`` to the model, timing every call and keeping the rows (and, if asked, the observations)
    it is given: those of the envs still running their episodes (:func:`~sb3_tap.common.callbacks.evaluate_episodes`
    forwards no others)."""

    def __init__(self, model: Any, observations_seen: list[np.ndarray] | None) -> None:
        self.model, self.observations_seen = model, observations_seen
        self.latencies: list[float] = []
        self.rows: list[int] = []

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False) -> Any:
        if self.observations_seen is not None:
            self.observations_seen.append(np.array(observation))
        self.rows.append(len(next(iter(observation.values()))) if isinstance(observation, dict) else len(observation))
        start = time.perf_counter()
        result = self.model.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        self.latencies.append(time.perf_counter() - start)
        return result


def run_episodes(
    model: Any,
    vec_env: Any,
    n_episodes: int,
    deterministic: bool,
    progress_bar: bool = True,
    observations_seen: list[np.ndarray] | None = None,
    rows_seen: list[int] | None = None,
) -> tuple[list[float], list[int], list[float], list[bool] | None]:
    """Run ``n_episodes`` over the envs of ``vec_env`` (each env its share), timing every ``predict`` call.

    The episodes are those of the package's one evaluation path, :func:`~sb3_tap.common.callbacks.evaluate_episodes`
    (SB3's ``evaluate_policy``, the model asked only for the envs still running their share; the success count of
    :mod:`sb3_tap.common.success`: an episode succeeds when any of its steps reports a true ``success`` or
    ``is_success``, and the successes are None when no step reports either key).

    :param model: the agent
    :param vec_env: VecEnv whose envs are ``Monitor``-wrapped (returns come from ``info["episode"]``)
    :param n_episodes: episodes in all
    :param deterministic: deterministic actions
    :param progress_bar: show a progress bar over episodes
    :param observations_seen: a list to append the observations the model acted on to (those of the envs running
        counted episodes, one array of rows per call; the planning diagnostics' states), or None to keep none
    :param rows_seen: a list to append the number of observations of each ``predict`` call to, or None
    :return: episode returns, episode lengths, seconds of each predict call, whether each episode succeeded
    """
    from tqdm.auto import tqdm

    from sb3_tap.common.callbacks import evaluate_episodes

    timed = _TimedPredictor(model, observations_seen)
    with tqdm(total=n_episodes, desc="episodes", unit="ep", disable=not progress_bar) as bar:

        def count_episode(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            # evaluate_policy counts a Monitor-wrapped env's episode where Monitor ends it
            if locals_["done"] and (not locals_["is_monitor_wrapped"] or "episode" in locals_["info"]):
                bar.update(1)

        episodes = evaluate_episodes(timed, vec_env, n_episodes, deterministic, None, callback=count_episode, warn=False)
    if rows_seen is not None:
        rows_seen.extend(timed.rows)
    return episodes.returns, episodes.lengths, timed.latencies, episodes.successes


def _summary(values: list[float]) -> dict[str, float]:
    from sb3_tap.common.statistics import standard_error

    return {"mean": float(np.mean(values)), "se": standard_error(values), "std": float(np.std(values))}


@dataclass(frozen=True)
class EpisodeSettings:
    """What an evaluation runs: how many episodes, over how many envs side by side, with which actions."""

    #: episodes in all
    episodes: int
    #: envs stepped side by side (at most ``episodes``)
    n_envs: int
    #: deterministic actions
    deterministic: bool


@dataclass(frozen=True)
class EpisodeResults:
    """What the episodes of an evaluation gave (see :func:`run_episodes`)."""

    #: episode returns
    returns: list[float]
    #: episode lengths
    lengths: list[int]
    #: seconds of each ``predict`` call
    latencies: list[float]
    #: seconds of all the episodes
    wall_s: float
    #: whether each episode succeeded (None when the env reports no ``success`` / ``is_success``)
    successes: list[bool] | None = None
    #: the observations the model acted on, (steps, S) (None unless asked: :func:`run_timed_episodes`)
    observations: np.ndarray | None = None
    #: observations given to each ``predict`` call (the envs still running; None: not recorded)
    rows: list[int] | None = None


def open_run(path: str | Path, threads: int) -> RunDir:
    """The run directory at ``path``, with torch's threads set for the episodes to come (``evaluate`` and ``record``).

    :param path: run directory
    :param threads: torch intra-op threads (0: torch's default)
    :raises ZooError: when ``path`` is not a run directory
    """
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    return RunDir(Path(path)).require_run()


def refuse_to_replace(file: Path, overwrite: bool, what: str, output_value: str) -> None:
    """Stop, before any episode, when ``file`` exists and may not be replaced: a report or a video is never lost
    to a rerun by accident.

    :param file: the file about to be written
    :param overwrite: replacing it is allowed (``--overwrite``)
    :param what: what the existing file is, said after its name (``""``: nothing)
    :param output_value: the ``--output`` value the message suggests (``FILE``, ``FILE.mp4``)
    :raises ZooError: when the file exists and ``overwrite`` is false
    """
    if file.exists() and not overwrite:
        raise ZooError(f"{file} exists{what}; expected a new file: pass --overwrite to replace it, or --output {output_value}")


def episode_settings(
    config: Mapping[str, Any], episodes: int | None, n_envs: int | None, deterministic: bool | None
) -> EpisodeSettings:
    """The evaluation's settings: those given, else the run's own (from its config), checked.

    :param config: the run's config (``eval_episodes``, ``n_envs``, ``eval_deterministic``)
    :param episodes: episodes (None: the run's ``eval_episodes``, else 10)
    :param n_envs: envs side by side (None: the run's ``n_envs``, else 1)
    :param deterministic: deterministic actions (None: the run's ``eval_deterministic``, else True)
    :raises ZooError: when episodes or envs are below 1
    """
    episodes = int(episodes if episodes is not None else config.get("eval_episodes") or 10)
    n_envs = int(n_envs if n_envs is not None else config.get("n_envs") or 1)
    deterministic = bool(config.get("eval_deterministic", True) if deterministic is None else deterministic)
    if episodes < 1 or n_envs < 1:
        raise ZooError(f"--episodes and --n-envs must be >= 1, got {episodes} and {n_envs}")
    # more envs than episodes would step envs whose episodes are never counted
    return EpisodeSettings(episodes=episodes, n_envs=min(n_envs, episodes), deterministic=deterministic)


def new_report_file(
    run: RunDir,
    output: str | None,
    label: str,
    seed: int,
    settings: EpisodeSettings,
    planning: Mapping[str, Any],
    overwrite: bool,
) -> Path:
    """The file the report goes to, checked before any episode runs (see :func:`refuse_to_replace`).

    :param run: the run directory
    :param output: the report's file (None: ``RUN_DIR/`` + :func:`report_name`)
    :param label: the model's label
    :param seed: seed of the first env reset
    :param settings: the evaluation's settings
    :param planning: planning settings changed for this evaluation
    :param overwrite: replace an existing report
    :raises ZooError: when the file exists and ``overwrite`` is false
    """
    name = report_name(label, seed, settings.episodes, settings.n_envs, settings.deterministic, planning)
    report_file = Path(output) if output else run.path / name
    refuse_to_replace(report_file, overwrite, " (an earlier evaluation's report)", "FILE")
    return report_file


def apply_planning(model: Any, planning: Mapping[str, Any]) -> None:
    """Change a planner's planning settings before its episodes (nothing to do when none are given).

    :param model: the agent (TAP or TT when ``planning`` is not empty)
    :param planning: planning settings, e.g. ``{"beam_width": 128}``
    :raises ZooError: when the model rejects a setting
    """
    if planning:
        try:
            model.set_planning(**planning)
        except ValueError as error:
            raise ZooError(f"--planning: {error}") from error


def make_episode_envs(
    model: Any,
    datasets: list[str],
    env_wrapper: Any,
    n_envs: int,
    seed: int,
    references: tuple[float, float] | None,
) -> Any:
    """The evaluation's VecEnv, made from the model file (its ``make_eval_env``), so that no dataset is needed.

    :param model: the agent
    :param datasets: the run's datasets
    :param env_wrapper: the run's ``env_wrapper`` setting
    :param n_envs: envs side by side
    :param seed: seed of the env resets (env i: ``seed + i``)
    :param references: reference scores to normalise the returns with (None: returns only)
    :raises ZooError: when the env cannot be made
    """
    from sb3_tap.zoo.envs import make_eval_vec_env

    try:
        return make_eval_vec_env(datasets, n_envs, env_wrapper, seed=seed, make_env=model.make_eval_env, references=references)
    except ValueError as error:  # a model file of an earlier version, whose dataset is not here
        raise ZooError(str(error)) from error


def run_timed_episodes(
    model: Any, vec_env: Any, settings: EpisodeSettings, progress_bar: bool, keep_observations: bool = False
) -> EpisodeResults:
    """Run the evaluation's episodes (see :func:`run_episodes`), timing them all, and close the envs.

    :param model: the agent
    :param vec_env: the evaluation's VecEnv (:func:`make_episode_envs`)
    :param settings: the evaluation's settings
    :param progress_bar: show a progress bar over episodes
    :param keep_observations: keep the observations the model acted on (``EpisodeResults.observations``)
    """
    seen: list[np.ndarray] | None = [] if keep_observations else None
    rows: list[int] = []
    start = time.perf_counter()
    try:
        returns, lengths, latencies, successes = run_episodes(
            model, vec_env, settings.episodes, settings.deterministic, progress_bar, seen, rows
        )
        wall = time.perf_counter() - start
    finally:  # an episode that raises (a diverged model, a broken env) must not leak the envs' processes / renderers
        vec_env.close()
    observations = np.concatenate(seen) if seen else None
    return EpisodeResults(
        returns=returns,
        lengths=lengths,
        latencies=latencies,
        wall_s=wall,
        successes=successes,
        observations=observations,
        rows=rows,
    )


def build_report(
    run: RunDir,
    args: Mapping[str, Any],
    model: Any,
    model_file: str,
    label: str,
    seed: int,
    settings: EpisodeSettings,
    planning: Mapping[str, Any],
    results: EpisodeResults,
    references: tuple[float, float] | None,
) -> dict[str, Any]:
    """The report of an evaluation (without its ``report_file``, which :func:`write_report` adds).

    Where the env reports success, the report also holds ``successes`` (one outcome per episode) and
    ``success_rate`` (``{"mean": fraction, "se": standard error}``); an env without success reports has neither key.

    :param run: the run directory
    :param args: the run's arguments (``args.yml``: its algorithm and datasets)
    :param model: the agent
    :param model_file: the model's file
    :param label: the model's label
    :param seed: seed of the first env reset
    :param settings: the evaluation's settings
    :param planning: planning settings changed for this evaluation
    :param results: what the episodes gave
    :param references: the reference scores the returns are normalised with (None: returns only)
    """
    from sb3_tap.data.scores import normalize_returns

    info = model.evaluation_info
    returns, latencies = results.returns, results.latencies
    # seconds per observation of each call: the calls plan for the envs still running, fewer towards the end
    per_env = [t / n for t, n in zip(latencies, results.rows, strict=True)] if results.rows else None
    report: dict[str, Any] = {
        "run_dir": str(run.path),
        "algo": args["algo"],
        "datasets": list(args["datasets"]),
        "model": model_file,
        "model_label": label,
        "num_timesteps": int(model.num_timesteps),
        "episodes": len(returns),
        "n_envs": settings.n_envs,
        "deterministic": settings.deterministic,
        "seed": seed,
        "planning": dict(planning),
        "returns": returns,
        "lengths": results.lengths,
        "return": _summary(returns),
        "length": _summary([float(n) for n in results.lengths]),
        "latency_ms": {
            "per_call_median": 1000.0 * float(np.median(latencies)),
            "per_env_median": 1000.0 * float(np.median(per_env) if per_env else np.median(latencies) / settings.n_envs),
            "per_call_mean": 1000.0 * float(np.mean(latencies)),
            "calls": len(latencies),
            **({"observations": int(sum(results.rows))} if results.rows else {}),
        },
        "wall_s": round(results.wall_s, 3),
        "normalized_score": None,  # no reference scores in the dataset: returns only
        "reference_scores": None,
        "dataset_score": info.dataset_score if info is not None else None,
        "command": evaluate_command(
            run.path, label, seed, settings.episodes, settings.n_envs, settings.deterministic, planning
        ),
    }
    if references is not None:
        scores = normalize_returns(returns, references).tolist()
        report["normalized_scores"] = scores
        report["normalized_score"] = _summary(scores)
        report["reference_scores"] = {"ref_min_score": references[0], "ref_max_score": references[1]}
    if results.successes is not None:
        from sb3_tap.common.success import success_summary

        success = success_summary(results.successes)
        assert success is not None
        report["successes"] = list(results.successes)
        report["success_rate"] = {"mean": success["success_rate"], "se": success["success_rate_se"]}
    return report


def write_report(report: dict[str, Any], report_file: Path) -> None:
    """Write the report (its own file name added as ``report_file``) in one step: never a half-written report.

    :param report: what :func:`build_report` made
    :param report_file: where it goes
    """
    from sb3_tap.common.files import write_json_atomically

    report_file.parent.mkdir(parents=True, exist_ok=True)
    report["report_file"] = str(report_file)
    write_json_atomically(report_file, report)


def evaluate(
    path: str,
    episodes: int | None = None,
    n_envs: int | None = None,
    deterministic: bool | None = None,
    which: str | None = None,
    seed: int = DEFAULT_SEED,
    device: str = "auto",
    threads: int = 1,
    progress_bar: bool = True,
    planning: Mapping[str, Any] | None = None,
    output: str | None = None,
    allow_pickle: bool = False,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Evaluate the model of a run directory, or a model file (no dataset needed), and write its report (see the
    module docstring).

    :param path: run directory, or a model file (a lone file: the defaults below stand for the run's settings)
    :param episodes: episodes (default: the run's ``eval_episodes``, else 10)
    :param n_envs: envs side by side (default: the run's ``n_envs``, else 1)
    :param deterministic: deterministic actions (default: the run's ``eval_deterministic``, else True)
    :param which: a run directory's model: ``"final"`` (the convention; None means it), ``"best"``, ``"auto"`` (best
        if saved, else final, else the newest checkpoint), ``"checkpoint"`` (the newest) or ``"checkpoint-N"``; None
        for a model file
    :param seed: seed of the env resets (env i: ``seed + i``)
    :param device: torch device
    :param threads: torch intra-op threads (0: torch's default)
    :param progress_bar: progress bar over episodes
    :param planning: planning settings to change before the episodes (planners only: TAP, TT; see their
        ``set_planning``), e.g. ``{"beam_width": 128}``; recorded in the report
    :param output: the report's file (default: ``RUN_DIR/`` + :func:`report_name`; beside a lone model file)
    :param allow_pickle: load a model file in SB3's pickling format (saved before the JSON format): this runs code
        stored in the file, only for files you trust
    :param overwrite: replace an existing report file (otherwise an existing one is an error, before any episode)
    :return: the report (also written to the file)
    """
    source = open_model(path, which, threads)
    config = source.config
    settings = episode_settings(config, episodes, n_envs, deterministic)
    model, model_file, label = load_model(source, device, allow_pickle), str(source.file), source.label
    datasets = source.datasets or list(model.dataset_ids)
    args = {"algo": source.algo, "datasets": datasets}
    run = source.folder
    planning = dict(planning or {})
    report_file = new_report_file(run, output, label, seed, settings, planning, overwrite)
    apply_planning(model, planning)
    references = reference_scores_of(model, datasets)
    vec_env = make_episode_envs(model, datasets, config.get("env_wrapper"), settings.n_envs, seed, references)
    # TAP's guard needs the states the planner saw (a few hundred of them are planned again when it flags the run)
    results = run_timed_episodes(model, vec_env, settings, progress_bar, keep_observations=source.algo == "tap")
    report = build_report(run, args, model, model_file, label, seed, settings, planning, results, references)
    if source.algo == "tap":
        check_planning_adds_something(report, model, results.observations, datasets, settings.deterministic)
    if source.run is None:  # a lone model file: no run directory, and the command names the file
        report["run_dir"] = None
        report["command"] = evaluate_command(
            source.file, None, seed, settings.episodes, settings.n_envs, settings.deterministic, planning
        )
    write_report(report, report_file)
    return report


#: Visited states the guard's planning diagnostics plan again at most (evenly spaced over the evaluation's steps).
GUARD_STATES = 256


def check_planning_adds_something(
    report: dict[str, Any],
    model: Any,
    observations: np.ndarray | None,
    datasets: list[str],
    deterministic: bool,
    max_states: int = GUARD_STATES,
) -> None:
    """TAP's guard: flag a score not above the dataset's own score by more than its standard error, with the planning
    diagnostics.

    Sets ``report["planning_adds_nothing"]`` (:func:`sb3_tap.zoo.tables.adds_nothing_over_data` of the
    normalised score, its s.e. over episodes and the dataset's own score; None when the report lacks one of them).
    When it is true, ``report["planning_diagnostics"]`` holds :class:`~sb3_tap.tap.diagnostics.PlanningDiagnostics`
    of at most ``max_states`` of the visited observations (evenly spaced), compared with the dataset where it is here
    (``dataset_compared``; else ``without_dataset`` says why), else None.

    :param report: the evaluation's report (:func:`build_report`), changed in place
    :param model: the TAP model, with the evaluation's planning settings
    :param observations: the observations the evaluation acted on (None: none kept)
    :param datasets: the run's datasets
    :param deterministic: the evaluation's action mode (the diagnostics plan the same way)
    :param max_states: states planned again at most
    """
    from sb3_tap.tap.diagnostics import planning_diagnostics
    from sb3_tap.zoo.tables import adds_nothing_over_data

    score, dataset_score = report.get("normalized_score"), report.get("dataset_score")
    report["planning_diagnostics"] = None
    if score is None or dataset_score is None:
        report["planning_adds_nothing"] = None  # no reference scores: nothing to compare
        return
    report["planning_adds_nothing"] = adds_nothing_over_data(score["mean"], score["se"], dataset_score)
    if not report["planning_adds_nothing"] or observations is None or len(observations) == 0:
        return
    episodes, without = dataset_episodes(datasets)
    states = guard_states(observations, max_states)
    diagnostics = planning_diagnostics(model, states, episodes, deterministic=deterministic)
    report["planning_diagnostics"] = {
        **diagnostics.to_dict(),
        "dataset_compared": episodes is not None,
        "without_dataset": without,
    }


def guard_states(observations: np.ndarray, max_states: int = GUARD_STATES) -> np.ndarray:
    """At most ``max_states`` of an evaluation's observations, evenly spaced over its steps (all when fewer).

    :param observations: the observations the evaluation acted on, (steps, S)
    :param max_states: how many at most
    """
    rows = np.unique(np.linspace(0, len(observations) - 1, min(max_states, len(observations))).astype(int))
    return observations[rows]


def dataset_episodes(datasets: list[str]) -> tuple[Any, str | None]:
    """The datasets' episodes where they are all here, else None and why not (what the guard says).

    :param datasets: the run's datasets
    """
    from sb3_tap.data import load_episodes
    from sb3_tap.data.episodes import is_local

    missing = [dataset for dataset in datasets if not is_local(dataset)]
    if not datasets or missing:
        return None, f"dataset not here: {', '.join(missing) or 'none named'}"
    try:
        return load_episodes(datasets), None
    except (ValueError, OSError) as error:  # a dataset file that cannot be read: the other figures still stand
        return None, f"dataset not readable: {error}"


def reference_scores_of(model: Any, datasets: list[str]) -> tuple[float, float] | None:
    """The reference scores that normalise the model's returns: those its file stores, else (a file saved by an
    earlier version stores none) the datasets' own, where they are here; None when neither has any.

    :param model: the agent
    :param datasets: the run's datasets
    """
    info = model.evaluation_info
    return info.references if info is not None else _dataset_references(datasets)


def _dataset_references(datasets: list[str]) -> tuple[float, float] | None:
    """The datasets' reference scores, for a model file that stores none (saved by an earlier version); None when the
    datasets are not here or have none."""
    from sb3_tap.data.scores import reference_scores

    try:
        return reference_scores(datasets)
    except ValueError:
        return None


def planning_flag_lines(report: dict[str, Any]) -> list[str]:
    """The lines of TAP's guard (see :func:`check_planning_adds_something`): the flag, then the diagnostics.

    :param report: an evaluation's report whose ``planning_adds_nothing`` is true
    """
    from dataclasses import fields

    from sb3_tap.tap.diagnostics import PlanningDiagnostics
    from sb3_tap.zoo.tables import position_to_data

    score = report["normalized_score"]
    where = position_to_data(score["mean"], score["se"], report["dataset_score"])
    lines = [
        f"planning adds nothing over the data here: score {score['mean']:.1f} +- {score['se']:.1f} vs the dataset's own "
        f"{report['dataset_score']:.1f} ({where}); what the planner did at the states it visited:"
    ]
    stored = report.get("planning_diagnostics")
    if not stored:
        return [*lines, "  (no diagnostics: the evaluation kept no observations)"]
    diagnostics = PlanningDiagnostics(**{f.name: stored[f.name] for f in fields(PlanningDiagnostics)})
    lines += [f"  {line}" for line in diagnostics.lines()]
    if stored.get("without_dataset"):
        lines.append(f"  ({stored['without_dataset']}: the comparisons with the data are skipped)")
    return lines


def format_report(report: dict[str, Any]) -> str:
    """The human-readable lines ``sb3-tap evaluate`` prints.

    :param report: what :func:`evaluate` returned
    """
    lines = [f"{report['algo']} on {'+'.join(report['datasets'])}: {report['model']} (update {report['num_timesteps']})"]
    score = report.get("normalized_score")
    if score is not None:
        episodes, references = report["episodes"], report["reference_scores"]
        lines.append(
            f"normalized score: {score['mean']:.1f} +- {score['se']:.1f} (s.e., {episodes} episodes, env seeds "
            f"{report['seed']}..; 0 = return {references['ref_min_score']:.1f}, the dataset's ref_min_score, 100 = "
            f"{references['ref_max_score']:.1f}, its ref_max_score)"
        )
        if report.get("dataset_score") is not None:
            lines.append(f"the dataset's own score: {report['dataset_score']:.1f} (mean normalised return of its episodes)")
        if report.get("planning_adds_nothing"):
            lines += planning_flag_lines(report)
    success = report.get("success_rate")
    if success is not None:
        succeeded = sum(report["successes"])
        lines.append(
            f"success rate: {100 * success['mean']:.1f}% +- {100 * success['se']:.1f}% (s.e.; {succeeded} of "
            f"{report['episodes']} episodes reached success at some step)"
        )
    ret, length, latency = report["return"], report["length"], report["latency_ms"]
    lines.append(f"return: {ret['mean']:.1f} +- {ret['se']:.1f} (s.e.; std {ret['std']:.1f})")
    lines.append(f"episode length: {length['mean']:.1f} +- {length['se']:.1f}")
    lines.append(
        f"decision latency: {latency['per_call_median']:.2f} ms per predict call (median, up to {report['n_envs']} envs: "
        f"those still running), {latency['per_env_median']:.2f} ms per env"
    )
    lines.append(f"wrote {report['report_file']}")
    return "\n".join(lines)

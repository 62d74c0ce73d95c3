"""The offline-RL algorithm base: every algorithm of the package (TAP, BC, IQL, CQL, TD3+BC, TT) derives from it.

It is a :class:`stable_baselines3.common.base_class.BaseAlgorithm`, so SB3's logger, callbacks, ``save``/``load`` and
``evaluate_policy`` work unchanged. What differs from online SB3 algorithms:

- the data is a fixed Minari dataset (``dataset=``: an id, a list of ids, or a loaded ``MinariDataset``); the env is
  optional: without one, the spaces come from the dataset and an evaluation env is recovered from the dataset's spec
  when something (e.g. ``EvalCallback``) asks for it;
- ``learn(total_timesteps)`` counts gradient updates: one ``train_step`` per timestep, one callback ``on_step`` per
  update;
- ``save()`` never stores the dataset, and ``load(path)`` needs none (pass ``dataset=`` to ``load`` to resume training):
  the model keeps what evaluating it needs (the evaluation env's spec and the reference scores, an
  :class:`~sb3_tap.data.EvaluationInfo`), so ``make_eval_env()`` works without the dataset;
  the file's ``data`` is JSON only and ``load`` runs no code from the file (:mod:`sb3_tap.common.model_files`);
  ``save(path, include_optimizer=False)`` leaves the optimizers' state out (a deployable file, a third of the size);
- a NaN or inf loss or gradient norm stops ``learn`` with a :class:`TrainingDivergedError`.

A subclass supplies its networks (a policy class in ``policy_aliases``), ``_make_sampler`` (how the dataset becomes
minibatches, and the normalisation fitted on it) and ``train_step(batch)``.
"""

from __future__ import annotations

import io
import math
import pathlib
import time
import warnings
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import Any, ClassVar, NoReturn, TypeVar, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    ProgressBarCallback,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import recursive_getattr, recursive_setattr
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize

from sb3_tap.common.callbacks import list_checkpoints
from sb3_tap.common.model_files import ModelFileError, data_to_safe_json, read_model_file, write_model_file
from sb3_tap.common.policies import OfflinePolicy, PlanningPolicy
from sb3_tap.common.precision import bfloat16_enabled, warn_if_emulated
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.settings import RemovedSettings
from sb3_tap.data import EpisodeData, EvaluationInfo, evaluation_info, load_episodes, recover_eval_env, resolve_datasets
from sb3_tap.data.episodes import DatasetLike  # also imported from here by the algorithms
from sb3_tap.data.scores import normalize_returns

SelfOfflineAlgorithm = TypeVar("SelfOfflineAlgorithm", bound="OfflineAlgorithm")


class GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar, advanced by one per gradient update instead of by the number of envs."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


def describe_spaces_mismatch(
    expected: tuple[spaces.Space, spaces.Space], given: tuple[spaces.Space, spaces.Space], expected_what: str, given_what: str
) -> str | None:
    """A message naming both sides when the (observation, action) spaces differ in shape or action bounds, else None."""
    (exp_obs, exp_act), (giv_obs, giv_act) = expected, given
    if not isinstance(giv_obs, spaces.Box) or exp_obs.shape != giv_obs.shape:
        hint = (
            " (wrap goal-conditioned envs with sb3_tap.wrappers.FlattenGoalObservation)"
            if isinstance(giv_obs, spaces.Dict)
            else ""
        )
        return f"observation space of {given_what} does not match {expected_what}: expected {exp_obs}, given {giv_obs}{hint}"
    if not isinstance(giv_act, spaces.Box) or exp_act.shape != giv_act.shape:
        return f"action space of {given_what} does not match {expected_what}: expected {exp_act}, given {giv_act}"
    exp_act = cast(spaces.Box, exp_act)  # models act in Box spaces only (_setup_model refuses others)
    if not (np.allclose(exp_act.low, giv_act.low) and np.allclose(exp_act.high, giv_act.high)):
        return f"action bounds of {given_what} do not match {expected_what}: expected {exp_act}, given {giv_act}"
    return None


def _callback_tree(callback: BaseCallback | Callable[..., Any] | None) -> list[BaseCallback | Callable[..., Any]]:
    """``callback`` and every callback inside it (CallbackList entries, an EventCallback's child, EvalCallback's); a
    plain function (which ``learn`` takes too, SB3 wraps it later) is one callback."""
    if callback is None:
        return []
    found: list[BaseCallback | Callable[..., Any]] = [callback]
    for child in getattr(callback, "callbacks", None) or ():
        found += _callback_tree(child)
    for name in ("callback", "callback_on_new_best"):
        child = getattr(callback, name, None)
        if isinstance(child, BaseCallback) and child is not callback:
            found += _callback_tree(child)
    return found


def _check_offline_callbacks(callback: BaseCallback | Callable[..., Any] | None) -> None:
    """Refuse callbacks that count the training env's episodes: offline training steps no env, so none ends."""
    for found in _callback_tree(callback):
        if isinstance(found, StopTrainingOnMaxEpisodes):
            raise ValueError(
                "StopTrainingOnMaxEpisodes counts the episodes of the training env, and offline training has none "
                "(learn counts gradient updates): expected a callback that works without episodes; give learn() the "
                "number of updates, or stop on evaluations with EvalCallback(callback_on_new_best="
                "StopTrainingOnRewardThreshold(...)) or EvalCallback(callback_after_eval="
                "StopTrainingOnNoModelImprovement(...))"
            )


class TrainingDivergedError(RuntimeError):
    """A loss or gradient norm became NaN or inf during ``learn``."""


def _last_checkpoint(callback: BaseCallback | None) -> str | None:
    """The newest checkpoint a ``CheckpointCallback`` in ``callback`` has written, or None."""
    found: list[tuple[int, str]] = []
    for child in _callback_tree(callback):
        if isinstance(child, CheckpointCallback):
            found += list_checkpoints(child.save_path, child.name_prefix)
    return max(found)[1] if found else None


class OfflineAlgorithm(BaseAlgorithm):
    """Base class of offline algorithms trained on a fixed Minari dataset.

    :param policy: policy class or alias from ``policy_aliases`` (e.g. ``"MlpPolicy"``)
    :param dataset: Minari dataset id, list of ids (concatenated, e.g. medium + expert), or a loaded ``MinariDataset``;
        may be None only when loading a saved model
    :param env: optional env, VecEnv or env id used for evaluation; its spaces must match the dataset's
    :param learning_rate: learning rate (constant or schedule of the remaining progress)
    :param batch_size: minibatch size of one gradient update
    :param mixed_precision: run forward passes under ``torch.autocast`` with bfloat16 (CPU and CUDA) where the device
        has native bfloat16; float32, with a warning, where it would be emulated (:mod:`sb3_tap.common.precision`)
    :param policy_kwargs: extra arguments for the policy (network sizes, ...)
    :param stats_window_size: SB3 episode-statistics window
    :param tensorboard_log: tensorboard log directory (None: no tensorboard)
    :param verbose: 0 silent, 1 info, 2 debug
    :param device: "auto", "cpu" or "cuda"
    :param seed: seed for networks, minibatch sampling and planning
    :param download: download dataset ids that are not found locally from Minari's server (``minari.download_dataset``;
        Minari's public datasets such as ``mujoco/hopper/medium-v0``); offline, a ``DatasetDownloadError`` names the id
    :param _init_setup_model: build the networks now (False when loading)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {}  # typed as SB3's; the values are OfflinePolicy classes
    #: names :meth:`set_planning` (and :meth:`load`) accept; empty for algorithms that act with a policy network
    planning_settings: ClassVar[tuple[str, ...]] = ()
    #: policy constructor arguments that ``_make_policy`` sets from the algorithm's own settings: a ``policy_kwargs``
    #: entry of that name that a config leaves out means the algorithm's value, not the policy's default
    policy_arguments: ClassVar[tuple[str, ...]] = ()
    #: attributes deleted since files were saved: :meth:`load` drops those at their former defaults, refuses the others
    removed_settings: ClassVar[RemovedSettings | None] = None
    policy: OfflinePolicy
    policy_class: type[OfflinePolicy]  # an alias's or the given class (SB3 types it as any BasePolicy)

    def __init__(
        self,
        policy: str | type[OfflinePolicy],
        dataset: DatasetLike | None = None,
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 3e-4,
        batch_size: int = 256,
        mixed_precision: bool = False,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        device: torch.device | str = "auto",
        seed: int | None = None,
        download: bool = False,
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            seed=seed,
        )
        if batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size}")
        self.batch_size = batch_size
        self.mixed_precision = mixed_precision
        self.dataset_ids: list[str] = []
        # the evaluation env's spec and the reference scores, saved with the model (None: loaded from an older file)
        self.evaluation_info: EvaluationInfo | None = None
        self._episodes: EpisodeData | None = None
        self._sampler: ArraySampler | None = None
        self._generator: torch.Generator | None = None
        self._normalization_fitted = False
        # loaded from a file saved with include_optimizer=False: the next learn() warns that the optimizers restart
        self._optimizer_state_missing = False
        if dataset is not None:
            # downloaded (and loaded) first: set_dataset, which subclasses extend, takes what it always took
            self.set_dataset(resolve_datasets(dataset, download=True) if download else dataset)
        elif _init_setup_model and self.env is None:
            raise ValueError(
                f"{type(self).__name__} needs a dataset (a Minari id, a list of ids or a MinariDataset), got none"
            )
        if _init_setup_model:
            self._setup_model()

    # ----------------------------------------------------------------------------------------------------------------
    # Data and env

    def set_dataset(self, dataset: DatasetLike) -> None:
        """Attach the training dataset (checked against the model's spaces); it is loaded, never saved (what evaluating
        the model needs from it is: :attr:`evaluation_info`).

        :param dataset: Minari dataset id, list of ids, or a loaded ``MinariDataset``
        """
        datasets = resolve_datasets(dataset)
        episodes = load_episodes(datasets)
        data_spaces = (episodes.observation_space, episodes.action_space)
        if getattr(self, "observation_space", None) is not None:
            message = describe_spaces_mismatch(
                (self.observation_space, self.action_space),
                data_spaces,
                "the model/env",
                f"dataset {list(episodes.dataset_ids)}",
            )
            if message:
                raise ValueError(message)
        else:
            self.observation_space, self.action_space = data_spaces
        self.dataset_ids = list(episodes.dataset_ids)
        self.evaluation_info = evaluation_info(datasets, episodes)
        self._episodes = episodes
        self._sampler = None

    def get_env(self) -> VecEnv | None:
        """The env given at construction, or one rebuilt from the dataset's spec (wrapped like SB3 wraps envs)."""
        if self.env is None and (self.evaluation_info is not None or self.dataset_ids):
            env = self._wrap_env(self._recover_env(), self.verbose)
            message = describe_spaces_mismatch(
                (self.observation_space, self.action_space),
                (env.observation_space, env.action_space),
                "the model",
                "the recovered env",
            )
            if message:
                raise ValueError(message)
            self.env, self.n_envs = env, env.num_envs
        return self.env

    def make_eval_env(self, **make_kwargs: Any) -> GymEnv:
        """A fresh evaluation env, in a ``Monitor`` (for ``EvalCallback`` / ``evaluate_policy``, which report the true
        episode returns through it).

        It is rebuilt from the spec the model keeps (:attr:`evaluation_info`: the dataset's evaluation env, as Minari's
        ``recover_environment`` makes it), so it needs no dataset. A model loaded from a file saved before models kept
        that spec recovers the env from its dataset, which must then be available.

        :param make_kwargs: passed to ``gymnasium.make`` (e.g. ``render_mode="rgb_array"``)
        :raises ValueError: when neither a stored spec nor the dataset is available, saying which is missing
        """
        return Monitor(self._recover_env(**make_kwargs))

    def _recover_env(self, **make_kwargs: Any) -> gym.Env:
        info = self.evaluation_info
        if info is not None and info.env_spec is not None:
            return info.make_env(**make_kwargs)
        if not self.dataset_ids:
            raise ValueError(
                f"this {type(self).__name__} knows no dataset to recover an evaluation env from (no dataset was given and "
                "its file stores no evaluation env spec); pass an env explicitly"
            )
        why = (
            "its dataset's env spec could not be stored as JSON"
            if info is not None
            else "its file was saved by an earlier version of sb3_tap"
        )
        try:
            return recover_eval_env(self.dataset_ids, **make_kwargs)
        except ValueError as error:
            raise ValueError(
                f"this {type(self).__name__} stores no evaluation env spec ({why}), so its env is recovered from its "
                f"dataset {self.dataset_ids}, which is not available: {error} Make the dataset available, pass an env "
                f"explicitly, or save the model again with its dataset attached "
                f"({type(self).__name__}.load(path, dataset=...).save(path)) to store the spec"
            ) from error

    def normalized_score(self, returns: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """The D4RL-convention normalised score of episode returns: ``100 * (return - ref_min) / (ref_max - ref_min)``,
        0 for the dataset's ``ref_min_score`` (e.g. a random policy), 100 for its ``ref_max_score`` (e.g. an expert);
        what Minari's ``get_normalized_score`` gives x100. From the references the model keeps: no dataset needed.

        :param returns: undiscounted episode return(s)
        :raises ValueError: when the model knows no reference scores (its dataset had none, or an older file)
        """
        references = self.evaluation_info.references if self.evaluation_info is not None else None
        if references is None:
            why = "its dataset has no ref_min_score / ref_max_score" if self.evaluation_info else "its file stores none"
            raise ValueError(f"this {type(self).__name__} knows no reference scores to normalise returns by ({why})")
        return normalize_returns(returns, references)

    # ----------------------------------------------------------------------------------------------------------------
    # What subclasses supply

    def _make_policy(self) -> OfflinePolicy:
        """Build the policy (networks and optimizers); subclasses pass extra arguments here."""
        # the concrete policies take the learning-rate schedule third (OfflinePolicy itself, which has no optimizer, does not)
        make_policy: Callable[..., OfflinePolicy] = self.policy_class
        return make_policy(self.observation_space, self.action_space, self.lr_schedule, **self._policy_kwargs())

    def _policy_kwargs(self) -> dict[str, Any]:
        """The policy's constructor arguments from ``policy_kwargs``; a planning policy rebuilt from a model file takes
        the file's planning settings (``_planning_state``, which ``set_planning`` may have changed since the
        ``policy_kwargs`` were given) over them (:meth:`PlanningPolicy.planning_arguments`)."""
        kwargs = dict(self.policy_kwargs)
        state = self.__dict__.get("_planning_state")
        if state is not None and isinstance(self.policy_class, type) and issubclass(self.policy_class, PlanningPolicy):
            kwargs.update(self.policy_class.planning_arguments(state))
        return kwargs

    def _make_sampler(self, episodes: EpisodeData) -> ArraySampler:
        """Turn the episodes into a minibatch sampler; fit the policy's normalisation unless ``_normalization_fitted``."""
        raise NotImplementedError

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        """One gradient update on ``batch``; returns the metrics to log (averaged over ``log_interval`` updates)."""
        raise NotImplementedError

    # ----------------------------------------------------------------------------------------------------------------
    # SB3 machinery

    def _setup_model(self) -> None:
        if getattr(self, "observation_space", None) is None:
            raise ValueError("cannot build the model: no observation/action spaces (give a dataset or an env)")
        if not isinstance(self.action_space, spaces.Box):
            raise ValueError(f"expected a Box (continuous) action space, got {self.action_space}")
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        warn_if_emulated(self.mixed_precision, self.device)
        self.policy = self._make_policy().to(self.device)
        self._keep_planning_state()

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's seeding (python, numpy, torch, the action space), and the policy's own random streams (TAP's stochastic
        planner), so that predictions after ``set_random_seed(s)`` repeat as SB3's algorithms' do.

        :param seed: the seed (None: nothing is reseeded)
        """
        super().set_random_seed(seed)
        policy = getattr(self, "policy", None)
        if seed is not None and isinstance(policy, OfflinePolicy):
            policy.reseed(seed)

    @property
    def uses_bfloat16(self) -> bool:
        """Whether ``mixed_precision`` is on and the device has native bfloat16 (float32 otherwise: see
        :mod:`sb3_tap.common.precision`)."""
        return bfloat16_enabled(self.mixed_precision, self.device)

    def autocast(self) -> AbstractContextManager:
        """``torch.autocast`` to bfloat16 when :attr:`uses_bfloat16`, else a no-op context."""
        if not self.uses_bfloat16:
            return nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)

    def _excluded_save_params(self) -> list[str]:
        # lr_schedule is rebuilt from learning_rate when the model is set up on load.
        return [*super()._excluded_save_params(), "_episodes", "_sampler", "_generator", "lr_schedule"]

    def save(self, path: Any, exclude: Any = None, include: Any = None, include_optimizer: bool = True) -> None:
        """Save the model to a zip in SB3's layout, with a ``data`` member that loads without running code.

        Besides SB3's attributes, the random states training goes on from (minibatch draws, dropout and noise) are saved,
        so that ``load`` + ``learn(..., reset_num_timesteps=False)`` continues exactly where an uninterrupted run would
        be. Every attribute is written as JSON (see :mod:`sb3_tap.common.model_files`), none pickled.

        ``include_optimizer=False`` writes a deployable file: the same weights, normalisation and settings (it predicts
        exactly as the full file does) without the optimizers' state (Adam's moments: most of a TAP file, e.g. 24 MB ->
        8 MB at the cpu profile). It loads like any model file; training it further works, but the optimizers restart
        from zero moments (``learn`` warns once), so the run does not continue exactly as an uninterrupted one.

        :param path: destination (``.zip`` appended when missing) or an open binary file
        :param exclude: further attribute names to leave out
        :param include: attribute names to save although excluded by default
        :param include_optimizer: save the optimizers' state (False: a smaller file for acting, see above)
        :raises TypeError: for an attribute that only pickling could store (name it in ``exclude``)
        """
        if not isinstance(include_optimizer, bool):
            raise TypeError(f"include_optimizer must be True or False, got {include_optimizer!r}")
        generator = self._generator
        self._saved_generator_state: torch.Tensor | None = generator.get_state() if generator is not None else None
        self._saved_torch_rng_state: torch.Tensor | None = torch.get_rng_state()
        cuda = torch.cuda.is_initialized()
        self._saved_cuda_rng_states: list[torch.Tensor] | None = torch.cuda.get_rng_state_all() if cuda else None
        try:
            # What SB3's save stores (its attributes less the exclusions and the torch modules), written without pickle.
            data = self.__dict__.copy()
            excluded = set(exclude or ()).union(self._excluded_save_params())
            if include is not None:
                excluded = excluded.difference(include)
            state_dict_names, variable_names = self._get_torch_save_params()
            excluded.update(name.split(".")[0] for name in [*state_dict_names, *variable_names])
            for name in excluded:
                data.pop(name, None)
            variables = {name: recursive_getattr(self, name) for name in variable_names}
            params = self.get_parameters()
            if not include_optimizer:
                for name in self._optimizer_names():
                    params.pop(name, None)
                data["_optimizer_state_missing"] = True  # load() accepts the missing states, learn() warns
            data_json = data_to_safe_json(data)
            write_model_file(path, data_json, params, variables)
        finally:
            self._saved_torch_rng_state = self._saved_cuda_rng_states = None
            self._saved_generator_state = None

    def _restore_rng_states(self) -> None:
        """Put back the global random states a checkpoint was saved with (the minibatch generator's is used lazily)."""
        torch_state = getattr(self, "_saved_torch_rng_state", None)
        if torch_state is not None:
            torch.set_rng_state(torch_state)
        cuda_states = getattr(self, "_saved_cuda_rng_states", None)
        if cuda_states is not None and torch.cuda.is_available() and len(cuda_states) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda_states)
        self._saved_torch_rng_state = self._saved_cuda_rng_states = None

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        """The policy and every optimizer it holds, so that training resumes exactly after ``load``."""
        optimizers = sorted(name for name, value in vars(self.policy).items() if isinstance(value, torch.optim.Optimizer))
        return ["policy", *(f"policy.{name}" for name in optimizers)], []

    def _optimizer_names(self) -> list[str]:
        """The names of :meth:`_get_torch_save_params` that are optimizers (left out by ``include_optimizer=False``)."""
        names = self._get_torch_save_params()[0]
        return [name for name in names if isinstance(recursive_getattr(self, name), torch.optim.Optimizer)]

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        # checked before SB3 initialises them: StopTrainingOnMaxEpisodes's own set-up already reads the training env
        for given in callback if isinstance(callback, list) else [callback]:
            _check_offline_callbacks(given)
        callback = super()._init_callback(callback, progress_bar=False)
        if progress_bar:
            callback = CallbackList([callback, GradientStepProgressBar()])
            callback.init_callback(self)
        return callback

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        # BaseAlgorithm._setup_learn resets the env to collect rollouts; offline training never steps it.
        self.start_time = time.time_ns()
        if reset_num_timesteps:
            self.num_timesteps = 0
        else:
            total_timesteps += self.num_timesteps
        self._total_timesteps = total_timesteps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        return total_timesteps, self._init_callback(callback, progress_bar)

    def _training_sampler(self) -> ArraySampler:
        if self._sampler is None:
            if self._episodes is None:
                raise ValueError(
                    f"{type(self).__name__} has no dataset to train on: pass dataset= to the constructor or to load()"
                )
            self._sampler = self._make_sampler(self._episodes)
            self._normalization_fitted = True
            n_samples = len(self._sampler)
            if self.batch_size > n_samples:
                unit = "windows" if self._sampler.starts is not None else "transitions"
                warnings.warn(
                    f"batch_size={self.batch_size} is larger than the dataset's {n_samples} {unit}: every minibatch draws "
                    f"the same samples several times (with replacement); expected batch_size <= {n_samples}",
                    stacklevel=3,
                )
        if self._generator is None:
            self._generator = torch.Generator(device=self.device)
            saved = getattr(self, "_saved_generator_state", None)
            self._saved_generator_state = None
            if not self._resume_generator(saved):
                self._generator.manual_seed(self.seed if self.seed is not None else int(torch.randint(2**31, ()).item()))
        return self._sampler

    def _resume_generator(self, state: torch.Tensor | None) -> bool:
        """Give the minibatch generator the state a checkpoint was saved with; False when there is none that fits."""
        if state is None or self._generator is None:
            return False
        try:
            self._generator.set_state(state)
        except RuntimeError:  # saved on another kind of device: the minibatches start afresh from the seed
            return False
        return True

    def _next_batch(self) -> dict[str, torch.Tensor]:
        """The minibatch of the next update (subclasses with several training stages may switch data here)."""
        return self._training_sampler().sample(self.batch_size, self._generator)

    def learn(
        self: SelfOfflineAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1000,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfOfflineAlgorithm:
        """Train for ``total_timesteps`` gradient updates.

        :param total_timesteps: number of gradient updates (added to the current count when ``reset_num_timesteps=False``)
        :param callback: SB3 callback(s); ``on_step`` is called once per update
        :param log_interval: dump the logger every this many updates
        :param tb_log_name: tensorboard run name (default: the class name)
        :param reset_num_timesteps: start counting from zero (False continues a previous ``learn``)
        :param progress_bar: show a progress bar over the updates
        :raises TrainingDivergedError: at the first update whose loss or gradient norm is NaN or inf
        """
        if total_timesteps < 0:
            raise ValueError(f"total_timesteps must be >= 0, got {total_timesteps}")
        self._training_sampler()  # build the data before the clock and the callbacks start
        restarting = self._optimizer_state_missing and total_timesteps > 0
        if restarting:
            warnings.warn(
                f"this {type(self).__name__} was loaded from a file saved without optimizer state "
                "(save(..., include_optimizer=False)): the optimizers restart from scratch (zero Adam moments and step "
                "counts), so training does not continue exactly as an uninterrupted run; resume from a full save "
                "(a checkpoint) for that",
                stacklevel=2,
            )
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        callback.on_training_start(locals(), globals())
        n_updates_at_start = self._n_updates
        sums: dict[str, torch.Tensor | float] = {}
        n_since_dump, dump_time, dump_step = 0, time.perf_counter(), self.num_timesteps
        while self.num_timesteps < total_timesteps:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            self.policy.set_training_mode(True)
            batch = self._next_batch()
            try:
                metrics = self.train_step(batch)
            except (ValueError, RuntimeError) as error:
                # e.g. torch.distributions refusing NaN parameters before any loss exists
                if not self._non_finite_inputs(batch):
                    raise
                message = (str(error).strip().splitlines() or [""])[0][:200]
                self._diverged(f"the update failed on NaN or inf values ({type(error).__name__}: {message})", callback)
            self._check_finite(metrics, callback)
            for name, value in metrics.items():
                value = value.detach().float() if isinstance(value, torch.Tensor) else float(value)
                sums[name] = sums[name] + value if name in sums else value
            n_since_dump += 1
            self.num_timesteps += 1
            self._n_updates += 1
            callback.update_locals(locals())
            if not callback.on_step():
                break
            if log_interval > 0 and self.num_timesteps % log_interval == 0:
                elapsed = time.perf_counter() - dump_time
                self._record_metrics(sums, n_since_dump, (self.num_timesteps - dump_step) / max(elapsed, 1e-9))
                sums, n_since_dump, dump_time, dump_step = {}, 0, time.perf_counter(), self.num_timesteps
        if n_since_dump and log_interval > 0:
            elapsed = time.perf_counter() - dump_time
            self._record_metrics(sums, n_since_dump, (self.num_timesteps - dump_step) / max(elapsed, 1e-9))
        if restarting and self._n_updates > n_updates_at_start:
            self._optimizer_state_missing = False  # the optimizers have state again (saved by the next full save)
        callback.on_training_end()
        return self

    def _check_finite(self, metrics: dict[str, torch.Tensor | float], callback: BaseCallback) -> None:
        """Stop at the first update whose loss or gradient norm is NaN or inf (training on would only spread it).

        The losses and gradient norms are the metrics named ``*loss*`` or ``*grad_norm*``; an algorithm that reports no
        gradient norm has a non-finite gradient show up as a non-finite loss one update later (its weights then are).

        :raises TrainingDivergedError: naming the metrics, the update and the last checkpoint of ``callback``
        """
        watched = {name: value for name, value in metrics.items() if "loss" in name or "grad_norm" in name}
        if not watched:
            return
        tensors = {
            name: value.detach().float().reshape(()) for name, value in watched.items() if isinstance(value, torch.Tensor)
        }
        finite = {name: math.isfinite(float(value)) for name, value in watched.items() if name not in tensors}
        if tensors:  # one device synchronisation for all of them
            finite.update(zip(tensors, torch.isfinite(torch.stack(list(tensors.values()))).tolist(), strict=True))
        if all(finite.values()):
            return
        self._diverged(", ".join(f"{name} = {float(watched[name])}" for name in watched if not finite[name]), callback)

    def _non_finite_inputs(self, batch: dict[str, torch.Tensor]) -> bool:
        """Whether the minibatch or the policy's parameters hold NaN or inf (checked only after an update failed)."""
        tensors = [*(value for value in batch.values() if value.is_floating_point()), *self.policy.parameters()]
        return any(not bool(torch.isfinite(tensor).all()) for tensor in tensors)

    def _diverged(self, what: str, callback: BaseCallback) -> NoReturn:
        """Raise the error of a diverged update: ``what`` went wrong, at which update, and the checkpoint to go back to."""
        update = self.num_timesteps + 1
        checkpoint = _last_checkpoint(callback)
        where = (
            f"the last checkpoint is {checkpoint} (resume from it with {type(self).__name__}.load(path, dataset=...) and "
            "learn(..., reset_num_timesteps=False), e.g. with a lower learning rate)"
            if checkpoint
            else "no checkpoint was saved (a CheckpointCallback keeps one to resume from)"
        )
        raise TrainingDivergedError(
            f"training diverged at update {update}: {what} (expected finite losses and gradients); training stopped, "
            f"the model's weights may hold the diverged update; {where}"
        )

    def _record_metrics(self, sums: dict[str, torch.Tensor | float], count: int, updates_per_second: float) -> None:
        for name, total in sums.items():
            self.logger.record(name if "/" in name else f"train/{name}", float(total) / count)
        self.logger.record("train/n_updates", self._n_updates)
        self.logger.record("time/gradient_steps_per_second", updates_per_second)
        self.logger.record("time/time_elapsed", int((time.time_ns() - self.start_time) / 1e9), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    @property
    def planning(self) -> Any:
        """The planner's settings dataclass (its policy's: one object, changed by :meth:`set_planning`); None for an
        algorithm that acts with a policy network."""
        policy = getattr(self, "policy", None)
        return policy.planning if isinstance(policy, PlanningPolicy) else None

    def set_planning(self, **changes: Any) -> None:
        """Change how a trained planner plans, without retraining; ``save()`` keeps the new settings.

        The names are those of ``planning_settings`` (the planner's settings dataclass, less the settings fixed after
        training, and its policy's ``planning_extras`` such as ``planning_seed``); ``load(path, NAME=value)`` takes the
        same. The settings are checked together before any is applied (:meth:`PlanningPolicy.set_planning`).

        :param changes: setting name -> new value, e.g. ``beam_width=128, ood_weight=100.0``
        :raises ValueError: for an unknown name or a value the model cannot plan with (nothing is changed then), and
            always for an algorithm that acts with a policy network (it has no planning settings)
        """
        if not isinstance(self.policy, PlanningPolicy):
            raise ValueError(
                f"{type(self).__name__} acts with a policy network and has no planning settings (given: {', '.join(changes)})"
            )
        self.policy.set_planning(**changes)

    def _keep_planning_state(self) -> None:
        """Keep a reference to the freshly built policy's planning settings (one object, saved with the model as
        ``_planning_state``); the policy was built with a model file's (:meth:`_policy_kwargs`), whose settings fixed
        after training must be the model's own."""
        state = self.__dict__.pop("_planning_state", None)  # a model file's (or a previous policy's) settings
        if not isinstance(self.policy, PlanningPolicy):
            return
        if state is not None:
            self.policy.check_fixed_settings(state, f"{type(self).__name__}'s saved _planning_state")
        self._planning_state = self.policy.planning_state

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Use ``env`` (wrapped like SB3 wraps envs) for evaluation, e.g. by ``EvalCallback``.

        Its spaces are checked like the dataset's: same shapes and action bounds (a float64 env of the float32 dataset it
        was recorded on fits); offline training never steps it, so any number of envs may be given.

        :param env: env, VecEnv or env id
        :param force_reset: kept for SB3's signature (offline training never resets the env)
        :raises ValueError: when the env's spaces differ from the model's
        """
        env = self._wrap_env(env, self.verbose)
        message = describe_spaces_mismatch(
            (self.observation_space, self.action_space), (env.observation_space, env.action_space), "the model", "the env"
        )
        if message:
            raise ValueError(message)
        self._vec_normalize_env = unwrap_vec_normalize(env)
        if force_reset:
            self._last_obs = None
        self.env, self.n_envs = env, env.num_envs

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfOfflineAlgorithm],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: torch.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        dataset: DatasetLike | None = None,
        allow_pickle: bool = False,
        download: bool = False,
        **kwargs: Any,
    ) -> SelfOfflineAlgorithm:
        """Load a saved model; no dataset is needed to predict. Pass ``dataset=`` to continue training.

        The file's ``data`` is read as JSON only and its tensors with ``torch.load(weights_only=True)``: loading runs no
        code from the file (see :mod:`sb3_tap.common.model_files`). Files in SB3's pickling format (saved by SB3 or by
        earlier versions of this package) are refused unless ``allow_pickle=True``. A file saved with
        ``include_optimizer=False`` loads the same way; its optimizers start fresh (``learn`` says so).

        Planning settings among ``kwargs`` (the names in ``planning_settings``, e.g. ``TAP.load(path, beam_width=128)``)
        go through :meth:`set_planning`, checked like it checks them; the other ``kwargs`` overwrite saved attributes
        as in SB3.

        :param path: the model file (``.zip`` tried when missing) or an open binary file
        :param env: evaluation env; its spaces must match the model's (shapes and action bounds, any float dtype)
        :param device: where the networks go
        :param custom_objects: attribute name -> value used instead of the stored one (as in SB3)
        :param print_system_info: print the system info the file was saved with
        :param force_reset: kept for SB3's signature
        :param dataset: the dataset to continue training on
        :param allow_pickle: unpickle SB3's pickled entries: this runs code stored in the file, only for files you trust
        :param download: download ``dataset`` ids that are not found locally from Minari's server
        :param kwargs: planning settings, or attributes to overwrite
        :raises UnsafeModelFileError: for a file with pickled entries, without ``allow_pickle``
        :raises ModelFileError: for a truncated file or one that is not a model
        """
        planning = {name: kwargs.pop(name) for name in list(kwargs) if name in cls.planning_settings}
        if print_system_info:
            print("== CURRENT SYSTEM INFO ==")
            utils.get_system_info()
        data, params, pytorch_variables = read_model_file(path, device, allow_pickle, custom_objects, print_system_info)
        missing = [name for name in ("policy_class", "observation_space", "action_space") if name not in data]
        if missing:
            raise ModelFileError(f"{path}: the model file has no {', '.join(missing)}; it was not saved by a model")
        if cls.removed_settings is not None:
            data = cls.removed_settings.drop(data, str(path))
        policy_removed = getattr(data["policy_class"], "removed_settings", None)
        if policy_removed is not None and isinstance(data.get("policy_kwargs"), dict):
            data["policy_kwargs"] = policy_removed.drop(data["policy_kwargs"], f"{path}: attribute 'policy_kwargs'")
        data.get("policy_kwargs", {}).pop("device", None)
        if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
            raise ValueError(
                f"policy_kwargs given to load differ from the saved ones: saved {data.get('policy_kwargs')}, "
                f"given {kwargs['policy_kwargs']}"
            )
        if env is not None:
            env = cls._wrap_env(env, data.get("verbose", 0))
            message = describe_spaces_mismatch(
                (data["observation_space"], data["action_space"]),
                (env.observation_space, env.action_space),
                "the saved model",
                "the env",
            )
            if message:
                raise ValueError(message)
            data["_last_obs"] = None
            data["n_envs"] = env.num_envs
        model = cls(policy=data["policy_class"], env=env, device=device, _init_setup_model=False)  # type: ignore[call-arg]
        model.__dict__.update(data)
        model.__dict__.update(kwargs)
        model._setup_model()
        missing_optimizers = [name for name in model._optimizer_names() if name not in params]
        if missing_optimizers:
            if not model._optimizer_state_missing:
                raise ModelFileError(
                    f"{path}: the model file has no state for the optimizer(s) {', '.join(missing_optimizers)} and does "
                    "not say it was saved without them (expected the members "
                    f"{', '.join(name + '.pth' for name in missing_optimizers)}, or a file of save(..., "
                    "include_optimizer=False)); the file is incomplete"
                )
            # saved with include_optimizer=False: the fresh optimizers keep their (empty) state; every other object
            # is still matched exactly
            params = {**params, **{name: recursive_getattr(model, name).state_dict() for name in missing_optimizers}}
        model.set_parameters(params, exact_match=True, device=device)
        for name, value in (pytorch_variables or {}).items():
            if value is not None:  # as SB3: set .data, so that optimizers keep pointing at the same tensors
                recursive_setattr(model, f"{name}.data", value.data)
        model._restore_rng_states()
        if planning:
            model.set_planning(**planning)
        if dataset is not None:
            model.set_dataset(resolve_datasets(dataset, download=True) if download else dataset)
        return model

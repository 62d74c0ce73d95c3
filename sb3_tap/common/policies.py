"""The policy base class shared by every algorithm of the package, and the base of the planning policies (TAP, TT):
their settings object and the one ``set_planning``."""

from __future__ import annotations

import dataclasses
import pathlib
import pickle
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.utils import ConstantSchedule, get_device

from sb3_tap.common.model_files import UnsafeModelFileError, data_to_safe_json, safe_json_to_data
from sb3_tap.common.settings import RemovedSettings, check_seed, replace_settings

SelfOfflinePolicy = TypeVar("SelfOfflinePolicy", bound="OfflinePolicy")


class OfflinePolicy(BasePolicy):
    """A :class:`~stable_baselines3.common.policies.BasePolicy` that validates observations and owns normalisation.

    Observation statistics live in buffers, so they are saved with the weights and a loaded model normalises raw
    environment observations with no dataset present.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param squash_output: whether the network outputs actions in [-1, 1] (rescaled to the bounds by SB3's ``predict``);
        when False, ``predict`` clips the actions to the bounds
    """

    obs_mean: torch.Tensor  # buffers
    obs_std: torch.Tensor
    # SB3 types them as any Space; the constructor below refuses all but Boxes
    observation_space: spaces.Box
    action_space: spaces.Box
    #: constructor arguments a subclass keeps as attributes of the same name: saved with the policy, so that
    #: ``policy.save`` / ``Policy.load`` (and SB3) rebuild it with them
    constructor_attributes: ClassVar[tuple[str, ...]] = ()
    #: constructor arguments renamed or deleted since files were saved: :meth:`load` reads a policy file's arguments,
    #: and the algorithm's ``load`` the ``policy_kwargs`` of a model file, through it (see :class:`RemovedSettings`)
    removed_settings: ClassVar[RemovedSettings | None] = None

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, squash_output: bool = False) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"expected a flat Box observation space, got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"expected a flat Box action space, got {action_space}")
        super().__init__(observation_space, action_space, squash_output=squash_output)
        obs_dim = observation_space.shape[0]
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("normalize_images", None)  # an argument of SB3's policies, not of this one
        # As in SB3's own policies: a policy saved and loaded on its own (``policy.save`` / ``Policy.load``) is for
        # acting, its optimizers get a zero learning rate; the algorithm's ``load`` restores training state.
        # (SB3's dummy schedule, as a schedule class: a function could only be stored by pickling it)
        data["lr_schedule"] = ConstantSchedule(0.0)
        data.update({name: getattr(self, name) for name in self.constructor_attributes})
        return data

    def save(self, path: str | pathlib.Path) -> None:
        """SB3's policy file (a torch file of the weights and the constructor arguments), with the arguments as JSON, so
        that :meth:`load` reads it with ``torch.load(weights_only=True)``.

        :param path: destination
        """
        data_json = data_to_safe_json(self._get_constructor_parameters())
        torch.save({"state_dict": self.state_dict(), "data_json": data_json}, path)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfOfflinePolicy], path: str | pathlib.Path, device: torch.device | str = "auto", allow_pickle: bool = False
    ) -> SelfOfflinePolicy:
        """Load a policy saved by :meth:`save`, running no code from the file.

        :param path: the policy file
        :param device: where the policy goes
        :param allow_pickle: also read a file of SB3's ``policy.save`` (pickled arguments): this runs code stored in the
            file, only for files you trust
        :raises UnsafeModelFileError: for a file with pickled objects, without ``allow_pickle``
        """
        device = get_device(device)
        try:
            saved = torch.load(path, map_location=device, weights_only=True)
        except pickle.UnpicklingError as error:
            if not allow_pickle:
                raise UnsafeModelFileError(
                    f"{path} holds pickled Python objects (a policy file of SB3's policy.save or of an earlier sb3_tap): "
                    "unpickling runs code stored in the file, so it is refused. To load it anyway, pass "
                    f"{cls.__name__}.load(..., allow_pickle=True): only for files you trust"
                ) from error
            saved = torch.load(path, map_location=device, weights_only=False)
        if not isinstance(saved, dict) or "state_dict" not in saved:
            raise ValueError(f"{path} is not a policy file: expected a dict with 'state_dict', got {type(saved).__name__}")
        if "data_json" in saved:
            data = safe_json_to_data(saved["data_json"], str(path), allow_pickle)
        else:
            data = saved["data"]
        if cls.removed_settings is not None:
            data = cls.removed_settings.drop(data, f"{path}: the policy's arguments")
        model = cls(**data)
        model.load_state_dict(saved["state_dict"])
        model.to(device)
        return model

    def reseed(self, seed: int) -> None:
        """Reseed the policy's own random streams, if it has any (the algorithm's ``set_random_seed`` calls this).

        :param seed: the seed
        """

    @property
    def obs_dim(self) -> int:
        return int(self.observation_space.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.action_space.shape[0])

    def set_observation_normalization(self, mean: np.ndarray, std: np.ndarray) -> None:
        """Store the per-dimension observation mean/std used by :meth:`normalize_observation`."""
        self.obs_mean.copy_(torch.as_tensor(np.asarray(mean), dtype=torch.float32))
        self.obs_std.copy_(torch.as_tensor(np.asarray(std), dtype=torch.float32))

    def normalize_observation(self, observation: torch.Tensor) -> torch.Tensor:
        return (observation - self.obs_mean) / self.obs_std

    def check_observation(self, observation: Any) -> np.ndarray:
        """Raise a ValueError naming expected and given when an observation cannot be planned on.

        :return: the observation as a float32 array (shape ``(S,)`` or ``(n_envs, S)``)
        """
        if isinstance(observation, dict):
            raise ValueError(
                f"expected a flat observation of shape {self.observation_space.shape}, "
                f"got a dict with keys {list(observation)};"
                " wrap goal-conditioned envs with sb3_tap.wrappers.FlattenGoalObservation"
            )
        shape = self.observation_space.shape
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError(
                f"expected an observation of shape {shape} or (n_envs, *{shape}), got a tuple (observation, info): "
                "what a gymnasium env's reset() returns; pass its observation (obs, info = env.reset(); model.predict(obs))"
            )
        try:
            array = np.asarray(observation)
        except ValueError as error:  # e.g. ragged nested sequences
            raise ValueError(
                f"expected an observation of shape {shape} or (n_envs, *{shape}), "
                f"got a {type(observation).__name__} that is not a rectangular array ({error})"
            ) from error
        if array.dtype.kind not in "fiu":  # floats and integers; not bools, complex numbers, times, strings, objects
            raise ValueError(f"expected a numeric observation (float32/float64), got dtype {array.dtype}")
        if array.shape != shape and (array.ndim != len(shape) + 1 or array.shape[1:] != shape):
            raise ValueError(f"expected an observation of shape {shape} or (n_envs, *{shape}), got shape {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"expected finite observation values, got NaN or inf: {array}")
        with np.errstate(over="ignore"):
            converted = array.astype(np.float32)
        if not np.all(np.isfinite(converted)):
            limit = float(np.finfo(np.float32).max)
            raise ValueError(f"expected observation values within float32's range (+-{limit:.4g}), got {array}")
        return converted

    def check_actions(self, actions: np.ndarray, observation: np.ndarray) -> np.ndarray:
        """``actions`` when they are all finite, else a ValueError naming the observations' magnitude.

        :param actions: the actions computed for ``observation``
        :param observation: the (checked, float32) observations
        """
        if not np.all(np.isfinite(actions)):
            raise ValueError(
                "expected finite actions from the policy, got NaN or inf for observation values up to "
                f"{float(np.abs(observation).max(initial=0.0)):.4g} in magnitude: observations this far outside the "
                "training data (or non-finite weights) overflow the networks"
            )
        return actions

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict`` on checked observations: one of shape ``(S,)`` or a batch ``(n_envs, S)`` of numbers (not
        bools), finite and within float32's range; anything else, NaN and inf included, raises a ValueError naming what
        was expected and what was given. An empty batch gives no actions; NaN actions (an observation so far outside the
        data that the networks overflow) raise a ValueError too."""
        obs = self.check_observation(observation)
        if obs.ndim == 2 and len(obs) == 0:  # an empty batch: no actions (the planners need at least one observation)
            return np.zeros((0, self.action_dim), dtype=self.action_space.dtype), state
        actions, state = super().predict(obs, state, episode_start, deterministic)
        return self.check_actions(actions, obs), state


def gamma_fixed_after_training(values: str) -> dict[str, str]:
    """The settings a trained planner may not change -> why: the discount ``gamma`` its values were trained with.

    :param values: what holds the discount (e.g. "TAP's value targets"), for the error message
    """
    return {"gamma": f"{values} were computed with it; set it when training"}


@dataclass
class PlanningState:
    """A planning policy's settings: the planner's settings dataclass and the few that are not the search's own.

    One object, held by the policy and referenced (not copied) by its algorithm, which saves it with the model
    (``_planning_state``); :meth:`PlanningPolicy.set_planning` changes it in place. A loaded model's policy is built
    with the saved one's settings (:meth:`PlanningPolicy.planning_arguments`).

    :param planning: the planner's settings dataclass (``PlannerConfig``, ``BeamSearchConfig``)
    :param extras: the ``planning_extras`` of the policy by name (``planning_seed``, TAP's ``replan_every``)
    """

    planning: Any
    extras: dict[str, int] = field(default_factory=dict)


class PlanningPolicy(OfflinePolicy):
    """A policy that acts by planning: its settings (:class:`PlanningState`) are changed through :meth:`set_planning`.

    The settings are constructor arguments of the subclass (given in the algorithm's ``policy_kwargs``), named like the
    fields of the settings dataclass and the ``planning_extras``; the algorithm's ``set_planning``,
    ``load(path, beam_width=...)`` and ``save`` go through the policy: it is the one holder of the settings.

    :param observation_space: flat Box observation space
    :param action_space: Box action space
    :param planning: the planner's settings (an instance of ``planning_config_class``)
    :param extras: the values of ``planning_extras`` (e.g. ``planning_seed=0``)
    """

    #: the planner's settings dataclass
    planning_config_class: ClassVar[type[Any]]  # not a bare type: isinstance would narrow to object, no dataclass
    #: settings beside the dataclass's fields that :meth:`set_planning` takes (read as attributes of the policy)
    planning_extras: ClassVar[tuple[str, ...]] = ("planning_seed",)
    #: fields a trained model may not change -> why
    fixed_after_training: ClassVar[Mapping[str, str]] = {}

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, planning: Any, **extras: int) -> None:
        super().__init__(observation_space, action_space, squash_output=False)
        if sorted(extras) != sorted(self.planning_extras):
            raise TypeError(f"expected the planning extras {', '.join(self.planning_extras)}, got {', '.join(extras)}")
        self.planning_state = PlanningState(planning, dict(extras))

    @property
    def planning(self) -> Any:
        """The planner's settings dataclass."""
        return self.planning_state.planning

    @planning.setter
    def planning(self, config: Any) -> None:
        self.planning_state.planning = config

    @property
    def planning_seed(self) -> int:
        """Seed of the planner's draws under ``deterministic=True``."""
        return self.planning_state.extras["planning_seed"]

    @classmethod
    def planning_setting_names(cls) -> tuple[str, ...]:
        """The names :meth:`set_planning` takes."""
        fields = [field.name for field in dataclasses.fields(cls.planning_config_class)]
        return (*[name for name in fields if name not in cls.fixed_after_training], *cls.planning_extras)

    def set_planning(self, **changes: Any) -> None:
        """Change how the policy plans; the settings are checked together before any is applied.

        :param changes: setting name -> new value: fields of the settings dataclass but ``fixed_after_training``, and
            the ``planning_extras``
        :raises ValueError: for an unknown name or a value the model cannot plan with (nothing is changed then)
        """
        config = replace_settings(self.planning, changes, "planning", self.planning_extras, self.fixed_after_training)
        extras = {name: changes.get(name, value) for name, value in self.planning_state.extras.items()}
        self._apply_planning(PlanningState(config, extras))

    @classmethod
    def planning_arguments(cls, state: PlanningState) -> dict[str, Any]:
        """The constructor arguments that build a policy planning with saved settings (a model file's
        ``_planning_state``): the names of :meth:`planning_setting_names`; extras the state lacks are left to the
        constructor's defaults. The ``fixed_after_training`` fields are left out: the model's own arguments give them.

        :param state: the settings
        :raises ValueError: for settings of another planner
        """
        if not isinstance(state, PlanningState) or not isinstance(state.planning, cls.planning_config_class):
            saved = state.planning if isinstance(state, PlanningState) else state
            raise ValueError(
                f"expected planning settings of type {cls.planning_config_class.__name__}, got {type(saved).__name__}"
            )
        arguments = {
            field.name: getattr(state.planning, field.name)
            for field in dataclasses.fields(state.planning)
            if field.name not in cls.fixed_after_training
        }
        arguments.update({name: value for name, value in state.extras.items() if name in cls.planning_extras})
        return arguments

    def check_fixed_settings(self, state: PlanningState, where: str) -> None:
        """Raise a ValueError unless saved settings hold the ``fixed_after_training`` values this policy was built with.

        :param state: saved settings (a model file's)
        :param where: what holds them, for the message
        """
        for name in self.fixed_after_training:
            saved, built = getattr(state.planning, name), getattr(self.planning, name)
            if saved != built:
                raise ValueError(
                    f"{where}: the saved planning settings hold {name}={saved!r}, the model's arguments {name}={built!r}: "
                    f"expected one value (it is fixed after training)"
                )

    def _apply_planning(self, state: PlanningState) -> None:
        """Check the new settings together, then apply them all to the policy's own state (nothing changes on an error)."""
        self.check_planning(state.planning, state.extras)
        self.planning_state.planning = state.planning
        self.planning_state.extras.update({name: int(value) for name, value in state.extras.items()})
        self.planning_changed()

    def check_planning(self, config: Any, extras: Mapping[str, Any]) -> None:
        """Raise a ValueError naming expected and given for settings this model cannot plan with (subclasses add the
        checks that need the model's sizes).

        :param config: the settings dataclass
        :param extras: the ``planning_extras`` values
        """
        check_seed("planning_seed", extras["planning_seed"])

    def planning_changed(self) -> None:
        """Called after the settings changed (e.g. plans made under the old settings are dropped)."""

"""Flattening of observation spaces to the flat float32 vectors that the sequence models and baselines consume.

Two kinds of observation space are supported:

- ``Box``: passed through as float32 (a multi-dimensional Box is flattened to one dimension, in C order).
- A goal-conditioned ``Dict`` with keys ``observation`` and ``desired_goal`` (and optionally ``achieved_goal``, which is
  ignored because it is a function of the observation), as in AntMaze / PointMaze. It becomes
  ``concat(observation, desired_goal)``.

:func:`flatten_observation` is the single place where observations are flattened: the dataset loader and the evaluation
wrapper (:class:`FlattenGoalObservation`) both call it, so that a policy sees exactly the same layout offline and online.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Keys of a goal-conditioned Dict observation, in the order they are concatenated.
GOAL_KEYS = ("observation", "desired_goal")
#: Keys that may be present in a goal-conditioned Dict observation but are dropped.
IGNORED_GOAL_KEYS = ("achieved_goal",)


def _describe(space: Any) -> str:
    return f"{type(space).__name__} {space!r}"


def _is_goal_dict(space: spaces.Space) -> bool:
    if not isinstance(space, spaces.Dict):
        return False
    keys = set(space.spaces)
    return set(GOAL_KEYS) <= keys and keys <= set(GOAL_KEYS) | set(IGNORED_GOAL_KEYS)


def _flat_box(space: spaces.Box) -> spaces.Box:
    return spaces.Box(
        low=space.low.astype(np.float32).reshape(-1),
        high=space.high.astype(np.float32).reshape(-1),
        dtype=np.float32,
    )


def flatten_observation_space(space: spaces.Space) -> spaces.Box:
    """
    Flat float32 ``Box`` corresponding to an observation space.

    :param space: a ``Box``, or a goal-conditioned ``Dict`` with ``observation`` and ``desired_goal`` Box entries
        (``achieved_goal`` allowed and ignored).
    :return: the flattened space; for a goal ``Dict`` its bounds are the concatenated bounds of ``observation`` and
        ``desired_goal``.
    :raises ValueError: for any other space.
    """
    if isinstance(space, spaces.Box):
        return _flat_box(space)
    if isinstance(space, spaces.Dict) and _is_goal_dict(space):
        parts = [space.spaces[key] for key in GOAL_KEYS]
        if not all(isinstance(part, spaces.Box) for part in parts):
            raise ValueError(
                "Expected the 'observation' and 'desired_goal' entries of a goal Dict observation space to be Box spaces, "
                f"got {_describe(space)}"
            )
        flat = [_flat_box(part) for part in parts]  # type: ignore[arg-type]
        return spaces.Box(
            low=np.concatenate([part.low for part in flat]),
            high=np.concatenate([part.high for part in flat]),
            dtype=np.float32,
        )
    raise ValueError(
        "Expected a Box observation space or a goal-conditioned Dict observation space with keys "
        f"{list(GOAL_KEYS)} (optionally {list(IGNORED_GOAL_KEYS)}), got {_describe(space)}"
    )


def _flatten_box_values(value: Any, space: spaces.Box, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float32)
    n_space_dims = len(space.shape)
    if array.ndim < n_space_dims or array.shape[array.ndim - n_space_dims :] != space.shape:
        raise ValueError(f"Expected {name} with trailing shape {space.shape}, got an array of shape {array.shape}")
    leading = array.shape[: array.ndim - n_space_dims]
    return array.reshape((*leading, int(np.prod(space.shape, dtype=np.int64))))


def flatten_observation(obs: Any, space: spaces.Space) -> np.ndarray:
    """
    Flatten one observation or a batch of observations of ``space``.

    Any leading (batch / time) dimensions are kept: a Box observation of shape ``(*batch, *space.shape)`` becomes
    ``(*batch, obs_dim)``; a goal Dict whose entries have shapes ``(*batch, d_obs)`` and ``(*batch, d_goal)`` becomes
    ``(*batch, d_obs + d_goal)``.

    :param obs: an array (Box) or a mapping of arrays (goal Dict).
    :param space: the *original* (unflattened) observation space.
    :return: float32 array of flattened observations.
    """
    if isinstance(space, spaces.Box):
        return _flatten_box_values(obs, space, "observations")
    if isinstance(space, spaces.Dict) and _is_goal_dict(space):
        if not isinstance(obs, Mapping):
            raise ValueError(f"Expected a dict observation with keys {list(GOAL_KEYS)}, got {type(obs).__name__}")
        missing = [key for key in GOAL_KEYS if key not in obs]
        if missing:
            raise ValueError(f"Dict observation is missing keys {missing} (has {sorted(obs)})")
        parts = [_flatten_box_values(obs[key], space.spaces[key], f"'{key}'") for key in GOAL_KEYS]  # type: ignore[arg-type]
        if parts[0].shape[:-1] != parts[1].shape[:-1]:
            raise ValueError(
                f"Leading dimensions of 'observation' {parts[0].shape[:-1]} and 'desired_goal' {parts[1].shape[:-1]} differ"
            )
        return np.concatenate(parts, axis=-1)
    # Delegate the error message to the space flattener so both functions reject the same spaces identically.
    flatten_observation_space(space)
    raise AssertionError("unreachable")


class FlattenGoalObservation(gym.ObservationWrapper):
    """
    Flatten a goal-conditioned Dict observation (``observation`` + ``desired_goal``) to a float32 vector.

    It uses :func:`flatten_observation`, the same function the dataset loader uses, so the online observations have
    exactly the layout the agent was trained on offline (also importable as ``sb3_tap.wrappers.FlattenGoalObservation``).

    :param env: environment with a goal Dict (or Box) observation space.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._original_observation_space = env.observation_space
        self.observation_space = flatten_observation_space(env.observation_space)

    def observation(self, observation: Any) -> np.ndarray:
        """
        Flatten one observation.

        :param observation: observation of the wrapped environment.
        :return: flat float32 observation.
        """
        return flatten_observation(observation, self._original_observation_space)

"""Gymnasium wrappers used to evaluate offline-trained agents in the environment of their dataset."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_tap.data.spaces import flatten_observation, flatten_observation_space


class FlattenGoalObservation(gym.ObservationWrapper):
    """
    Flatten a goal-conditioned Dict observation (``observation`` + ``desired_goal``) to a float32 vector.

    It uses :func:`sb3_tap.data.spaces.flatten_observation`, the same function the dataset loader uses, so the online
    observations have exactly the layout the agent was trained on offline.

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

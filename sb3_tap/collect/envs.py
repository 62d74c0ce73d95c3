"""Environments of dataset generation: the ``EnvSpec`` of an id, and the ENVNAME part of the dataset ids."""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec


def env_spec_of(env: str | EnvSpec) -> EnvSpec:
    """
    The ``EnvSpec`` of an environment id (registering gymnasium_robotics' environments when the id needs them).

    :param env: environment id or spec.
    :return: the spec.
    """
    if isinstance(env, EnvSpec):
        return env
    try:
        return gym.spec(env)
    except gym.error.Error:
        # Maze / Adroit ids live in gymnasium_robotics, which only registers them on request.
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        return gym.spec(env)


def env_dataset_name(env: str | EnvSpec) -> str:
    """
    The ENVNAME part of dataset ids: the environment name, lowercased, without namespace and version.

    :param env: environment id or spec, e.g. ``"Hopper-v5"``.
    :return: e.g. ``"hopper"``.
    """
    env_id = env.id if isinstance(env, EnvSpec) else env
    _, name, _ = gym.envs.registration.parse_env_id(env_id)
    return name.lower()

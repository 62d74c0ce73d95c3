"""The transitions of an SB3 replay buffer as episodes (the medium-replay dataset of dataset generation)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces


def _index_observations(observations: Any, index: Any) -> Any:
    """``observations[index]``, per entry of a dict of arrays."""
    if isinstance(observations, Mapping):
        return {key: _index_observations(value, index) for key, value in observations.items()}
    return observations[index]


def _concat_observations(first: Any, last: Any) -> Any:
    """``first`` with one more row, ``last`` (per entry of a dict of arrays)."""
    if isinstance(first, Mapping):
        return {key: _concat_observations(first[key], last[key]) for key in first}
    return np.concatenate([first, last[None]])


def _unscaled_actions(scaled: np.ndarray, action_space: spaces.Box) -> np.ndarray:
    """Actions SB3 stored rescaled to [-1, 1], mapped back to the bounds of ``action_space``."""
    n_steps = len(scaled)
    scaled = scaled.reshape(n_steps, -1).astype(np.float64)
    low, high = action_space.low.astype(np.float64), action_space.high.astype(np.float64)
    return (low + 0.5 * (scaled + 1.0) * (high - low)).astype(action_space.dtype).reshape((n_steps, *action_space.shape))


def _episode_bounds(dones: np.ndarray, n_steps: int) -> list[tuple[int, int]]:
    """``(start, end)`` of each episode in the first ``n_steps`` transitions; the last one may be cut by ``n_steps``."""
    ends = np.flatnonzero(dones) + 1
    if len(ends) == 0 or ends[-1] != n_steps:
        ends = np.append(ends, n_steps)
    starts = np.concatenate([[0], ends[:-1]])
    return list(zip(starts, ends, strict=True))


def replay_buffer_episodes(replay_buffer: Any, n_steps: int, action_space: spaces.Box) -> list[dict[str, Any]]:
    """
    Split the first ``n_steps`` transitions of an SB3 (Dict)ReplayBuffer with one env into episodes.

    An episode still running at ``n_steps`` ends with a truncation. SB3 stores actions rescaled to [-1, 1] for Box
    spaces, so they are mapped back to the environment's bounds.

    :param replay_buffer: the buffer (must not have wrapped around before ``n_steps``).
    :param n_steps: number of transitions to use, from the start of training.
    :param action_space: the environment's action space.
    :return: the episodes.
    """
    if replay_buffer.full or replay_buffer.pos < n_steps:
        raise ValueError(f"The replay buffer does not hold the first {n_steps} transitions in order")
    if replay_buffer.n_envs != 1:
        raise ValueError(f"Only single-env replay buffers can be split into episodes, got {replay_buffer.n_envs} envs")
    dones = replay_buffer.dones[:n_steps, 0] > 0.5
    timeouts = replay_buffer.timeouts[:n_steps, 0] > 0.5
    observations = _index_observations(replay_buffer.observations, (slice(0, n_steps), 0))
    next_observations = _index_observations(replay_buffer.next_observations, (slice(0, n_steps), 0))
    actions = _unscaled_actions(replay_buffer.actions[:n_steps, 0], action_space)
    rewards = replay_buffer.rewards[:n_steps, 0].astype(np.float64)
    episodes = []
    for start, end in _episode_bounds(dones, n_steps):
        truncations = timeouts[start:end].copy()
        terminations = dones[start:end] & ~timeouts[start:end]
        if not (terminations[-1] or truncations[-1]):
            truncations[-1] = True  # cut by the end of the prefix
        episodes.append(
            {
                "observations": _concat_observations(
                    _index_observations(observations, slice(start, end)), _index_observations(next_observations, end - 1)
                ),
                "actions": actions[start:end],
                "rewards": rewards[start:end],
                "terminations": terminations,
                "truncations": truncations,
            }
        )
    return episodes

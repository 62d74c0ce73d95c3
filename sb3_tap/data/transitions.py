"""Flat ``(s, a, r, s', done)`` transitions for the model-free offline baselines."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sb3_tap.data.episodes import EpisodeData


@dataclass
class Transitions:
    """
    All transitions of a set of episodes, as float32 arrays with one row per step.

    :param observations: ``(N, obs_dim)``.
    :param actions: ``(N, act_dim)``.
    :param rewards: ``(N,)``.
    :param next_observations: ``(N, obs_dim)``; for an episode's last step, its final observation.
    :param terminations: ``(N,)`` 1.0 only on true terminations. A truncation is *not* a termination: the target of a
        truncated transition still bootstraps from ``next_observations``.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminations: np.ndarray

    @classmethod
    def from_episodes(cls, episodes: EpisodeData) -> Transitions:
        """
        Build transitions from episodes (vectorised: ``s'`` is the observation row after ``s``).

        :param episodes: the episodes.
        :return: the transitions.
        """
        rows = episodes.observation_rows()
        return cls(
            observations=episodes.observations[rows].astype(np.float32, copy=False),
            actions=episodes.actions.astype(np.float32, copy=False),
            rewards=episodes.rewards.astype(np.float32, copy=False),
            next_observations=episodes.observations[rows + 1].astype(np.float32, copy=False),
            terminations=episodes.terminations.astype(np.float32),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """
        The fields as a dict.

        :return: ``observations, actions, rewards, next_observations, terminations``.
        """
        return {
            "observations": self.observations,
            "actions": self.actions,
            "rewards": self.rewards,
            "next_observations": self.next_observations,
            "terminations": self.terminations,
        }

    def __len__(self) -> int:
        """Number of transitions."""
        return len(self.rewards)

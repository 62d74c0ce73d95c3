"""Base of the model-free baselines: minibatches of transitions (s, a, r, s', done)."""

from __future__ import annotations

import warnings
from typing import Any, Literal

import numpy as np

from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.common.settings import is_number
from sb3_tap.data import EpisodeData, Transitions

# The model-free baselines' observation normalisation, (obs - mean) / (std + 1e-3), is TD3+BC's (Fujimoto & Gu 2021),
# kept for comparability with its published numbers; TAP's windows floor the std instead (data.windows.STD_FLOOR).
STD_OFFSET = 1e-3


class TransitionOfflineAlgorithm(OfflineAlgorithm):
    """An :class:`OfflineAlgorithm` trained on single transitions.

    Batches hold ``observations`` and ``next_observations`` already normalised with the policy's statistics,
    ``actions`` rescaled to [-1, 1] (the policies squash their outputs and SB3's ``predict`` rescales them to the
    bounds), ``rewards`` (``scale * r + reward_bias``, see ``reward_scaling``) and ``terminations`` (1 only on true
    terminations: a time-limit truncation still bootstraps).

    :param args: the :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    :param reward_scaling: factor of the dataset rewards: ``"locomotion"`` (IQL's ``1000 / (max - min episode
        return)``), a number, or None (1)
    :param reward_bias: added to the scaled rewards (the references' AntMaze shaping: IQL ``r - 1``, CQL
        ``4 * (r - 0.5)``, i.e. ``reward_scaling=4, reward_bias=-2``)
    :param kwargs: the remaining :class:`~sb3_tap.common.offline_algorithm.OfflineAlgorithm` arguments
    """

    normalize_observations: bool = True

    def __init__(
        self,
        *args: Any,
        reward_scaling: Literal["locomotion"] | float | None = None,
        reward_bias: float = 0.0,
        **kwargs: Any,
    ) -> None:
        valid_scaling = reward_scaling is None or reward_scaling == "locomotion"
        if not valid_scaling and not is_number(reward_scaling):
            raise ValueError(f"reward_scaling must be 'locomotion', a number or None, got {reward_scaling!r}")
        if not is_number(reward_bias):
            raise ValueError(f"reward_bias must be a number, got {reward_bias!r}")
        self.reward_scaling = reward_scaling
        self.reward_bias = float(reward_bias)
        self.reward_scale: float = 1.0  # the factor in use, once the dataset is known
        super().__init__(*args, **kwargs)

    def _reward_scale(self, episodes: EpisodeData) -> float:
        """The factor of the dataset rewards (``reward_scaling`` resolved on ``episodes``)."""
        if self.reward_scaling is None:
            scale = 1.0
        elif self.reward_scaling == "locomotion":
            returns = episodes.episode_returns()
            spread = float(np.max(returns) - np.min(returns))
            if spread <= 0.0:
                warnings.warn("all episode returns are equal: locomotion reward scaling is undefined, rewards left unscaled")
                scale = 1.0
            else:
                scale = 1000.0 / spread
        else:
            scale = float(self.reward_scaling)
        self.reward_scale = scale
        return scale

    def _make_sampler(self, episodes: EpisodeData) -> ArraySampler:
        transitions = Transitions.from_episodes(episodes)
        if not self._normalization_fitted:
            if self.normalize_observations:
                mean = transitions.observations.mean(axis=0)
                std = transitions.observations.std(axis=0) + STD_OFFSET
            else:
                mean, std = np.zeros(self.policy.obs_dim), np.ones(self.policy.obs_dim)
            self.policy.set_observation_normalization(mean, std)
        mean, std = self.policy.obs_mean.cpu().numpy(), self.policy.obs_std.cpu().numpy()
        arrays = {
            "observations": (transitions.observations - mean) / std,
            "actions": self.policy.scale_action(transitions.actions),
            "rewards": transitions.rewards * self._reward_scale(episodes) + self.reward_bias,
            "next_observations": (transitions.next_observations - mean) / std,
            "terminations": transitions.terminations,
        }
        return ArraySampler({k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}, self.device)

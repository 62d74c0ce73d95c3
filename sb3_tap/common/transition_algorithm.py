"""Base of the model-free baselines: minibatches of transitions (s, a, r, s', done)."""

from __future__ import annotations

import numpy as np

from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.common.sampling import ArraySampler
from sb3_tap.data import EpisodeData, Transitions

# The model-free baselines' observation normalisation, (obs - mean) / (std + 1e-3), is TD3+BC's (Fujimoto & Gu 2021),
# kept for comparability with its published numbers; TAP's windows floor the std instead (data.windows.STD_FLOOR).
STD_OFFSET = 1e-3


class TransitionOfflineAlgorithm(OfflineAlgorithm):
    """An :class:`OfflineAlgorithm` trained on single transitions.

    Batches hold ``observations`` and ``next_observations`` already normalised with the policy's statistics,
    ``actions`` rescaled to [-1, 1] (the policies squash their outputs and SB3's ``predict`` rescales them to the
    bounds), ``rewards`` (after :meth:`_reward_scale`) and ``terminations`` (1 only on true terminations: a time-limit
    truncation still bootstraps).
    """

    normalize_observations: bool = True

    def _reward_scale(self, episodes: EpisodeData) -> float:
        """Factor applied to the dataset rewards (1 by default; IQL rescales locomotion rewards)."""
        return 1.0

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
            "rewards": transitions.rewards * self._reward_scale(episodes),
            "next_observations": (transitions.next_observations - mean) / std,
            "terminations": transitions.terminations,
        }
        return ArraySampler({k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}, self.device)

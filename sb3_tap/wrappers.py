"""Gymnasium wrappers used to evaluate offline-trained agents in the environment of their dataset."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym

from sb3_tap.data.scores import normalize_returns, reference_scores
from sb3_tap.data.spaces import FlattenGoalObservation

__all__ = ["FlattenGoalObservation", "NormalizedScoreWrapper", "reference_scores"]


class NormalizedScoreWrapper(gym.Wrapper):
    """
    Put the episode's D4RL normalised score, ``100 * (return - ref_min) / (ref_max - ref_min)``, in the final ``info``.

    At the step that ends an episode (terminated or truncated), ``info["normalized_score"]`` holds the score of the
    undiscounted return accumulated since the last reset. When an inner wrapper already wrote ``info["episode"]``
    (SB3's ``Monitor``, Gymnasium's ``RecordEpisodeStatistics``) the score is also added there as
    ``info["episode"]["normalized_score"]``; an outer ``Monitor(env, info_keywords=("normalized_score",))`` records it
    in its CSV. The reference scores come from a dataset's metadata or are given directly::

        env = NormalizedScoreWrapper(recover_eval_env("mujoco/hopper/medium-v0"), "mujoco/hopper/medium-v0")
        env = NormalizedScoreWrapper(gym.make("Hopper-v5"), ref_min_score=-20.3, ref_max_score=3234.3)

    From a zoo YAML file: ``env_wrapper: sb3_tap.wrappers.NormalizedScoreWrapper`` (the zoo passes the run's datasets).

    :param env: environment to wrap.
    :param dataset_ids: dataset id(s) whose reference scores to use (the first dataset's).
    :param ref_min_score: score 0 (e.g. a random policy's return), instead of ``dataset_ids``.
    :param ref_max_score: score 100 (e.g. an expert's return), instead of ``dataset_ids``.
    """

    def __init__(
        self,
        env: gym.Env,
        dataset_ids: str | Sequence[str] | None = None,
        ref_min_score: float | None = None,
        ref_max_score: float | None = None,
    ) -> None:
        super().__init__(env)
        if (ref_min_score is None) != (ref_max_score is None):
            raise ValueError("give both ref_min_score and ref_max_score, or neither")
        if ref_min_score is None:
            if dataset_ids is None:
                raise ValueError("NormalizedScoreWrapper needs dataset_ids or ref_min_score and ref_max_score")
            ref_min_score, ref_max_score = reference_scores(dataset_ids)
        assert ref_max_score is not None
        if ref_max_score == ref_min_score:
            raise ValueError(f"ref_max_score must differ from ref_min_score, both are {ref_min_score}")
        self.ref_min_score, self.ref_max_score = float(ref_min_score), float(ref_max_score)
        self._episode_return = 0.0

    def normalize(self, episode_return: float) -> float:
        """
        The normalised score of one return.

        :param episode_return: undiscounted episode return.
        :return: ``100 * (return - ref_min) / (ref_max - ref_min)``.
        """
        return float(normalize_returns(episode_return, (self.ref_min_score, self.ref_max_score)))

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """
        Reset the environment and the accumulated return.

        :param kwargs: passed to the wrapped environment's ``reset``.
        :return: observation and info.
        """
        self._episode_return = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """
        Step the environment; at the end of an episode add its normalised score to ``info``.

        :param action: action.
        :return: observation, reward, terminated, truncated, info.
        """
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._episode_return += float(reward)
        if terminated or truncated:
            score = self.normalize(self._episode_return)
            info = dict(info)
            info["normalized_score"] = score
            if isinstance(info.get("episode"), dict):
                info["episode"] = {**info["episode"], "normalized_score": score}
        return observation, reward, terminated, truncated, info

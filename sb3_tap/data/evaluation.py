"""What a trained model needs to be evaluated without its dataset: the evaluation env's spec and the reference scores.

A model records an :class:`EvaluationInfo` when it is given a dataset (and ``save()`` keeps it), so that a model file
alone rebuilds the env it is evaluated in and normalises its returns: the dataset may be gone, or never downloaded on
the machine that acts.

- the env is the one Minari's ``recover_environment(eval_env=True)`` makes: the dataset's evaluation env spec when it
  declares one, else its data-collection env spec (a Gymnasium ``EnvSpec``: id, kwargs, time limit), kept as the
  ``EnvSpec`` JSON that Minari itself stores in the dataset's metadata;
- the reference scores are the dataset's ``ref_min_score`` (score 0, e.g. a random policy's mean return) and
  ``ref_max_score`` (score 100, e.g. an expert's), which Minari's ``get_normalized_score`` uses;
- the dataset's own score is the mean normalised return of its episodes (of all the datasets combined).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec
from minari import MinariDataset

from sb3_tap.data.episodes import EpisodeData, flatten_goal_env
from sb3_tap.data.scores import ReferenceScores, normalize_returns, reference_scores


@dataclass(frozen=True)
class EvaluationInfo:
    """How to rebuild a model's evaluation env and score its returns, without the dataset.

    :param dataset_ids: the datasets the model was trained on
    :param env_spec: the evaluation env's Gymnasium ``EnvSpec`` as JSON (None: the dataset's spec could not be stored)
    :param ref_min_score: the return of normalised score 0 (None: the dataset has no reference scores)
    :param ref_max_score: the return of normalised score 100
    :param dataset_score: mean normalised return of the dataset's episodes (None without reference scores)
    """

    dataset_ids: tuple[str, ...]
    env_spec: str | None
    ref_min_score: float | None = None
    ref_max_score: float | None = None
    dataset_score: float | None = None

    @property
    def references(self) -> ReferenceScores | None:
        """``(ref_min_score, ref_max_score)``, or None when the dataset had none."""
        if self.ref_min_score is None or self.ref_max_score is None:
            return None
        return self.ref_min_score, self.ref_max_score

    @property
    def env_id(self) -> str | None:
        """The evaluation env's id (e.g. ``Hopper-v5``), or None when no spec is stored."""
        return json.loads(self.env_spec)["id"] if self.env_spec is not None else None

    def make_env(self, **make_kwargs: Any) -> gym.Env:
        """A new evaluation env from the stored spec (goal dict observations flattened like the dataset loader's).

        :param make_kwargs: passed to ``gymnasium.make`` (e.g. ``render_mode="rgb_array"``)
        :raises ValueError: when no spec is stored
        """
        if self.env_spec is None:
            raise ValueError(
                f"no evaluation env spec is stored for {list(self.dataset_ids)} (the dataset's env spec could not be "
                "written as JSON); pass an env explicitly"
            )
        return flatten_goal_env(gym.make(EnvSpec.from_json(self.env_spec), **make_kwargs))


def _spec_json(dataset: MinariDataset) -> str | None:
    """The EnvSpec JSON ``recover_environment(eval_env=True)`` builds its env from (Minari's metadata keeps it as JSON)."""
    metadata = dataset.storage.metadata
    for key in ("eval_env_spec", "env_spec"):
        value = metadata.get(key)
        if isinstance(value, str) and value:
            return value
    spec = dataset.spec.env_spec
    try:
        return spec.to_json() if spec is not None else None
    except ValueError:  # a callable entry point or kwargs that JSON cannot hold
        return None


def evaluation_info(datasets: list[MinariDataset], episodes: EpisodeData) -> EvaluationInfo:
    """The :class:`EvaluationInfo` of loaded datasets (the first one's env and references: combined datasets share them).

    :param datasets: the loaded datasets, in order
    :param episodes: their episodes (for the dataset's own score)
    """
    try:
        references: ReferenceScores | None = reference_scores(datasets)
    except ValueError:  # no reference scores: returns only
        references = None
    dataset_score = None
    if references is not None and episodes.n_episodes:
        dataset_score = float(np.mean(normalize_returns(episodes.episode_returns(), references)))
    low, high = references if references is not None else (None, None)
    return EvaluationInfo(tuple(episodes.dataset_ids), _spec_json(datasets[0]), low, high, dataset_score)

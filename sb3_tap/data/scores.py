"""D4RL-convention normalised scores, ``100 * (return - ref_min) / (ref_max - ref_min)``, from a dataset's references.

The reference scores (a random and an expert policy's returns) live in a Minari dataset's metadata
(``ref_min_score`` / ``ref_max_score``). :func:`normalized_score` scores returns with Minari's own
``get_normalized_score``; the evaluation wrapper and callback, which read the references once and then score many
episodes (or are given references without a dataset), use :func:`reference_scores` and :func:`normalize_returns`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import minari
import numpy as np

from sb3_tap.data.episodes import DatasetLike, EpisodeData, resolve_datasets

ReferenceScores = tuple[float, float]


def reference_scores(dataset: DatasetLike | EpisodeData) -> ReferenceScores:
    """
    The ``(ref_min_score, ref_max_score)`` of a dataset (the first one of a list: combined datasets of one environment
    share them), from its Minari metadata.

    :param dataset: dataset id(s) / ``MinariDataset``(s) or an :class:`EpisodeData`
    :return: the reference scores
    :raises ValueError: when the dataset has none
    """
    if isinstance(dataset, EpisodeData):
        dataset = list(dataset.dataset_ids)
    first = resolve_datasets(dataset)[0]
    metadata = first.storage.metadata
    low, high = metadata.get("ref_min_score"), metadata.get("ref_max_score")
    if low is None or high is None:
        raise ValueError(
            f"Dataset {first.spec.dataset_id!r} has no reference scores (ref_min_score / ref_max_score in its metadata), "
            "so a normalised score cannot be computed; report raw returns instead"
        )
    if float(low) == float(high):
        raise ValueError(f"Dataset {first.spec.dataset_id!r} has equal reference scores ({low}): nothing to normalise by")
    return float(low), float(high)


def normalize_returns(returns: float | Sequence[float] | np.ndarray, references: ReferenceScores) -> np.ndarray:
    """
    ``100 * (return - ref_min) / (ref_max - ref_min)`` of each return, float64, the shape of ``returns``.

    :param returns: undiscounted episode return(s)
    :param references: ``(ref_min_score, ref_max_score)``
    """
    low, high = references
    return 100.0 * (np.asarray(returns, dtype=np.float64) - low) / (high - low)


def normalized_score(dataset: DatasetLike | EpisodeData, returns: Any) -> np.ndarray:
    """
    D4RL-convention normalised score of ``returns`` on ``dataset``, by Minari's ``get_normalized_score``.

    :param dataset: dataset id(s) / ``MinariDataset``(s) or an :class:`EpisodeData`; the first dataset's reference
        scores are used (combined datasets of one environment share them).
    :param returns: undiscounted episode return(s).
    :return: normalised score(s), float64, same shape as ``returns``.
    :raises ValueError: when the dataset has no ``ref_min_score`` / ``ref_max_score``.
    """
    if isinstance(dataset, EpisodeData):
        dataset = list(dataset.dataset_ids)
    first = resolve_datasets(dataset)[0]
    reference_scores(first)  # the clear error for a dataset without references
    return 100.0 * np.asarray(minari.get_normalized_score(first, np.asarray(returns, dtype=np.float64)), dtype=np.float64)

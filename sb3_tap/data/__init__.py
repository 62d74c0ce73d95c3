"""Data layer: Minari datasets -> flat episodes -> TAP trajectory windows / model-free transitions."""

from sb3_tap.data.episodes import (
    EpisodeData,
    load_episodes,
    normalized_score,
    recover_eval_env,
    resolve_datasets,
)
from sb3_tap.data.spaces import flatten_observation, flatten_observation_space
from sb3_tap.data.transitions import Transitions
from sb3_tap.data.windows import (
    NormalizationStats,
    TrajectoryWindows,
    apply_termination_penalty,
    discounted_returns_to_go,
    token_slices,
)

__all__ = [
    "EpisodeData",
    "NormalizationStats",
    "TrajectoryWindows",
    "Transitions",
    "apply_termination_penalty",
    "discounted_returns_to_go",
    "flatten_observation",
    "flatten_observation_space",
    "load_episodes",
    "normalized_score",
    "recover_eval_env",
    "resolve_datasets",
    "token_slices",
]

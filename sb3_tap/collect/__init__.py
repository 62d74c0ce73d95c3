"""Dataset generation: D4RL-style Minari datasets from an online SAC run, and the writer of Minari datasets.

This is the one place of the package that trains online; :mod:`sb3_tap.data` only reads datasets. It may import
``data`` and ``common`` (and SB3), and neither of them imports it.

- :func:`generate_datasets` (:mod:`~sb3_tap.collect.sac`): train SAC, pick the expert and medium checkpoints, write
  ``NAMESPACE/ENVNAME/{expert,medium,medium-replay}-v0`` with reference scores (the protocol is in that module);
  ``python -m sb3_tap.collect --env Hopper-v5 --namespace mydata --sac-steps 250000`` (= ``sb3-tap collect``).
- :func:`write_dataset` (:mod:`~sb3_tap.collect.writer`): episodes -> a Minari dataset, atomically (also used by the
  tests to build tiny datasets).
- :func:`collect_episodes` (:mod:`~sb3_tap.collect.rollouts`): whole episodes of any policy;
  :func:`replay_buffer_episodes` (:mod:`~sb3_tap.collect.replay`): an SB3 replay buffer's transitions as episodes.
"""

from sb3_tap.collect.cli import main
from sb3_tap.collect.envs import env_dataset_name, env_spec_of
from sb3_tap.collect.replay import replay_buffer_episodes
from sb3_tap.collect.rollouts import Policy, collect_episodes, mean_return, random_policy_score, run_episode
from sb3_tap.collect.sac import (
    DATASET_NAMES,
    Checkpoint,
    CheckpointEvalCallback,
    checkpoint_rollouts,
    choose_checkpoints,
    generate_datasets,
    train_sac,
)
from sb3_tap.collect.writer import float32_space, write_dataset

__all__ = [
    "DATASET_NAMES",
    "Checkpoint",
    "CheckpointEvalCallback",
    "Policy",
    "checkpoint_rollouts",
    "choose_checkpoints",
    "collect_episodes",
    "env_dataset_name",
    "env_spec_of",
    "float32_space",
    "generate_datasets",
    "main",
    "mean_return",
    "random_policy_score",
    "replay_buffer_episodes",
    "run_episode",
    "train_sac",
    "write_dataset",
]

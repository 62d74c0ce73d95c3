"""Flat transitions for the model-free baselines."""

import numpy as np

from sb3_tap.data import Transitions, load_episodes


def test_next_observations_and_terminations(tiny_dataset_id: str) -> None:
    episodes = load_episodes(tiny_dataset_id)
    transitions = Transitions.from_episodes(episodes)
    assert len(transitions) == episodes.n_steps
    arrays = transitions.arrays()
    assert set(arrays) == {"observations", "actions", "rewards", "next_observations", "terminations"}
    assert all(array.dtype == np.float32 and len(array) == episodes.n_steps for array in arrays.values())
    for i in range(episodes.n_episodes):
        start, end = episodes.episode_starts[i], episodes.episode_starts[i + 1]
        episode_obs = episodes.observations[start + i : end + i + 1]
        np.testing.assert_array_equal(transitions.observations[start:end], episode_obs[:-1])
        np.testing.assert_array_equal(transitions.next_observations[start:end], episode_obs[1:])
        # a step's next observation is the following step's observation, except across episodes
        np.testing.assert_array_equal(
            transitions.next_observations[start : end - 1], transitions.observations[start + 1 : end]
        )
    # 1.0 exactly on true terminations; truncated ends are not done
    np.testing.assert_array_equal(transitions.terminations, episodes.terminations.astype(np.float32))
    last = episodes.episode_starts[1:] - 1
    truncated_ends = last[episodes.truncations[last]]
    assert len(truncated_ends) > 0 and (transitions.terminations[truncated_ends] == 0).all()
    assert transitions.terminations.sum() == episodes.terminations[last].sum() > 0

"""Observation-space flattening shared by the loader and the evaluation wrapper."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_tap.data import flatten_observation, flatten_observation_space
from sb3_tap.wrappers import FlattenGoalObservation

GOAL_SPACE = spaces.Dict(
    {
        "achieved_goal": spaces.Box(-5.0, 5.0, (2,), np.float64),
        "desired_goal": spaces.Box(-4.0, 4.0, (2,), np.float64),
        "observation": spaces.Box(-np.inf, np.inf, (3,), np.float64),
    }
)


def test_box_passes_through_as_float32() -> None:
    space = spaces.Box(-1.0, 2.0, (4,), np.float64)
    flat = flatten_observation_space(space)
    assert flat.dtype == np.float32 and flat.shape == (4,)
    np.testing.assert_array_equal(flat.low, -1.0)
    obs = np.arange(8, dtype=np.float64).reshape(2, 4)
    out = flatten_observation(obs, space)
    assert out.dtype == np.float32 and out.shape == (2, 4)
    np.testing.assert_array_equal(out, obs)
    assert flatten_observation(obs[0], space).shape == (4,)


def test_multidimensional_box_is_flattened() -> None:
    space = spaces.Box(0.0, 1.0, (2, 3), np.float32)
    assert flatten_observation_space(space).shape == (6,)
    assert flatten_observation(np.zeros((5, 7, 2, 3)), space).shape == (5, 7, 6)
    with pytest.raises(ValueError, match="trailing shape"):
        flatten_observation(np.zeros((5, 3, 2)), space)


def test_goal_dict_concatenates_observation_and_desired_goal() -> None:
    flat = flatten_observation_space(GOAL_SPACE)
    assert flat.shape == (5,) and flat.dtype == np.float32
    np.testing.assert_array_equal(flat.low, [-np.inf, -np.inf, -np.inf, -4.0, -4.0])
    single = {"observation": np.array([1.0, 2.0, 3.0]), "desired_goal": np.array([4.0, 5.0]), "achieved_goal": np.zeros(2)}
    np.testing.assert_array_equal(flatten_observation(single, GOAL_SPACE), [1, 2, 3, 4, 5])
    batch = {key: np.stack([value] * 6).reshape(2, 3, -1) for key, value in single.items()}
    out = flatten_observation(batch, GOAL_SPACE)
    assert out.shape == (2, 3, 5) and out.dtype == np.float32
    np.testing.assert_array_equal(out[1, 2], [1, 2, 3, 4, 5])
    # achieved_goal is optional
    no_achieved = spaces.Dict({key: GOAL_SPACE[key] for key in ("observation", "desired_goal")})
    assert flatten_observation_space(no_achieved).shape == (5,)


@pytest.mark.parametrize(
    "space",
    [
        spaces.Discrete(3),
        spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "other": spaces.Box(0, 1, (2,))}),
        spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "desired_goal": spaces.Box(0, 1, (2,)), "x": spaces.Discrete(2)}),
        spaces.Tuple([spaces.Box(0, 1, (2,))]),
    ],
)
def test_unsupported_spaces_name_expected_and_given(space: spaces.Space) -> None:
    with pytest.raises(ValueError, match=r"Expected a Box observation space or a goal-conditioned Dict.*got"):
        flatten_observation_space(space)
    with pytest.raises(ValueError, match="Expected a Box"):
        flatten_observation(space.sample(), space)


def test_goal_observation_errors() -> None:
    with pytest.raises(ValueError, match="missing keys"):
        flatten_observation({"observation": np.zeros(3)}, GOAL_SPACE)
    with pytest.raises(ValueError, match="Leading dimensions"):
        flatten_observation({"observation": np.zeros((4, 3)), "desired_goal": np.zeros((5, 2))}, GOAL_SPACE)


class _GoalEnv(gym.Env):
    observation_space = GOAL_SPACE
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_wrapper_flattens_like_the_loader() -> None:
    env = FlattenGoalObservation(_GoalEnv())
    assert env.observation_space == flatten_observation_space(GOAL_SPACE)
    raw = GOAL_SPACE.sample()
    np.testing.assert_array_equal(env.observation(raw), flatten_observation(raw, GOAL_SPACE))
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (5,)

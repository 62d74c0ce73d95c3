"""Tests of ``sb3_tap.wrappers``: the normalised-score wrapper (by hand, with Monitor, from a dataset, from YAML)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.monitor import Monitor

from sb3_tap.data import normalized_score, recover_eval_env
from sb3_tap.wrappers import FlattenGoalObservation, NormalizedScoreWrapper, reference_scores


class CountingEnv(gym.Env):
    """Reward 1 per step, episodes of ``length`` steps (truncated)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, length: int = 5) -> None:
        self.length, self.t = length, 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return np.zeros(2, np.float32), 1.0, False, self.t >= self.length, {}


def run_episode(env: gym.Env) -> list[dict[str, Any]]:
    env.reset(seed=0)
    infos, done = [], False
    while not done:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        infos.append(info)
        done = terminated or truncated
    return infos


def test_score_in_final_info_only() -> None:
    env = NormalizedScoreWrapper(CountingEnv(5), ref_min_score=0.0, ref_max_score=10.0)
    infos = run_episode(env)
    assert all("normalized_score" not in info for info in infos[:-1])
    assert infos[-1]["normalized_score"] == pytest.approx(50.0)
    assert env.normalize(10.0) == pytest.approx(100.0)
    # the return restarts at reset
    assert run_episode(env)[-1]["normalized_score"] == pytest.approx(50.0)


def test_monitor_inside_and_outside() -> None:
    inside = NormalizedScoreWrapper(Monitor(CountingEnv(4)), ref_min_score=2.0, ref_max_score=6.0)
    final = run_episode(inside)[-1]
    assert final["episode"]["r"] == 4.0 and final["episode"]["normalized_score"] == pytest.approx(50.0)
    outside = Monitor(
        NormalizedScoreWrapper(CountingEnv(4), ref_min_score=2.0, ref_max_score=6.0), info_keywords=("normalized_score",)
    )
    final = run_episode(outside)[-1]
    assert final["episode"]["normalized_score"] == pytest.approx(50.0)


def test_reference_scores_from_dataset(tiny_dataset_id: str) -> None:
    env = NormalizedScoreWrapper(recover_eval_env(tiny_dataset_id), tiny_dataset_id)
    assert (env.ref_min_score, env.ref_max_score) == reference_scores(tiny_dataset_id)
    env.reset(seed=0)
    total, done, info = 0.0, False, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += float(reward)
        done = terminated or truncated
    assert info["normalized_score"] == pytest.approx(float(normalized_score(tiny_dataset_id, total)))


def test_bad_arguments(make_dataset: Callable[..., str]) -> None:
    with pytest.raises(ValueError, match="needs dataset_ids or ref_min_score"):
        NormalizedScoreWrapper(CountingEnv())
    with pytest.raises(ValueError, match="give both"):
        NormalizedScoreWrapper(CountingEnv(), ref_min_score=1.0)
    with pytest.raises(ValueError, match="must differ"):
        NormalizedScoreWrapper(CountingEnv(), ref_min_score=1.0, ref_max_score=1.0)
    no_refs = make_dataset("no-refs", ref_scores=False)
    with pytest.raises(ValueError, match="has no reference scores"):
        NormalizedScoreWrapper(CountingEnv(), no_refs)


def test_env_wrapper_from_yaml_values(tiny_dataset_id: str) -> None:
    """The zoo builds evaluation envs from the YAML ``env_wrapper`` forms and passes the run's datasets."""
    from sb3_tap.zoo.envs import make_env_factory, wrapper_specs
    from sb3_tap.zoo.errors import ZooError

    env = make_env_factory([tiny_dataset_id], "sb3_tap.wrappers.NormalizedScoreWrapper")()
    assert isinstance(env, NormalizedScoreWrapper) and isinstance(env.env, Monitor)
    assert (env.ref_min_score, env.ref_max_score) == reference_scores(tiny_dataset_id)
    spec = [{"sb3_tap.wrappers.NormalizedScoreWrapper": {"ref_min_score": 0.0, "ref_max_score": 2.0}}]
    env = make_env_factory([tiny_dataset_id], spec)()
    assert isinstance(env, NormalizedScoreWrapper) and env.ref_max_score == 2.0
    assert wrapper_specs(None) == []
    with pytest.raises(ZooError, match="has no NoSuchWrapper"):
        wrapper_specs("sb3_tap.wrappers.NoSuchWrapper")
    with pytest.raises(ZooError, match="dotted path"):
        wrapper_specs("NormalizedScoreWrapper")
    with pytest.raises(ZooError, match="cannot import"):
        wrapper_specs("no_such_module.Wrapper")
    with pytest.raises(ZooError, match="must be a mapping"):
        wrapper_specs({"sb3_tap.wrappers.NormalizedScoreWrapper": 3})


def test_flatten_goal_observation_is_exported() -> None:
    assert issubclass(FlattenGoalObservation, gym.ObservationWrapper)

"""SB3 calls a new user makes, as SB3's own algorithms answer them: envs on load and set_env, reseeding, callbacks that
need episodes, broken files, oversized batches and the (obs, info) tuple of reset()."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import CallbackList, EvalCallback, StopTrainingOnMaxEpisodes
from tiny_models import tiny_settings

from sb3_tap.baselines import BC, IQL
from sb3_tap.baselines.tt import TT
from sb3_tap.common.model_files import ModelFileError
from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.data import load_episodes
from sb3_tap.tap import TAP

SETTINGS = {cls: tiny_settings(cls) for cls in (TAP, TT, BC, IQL)}


def make(algorithm: type[OfflineAlgorithm], dataset_id: str, **kwargs: Any) -> OfflineAlgorithm:
    return algorithm("MlpPolicy", dataset_id, **{**SETTINGS[algorithm], **kwargs})


@pytest.mark.parametrize("algorithm", list(SETTINGS), ids=lambda cls: cls.__name__)
def test_load_and_set_env_accept_the_float64_env_the_dataset_was_recorded_on(
    algorithm: type[OfflineAlgorithm], tiny_dataset_id: str, tmp_path: Path
) -> None:
    model = make(algorithm, tiny_dataset_id)
    env = gym.make("InvertedPendulum-v5")
    assert env.observation_space.dtype == np.float64 and model.observation_space.dtype == np.float32
    model.set_env(env)  # a model built without env=
    assert model.get_env().num_envs == 1 and model.n_envs == 1
    model.save(tmp_path / "model.zip")
    loaded = algorithm.load(tmp_path / "model.zip", env=gym.make("InvertedPendulum-v5"))
    obs = loaded.get_env().reset()
    assert loaded.predict(obs, deterministic=True)[0].shape == (1, 1)
    # a truly different env is still refused, with the package's message
    with pytest.raises(ValueError, match=r"observation space of the env does not match the saved model: expected"):
        algorithm.load(tmp_path / "model.zip", env=gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match=r"observation space of the env does not match the model: expected"):
        model.set_env(gym.make("Pendulum-v1"))


def test_set_random_seed_makes_tap_stochastic_planning_repeat(tiny_dataset_id: str) -> None:
    model = make(TAP, tiny_dataset_id)
    model.learn(4, log_interval=0)
    observations = load_episodes(tiny_dataset_id).observations[:6]

    def stochastic_actions() -> np.ndarray:
        return np.stack([model.predict(observations, deterministic=False)[0] for _ in range(3)])

    model.set_random_seed(123)
    first = stochastic_actions()
    model.predict(observations, deterministic=False)  # the stream moves on ...
    model.set_random_seed(123)  # ... and the seed restarts it
    np.testing.assert_array_equal(stochastic_actions(), first)
    seeds = model.policy._generators(2, deterministic=False)
    model.set_random_seed(124)
    assert [g.initial_seed() for g in model.policy._generators(2, deterministic=False)] != [g.initial_seed() for g in seeds]


@pytest.mark.parametrize("nested", [False, True])
def test_stop_training_on_max_episodes_is_a_clear_error(tiny_dataset_id: str, nested: bool) -> None:
    model = make(BC, tiny_dataset_id)
    callback: Any = StopTrainingOnMaxEpisodes(max_episodes=2)
    if nested:
        callback = CallbackList([EvalCallback(model.make_eval_env(), callback_after_eval=callback, eval_freq=5)])
    with pytest.raises(ValueError, match=r"StopTrainingOnMaxEpisodes counts the episodes .* offline training has none"):
        model.learn(10, callback=callback, log_interval=0)
    assert model.num_timesteps == 0


@pytest.mark.parametrize("cut", ["end", "half", "text"])
def test_a_truncated_file_is_a_clear_error_naming_it(tiny_dataset_id: str, tmp_path: Path, cut: str) -> None:
    make(BC, tiny_dataset_id).save(tmp_path / "model.zip")
    content = (tmp_path / "model.zip").read_bytes()
    broken = tmp_path / "broken.zip"
    broken.write_bytes({"end": content[:-30], "half": content[: len(content) // 2], "text": b"not a model"}[cut])
    with pytest.raises(ModelFileError, match=f"{broken}.*truncated .* or is not a model file"):
        BC.load(broken)


@pytest.mark.parametrize("algorithm", [BC, TAP], ids=lambda cls: cls.__name__)
def test_a_batch_size_above_the_dataset_size_warns(algorithm: type[OfflineAlgorithm], tiny_dataset_id: str) -> None:
    model = make(algorithm, tiny_dataset_id, batch_size=100_000)
    unit = "windows" if algorithm is TAP else "transitions"
    with pytest.warns(UserWarning, match=rf"batch_size=100000 is larger than the dataset's \d+ {unit}"):
        model.learn(1, log_interval=0)


@pytest.mark.parametrize("algorithm", [BC, TAP], ids=lambda cls: cls.__name__)
def test_predict_on_the_reset_tuple_says_what_was_given(algorithm: type[OfflineAlgorithm], tiny_dataset_id: str) -> None:
    model = make(algorithm, tiny_dataset_id)
    reset = gym.make("InvertedPendulum-v5").reset(seed=0)
    with pytest.raises(ValueError, match=r"got a tuple \(observation, info\).*obs, info = env.reset\(\)"):
        model.predict(reset)
    with pytest.raises(ValueError, match="not a rectangular array"):
        model.predict([[0.0, 0.0, 0.0, 0.0], [0.0]])
    assert model.predict(reset[0], deterministic=True)[0].shape == (1,)

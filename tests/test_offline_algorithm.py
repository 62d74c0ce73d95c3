"""The shared offline base, through its simplest subclass (behaviour cloning)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_tap.baselines import BC


class CountingCallback(BaseCallback):
    """Records the order and number of callback events."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[str] = []

    def _on_training_start(self) -> None:
        self.events.append("start")

    def _on_step(self) -> bool:
        self.events.append("step")
        return True

    def _on_training_end(self) -> None:
        self.events.append("end")


def test_callbacks_are_called_once_per_update(tiny_dataset_id: str) -> None:
    model = BC(dataset=tiny_dataset_id, batch_size=16, seed=0)
    counter = CountingCallback()
    model.learn(25, callback=counter, log_interval=10)
    assert counter.events == ["start"] + ["step"] * 25 + ["end"]
    assert model.num_timesteps == 25


def test_callback_can_stop_training(tiny_dataset_id: str) -> None:
    class StopAt(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < 7

    model = BC(dataset=tiny_dataset_id, batch_size=16)
    model.learn(100, callback=StopAt(), log_interval=0)
    assert model.num_timesteps == 7


def test_eval_and_checkpoint_callbacks_with_recovered_env(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = BC(dataset=tiny_dataset_id, batch_size=16, tensorboard_log=str(tmp_path / "tb"), seed=0)
    assert model.env is None
    callbacks = CallbackList(
        [
            EvalCallback(model.make_eval_env(), n_eval_episodes=2, eval_freq=10, log_path=str(tmp_path), warn=False),
            CheckpointCallback(save_freq=10, save_path=str(tmp_path / "ckpt"), name_prefix="bc"),
        ]
    )
    model.learn(30, callback=callbacks, log_interval=10, progress_bar=True, tb_log_name="bc_run")
    evaluations = np.load(tmp_path / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [10, 20, 30]
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["bc_10_steps.zip", "bc_20_steps.zip", "bc_30_steps.zip"]
    assert list((tmp_path / "tb").glob("bc_run_1/events.out.tfevents*"))
    # the eval env the callbacks saw as the training env was recovered from the dataset's spec
    assert isinstance(model.get_env(), VecEnv)


def test_reset_num_timesteps_false_continues_counting(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = BC(dataset=tiny_dataset_id, batch_size=16, tensorboard_log=str(tmp_path))
    model.learn(10, log_interval=5)
    model.learn(15, log_interval=5, reset_num_timesteps=False)
    assert model.num_timesteps == 25 and model._n_updates == 25
    assert len(list(tmp_path.iterdir())) == 1  # one tensorboard run continued, not a second one
    model.learn(5, log_interval=5)
    assert model.num_timesteps == 5


def test_save_never_stores_the_dataset_and_load_needs_none(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = BC(dataset=tiny_dataset_id, batch_size=16, seed=0)
    model.learn(20, log_interval=0)
    model.save(tmp_path / "bc.zip")
    with zipfile.ZipFile(tmp_path / "bc.zip") as archive:
        data = archive.read("data").decode()
        members = set(archive.namelist())
    assert "_episodes" not in data and "_sampler" not in data and "observations" not in data
    saved = {"data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth"}
    assert members == saved | {"_stable_baselines3_version", "system_info.txt", "sb3_tap_format"}
    loaded = BC.load(tmp_path / "bc.zip")
    obs = np.zeros((3, 4), np.float32)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    with pytest.raises(ValueError, match="no dataset to train on"):
        loaded.learn(5)
    loaded.set_dataset(tiny_dataset_id)
    loaded.learn(5, reset_num_timesteps=False, log_interval=0)
    assert loaded.num_timesteps == 25


@pytest.mark.parametrize("make_env", [lambda: "InvertedPendulum-v5", lambda: gym.make("InvertedPendulum-v5")])
def test_env_can_be_an_id_an_env_or_a_vec_env(tiny_dataset_id: str, make_env) -> None:
    model = BC(dataset=tiny_dataset_id, env=make_env(), batch_size=16)
    assert model.get_env().num_envs == 1
    vec = DummyVecEnv([lambda: gym.make("InvertedPendulum-v5")] * 2)
    model = BC(dataset=tiny_dataset_id, env=vec, batch_size=16)
    model.learn(3, log_interval=0)
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (2, 1)


def test_spaces_come_from_the_dataset(tiny_dataset_id: str) -> None:
    model = BC(dataset=tiny_dataset_id)
    assert model.observation_space.shape == (4,)
    assert model.action_space.shape == (1,)
    assert model.dataset_ids == [tiny_dataset_id]


def test_bad_batch_size_and_total_timesteps(tiny_dataset_id: str) -> None:
    with pytest.raises(ValueError, match="batch_size must be a positive integer, got 0"):
        BC(dataset=tiny_dataset_id, batch_size=0)
    with pytest.raises(ValueError, match="total_timesteps must be >= 0, got -1"):
        BC(dataset=tiny_dataset_id).learn(-1)


def test_unknown_dataset_id_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="minari download"):
        BC(dataset="nobody/nothing/none-v0")

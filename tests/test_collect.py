"""Dataset generation: write_dataset atomicity, replay-buffer episodes, and the SAC pipeline end to end (tiny)."""

import dataclasses
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
import torch

from sb3_tap import collect
from sb3_tap.collect import (
    Checkpoint,
    choose_checkpoints,
    collect_episodes,
    env_dataset_name,
    generate_datasets,
    replay_buffer_episodes,
    write_dataset,
)
from sb3_tap.data import load_episodes, normalized_score, recover_eval_env


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """SAC's small networks gain nothing from intra-op threads, and on a busy 2-core machine they slow it down a lot."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def _leftovers(root: Path) -> list[str]:
    return [p.name for p in root.iterdir() if p.name.startswith(".")]


def test_write_dataset_existing_id_and_overwrite(make_episodes: Callable[..., list], minari_root: Path) -> None:
    dataset_id = "test/invertedpendulum/written-v0"
    episodes = make_episodes(n_episodes=2, min_length=5, max_length=8)
    dataset = write_dataset(dataset_id, episodes, "InvertedPendulum-v5", ref_min_score=0.0, ref_max_score=10.0)
    assert dataset.total_episodes == 2 and dataset.observation_space.dtype == np.float32
    assert dataset.storage.metadata["ref_max_score"] == 10.0
    assert dataset.recover_environment().spec.id == "InvertedPendulum-v5"
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_dataset(dataset_id, episodes, "InvertedPendulum-v5")
    replaced = write_dataset(dataset_id, episodes[:1], "InvertedPendulum-v5", overwrite=True)
    assert replaced.total_episodes == 1 and minari.load_dataset(dataset_id).total_episodes == 1
    assert _leftovers(minari_root) == []
    with pytest.raises(ValueError, match="missing"):
        write_dataset("test/invertedpendulum/broken-v0", [{"observations": np.zeros((2, 4))}], "InvertedPendulum-v5")
    with pytest.raises(ValueError, match="observations has 3 rows, expected"):
        write_dataset(
            "test/invertedpendulum/broken-v0", [{**episodes[0], "observations": np.zeros((3, 4))}], "InvertedPendulum-v5"
        )
    assert not (minari_root / "test" / "invertedpendulum" / "broken-v0").exists()


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_interrupted_write_leaves_no_dataset(
    make_episodes: Callable[..., list], minari_root: Path, monkeypatch: pytest.MonkeyPatch, error: type
) -> None:
    episodes = make_episodes(n_episodes=3, min_length=5, max_length=8)
    real_update = minari.dataset._storages.hdf5_storage.HDF5Storage.update_episodes

    def fail_midway(self: object, buffers: list) -> None:
        buffers = list(buffers)
        real_update(self, buffers[:1])  # part of the data is on disk when the failure hits
        raise error("interrupted")

    monkeypatch.setattr(minari.dataset._storages.hdf5_storage.HDF5Storage, "update_episodes", fail_midway)
    dataset_id = f"test/invertedpendulum/interrupted-{error.__name__.lower()}-v0"
    with pytest.raises(error):
        write_dataset(dataset_id, episodes, "InvertedPendulum-v5")
    monkeypatch.undo()
    assert dataset_id not in minari.list_local_datasets()
    assert not (minari_root / dataset_id).exists()
    assert _leftovers(minari_root) == []
    # an interrupted overwrite keeps the previous dataset intact
    write_dataset(dataset_id, episodes, "InvertedPendulum-v5")
    monkeypatch.setattr(minari.dataset._storages.hdf5_storage.HDF5Storage, "update_episodes", fail_midway)
    with pytest.raises(error):
        write_dataset(dataset_id, episodes[:1], "InvertedPendulum-v5", overwrite=True)
    monkeypatch.undo()
    assert minari.load_dataset(dataset_id).total_episodes == 3


def test_collect_episodes_and_names() -> None:
    env = gym.make("Pendulum-v1")
    episodes = collect_episodes(env, lambda _: env.action_space.sample(), n_steps=50, max_episode_steps=20, seed=3)
    assert [len(e["rewards"]) for e in episodes] == [20, 20, 20]  # the last episode is completed
    assert all(e["truncations"][-1] and not e["terminations"].any() for e in episodes)
    assert episodes[1]["seed"] == 4 and episodes[0]["observations"].shape == (21, 3)
    assert env_dataset_name("Hopper-v5") == "hopper" and env_dataset_name("PointMaze_UMaze-v3") == "pointmaze_umaze"


def test_choose_checkpoints() -> None:
    checkpoints = [Checkpoint(step, f"c{step}", ret, 0.0) for step, ret in [(1, 10.0), (2, 45.0), (3, 30.0), (4, 100.0)]]
    expert, medium = choose_checkpoints(checkpoints, 0.4)
    assert expert.step == 4 and medium.step == 2  # 45 is the closest to 0.4 x 100
    expert, medium = choose_checkpoints(checkpoints, 0.4, baseline=-50.0)  # target -50 + 0.4 x 150 = 10
    assert medium.step == 1


def test_replay_buffer_episodes() -> None:
    from stable_baselines3.common.buffers import ReplayBuffer

    obs_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    act_space = gym.spaces.Box(np.array([-2.0], np.float32), np.array([4.0], np.float32), dtype=np.float32)
    buffer = ReplayBuffer(20, obs_space, act_space, handle_timeout_termination=True)
    # episode 1: 3 steps, terminated; episode 2: 2 steps, time limit; episode 3: cut by the prefix
    ends = {2: (True, False), 4: (True, True)}
    for t in range(8):
        done, timeout = ends.get(t, (False, False))
        buffer.add(
            np.array([[t, 0]]), np.array([[t + 0.5, 1]]), np.array([[0.5]]), np.array([float(t)]), np.array([done]),
            [{"TimeLimit.truncated": timeout}],
        )  # fmt: skip
    episodes = replay_buffer_episodes(buffer, 7, act_space)
    assert [len(e["rewards"]) for e in episodes] == [3, 2, 2]
    assert [(e["terminations"][-1], e["truncations"][-1]) for e in episodes] == [(True, False), (False, True), (False, True)]
    np.testing.assert_array_equal(episodes[0]["observations"][:, 0], [0, 1, 2, 2.5])
    np.testing.assert_allclose(episodes[0]["actions"], 2.5)  # 0.5 in [-1, 1] -> 2.5 in [-2, 4]
    np.testing.assert_array_equal(episodes[2]["rewards"], [5, 6])
    with pytest.raises(ValueError, match="first 9 transitions"):
        replay_buffer_episodes(buffer, 9, act_space)


@pytest.mark.usefixtures("one_torch_thread")
def test_generate_datasets_end_to_end(minari_root: Path, tmp_path: Path) -> None:
    written = generate_datasets(
        "InvertedPendulum-v5",
        "tinycollect",
        300,
        checkpoint_freq=100,
        eval_episodes=2,
        dataset_steps=200,
        learning_starts=100,
        random_episodes=5,
        work_dir=tmp_path,
        progress_bar=False,
        verbose=0,
        sac_kwargs={"batch_size": 32, "policy_kwargs": {"net_arch": [32, 32]}},
    )
    assert set(written) == {"expert", "medium", "medium-replay"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [c["step"] for c in summary["checkpoints"]] == [100, 200, 300]
    assert all(Path(c["path"]).exists() for c in summary["checkpoints"])
    for name in ("expert", "medium"):
        dataset_id = f"tinycollect/invertedpendulum/{name}-v0"
        episodes = load_episodes(dataset_id)
        assert episodes.n_steps >= 200
        assert minari.load_dataset(dataset_id).observation_space.dtype == np.float32
    replay = load_episodes("tinycollect/invertedpendulum/medium-replay-v0")
    assert replay.n_steps == summary["medium_step"]
    expert = load_episodes("tinycollect/invertedpendulum/expert-v0")
    # ref_max_score is the expert dataset's mean return
    assert normalized_score("tinycollect/invertedpendulum/expert-v0", expert.episode_returns().mean()) == pytest.approx(100.0)
    env = recover_eval_env("tinycollect/invertedpendulum/medium-v0")
    assert env.spec.id == "InvertedPendulum-v5"
    with pytest.raises(FileExistsError):
        generate_datasets("InvertedPendulum-v5", "tinycollect", 300, work_dir=tmp_path, progress_bar=False, verbose=0)


@pytest.mark.usefixtures("one_torch_thread")
def test_command_line(minari_root: Path, tmp_path: Path) -> None:
    collect.main(
        [
            "--env", "Pendulum-v1", "--namespace", "tinycli", "--sac-steps", "200", "--learning-starts", "100",
            "--checkpoint-freq", "100", "--eval-episodes", "1", "--dataset-steps", "200", "--random-episodes", "2",
            "--medium-baseline", "random", "--datasets", "medium", "medium-replay", "--work-dir", str(tmp_path),
            "--no-progress",
        ]
    )  # fmt: skip
    assert "tinycli/pendulum/medium-v0" in minari.list_local_datasets()
    assert "tinycli/pendulum/expert-v0" not in minari.list_local_datasets()
    medium_step = json.loads((tmp_path / "summary.json").read_text())["medium_step"]
    assert load_episodes("tinycli/pendulum/medium-replay-v0").n_steps == medium_step


def test_eval_env_is_recorded_and_recovered(make_episodes: Callable[..., list]) -> None:
    eval_spec = dataclasses.replace(gym.spec("InvertedPendulum-v5"), max_episode_steps=77)
    dataset_id = "test/invertedpendulum/with-eval-env-v0"
    write_dataset(
        dataset_id, make_episodes(n_episodes=1, min_length=5, max_length=6), "InvertedPendulum-v5", eval_env=eval_spec
    )
    assert recover_eval_env(dataset_id).spec.max_episode_steps == 77
    assert recover_eval_env(dataset_id, eval_env=False).spec.max_episode_steps == 1000

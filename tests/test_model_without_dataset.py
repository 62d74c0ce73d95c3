"""A saved model rebuilds its evaluation env and scores its returns without the dataset that trained it."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from tiny_models import TINY_SETTINGS, tiny_settings

from sb3_tap.common.offline_algorithm import OfflineAlgorithm
from sb3_tap.data import load_episodes, normalized_score
from sb3_tap.tap import TAP
from sb3_tap.zoo.__main__ import main


@pytest.fixture
def hide_datasets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """Point ``MINARI_DATASETS_PATH`` at an empty folder: no dataset can be found any more."""
    return lambda: monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "no_datasets"))


@pytest.mark.parametrize("algorithm", list(TINY_SETTINGS), ids=lambda cls: cls.__name__)
def test_loaded_model_makes_its_eval_env_and_scores_without_the_dataset(
    algorithm: type[OfflineAlgorithm], tiny_dataset_id: str, tmp_path: Path, hide_datasets: Callable[[], None]
) -> None:
    model = algorithm("MlpPolicy", dataset=tiny_dataset_id, **tiny_settings(algorithm))
    model.learn(2)
    model.save(tmp_path / "model.zip")
    dataset_score = float(np.mean(normalized_score(tiny_dataset_id, load_episodes(tiny_dataset_id).episode_returns())))
    expected_score = normalized_score(tiny_dataset_id, [10.0, 50.0])
    hide_datasets()

    loaded = algorithm.load(tmp_path / "model.zip")
    env = loaded.make_eval_env()
    assert isinstance(env, Monitor) and env.spec is not None and env.spec.id == "InvertedPendulum-v5"
    returns, lengths = evaluate_policy(loaded, env, n_eval_episodes=1, return_episode_rewards=True)
    assert len(returns) == 1 and lengths[0] >= 1
    np.testing.assert_allclose(loaded.normalized_score([10.0, 50.0]), expected_score)  # Minari's get_normalized_score x100
    assert loaded.evaluation_info is not None
    assert loaded.evaluation_info.dataset_score == pytest.approx(dataset_score)
    assert loaded.get_env() is not None  # SB3's accessor rebuilds it too


def test_deployable_file_keeps_the_eval_env(tiny_dataset_id: str, tmp_path: Path, hide_datasets: Callable[[], None]) -> None:
    model = TAP("MlpPolicy", dataset=tiny_dataset_id, **tiny_settings(TAP))
    model.save(tmp_path / "deploy.zip", include_optimizer=False)
    hide_datasets()
    env = TAP.load(tmp_path / "deploy.zip").make_eval_env(render_mode="rgb_array")
    assert env.unwrapped.render_mode == "rgb_array"  # make_kwargs reach gymnasium.make


def test_file_without_the_spec_loads_and_says_what_is_missing(
    tiny_dataset_id: str, tmp_path: Path, hide_datasets: Callable[[], None]
) -> None:
    model = TAP("MlpPolicy", dataset=tiny_dataset_id, **tiny_settings(TAP))
    # what files saved before models kept their evaluation env look like: no evaluation_info in the data member
    model.save(tmp_path / "old.zip", exclude=["evaluation_info"])
    with zipfile.ZipFile(tmp_path / "old.zip") as archive:
        assert "evaluation_info" not in json.loads(archive.read("data"))
    assert isinstance(TAP.load(tmp_path / "old.zip").make_eval_env(), Monitor)  # dataset here: recovered from it
    hide_datasets()
    old = TAP.load(tmp_path / "old.zip")
    action, _ = old.predict(np.zeros(4, dtype=np.float32), deterministic=True)  # acting needs nothing more
    assert action.shape == (1,)
    with pytest.raises(ValueError, match="stores no evaluation env spec") as error:
        old.make_eval_env()
    assert tiny_dataset_id in str(error.value) and "earlier version" in str(error.value)
    with pytest.raises(ValueError, match="knows no reference scores"):
        old.normalized_score([1.0])


def test_zoo_evaluates_a_run_without_its_dataset(
    tiny_dataset_id: str, tmp_path: Path, hide_datasets: Callable[[], None], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--log-folder", str(tmp_path), "--seed", "0",
            "-n", "3", "--no-progress", "--verbose", "0", "-params", "eval_episodes:1", "checkpoint_freq:0",
            "policy_kwargs:dict(net_arch=[8])", "batch_size:16",
            # a wrapper that takes the run's datasets for their reference scores gets the model's instead
            "env_wrapper:sb3_tap.wrappers.NormalizedScoreWrapper"]  # fmt: skip
    assert main(argv) == 0
    (run,) = (tmp_path / "bc").iterdir()
    hide_datasets()
    capsys.readouterr()
    assert main(["evaluate", "--path", str(run), "--episodes", "2", "--n-envs", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    report = json.loads((run / "evaluation_final_seed0_2ep_1envs.json").read_text())
    assert report["episodes"] == 2 and report["normalized_score"] is not None and report["dataset_score"] is not None
    assert f"the dataset's own score: {report['dataset_score']:.1f}" in out
    assert "the dataset's ref_min_score" in out


def test_the_datasets_own_evaluation_env_is_kept(
    make_episodes: Callable[..., list], hide_datasets: Callable[[], None], tmp_path: Path
) -> None:
    import dataclasses

    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer

    from sb3_tap.baselines import BC

    episodes = make_episodes(n_episodes=2, min_length=5, max_length=6)
    fields = ("observations", "actions", "rewards", "terminations", "truncations")
    buffers = [EpisodeBuffer(id=i, **{name: list(episode[name]) for name in fields}) for i, episode in enumerate(episodes)]
    eval_spec = dataclasses.replace(gym.spec("InvertedPendulum-v5"), max_episode_steps=77)  # not the collection env's
    dataset_id = "test/invertedpendulum/own-eval-env-v0"
    minari.create_dataset_from_buffers(
        dataset_id, buffers, env="InvertedPendulum-v5", eval_env=eval_spec, algorithm_name="scripted", author="test",
        author_email="test@example.org", code_permalink="https://example.org", description="an eval env of its own",
    )  # fmt: skip
    BC("MlpPolicy", dataset=dataset_id, **tiny_settings(BC)).save(tmp_path / "bc.zip")
    hide_datasets()
    env = BC.load(tmp_path / "bc.zip").make_eval_env()
    assert env.spec is not None and env.spec.max_episode_steps == 77  # what Minari's recover_environment(eval_env=True) makes

"""Tests of ``sb3_tap.common.callbacks``: normalised-score evaluations, resumable checkpoints, atomic saves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sb3_tap.baselines import BC
from sb3_tap.common.callbacks import (
    NormalizedScoreEvalCallback,
    ResumableCheckpointCallback,
    list_checkpoints,
    save_atomically,
    standard_error,
)
from sb3_tap.common.files import atomic_path, write_json_atomically
from sb3_tap.wrappers import reference_scores
from sb3_tap.zoo.envs import make_eval_vec_env


def tiny_bc(dataset_id: str) -> BC:
    return BC("MlpPolicy", dataset=dataset_id, policy_kwargs={"net_arch": [8]}, batch_size=16, seed=0)


def test_eval_callback_scores_and_final_evaluation(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_bc(tiny_dataset_id)
    env = make_eval_vec_env([tiny_dataset_id], n_envs=2, seed=0)
    callback = NormalizedScoreEvalCallback(
        env, dataset_ids=tiny_dataset_id, n_eval_episodes=2, eval_freq=4, log_path=str(tmp_path), verbose=0, warn=False
    )
    model.learn(10, callback=callback, log_interval=0)
    with np.load(tmp_path / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [4, 8, 10]  # multiples of eval_freq, then the end of training
        low, high = reference_scores(tiny_dataset_id)
        np.testing.assert_allclose(data["normalized_scores"], 100 * (data["results"] - low) / (high - low))
    assert callback.last_normalized_score == pytest.approx(float(np.mean(callback.evaluations_scores[-1])))

    # resumed from update 8: the evaluation at 10 belongs to the interrupted part and is dropped
    model.num_timesteps = 8
    resumed = NormalizedScoreEvalCallback(env, dataset_ids=tiny_dataset_id, eval_freq=4, log_path=str(tmp_path), warn=False)
    resumed.init_callback(model)
    assert resumed.evaluations_timesteps == [4, 8]
    assert resumed.best_mean_reward == max(float(np.mean(r)) for r in callback.evaluations_results[:2])


@pytest.mark.parametrize("dropped_was_best", [True, False])
def test_resume_drops_a_best_model_of_a_dropped_evaluation(
    tiny_dataset_id: str, tmp_path: Path, dropped_was_best: bool
) -> None:
    model = tiny_bc(tiny_dataset_id)
    results = [[1.0, 1.0], [5.0, 5.0]] if dropped_was_best else [[5.0, 5.0], [1.0, 1.0]]
    np.savez(tmp_path / "evaluations.npz", timesteps=[4, 8], results=results, ep_lengths=[[3, 3], [3, 3]])
    save_atomically(model, str(tmp_path / "best_model.zip"))
    model.num_timesteps = 4  # resumed from update 4: the evaluation at 8 is redone
    callback = NormalizedScoreEvalCallback(
        make_eval_vec_env([tiny_dataset_id]), eval_freq=4, log_path=str(tmp_path), best_model_save_path=str(tmp_path)
    )
    callback.init_callback(model)
    assert callback.evaluations_timesteps == [4] and callback.best_mean_reward == results[0][0]
    # the best model came from update 8 in the first case: it is not this run's best any more
    assert (tmp_path / "best_model.zip").exists() == (not dropped_was_best)


def test_eval_callback_without_reference_scores(make_dataset, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    dataset_id = make_dataset("no-refs-cb", ref_scores=False)
    model = tiny_bc(dataset_id)
    callback = NormalizedScoreEvalCallback(
        make_eval_vec_env([dataset_id]),
        dataset_ids=dataset_id,
        n_eval_episodes=1,
        eval_freq=0,
        log_path=str(tmp_path),
        warn=False,
    )
    model.learn(3, callback=callback, log_interval=0)
    with np.load(tmp_path / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [3] and "normalized_scores" not in data


def test_checkpoints_at_multiples_keep_last(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_bc(tiny_dataset_id)
    model.learn(7, callback=ResumableCheckpointCallback(2, str(tmp_path), keep_last=2), log_interval=0)
    assert [step for step, _ in list_checkpoints(str(tmp_path))] == [4, 6]
    # a resumed run saves at the same multiples of the update count, not of its own calls
    model.learn(
        5, callback=ResumableCheckpointCallback(2, str(tmp_path), keep_last=0), log_interval=0, reset_num_timesteps=False
    )
    assert [step for step, _ in list_checkpoints(str(tmp_path))] == [4, 6, 8, 10, 12]
    assert not list(tmp_path.glob("*.partial"))
    loaded = BC.load(list_checkpoints(str(tmp_path))[-1][1])
    assert loaded.num_timesteps == 12


def test_save_atomically_replaces(tiny_dataset_id: str, tmp_path: Path) -> None:
    model = tiny_bc(tiny_dataset_id)
    path = tmp_path / "sub" / "model.zip"
    save_atomically(model, str(path))
    save_atomically(model, str(path))
    assert BC.load(path).num_timesteps == 0
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.zip"]


def test_atomic_path_leaves_the_old_file_on_error(tmp_path: Path) -> None:
    path = tmp_path / "result.json"
    write_json_atomically(path, {"score": 1})
    with pytest.raises(RuntimeError), atomic_path(path) as temporary:
        Path(temporary).write_text('{"sco')
        raise RuntimeError("interrupted while writing")
    assert json.loads(path.read_text()) == {"score": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]
    with atomic_path(tmp_path / "evaluations.npz") as temporary:
        np.savez(temporary, x=[1])  # the temporary name keeps the extension: savez appends nothing
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evaluations.npz", "result.json"]


def test_standard_error() -> None:
    assert standard_error([1.0]) == 0.0
    assert standard_error([1.0, 3.0]) == pytest.approx(1.0)

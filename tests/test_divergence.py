"""Training that diverges: a NaN or inf loss or gradient stops learn() at once, naming the loss, the update and the last
checkpoint."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tiny_models import tiny_settings

from sb3_tap.baselines import BC, CQL, IQL, TD3BC
from sb3_tap.common.callbacks import ResumableCheckpointCallback
from sb3_tap.common.offline_algorithm import OfflineAlgorithm, TrainingDivergedError
from sb3_tap.tap import TAP

# the prior stage starts late: the NaN batch meets the VQ-VAE stage
SETTINGS = {
    cls: tiny_settings(cls, prior_start=100) if cls is TAP else tiny_settings(cls) for cls in (TAP, BC, IQL, CQL, TD3BC)
}
# what each reports first: a loss, or (the Gaussian actors refuse NaN parameters before a loss exists) the failure
FIRST_PROBLEM = {
    TAP: "train/vqvae_loss = nan",
    BC: "train/actor_loss = nan",
    IQL: "the update failed on NaN or inf values (ValueError: Expected parameter loc",
    CQL: "the update failed on NaN or inf values (ValueError: Expected parameter loc",
    TD3BC: "loss = nan",
}


def inject_nan_batch(monkeypatch: pytest.MonkeyPatch, model: OfflineAlgorithm, at_update: int) -> None:
    """From update ``at_update`` (1-based) on, every minibatch is NaN (as a corrupt dataset row would make it)."""
    next_batch = type(model)._next_batch

    def poisoned(self: OfflineAlgorithm) -> dict[str, torch.Tensor]:
        batch = next_batch(self)
        if model.num_timesteps + 1 >= at_update:
            batch = {
                name: torch.full_like(value, float("nan")) if value.is_floating_point() else value
                for name, value in batch.items()
            }
        return batch

    monkeypatch.setattr(type(model), "_next_batch", poisoned)  # on the class: checkpoints save no function


@pytest.mark.parametrize("algorithm", list(SETTINGS), ids=lambda cls: cls.__name__)
def test_a_nan_batch_stops_training_naming_the_loss_the_update_and_the_checkpoint(
    algorithm: type[OfflineAlgorithm], tiny_dataset_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = algorithm("MlpPolicy", tiny_dataset_id, **SETTINGS[algorithm])
    inject_nan_batch(monkeypatch, model, at_update=7)
    checkpoints = ResumableCheckpointCallback(3, str(tmp_path), "model")
    with pytest.raises(TrainingDivergedError, match=r"training diverged at update 7: ") as error:
        model.learn(20, callback=checkpoints, log_interval=0)
    assert model.num_timesteps == 6  # stopped at once: the diverged update is not counted, none after it ran
    assert str(tmp_path / "model_6_steps.zip") in str(error.value)
    assert FIRST_PROBLEM[algorithm] in str(error.value)
    # the checkpoint named is intact: training resumes from it
    monkeypatch.undo()
    resumed = algorithm.load(tmp_path / "model_6_steps.zip", dataset=tiny_dataset_id)
    resumed.learn(2, log_interval=0, reset_num_timesteps=False)
    assert all(torch.isfinite(p).all() for p in resumed.policy.parameters())


def test_a_non_finite_gradient_norm_stops_training_without_a_checkpoint(tiny_dataset_id: str) -> None:
    model = TAP("MlpPolicy", tiny_dataset_id, **SETTINGS[TAP])
    train_step = model.train_step

    def exploding(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor | float]:
        metrics = train_step(batch)
        if model.num_timesteps == 2:
            metrics["train/grad_norm"] = torch.tensor(float("inf"))
        return metrics

    model.train_step = exploding  # type: ignore[method-assign]
    with pytest.raises(TrainingDivergedError, match=r"update 3: train/grad_norm = inf .*no checkpoint was saved"):
        model.learn(10, log_interval=0)

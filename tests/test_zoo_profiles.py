"""``sb3_tap.zoo.profile_kwargs``: a zoo profile's constructor arguments, from Python, merged as ``train`` merges them."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from sb3_tap.tap import TAP
from sb3_tap.zoo import ZooError, profile_kwargs
from sb3_tap.zoo.__main__ import main


def test_cpu_profile_builds_a_cpu_sized_model(tiny_dataset_id: str) -> None:
    kwargs = profile_kwargs("tap", tiny_dataset_id, "cpu")
    model = TAP("MlpPolicy", dataset=tiny_dataset_id, **kwargs)
    assert model.batch_size == 128 and model.mixed_precision is True
    assert model.policy_kwargs["n_embd"] == 128 and model.policy_kwargs["n_layer"] == 3
    assert "n_timesteps" not in kwargs and "eval_freq" not in kwargs  # the zoo's own keys stay out


def test_overrides_merge_key_by_key_like_params() -> None:
    kwargs = profile_kwargs("tap", "mujoco/hopper/medium-v0", "cpu", overrides={"policy_kwargs": {"n_layer": 1}})
    assert kwargs["policy_kwargs"]["n_layer"] == 1 and kwargs["policy_kwargs"]["n_embd"] == 128
    assert kwargs["termination_penalty"] == -100  # the */hopper/* section applies to Minari's public ids


def test_same_arguments_as_a_train_run(tiny_dataset_id: str, tmp_path: Path) -> None:
    argv = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--profile", "cpu", "--log-folder", str(tmp_path),
            "--seed", "0", "-n", "1", "--no-progress", "--verbose", "0", "-params", "eval_episodes:0",
            "checkpoint_freq:0"]  # fmt: skip
    assert main(argv) == 0
    (run,) = (tmp_path / "bc").iterdir()
    config = yaml.safe_load((run / "config.yml").read_text())
    kwargs = profile_kwargs("bc", tiny_dataset_id, "cpu")
    assert kwargs == {key: value for key, value in config.items() if key in kwargs}
    assert kwargs and set(kwargs) <= set(config)


def test_unknown_profile_names_the_known_ones() -> None:
    with pytest.raises(ZooError, match=r"unknown profile 'cpux'.*known: cpu"):
        profile_kwargs("tap", "mujoco/hopper/medium-v0", "cpux")

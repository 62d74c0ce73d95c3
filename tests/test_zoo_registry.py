"""Tests of the zoo's algorithm registry and of its rl_zoo3 registration."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest

from sb3_tap.baselines import BC
from sb3_tap.zoo import register_rl_zoo3
from sb3_tap.zoo.errors import ZooError
from sb3_tap.zoo.registry import ALGOS, canonical_algo, display_name, get_algo_class


def test_every_algorithm_imports() -> None:
    from sb3_tap.common.offline_algorithm import OfflineAlgorithm

    for name in ALGOS:
        assert issubclass(get_algo_class(name), OfflineAlgorithm)
    assert set(ALGOS) >= {"tap", "bc", "iql", "cql", "td3bc"}


def test_names_and_aliases() -> None:
    assert canonical_algo("TAP") == "tap"
    assert canonical_algo("td3+bc") == "td3bc"
    assert display_name("td3bc") == "TD3+BC" and display_name("iql") == "IQL"
    with pytest.raises(ZooError, match=r"unknown algorithm 'cqll' \(did you mean 'cql'\?\)"):
        canonical_algo("cqll")
    with pytest.raises(ZooError, match="unknown algorithm 'ppo'; known:"):
        get_algo_class("ppo")


def save_tiny_bc(dataset_id: str, path: Path) -> Path:
    model = BC("MlpPolicy", dataset=dataset_id, policy_kwargs={"net_arch": [8]}, seed=0)
    model.learn(2)
    model.save(path)
    return path


def test_register_into_rl_zoo3_algos(tiny_dataset_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The registration fills rl_zoo3.ALGOS, through which rl_zoo3's scripts load agents (a stand-in module here)."""
    fake = types.ModuleType("rl_zoo3")
    fake.ALGOS = {"ppo": object}  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "rl_zoo3", fake)
    added = register_rl_zoo3()
    assert set(added) == set(ALGOS)
    assert fake.ALGOS["tap"] is get_algo_class("tap") and "ppo" in fake.ALGOS  # type: ignore[attr-defined]
    path = save_tiny_bc(tiny_dataset_id, tmp_path / "bc.zip")
    loaded = fake.ALGOS["bc"].load(path)  # type: ignore[attr-defined]
    assert isinstance(loaded, BC) and loaded.num_timesteps == 2


def test_register_without_rl_zoo3(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rl_zoo3", None)  # makes `import rl_zoo3` fail
    with pytest.raises(ZooError, match="rl_zoo3 is not installed"):
        register_rl_zoo3()


def test_real_rl_zoo3_loads_a_zoo_run(tiny_dataset_id: str, tmp_path: Path) -> None:
    rl_zoo3 = pytest.importorskip("rl_zoo3")
    from rl_zoo3.utils import get_latest_run_id

    from sb3_tap.zoo.__main__ import main

    args = ["train", "--algo", "bc", "--dataset", tiny_dataset_id, "--log-folder", str(tmp_path), "-n", "5"]
    assert main([*args, "--eval-episodes", "0", "--no-progress", "--verbose", "0"]) == 0
    register_rl_zoo3()
    slug = "test-invertedpendulum-tiny-v0"
    run_id = get_latest_run_id(str(tmp_path / "bc"), slug)
    assert run_id == 1
    model = rl_zoo3.ALGOS["bc"].load(tmp_path / "bc" / f"{slug}_{run_id}" / f"{slug}.zip")
    assert model.num_timesteps == 5

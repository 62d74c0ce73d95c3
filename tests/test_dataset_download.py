"""Missing public datasets are downloaded on request through Minari's own ``download_dataset`` (faked: no network)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import minari
import pytest
from minari.storage.datasets_root_dir import get_dataset_path

from sb3_tap.baselines import BC
from sb3_tap.data import DatasetDownloadError, resolve_datasets
from sb3_tap.zoo.__main__ import main
from sb3_tap.zoo.train import check_datasets

SMALL = {"policy_kwargs": {"net_arch": [8]}, "batch_size": 16, "seed": 0}


@pytest.fixture
def remote(make_dataset: Callable[..., str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[str, list[str]]:
    """A dataset only "on the server": ``MINARI_DATASETS_PATH`` points at an empty root, and ``minari.download_dataset``
    copies the dataset into it (what the real one does over the network); returns its id and the calls made."""
    dataset_id = make_dataset("remote")
    source = get_dataset_path(dataset_id)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty_root"))
    calls: list[str] = []

    def fake_download(requested: str, force_download: bool = False) -> None:
        calls.append(requested)
        shutil.copytree(source, get_dataset_path(requested), dirs_exist_ok=True)

    monkeypatch.setattr(minari, "download_dataset", fake_download)
    return dataset_id, calls


def offline(requested: str, force_download: bool = False) -> None:
    raise ConnectionError("[Errno -2] Name or service not known")  # what an offline machine gets from Minari's client


def test_missing_dataset_is_downloaded_only_when_asked(remote: tuple[str, list[str]]) -> None:
    dataset_id, calls = remote
    with pytest.raises(ValueError, match=r"download=True \(Python\), --download \(sb3-tap train\)"):
        BC("MlpPolicy", dataset=dataset_id, **SMALL)
    assert calls == []
    model = BC("MlpPolicy", dataset=dataset_id, download=True, **SMALL)
    assert calls == [dataset_id] and model.dataset_ids == [dataset_id]
    resolve_datasets(dataset_id, download=True)  # now local: not downloaded again
    assert calls == [dataset_id]


def test_offline_download_names_the_id_and_the_command(
    make_dataset: Callable[..., str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dataset_id = make_dataset("remote")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty_root"))
    monkeypatch.setattr(minari, "download_dataset", offline)
    with pytest.raises(DatasetDownloadError) as error:
        BC("MlpPolicy", dataset=dataset_id, download=True, **SMALL)
    message = str(error.value)
    assert f"could not download Minari dataset {dataset_id!r}" in message and "ConnectionError" in message
    assert f"`minari download {dataset_id}`" in message and "network access" in message


def test_cli_downloads_with_the_flag_and_reports_an_offline_failure(
    remote: tuple[str, list[str]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    dataset_id, calls = remote
    argv = ["train", "--algo", "bc", "--dataset", dataset_id, "--log-folder", str(tmp_path / "logs"), "--seed", "0",
            "-n", "2", "--no-progress", "--verbose", "0", "-params", "eval_episodes:0", "checkpoint_freq:0",
            "policy_kwargs:dict(net_arch=[8])", "batch_size:16"]  # fmt: skip
    assert main(argv) == 2
    assert "--download" in capsys.readouterr().err and calls == []
    monkeypatch.setattr(minari, "download_dataset", offline)
    assert main([*argv, "--download"]) == 2
    err = capsys.readouterr().err
    assert f"could not download Minari dataset {dataset_id!r}" in err and f"`minari download {dataset_id}`" in err
    assert not (tmp_path / "logs").exists()  # nothing written before the data is there


def test_zoo_downloads_a_missing_dataset_once(remote: tuple[str, list[str]]) -> None:
    dataset_id, calls = remote
    check_datasets([dataset_id], download=True)
    assert calls == [dataset_id]
    check_datasets([dataset_id], download=True)  # present now
    assert calls == [dataset_id]


def test_missing_project_dataset_says_how_it_is_generated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "empty_root"))
    with pytest.raises(ValueError, match=r"the sb3tap/\* datasets are not on Minari's server, they are made with"):
        resolve_datasets("sb3tap/hopper/medium-v0")


def test_load_downloads_the_dataset_to_resume_on(remote: tuple[str, list[str]], tmp_path: Path) -> None:
    dataset_id, calls = remote
    BC("MlpPolicy", dataset=dataset_id, download=True, **SMALL).save(tmp_path / "bc.zip")
    shutil.rmtree(get_dataset_path(dataset_id))  # gone again: e.g. another machine
    resumed = BC.load(tmp_path / "bc.zip", dataset=dataset_id, download=True)
    assert calls == [dataset_id, dataset_id] and resumed.learn(1).num_timesteps == 1

"""``studies/tap_score/tap_ablations.py``: a cell is the package's evaluation of the run under the cell's setting."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from benchmark_scripts import load_study_script
from tiny_models import TINY_ZOO_TAP_PARAMS

from sb3_tap.zoo.__main__ import main
from sb3_tap.zoo.evaluate import evaluate
from sb3_tap.zoo.sweep import load_sweep


@pytest.fixture(scope="module")
def finished_run(tiny_dataset_id: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("ablations")
    params = {**TINY_ZOO_TAP_PARAMS, "eval_freq": 0, "eval_episodes": 2, "n_envs": 2}
    sweep = {"name": "ablations", "log_folder": str(folder / "logs"), "datasets": [tiny_dataset_id]}
    sweep["algos"] = {"tap": {"params": params, "profile": "cpu"}}
    (folder / "sweep.yml").write_text(yaml.safe_dump(sweep, sort_keys=False))
    assert main(["sweep", str(folder / "sweep.yml")]) == 0
    (run,) = load_sweep(folder / "sweep.yml").runs
    return run.run_dir


def test_a_cell_scores_the_same_episodes_as_sb3_tap_evaluate(finished_run: Path, tmp_path: Path) -> None:
    ablations = load_study_script("tap_ablations")
    cell = ablations.run_cell(finished_run, {"beam_width": 2}, episodes=3, seed=5)
    report = evaluate(
        str(finished_run),
        episodes=3,
        n_envs=3,
        seed=5,
        progress_bar=False,
        planning={"beam_width": 2},
        output=str(tmp_path / "report.json"),
    )
    assert cell["returns"] == report["returns"] and cell["normalized_scores"] == report["normalized_scores"]
    assert cell["planning"] == {"beam_width": 2} and cell["env_seeds"] == [5, 7] and len(cell["lengths"]) == 3


def test_a_cell_of_a_missing_checkpoint_is_an_error(finished_run: Path) -> None:
    ablations = load_study_script("tap_ablations")
    with pytest.raises(Exception, match="checkpoint"):
        ablations.run_cell(finished_run, {"checkpoint": 123456}, episodes=1, seed=0)


def test_the_critic_copy_trains_with_the_given_expectile_and_plans_like_the_original(
    finished_run: Path, tmp_path: Path
) -> None:
    from sb3_tap.tap import TAP

    add_critic = load_study_script("tap_add_critic")
    record = add_critic.add_critic(finished_run, tmp_path / "copy", updates=3, seed=0, expectile=0.9)
    assert record["expectile"] == 0.9 and record["updates"] == 3
    (model_file,) = (tmp_path / "copy").glob("*.zip")
    copy = TAP.load(model_file, device="cpu")
    assert copy.policy.critic is not None and copy.value_critic is not None and copy.value_critic.expectile == 0.9
    assert (tmp_path / "copy" / "critic.json").is_file() and not (tmp_path / "copy" / "result.json").exists()
    decoded = evaluate(str(finished_run), episodes=2, n_envs=2, seed=3, progress_bar=False, output=str(tmp_path / "a.json"))
    with_critic = evaluate(
        str(tmp_path / "copy"), episodes=2, n_envs=2, seed=3, progress_bar=False, output=str(tmp_path / "b.json")
    )
    assert with_critic["returns"] == decoded["returns"]  # bootstrap="decoded" never reads the critic


def test_a_critic_copy_with_an_expectile_outside_0_1_is_refused_before_anything_is_written(
    finished_run: Path, tmp_path: Path
) -> None:
    add_critic = load_study_script("tap_add_critic")
    with pytest.raises(ValueError, match=r"expectile must be a number in \(0, 1\), got 1.5"):
        add_critic.add_critic(finished_run, tmp_path / "copy", updates=1, seed=0, expectile=1.5)
    assert not (tmp_path / "copy").exists()

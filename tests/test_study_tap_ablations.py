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
